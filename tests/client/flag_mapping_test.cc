// The one path from `radiosity solve` flags to the engine's options and to the proto:
// every flag is parsed by CLI11 through AddSolveFlags/AddRemoteSolveOptions, exactly as
// the command does, and checked in rad::SolveOptions and in pb::StartSolveRequest. Also
// the count parser every path-count option shares, and the summary's wording.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "client/solve_flags.h"
#include "client/summary.h"
#include "engine/error.h"

namespace rad::cli {
namespace {

using Kind = rad::PolicySpec::Kind;

struct Parsed {
    SolveArgs args;
    RemoteSolveArgs remote;
};

// Parses `radiosity solve SCENE FLAGS...` as radiosity_main does.
Parsed ParseSolve(const std::vector<std::string>& flags) {
    Parsed p;
    CLI::App app;
    app.add_option("SCENE", p.args.scene)->required();
    AddSolveFlags(&app, &p.args, /*with_outputs=*/true);
    AddRemoteSolveOptions(&app, &p.remote);
    std::vector<std::string> words = {"radiosity", "builtin:cornell"};
    words.insert(words.end(), flags.begin(), flags.end());
    std::vector<char*> argv;
    for (std::string& w : words) argv.push_back(w.data());
    app.parse(int(argv.size()), argv.data());
    return p;
}

rad::SolveOptions Options(const std::vector<std::string>& flags) {
    Parsed p = ParseSolve(flags);
    return ToSolveOptions(p.args, &p.remote);
}

pb::StartSolveRequest Request(const std::vector<std::string>& flags) {
    Parsed p = ParseSolve(flags);
    return ToStartRequest(ToSolveOptions(p.args, &p.remote), "scene-7", p.args.threads,
                          p.remote.predict);
}

std::string WriteTempFile(const std::string& name, const std::string& text) {
    const std::string path = testing::TempDir() + "/" + name;
    std::ofstream(path) << text;
    return path;
}

TEST(FlagMapping, DefaultsAreTheOfflineSolvesDefaults) {
    const rad::SolveOptions o = Options({});
    EXPECT_EQ(o.walk.estimator, rad::Estimator::kShooting);
    EXPECT_EQ(o.walk.starts, rad::Starts::kUniform);
    EXPECT_EQ(o.walk.transition, rad::Transition::kDiscrete);
    EXPECT_EQ(o.walk.seed, 1u);
    EXPECT_TRUE(o.walk.start_patches.empty());
    EXPECT_EQ(o.policy.kind, Kind::kReflectance);
    EXPECT_EQ(o.policy.text, "reflectance");
    EXPECT_TRUE(o.clamp);
    EXPECT_EQ(o.region, "");
    EXPECT_EQ(o.stopping.max_paths, 1'000'000u);
    EXPECT_EQ(o.stopping.max_seconds, 0);
    EXPECT_EQ(o.stopping.target_relative_error, 0);
    EXPECT_EQ(o.batch_paths, 0u);

    const pb::StartSolveRequest r = Request({});
    EXPECT_EQ(r.scene_id(), "scene-7");
    EXPECT_EQ(r.options().estimator(), pb::ESTIMATOR_SHOOTING);
    EXPECT_EQ(r.options().starts(), pb::STARTS_UNIFORM);
    EXPECT_EQ(r.options().transition(), pb::TRANSITION_DISCRETE);
    EXPECT_EQ(r.options().policy().spec(), "reflectance");
    EXPECT_EQ(r.options().policy().alpha_size(), 0);
    EXPECT_FALSE(r.options().policy().no_clamp());
    ASSERT_TRUE(r.options().has_seed());
    EXPECT_EQ(r.options().seed(), 1u);
    EXPECT_EQ(r.options().batch_paths(), 0u);
    EXPECT_EQ(r.options().threads(), 0u);
    EXPECT_EQ(r.options().region(), "");
    EXPECT_FALSE(r.predict());
    EXPECT_FALSE(r.start_paused());
    EXPECT_EQ(r.stopping().max_paths(), 1'000'000u);
    EXPECT_EQ(r.stopping().max_seconds(), 0);
    EXPECT_EQ(r.stopping().target_relative_error(), 0);
}

TEST(FlagMapping, WalkFlagsAndSeed) {
    const std::vector<std::string> flags = {
        "--estimator", "gathering", "--starts", "area",      "--transition",
        "continuous",  "--seed",    "42",       "--threads", "3"};
    const rad::SolveOptions o = Options(flags);
    EXPECT_EQ(o.walk.estimator, rad::Estimator::kGathering);
    EXPECT_EQ(o.walk.starts, rad::Starts::kArea);
    EXPECT_EQ(o.walk.transition, rad::Transition::kContinuous);
    EXPECT_EQ(o.walk.seed, 42u);

    const pb::StartSolveRequest r = Request(flags);
    EXPECT_EQ(r.options().estimator(), pb::ESTIMATOR_GATHERING);
    EXPECT_EQ(r.options().starts(), pb::STARTS_AREA);
    EXPECT_EQ(r.options().transition(), pb::TRANSITION_CONTINUOUS);
    EXPECT_EQ(r.options().seed(), 42u);
    EXPECT_EQ(r.options().threads(), 3u);
}

TEST(FlagMapping, LightSamplingWithGatheringOnly) {
    EXPECT_FALSE(Options({}).walk.light_sampling);
    EXPECT_FALSE(Request({}).options().light_sampling());
    const std::vector<std::string> flags = {"--estimator", "gathering",
                                            "--light-sampling"};
    EXPECT_TRUE(Options(flags).walk.light_sampling);
    EXPECT_EQ(Options(flags).walk.estimator, rad::Estimator::kGathering);
    const pb::StartSolveRequest r = Request(flags);
    EXPECT_TRUE(r.options().light_sampling());
    EXPECT_EQ(r.options().estimator(), pb::ESTIMATOR_GATHERING);
    // With shooting (the default estimator) the flag is refused, naming what it needs.
    try {
        Options({"--light-sampling"});
        FAIL() << "--light-sampling with shooting was accepted";
    } catch (const rad::Error& e) {
        EXPECT_EQ(e.code(), rad::ErrorCode::kInvalidArgument);
        EXPECT_NE(std::string(e.what()).find("--estimator gathering"), std::string::npos)
            << e.what();
    }
}

TEST(FlagMapping, PolicyKindsAsTheEngineParsesThem) {
    rad::SolveOptions o = Options({"--policy", "constant:0.5"});
    EXPECT_EQ(o.policy.kind, Kind::kConstant);
    EXPECT_EQ(o.policy.constant, 0.5);
    EXPECT_EQ(Request({"--policy", "constant:0.5"}).options().policy().spec(),
              "constant:0.5");

    o = Options({"--policy", "infinite:8"});
    EXPECT_EQ(o.policy.kind, Kind::kInfinite);
    EXPECT_EQ(o.policy.max_length, 8u);
    EXPECT_EQ(Request({"--policy", "infinite:8"}).options().policy().spec(),
              "infinite:8");

    o = Options({"--policy", "radiosity-driven"});
    EXPECT_EQ(o.policy.kind, Kind::kRadiosityDriven);
    EXPECT_TRUE(o.policy.needs_estimate());

    o = Options({"--policy", "importance-driven:material:far_wall"});
    EXPECT_EQ(o.policy.kind, Kind::kImportanceDriven);
    EXPECT_EQ(o.policy.region, "material:far_wall");
    EXPECT_EQ(Request({"--policy", "importance-driven:material:far_wall"})
                  .options()
                  .policy()
                  .spec(),
              "importance-driven:material:far_wall");
}

TEST(FlagMapping, BadPolicyIsRefusedBeforeAnythingIsSent) {
    try {
        Options({"--policy", "constant:1.5"});
        FAIL() << "constant:1.5 was accepted";
    } catch (const rad::Error& e) {
        EXPECT_EQ(e.code(), rad::ErrorCode::kInvalidArgument);
        EXPECT_NE(std::string(e.what()).find("C must be a number in (0, 1]"),
                  std::string::npos)
            << e.what();
    }
}

TEST(FlagMapping, FilePolicyIsReadIntoAnAlphaArrayLabelledWithItsText) {
    const std::string path = WriteTempFile("alpha.txt", "# one per patch\n0.5 0.75\n1\n");
    const std::string flag = "file:" + path;
    const rad::SolveOptions o = Options({"--policy", flag});
    EXPECT_EQ(o.policy.kind, Kind::kArray);
    EXPECT_EQ(o.policy.values, (std::vector<float>{0.5f, 0.75f, 1.0f}));
    EXPECT_EQ(o.policy.text, flag);

    const pb::StartSolveRequest r = Request({"--policy", flag});
    const pb::SurvivalPolicy& p = r.options().policy();
    EXPECT_EQ(p.spec(), "");  // the server reads no client files
    ASSERT_EQ(p.alpha_size(), 3);
    EXPECT_EQ(p.alpha(0), 0.5f);
    EXPECT_EQ(p.alpha(1), 0.75f);
    EXPECT_EQ(p.alpha(2), 1.0f);
    EXPECT_EQ(p.label(), flag);
}

TEST(FlagMapping, EmptyPolicyFileIsRefused) {
    const std::string path = WriteTempFile("empty_alpha.txt", "# nothing\n");
    try {
        Options({"--policy", "file:" + path});
        FAIL() << "an empty policy file was accepted";
    } catch (const rad::Error& e) {
        EXPECT_EQ(std::string(e.what()), "policy file " + path + ": has no values");
    }
}

TEST(FlagMapping, NoClampAndRegion) {
    const std::vector<std::string> flags = {"--no-clamp", "--region", "patches:0-3"};
    const rad::SolveOptions o = Options(flags);
    EXPECT_FALSE(o.clamp);
    EXPECT_EQ(o.region, "patches:0-3");
    const pb::StartSolveRequest r = Request(flags);
    EXPECT_TRUE(r.options().policy().no_clamp());
    EXPECT_EQ(r.options().region(), "patches:0-3");
}

TEST(FlagMapping, PathsAreTheBudgetUnlessOnlyATimeOrErrorTargetIsGiven) {
    // --paths alone, in floating form.
    rad::SolveOptions o = Options({"--paths", "2e4"});
    EXPECT_EQ(o.stopping.max_paths, 20'000u);
    EXPECT_EQ(o.stopping.max_seconds, 0);

    // A time budget alone: no path budget.
    o = Options({"--time-budget", "2.5"});
    EXPECT_EQ(o.stopping.max_paths, 0u);
    EXPECT_EQ(o.stopping.max_seconds, 2.5);
    EXPECT_EQ(Request({"--time-budget", "2.5"}).stopping().max_paths(), 0u);

    // A target error alone: no path budget either.
    o = Options({"--target-error", "0.01"});
    EXPECT_EQ(o.stopping.max_paths, 0u);
    EXPECT_EQ(o.stopping.target_relative_error, 0.01);

    // Both: every rule is in force, the first that holds ends the solve.
    const std::vector<std::string> both = {"--paths", "5000",           "--time-budget",
                                           "2",       "--target-error", "0.02"};
    o = Options(both);
    EXPECT_EQ(o.stopping.max_paths, 5000u);
    EXPECT_EQ(o.stopping.max_seconds, 2);
    EXPECT_EQ(o.stopping.target_relative_error, 0.02);
    const pb::StartSolveRequest r = Request(both);
    EXPECT_EQ(r.stopping().max_paths(), 5000u);
    EXPECT_EQ(r.stopping().max_seconds(), 2);
    EXPECT_EQ(r.stopping().target_relative_error(), 0.02);

    // The local solve (no remote options): --paths, or its default, always.
    Parsed p = ParseSolve({});
    EXPECT_EQ(ToSolveOptions(p.args, nullptr).stopping.max_paths, 1'000'000u);
}

TEST(FlagMapping, BatchPathsAndPredict) {
    const std::vector<std::string> flags = {"--batch-paths", "6.5536e4", "--predict"};
    const rad::SolveOptions o = Options(flags);
    EXPECT_EQ(o.batch_paths, 65'536u);
    const pb::StartSolveRequest r = Request(flags);
    EXPECT_EQ(r.options().batch_paths(), 65'536u);
    EXPECT_TRUE(r.predict());
}

TEST(FlagMapping, ABadCountIsAValidationErrorNamingTheOption) {
    for (const char* bad : {"2.5", "1e-3", "0", "1e14", "abc"}) {
        try {
            ParseSolve({"--paths", bad});
            ADD_FAILURE() << "--paths " << bad << " was accepted";
        } catch (const CLI::ValidationError& e) {
            EXPECT_EQ(std::string(e.what()).rfind("--paths: ", 0), 0u) << e.what();
        }
    }
    EXPECT_THROW(ParseSolve({"--batch-paths", "1e10"}), CLI::ValidationError);
}

TEST(ParseCount, AcceptsExactIntegersInEitherForm) {
    std::string error;
    struct Case {
        const char* text;
        uint64_t value;
    };
    for (const Case& c :
         {Case{"1", 1}, Case{"20000", 20000}, Case{"1e9", 1'000'000'000},
          Case{"2.5e6", 2'500'000}, Case{"1.0e3", 1000}, Case{"1E3", 1000}, Case{"+7", 7},
          Case{"0.5e1", 5}, Case{"10000e-4", 1}, Case{"1e13", 10'000'000'000'000},
          Case{"18446744073709551615", UINT64_MAX}}) {
        std::optional<uint64_t> n = ParseCount(c.text, 0, UINT64_MAX, &error);
        ASSERT_TRUE(n) << c.text << ": " << error;
        EXPECT_EQ(*n, c.value) << c.text;
    }
}

TEST(ParseCount, RefusesNonIntegersNonNumbersAndOutOfRange) {
    struct Case {
        const char* text;
        const char* error;
    };
    for (const Case& c :
         {Case{"2.5", "2.5 is not a whole number"},
          Case{"1e-3", "1e-3 is not a whole number"},
          Case{"1.00001e4", "1.00001e4 is not a whole number"},
          Case{"abc", "abc is not a number"}, Case{"", " is not a number"},
          Case{"1e", "1e is not a number"}, Case{"1e9 ", "1e9  is not a number"},
          Case{"0x10", "0x10 is not a number"}, Case{"0", "0 is out of range [1, 1e13]"},
          Case{"-5", "-5 is out of range [1, 1e13]"},
          Case{"1.0000000000001e13", "1.0000000000001e13 is out of range [1, 1e13]"},
          Case{"1e400", "1e400 is out of range [1, 1e13]"},
          Case{"99999999999999999999999",
               "99999999999999999999999 is out of range [1, 1e13]"}}) {
        std::string error;
        EXPECT_FALSE(ParseCount(c.text, 1, kMaxPaths, &error)) << c.text;
        EXPECT_EQ(error, c.error);
    }
    std::string error;
    EXPECT_FALSE(ParseCount("4294967297", 0, kMaxBatchPaths, &error));
    EXPECT_EQ(error, "4294967297 is out of range [0, 4294967296]");
}

TEST(Summary, VerdictWording) {
    rad::VarianceVerdict v;
    EXPECT_EQ(VerdictText(v), "pending (the variance check has not finished)");
    v.pending = false;
    v.rho = 0.5;
    v.rho_fourth = 0.25;
    EXPECT_EQ(VerdictText(v), "ok (rho 0.5, fourth-moment rho 0.25, bounds)");
    v.rho_fourth = 1.2;
    v.estimated = true;
    EXPECT_EQ(VerdictText(v), "UNRELIABLE (rho 0.5, fourth-moment rho 1.2, estimated)");
    v.rho = 1.25;
    EXPECT_EQ(
        VerdictText(v),
        "INFINITE (reported variance meaningless) (rho 1.25, fourth-moment rho 1.2, "
        "estimated)");
}

// The summary's text for a given progress, and what it says on stderr.
std::pair<std::string, std::string> Summary(const rad::SolveProgress& p) {
    std::FILE* f = std::tmpfile();
    testing::internal::CaptureStderr();
    PrintSummary(f, SceneLine{"builtin:furnace", 6, 6, 6}, p, 0.5);
    const std::string err = testing::internal::GetCapturedStderr();
    std::rewind(f);
    std::string out;
    for (int c; (c = std::fgetc(f)) != EOF;) out += char(c);
    std::fclose(f);
    return {out, err};
}

TEST(Summary, PrintsTheSolvesSummaryAndWarnsOfBiasFromTheFlag) {
    rad::SolveProgress p;
    p.paths = 20000;
    p.rays = 40000;
    p.mean_path_length = 2;
    p.relative_error = 0.005;
    p.policy = "infinite:8";
    p.ratio_ave = 0.25;
    p.variance.pending = false;
    p.variance.rho = p.variance.rho_fourth = 0.25;
    p.elapsed_seconds = 0.25;
    auto [out, err] = Summary(p);
    EXPECT_EQ(
        out,
        "scene builtin:furnace: 6 patches from 6 faces, 6 emitters\n"
        "estimator shooting, transition discrete, sampler rqmc (8 randomizations), "
        "policy infinite:8\n"
        "paths 20000, rays 40000, mean path length 2.0000 rays, escaped rays 0 (0), "
        "back-face hits 0, truncated paths 0\n"
        "(R^2/alpha)_ave 0.2500, relative standard error 0.005, variance ok (rho "
        "0.25, fourth-moment rho 0.25, bounds)\n"
        "wall time 0.250 s (walks), 0.500 s (total), 160.0k rays/s\n");
    // The policy's name is not what says it is biased: the flag is.
    EXPECT_EQ(err, "");

    p.biased = true;
    p.region = "patches:0-1";
    p.region_patches = 2;
    p.region_relative_error = 0.01;
    std::tie(out, err) = Summary(p);
    EXPECT_EQ(err,
              "radiosity: warning: the reported B is biased low by the length cap\n");
    EXPECT_NE(out.find("region patches:0-1: 2 patches, relative standard error 0.01\n"),
              std::string::npos)
        << out;
}

}  // namespace
}  // namespace rad::cli
