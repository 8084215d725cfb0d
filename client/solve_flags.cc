#include "client/solve_flags.h"

#include <cctype>
#include <utility>

#include "engine/error.h"

namespace rad::cli {
namespace {

// 10000000000000 -> "1e13", 4294967296 -> "4294967296": a bound as a user would write it.
std::string CountText(uint64_t n) {
    int zeros = 0;
    uint64_t lead = n;
    while (lead >= 10 && lead % 10 == 0) lead /= 10, ++zeros;
    if (zeros >= 4 && lead < 10)
        return std::to_string(lead) + "e" + std::to_string(zeros);
    return std::to_string(n);
}

bool IsDigit(char c) { return std::isdigit(static_cast<unsigned char>(c)) != 0; }

}  // namespace

std::optional<uint64_t> ParseCount(std::string_view text, uint64_t min, uint64_t max,
                                   std::string* error) {
    auto fail = [&](const std::string& why) -> std::optional<uint64_t> {
        if (error) *error = std::string(text) + why;
        return std::nullopt;
    };
    const std::string range =
        " is out of range [" + CountText(min) + ", " + CountText(max) + "]";
    // Decimal, exactly: value = digits x 10^exponent, so that 2.5e6 is whole and 1e-3 is
    // not, without the rounding of a conversion to double.
    size_t i = 0;
    bool negative = false;
    if (i < text.size() && (text[i] == '+' || text[i] == '-'))
        negative = text[i++] == '-';
    std::string digits;
    int64_t exponent = 0;
    for (; i < text.size() && IsDigit(text[i]); ++i) digits += text[i];
    if (i < text.size() && text[i] == '.') {
        for (++i; i < text.size() && IsDigit(text[i]); ++i) digits += text[i], --exponent;
    }
    if (digits.empty()) return fail(" is not a number");
    if (i < text.size() && (text[i] == 'e' || text[i] == 'E')) {
        ++i;
        bool exponent_negative = false;
        if (i < text.size() && (text[i] == '+' || text[i] == '-')) {
            exponent_negative = text[i++] == '-';
        }
        if (i == text.size() || !IsDigit(text[i])) return fail(" is not a number");
        int64_t e = 0;
        // Saturated: any exponent this large is out of range or not whole anyway.
        for (; i < text.size() && IsDigit(text[i]); ++i) {
            e = std::min<int64_t>(e * 10 + (text[i] - '0'), 1'000'000);
        }
        exponent += exponent_negative ? -e : e;
    }
    if (i != text.size()) return fail(" is not a number");

    digits.erase(0, digits.find_first_not_of('0'));
    while (!digits.empty() && digits.back() == '0') digits.pop_back(), ++exponent;
    uint64_t value = 0;
    if (!digits.empty()) {
        // With the trailing zeros gone, a negative exponent leaves a fractional digit.
        if (exponent < 0) return fail(" is not a whole number");
        if (negative || int64_t(digits.size()) + exponent > 20) return fail(range);
        unsigned __int128 v = 0;
        for (char c : digits) v = v * 10 + unsigned(c - '0');
        for (int64_t k = 0; k < exponent; ++k) v *= 10;
        if (v > max) return fail(range);
        value = uint64_t(v);
    }
    if (value < min || value > max) return fail(range);
    return value;
}

CLI::Option* AddCountOption(CLI::App* app, const std::string& name, uint64_t* value,
                            const std::string& description, uint64_t min, uint64_t max) {
    // A transform, so that CLI11's own conversion then sees the plain integer.
    CLI::Validator count(
        [min, max](std::string& input) {
            std::string error;
            std::optional<uint64_t> n = ParseCount(input, min, max, &error);
            if (!n) return error;
            input = std::to_string(*n);
            return std::string();
        },
        "whole number in [" + CountText(min) + " - " + CountText(max) +
            "], as 2000000 or 2e6",
        "COUNT");
    return app->add_option(name, *value, description)->transform(count);
}

void AddSolveFlags(CLI::App* solve, SolveArgs* s, bool with_outputs) {
    solve->add_option("--estimator", s->estimator, "shooting or gathering")
        ->check(CLI::IsMember({"shooting", "gathering"}));
    solve
        ->add_option("--starts", s->starts,
                     "gathering: paths per patch equal (uniform) or about "
                     "proportional to area")
        ->check(CLI::IsMember({"uniform", "area"}));
    solve->add_option("--policy", s->policy,
                      "survival: reflectance, constant:C, infinite:L, file:PATH, "
                      "radiosity-driven[:RESULT.csv] or importance-driven:REGION");
    solve->add_flag("--no-clamp", s->no_clamp,
                    "do not raise alpha to R^2 + eps (experiments)");
    solve->add_option("--transition", s->transition, "discrete or continuous")
        ->check(CLI::IsMember({"discrete", "continuous"}))
        ->each([s](const std::string&) { s->transition_given = true; });
    solve
        ->add_option("--sampler", s->sampler,
                     "random numbers of a path: random (independent streams), rqmc "
                     "(scrambled Sobol' points; shooting only) or auto (rqmc for "
                     "shooting, random for gathering)")
        ->check(CLI::IsMember({"auto", "random", "rqmc"}));
    solve->add_flag("--light-sampling", s->light_sampling,
                    "gathering: also cast a shadow ray to an emitter from every vertex, "
                    "combined with the walk's rays by multiple importance sampling "
                    "(for small lights)");
    AddCountOption(solve, "--paths", &s->paths, "number of paths", 1, kMaxPaths)
        ->each([s](const std::string&) { s->paths_given = true; });
    solve->add_option("--seed", s->seed, "random seed");
    solve->add_option("--threads", s->threads, "worker threads (default: all cores)")
        ->check(CLI::Range(1, 1024));
    solve->add_option("--max-edge", s->max_edge,
                      "subdivide faces to this edge length (with --adaptive: the largest "
                      "edge of the elements it starts from)")
        ->check(CLI::PositiveNumber);
    solve->add_flag("--adaptive", s->adaptive,
                    "adaptive elements: split elements where the estimate varies more "
                    "than its noise explains (shooting, continuous transitions; see the "
                    "README)");
    AddCountOption(solve, "--max-patches", &s->max_patches,
                   "with --adaptive: at most this many elements (default 10000)", 1,
                   10'000'000)
        ->each([s](const std::string&) { s->max_patches_given = true; });
    solve->add_option("--min-element", s->min_element,
                      "with --adaptive: smallest element edge (default: 1/256 of the "
                      "scene's diagonal)")
        ->check(CLI::PositiveNumber);
    solve->add_option("--region", s->region,
                      "region of interest (patches:LIST, faces:LIST, material:A+B): "
                      "gathering starts only there; the summary reports its error");
    if (with_outputs) {
        solve->add_option("--csv", s->csv, "write per-patch results here");
        solve->add_option("--png", s->png,
                          "write a picture of the solution here (smooth: radiosity "
                          "interpolated between vertices; --flat for one value a patch)");
        solve->add_option("--ply", s->ply,
                          "write the mesh here: binary PLY with float B_r B_g B_b per "
                          "vertex and per face (with --adaptive, the leaf elements)");
        solve->add_option("--gltf", s->gltf,
                          "write the solved mesh here as binary glTF (.glb): COLOR_0 the "
                          "tone-mapped solution, _RADIOSITY the float B (with --adaptive, "
                          "the leaf elements)");
        solve->add_option("--exr", s->exr,
                          "write the --png picture here in linear HDR (OpenEXR, float "
                          "R G B = radiosity B in W/m^2, before the tone map)");
        solve->add_flag("--flat", s->flat, "flat-shaded --png: one value per patch or element");
    }
}

void AddSecurityOptions(CLI::App* cmd, std::string* tls_ca, std::string* token_file) {
    cmd->add_option(
        "--tls-ca", *tls_ca,
        "speak TLS to the server, trusting the CA certificate in this PEM file");
    cmd->add_option("--token-file", *token_file,
                    "send the bearer token in this file with every call "
                    "(radiosity-server --auth-token-file)")
        ->envname("RADIOSITY_TOKEN_FILE");
}

void AddRemoteSolveOptions(CLI::App* solve, RemoteSolveArgs* r) {
    solve->add_option("--server", r->server,
                      "solve on this radiosity-server (HOST:PORT) instead of locally");
    AddSecurityOptions(solve, &r->tls_ca, &r->token_file);
    AddCountOption(solve, "--batch-paths", &r->batch_paths,
                   "paths per batch (default: automatic, about 0.2 s)", 0,
                   kMaxBatchPaths);
    solve
        ->add_option("--time-budget", r->time_budget,
                     "stop after this many seconds of solving")
        ->check(CLI::NonNegativeNumber);
    solve
        ->add_option("--target-error", r->target_error,
                     "stop at this estimated relative error (see the README)")
        ->check(CLI::NonNegativeNumber);
    solve->add_flag("--predict", r->predict,
                    "with --server: predict the variance and cost of the policy and show "
                    "them beside the observed ones");
    // Offline only: a server keeps its solves itself (radiosity-server --state-dir).
    solve
        ->add_option(
            "--checkpoint", r->checkpoint,
            "keep the solve's state in this file: resume from it when it exists, "
            "write it every --checkpoint-interval seconds and at the end")
        ->excludes("--server");
    solve
        ->add_option("--checkpoint-interval", r->checkpoint_interval,
                     "seconds between checkpoints (default 5; 0 = after every batch)")
        ->check(CLI::NonNegativeNumber)
        ->needs("--checkpoint");
    solve
        ->add_option("--mpi-reduce", r->mpi_reduce,
                     "under mpirun, how the ranks reduce each batch: owner (each rank "
                     "merges its own patches' sums), all (every rank merges every "
                     "rank's), auto (owner unless --adaptive or --region)")
        ->check(CLI::IsMember({"auto", "all", "owner"}))
        ->excludes("--server");
    solve
        ->add_flag("--mpi-probe", r->mpi_probe,
                   "under mpirun, time a plain exchange of 8 bytes from each other rank "
                   "or 8 MiB from all after every 4th reduction, and report the "
                   "communication model's latency and bandwidth as the solve's "
                   "processes see them")
        ->excludes("--server");
}

void CheckLocalSolve(const CLI::App* solve) {
    // The stopping rules and batch size are the solve core's, local or remote; the
    // prediction is the service's.
    if (solve->count("--predict")) ThrowInvalid("--predict needs --server");
}

rad::Estimator EstimatorFromFlag(const std::string& flag) {
    return flag == "gathering" ? rad::Estimator::kGathering : rad::Estimator::kShooting;
}

rad::Starts StartsFromFlag(const std::string& flag) {
    return flag == "area" ? rad::Starts::kArea : rad::Starts::kUniform;
}

rad::Transition TransitionFromFlag(const std::string& flag) {
    return flag == "continuous" ? rad::Transition::kContinuous
                                : rad::Transition::kDiscrete;
}

rad::Sampler SamplerFromFlag(const std::string& flag) {
    return flag == "rqmc"     ? rad::Sampler::kRqmc
           : flag == "random" ? rad::Sampler::kRandom
                              : rad::Sampler::kAuto;
}

rad::PolicySpec PolicyFromFlag(const std::string& flag) {
    rad::PolicySpec spec = rad::PolicySpec::Parse(flag);
    if (spec.kind == rad::PolicySpec::Kind::kFile) {
        // Read on this machine, for a remote solve too: the server reads no client files.
        spec.values = rad::ReadPolicyFile(spec.path);
        if (spec.values.empty())
            ThrowInvalid("policy file " + spec.path + ": has no values");
        spec.kind = rad::PolicySpec::Kind::kArray;
        spec.path.clear();
    }
    return spec;
}

rad::SolveOptions ToSolveOptions(const SolveArgs& a, const RemoteSolveArgs* remote) {
    rad::SolveOptions o;
    o.walk.estimator = EstimatorFromFlag(a.estimator);
    o.walk.starts = StartsFromFlag(a.starts);
    o.walk.transition = TransitionFromFlag(a.transition);
    o.walk.sampler = SamplerFromFlag(a.sampler);
    o.walk.light_sampling = a.light_sampling;
    if (o.walk.light_sampling && o.walk.estimator != rad::Estimator::kGathering) {
        ThrowInvalid("--light-sampling needs --estimator gathering");
    }
    o.walk.seed = a.seed;
    o.policy = PolicyFromFlag(a.policy);
    o.clamp = !a.no_clamp;
    o.region = a.region;
    if (!a.adaptive && (a.max_patches_given || a.min_element > 0)) {
        ThrowInvalid(std::string(a.max_patches_given ? "--max-patches" : "--min-element") +
                     " needs --adaptive");
    }
    if (a.adaptive) {
        if (o.walk.estimator != rad::Estimator::kShooting) {
            ThrowInvalid("--adaptive needs the shooting estimator: hits are binned into "
                         "the elements where they land");
        }
        if (a.transition_given && o.walk.transition != rad::Transition::kContinuous) {
            ThrowInvalid("--adaptive needs continuous transitions: a discrete walk leaves "
                         "from a uniform point of the patch, which no element can bin");
        }
        o.walk.transition = rad::Transition::kContinuous;
        o.adaptive.enabled = true;
        o.adaptive.max_elements = a.max_patches;
        o.adaptive.min_edge = a.min_element;
        o.adaptive.initial_edge = a.max_edge;
    }
    const bool other_rule =
        remote && (remote->time_budget > 0 || remote->target_error > 0);
    if (a.paths_given || !other_rule) o.stopping.max_paths = a.paths;
    if (remote) {
        o.stopping.max_seconds = remote->time_budget;
        o.stopping.target_relative_error = remote->target_error;
        o.batch_paths = remote->batch_paths;
    }
    return o;
}

pb::Estimator ToProto(rad::Estimator estimator) {
    return estimator == rad::Estimator::kGathering ? pb::ESTIMATOR_GATHERING
                                                   : pb::ESTIMATOR_SHOOTING;
}

pb::Starts ToProto(rad::Starts starts) {
    return starts == rad::Starts::kArea ? pb::STARTS_AREA : pb::STARTS_UNIFORM;
}

pb::Transition ToProto(rad::Transition transition) {
    return transition == rad::Transition::kContinuous ? pb::TRANSITION_CONTINUOUS
                                                      : pb::TRANSITION_DISCRETE;
}

pb::Sampler ToProto(rad::Sampler sampler) {
    switch (sampler) {
        case rad::Sampler::kRandom:
            return pb::SAMPLER_RANDOM;
        case rad::Sampler::kRqmc:
            return pb::SAMPLER_RQMC;
        default:
            return pb::SAMPLER_UNSPECIFIED;
    }
}

void ToProto(const rad::PolicySpec& spec, bool clamp, pb::SurvivalPolicy* out) {
    out->Clear();
    out->set_no_clamp(!clamp);
    if (spec.kind == rad::PolicySpec::Kind::kFile) {
        ToProto(PolicyFromFlag(spec.text), clamp, out);
    } else if (spec.kind == rad::PolicySpec::Kind::kArray) {
        out->mutable_alpha()->Assign(spec.values.begin(), spec.values.end());
        out->set_label(spec.text);
    } else {
        out->set_spec(spec.text);
    }
}

pb::StartSolveRequest ToStartRequest(const rad::SolveOptions& options,
                                     const std::string& scene_id, int threads,
                                     bool predict) {
    pb::StartSolveRequest request;
    request.set_scene_id(scene_id);
    pb::SolveOptions* o = request.mutable_options();
    o->set_estimator(ToProto(options.walk.estimator));
    o->set_starts(ToProto(options.walk.starts));
    o->set_transition(ToProto(options.walk.transition));
    o->set_sampler(ToProto(options.walk.sampler));
    o->set_light_sampling(options.walk.light_sampling);
    ToProto(options.policy, options.clamp, o->mutable_policy());
    o->set_seed(options.walk.seed);
    o->set_batch_paths(options.batch_paths);
    o->set_threads(uint32_t(threads));
    o->set_region(options.region);
    if (options.adaptive.enabled) {
        pb::AdaptiveElements* a = o->mutable_adaptive();
        a->set_enabled(true);
        a->set_max_elements(options.adaptive.max_elements);
        a->set_min_edge(options.adaptive.min_edge);
        a->set_initial_edge(options.adaptive.initial_edge);
        a->set_target_error(options.adaptive.target_error);
    }
    request.set_predict(predict);
    pb::StoppingRule* s = request.mutable_stopping();
    s->set_max_paths(options.stopping.max_paths);
    s->set_max_seconds(options.stopping.max_seconds);
    s->set_target_relative_error(options.stopping.target_relative_error);
    return request;
}

}  // namespace rad::cli
