#include "client/remote_commands.h"

#include <cstdio>
#include <regex>
#include <sstream>
#include <utility>
#include <vector>

#include "client/console.h"
#include "client/remote_client.h"
#include "client/remote_watch.h"
#include "client/solve_flags.h"
#include "client/summary.h"
#include "engine/error.h"

namespace rad::cli {

// The parsed arguments of every management subcommand (only the one given is used) and
// the subcommands with their handlers.
class RemoteCommands {
  public:
    std::string server;
    std::string tls_ca, token_file;
    double timeout = 5;
    // upload / start
    std::string scene;
    double max_edge = 0;
    SolveArgs solve;
    RemoteSolveArgs remote;
    bool paused = false, watch = false;
    // solve ids and refinements
    std::string id;
    double interval = 0;
    std::string policy;
    std::string estimator, starts, transition, region;  // refine: a walk change
    std::string light_sampling;                         // refine: "on" or "off"
    bool no_clamp = false, pause = false, resume = false;
    uint64_t paths = 0, at_paths = 0;
    double time_budget = 0, target_error = 0;
    std::string csv, png, ply, gltf, exr;
    int width = 512, height = 512;

    // Runs one subcommand on the server; returns the exit status.
    using Handler = int (*)(RemoteCommands& c, const CLI::App& cmd, RemoteClient& client);
    std::vector<std::pair<CLI::App*, Handler>> commands;
};

namespace {

// ---------------------------------------------------------------------------------------
// Presentation.

bool IsSceneId(const std::string& s) {
    static const std::regex id("scene-[0-9]+");
    return std::regex_match(s, id);
}

void PrintScene(const pb::SceneInfo& s, bool detailed) {
    if (!detailed) {
        std::printf("%-10s %-28s %10llu %8llu %10.4g %12s %6u\n", s.scene_id().c_str(),
                    s.name().c_str(), (unsigned long long)s.patch_count(),
                    (unsigned long long)s.emitter_count(), s.total_area(),
                    (Human(double(s.memory_bytes())) + "B").c_str(), s.solves());
        return;
    }
    std::printf(
        "%s: %s\n  patches %llu from %llu faces (max edge %g), %llu triangles, %llu "
        "emitters\n"
        "  area %.6g, bounds (%g, %g, %g) - (%g, %g, %g)\n"
        "  power %.6g %.6g %.6g W, memory %llu bytes, loaded in %.3f s, %u solve(s)\n",
        s.scene_id().c_str(), s.name().c_str(), (unsigned long long)s.patch_count(),
        (unsigned long long)s.face_count(), s.max_edge(),
        (unsigned long long)s.triangle_count(), (unsigned long long)s.emitter_count(),
        s.total_area(), s.bounds_min().x(), s.bounds_min().y(), s.bounds_min().z(),
        s.bounds_max().x(), s.bounds_max().y(), s.bounds_max().z(),
        s.total_power_size() == 3 ? s.total_power(0) : 0,
        s.total_power_size() == 3 ? s.total_power(1) : 0,
        s.total_power_size() == 3 ? s.total_power(2) : 0,
        (unsigned long long)s.memory_bytes(), s.load_seconds(), s.solves());
    if (s.dropped_faces())
        std::printf("  dropped faces %llu\n", (unsigned long long)s.dropped_faces());
    for (const std::string& w : s.warnings()) std::printf("  warning: %s\n", w.c_str());
}

void PrintSolve(const pb::SolveStatus& s, bool detailed) {
    const pb::Progress& p = s.progress();
    if (!detailed) {
        std::printf("%-10s %-10s %-9s %10s %10.3g  %s\n", s.solve_id().c_str(),
                    s.scene_id().c_str(), StateName(s.state()),
                    Human(double(p.paths())).c_str(), p.relative_standard_error(),
                    p.policy().c_str());
        return;
    }
    std::printf("%s on %s: %s%s%s\n", s.solve_id().c_str(), s.scene_id().c_str(),
                StateName(s.state()), s.stop_reason().empty() ? "" : ", ",
                s.stop_reason().c_str());
    std::printf("  %s\n", ProgressText(p, s.stopping().max_paths()).c_str());
    std::printf("  policy %s (epoch %u, (R^2/alpha)_ave %.4f), seed %llu, %u thread(s)\n",
                p.policy().c_str(), p.policy_epoch(), p.ratio_ave(),
                (unsigned long long)s.options().seed(), p.threads());
    std::printf("  walk %s\n", p.walk().c_str());
    std::printf("  variance %s%s\n", VerdictText(FromProto(p).variance).c_str(),
                p.variance_unreliable() ? ", VARIANCE UNRELIABLE" : "");
    if (!p.region().empty()) {
        std::printf("  region %s: %llu patches, relative standard error %.4g\n",
                    p.region().c_str(), (unsigned long long)p.region_patches(),
                    p.region_relative_standard_error());
    }
    std::istringstream prediction(PredictionText(p));
    for (std::string l; std::getline(prediction, l);) std::printf("  %s\n", l.c_str());
    std::printf("  stopping: paths %llu, seconds %g, target error %g (0 = none)\n",
                (unsigned long long)s.stopping().max_paths(), s.stopping().max_seconds(),
                s.stopping().target_relative_error());
    for (const std::string& w : s.warnings()) std::printf("  warning: %s\n", w.c_str());
    for (const pb::SolveEvent& e : s.events()) {
        std::printf("  event %u at batch %llu, path %llu: %s\n", e.sequence(),
                    (unsigned long long)e.batch_index(), (unsigned long long)e.paths(),
                    e.description().c_str());
    }
}

// ---------------------------------------------------------------------------------------
// One function pair per subcommand: its arguments and what it does. Every one also takes
// --server (AddRemoteCommands adds it first).

void AddId(CLI::App* cmd, RemoteCommands* c, const char* what) {
    cmd->add_option("ID", c->id, what)->required();
}

void AddHealth(CLI::App* cmd, RemoteCommands* c) {
    cmd->add_option("--timeout", c->timeout, "seconds to wait for the answer")
        ->check(CLI::PositiveNumber);
}

int RunHealth(RemoteCommands& c, const CLI::App&, RemoteClient& client) {
    std::string text;
    const bool ok = client.Healthy(c.timeout, &text);
    std::printf("%s\n", text.c_str());
    return ok ? 0 : 1;
}

void AddUpload(CLI::App* cmd, RemoteCommands* c) {
    cmd->add_option("SCENE", c->scene,
                    "an .obj file (sent with its MTL files) or builtin:NAME")
        ->required();
    cmd->add_option("--max-edge", c->max_edge, "subdivide faces to this edge length")
        ->check(CLI::PositiveNumber);
}

int RunUpload(RemoteCommands& c, const CLI::App&, RemoteClient& client) {
    pb::SceneInfo s = client.LoadScene(c.scene, c.max_edge);
    std::printf("%s\n", s.scene_id().c_str());
    PrintScene(s, true);
    return 0;
}

void AddNothing(CLI::App*, RemoteCommands*) {}

int RunScenes(RemoteCommands&, const CLI::App&, RemoteClient& client) {
    std::printf("%-10s %-28s %10s %8s %10s %12s %6s\n", "id", "name", "patches",
                "emitters", "area", "memory", "solves");
    for (const pb::SceneInfo& s : client.ListScenes()) PrintScene(s, false);
    return 0;
}

void AddSceneId(CLI::App* cmd, RemoteCommands* c) { AddId(cmd, c, "scene id"); }

int RunScene(RemoteCommands& c, const CLI::App&, RemoteClient& client) {
    PrintScene(client.GetScene(c.id), true);
    return 0;
}

int RunDeleteScene(RemoteCommands& c, const CLI::App&, RemoteClient& client) {
    client.DeleteScene(c.id);
    return 0;
}

void AddStart(CLI::App* cmd, RemoteCommands* c) {
    cmd->add_option("SCENE", c->scene,
                    "a scene id, builtin:NAME, or an .obj file (uploaded first)")
        ->required();
    AddSolveFlags(cmd, &c->solve, /*with_outputs=*/false);
    AddCountOption(cmd, "--batch-paths", &c->remote.batch_paths,
                   "paths per batch (default: automatic, about 0.2 s)", 0,
                   kMaxBatchPaths);
    cmd->add_option("--time-budget", c->remote.time_budget,
                    "stop after this many seconds of solving")
        ->check(CLI::NonNegativeNumber);
    cmd->add_option("--target-error", c->remote.target_error,
                    "stop at this relative standard error")
        ->check(CLI::NonNegativeNumber);
    cmd->add_flag("--paused", c->paused,
                  "create it paused (resume with refine --resume)");
    cmd->add_flag("--predict", c->remote.predict,
                  "predict the variance and cost of the policy in force and report "
                  "them beside the observed ones (costs rays)");
    cmd->add_flag("--watch", c->watch, "then watch it with a progress line");
}

int RunStart(RemoteCommands& c, const CLI::App& cmd, RemoteClient& client) {
    // The flags first: a bad policy (file) is refused before anything is uploaded.
    const rad::SolveOptions options = ToSolveOptions(c.solve, &c.remote);
    std::string scene_id = c.scene;
    bool loaded = false;
    if (!IsSceneId(c.scene)) {
        scene_id = client.LoadScene(c.scene, c.solve.max_edge).scene_id();
        loaded = true;
    } else if (cmd.count("--max-edge")) {
        ThrowInvalid("--max-edge applies when a scene is loaded, not to " + c.scene);
    }
    pb::StartSolveRequest request =
        ToStartRequest(options, scene_id, c.solve.threads, c.remote.predict);
    request.set_start_paused(c.paused);
    pb::SolveStatus st;
    try {
        st = client.StartSolve(request);
    } catch (...) {
        if (loaded) client.DeleteScene(scene_id);
        throw;
    }
    for (const std::string& w : st.warnings()) Warn(w);
    std::printf("%s\n", st.solve_id().c_str());
    std::fflush(stdout);
    if (!c.watch) return 0;
    CancelOnInterrupt interrupt;
    pb::SolveUpdate last = WatchToEnd(client, st.solve_id(), st.stopping().max_paths(), 0,
                                      0, true, &interrupt);
    std::fprintf(stderr, "radiosity: %s %s: %s\n", st.solve_id().c_str(),
                 StateName(last.state()), last.stop_reason().c_str());
    return last.state() == pb::SOLVE_STATE_DONE ? 0 : 1;
}

int RunSolves(RemoteCommands&, const CLI::App&, RemoteClient& client) {
    std::printf("%-10s %-10s %-9s %10s %10s  %s\n", "id", "scene", "state", "paths",
                "rel.err", "policy");
    for (const pb::SolveStatus& s : client.ListSolves()) PrintSolve(s, false);
    return 0;
}

void AddSolveId(CLI::App* cmd, RemoteCommands* c) { AddId(cmd, c, "solve id"); }

int RunStatus(RemoteCommands& c, const CLI::App&, RemoteClient& client) {
    PrintSolve(client.GetSolve(c.id), true);
    return 0;
}

void AddWatch(CLI::App* cmd, RemoteCommands* c) {
    AddSolveId(cmd, c);
    cmd->add_option("--interval", c->interval, "at most one update per this many seconds")
        ->check(CLI::Range(0.0, 3600.0));
}

int RunWatch(RemoteCommands& c, const CLI::App&, RemoteClient& client) {
    const uint64_t max_paths = client.GetSolve(c.id).stopping().max_paths();
    pb::SolveUpdate last =
        WatchToEnd(client, c.id, max_paths, 0, c.interval, true, nullptr);
    std::fprintf(stderr, "radiosity: %s %s: %s\n", c.id.c_str(), StateName(last.state()),
                 last.stop_reason().c_str());
    return last.state() == pb::SOLVE_STATE_DONE ? 0 : 1;
}

void AddRefine(CLI::App* cmd, RemoteCommands* c) {
    AddSolveId(cmd, c);
    cmd->add_option(
        "--policy", c->policy,
        "new survival policy: reflectance, constant:C, infinite:L, file:PATH, "
        "importance-driven:REGION or radiosity-driven (from the solve's estimate)");
    cmd->add_flag("--no-clamp", c->no_clamp, "with --policy: do not clamp alpha");
    cmd->add_option("--estimator", c->estimator,
                    "switch the walk to shooting or gathering (with --policy at the same "
                    "path; alone, the policy in force goes on in a new epoch)")
        ->check(CLI::IsMember({"shooting", "gathering"}));
    cmd->add_option("--starts", c->starts, "switch gathering's starts: uniform or area")
        ->check(CLI::IsMember({"uniform", "area"}));
    cmd->add_option("--transition", c->transition,
                    "switch the transitions: discrete or continuous")
        ->check(CLI::IsMember({"discrete", "continuous"}));
    cmd->add_option("--light-sampling", c->light_sampling,
                    "gathering's light sampling from then on: on or off")
        ->check(CLI::IsMember({"on", "off"}));
    cmd->add_option("--region", c->region,
                    "gathering starts only from this region from then on (patches:LIST, "
                    "faces:LIST, material:A+B); 'all' = every patch again");
    AddCountOption(cmd, "--at-paths", &c->at_paths,
                   "with --policy or a walk change: switch when this many paths are done "
                   "(a fixed switch keeps the run reproducible)",
                   0, kMaxPaths);
    AddCountOption(cmd, "--paths", &c->paths, "new path budget (0 = none)", 0, kMaxPaths);
    cmd->add_option("--time-budget", c->time_budget,
                    "new time budget, seconds (0 = none)")
        ->check(CLI::NonNegativeNumber);
    cmd->add_option("--target-error", c->target_error,
                    "new target relative standard error (0 = none)")
        ->check(CLI::NonNegativeNumber);
    auto* pause = cmd->add_flag("--pause", c->pause, "pause it");
    cmd->add_flag("--resume", c->resume, "resume it")->excludes(pause);
}

int RunRefine(RemoteCommands& c, const CLI::App& cmd, RemoteClient& client) {
    pb::UpdateSolveRequest request;
    request.set_solve_id(c.id);
    const bool walk = cmd.count("--estimator") || cmd.count("--starts") ||
                      cmd.count("--transition") || cmd.count("--region") ||
                      cmd.count("--light-sampling");
    if (walk) {
        pb::WalkChange* w = request.mutable_walk();
        if (!c.estimator.empty())
            w->set_estimator(ToProto(EstimatorFromFlag(c.estimator)));
        if (!c.starts.empty()) w->set_starts(ToProto(StartsFromFlag(c.starts)));
        if (!c.transition.empty()) {
            w->set_transition(ToProto(TransitionFromFlag(c.transition)));
        }
        if (cmd.count("--region")) w->set_region(c.region == "all" ? "" : c.region);
        if (!c.light_sampling.empty()) w->set_light_sampling(c.light_sampling == "on");
    }
    if (cmd.count("--policy")) {
        ToProto(PolicyFromFlag(c.policy), !c.no_clamp, request.mutable_policy());
    }
    if (c.no_clamp && !cmd.count("--policy"))
        ThrowInvalid("--no-clamp goes with --policy");
    if (cmd.count("--at-paths")) {
        if (!walk && !cmd.count("--policy")) {
            ThrowInvalid("--at-paths goes with --policy or a walk change");
        }
        request.set_policy_at_paths(c.at_paths);
    }
    if (cmd.count("--paths")) request.set_max_paths(c.paths);
    if (cmd.count("--time-budget")) request.set_max_seconds(c.time_budget);
    if (cmd.count("--target-error")) request.set_target_relative_error(c.target_error);
    if (c.pause) request.set_action(pb::UpdateSolveRequest::ACTION_PAUSE);
    if (c.resume) request.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    PrintSolve(client.UpdateSolve(request), false);
    return 0;
}

int RunCancel(RemoteCommands& c, const CLI::App&, RemoteClient& client) {
    PrintSolve(client.CancelSolve(c.id), false);
    return 0;
}

void AddResult(CLI::App* cmd, RemoteCommands* c) {
    AddSolveId(cmd, c);
    cmd->add_option("--csv", c->csv, "per-patch CSV, the columns of solve --csv");
    cmd->add_option("--png", c->png, "picture, as solve --png");
    cmd->add_option("--ply", c->ply, "mesh with per-vertex colours (binary PLY)");
    cmd->add_option("--gltf", c->gltf, "the solved mesh as binary glTF (.glb), as solve --gltf");
    cmd->add_option("--exr", c->exr, "the picture in linear HDR (OpenEXR), as solve --exr");
    cmd->add_option("--width", c->width, "PNG width, pixels")->check(CLI::Range(1, 8192));
    cmd->add_option("--height", c->height, "PNG height, pixels")
        ->check(CLI::Range(1, 8192));
}

int RunResult(RemoteCommands& c, const CLI::App&, RemoteClient& client) {
    if (c.csv.empty() && c.png.empty() && c.ply.empty() && c.gltf.empty() && c.exr.empty()) {
        ThrowInvalid("give --csv, --png, --ply, --gltf or --exr");
    }
    if (!c.csv.empty()) WriteFile(c.csv, client.Export(c.id, pb::EXPORT_FORMAT_CSV));
    if (!c.png.empty()) {
        WriteFile(c.png, client.Export(c.id, pb::EXPORT_FORMAT_PNG, c.width, c.height));
    }
    if (!c.ply.empty()) WriteFile(c.ply, client.Export(c.id, pb::EXPORT_FORMAT_PLY));
    if (!c.gltf.empty()) WriteFile(c.gltf, client.Export(c.id, pb::EXPORT_FORMAT_GLTF));
    if (!c.exr.empty()) {
        WriteFile(c.exr, client.Export(c.id, pb::EXPORT_FORMAT_EXR, c.width, c.height));
    }
    return 0;
}

int RunDeleteSolve(RemoteCommands& c, const CLI::App&, RemoteClient& client) {
    client.DeleteSolve(c.id);
    return 0;
}

// The subcommands, in the order `radiosity --help` lists them.
struct CommandSpec {
    const char* name;
    const char* description;
    void (*add)(CLI::App* cmd, RemoteCommands* c);
    RemoteCommands::Handler run;
};

const CommandSpec kCommands[] = {
    {"health", "Exit 0 if the server answers SERVING", AddHealth, RunHealth},
    {"upload", "Load a scene on the server; prints its id", AddUpload, RunUpload},
    {"scenes", "List the scenes on the server", AddNothing, RunScenes},
    {"scene", "Describe a scene on the server", AddSceneId, RunScene},
    {"delete-scene", "Delete a scene from the server", AddSceneId, RunDeleteScene},
    {"start", "Start a solve on the server; prints its id", AddStart, RunStart},
    {"solves", "List the solves on the server", AddNothing, RunSolves},
    {"status", "State, progress and events of a solve", AddSolveId, RunStatus},
    {"watch", "Follow a solve with a live progress line", AddWatch, RunWatch},
    {"refine", "Change a running solve: policy, walk, stopping rule, pause", AddRefine,
     RunRefine},
    {"cancel", "Cancel a solve (its estimate so far is kept)", AddSolveId, RunCancel},
    {"result", "Write a solve's current estimate", AddResult, RunResult},
    {"delete-solve", "Forget a finished solve", AddSolveId, RunDeleteSolve},
};

}  // namespace

void RemoteCommandsDeleter::operator()(RemoteCommands* commands) const {
    delete commands;
}

RemoteCommandsPtr AddRemoteCommands(CLI::App& app) {
    RemoteCommandsPtr c(new RemoteCommands);
    for (const CommandSpec& spec : kCommands) {
        CLI::App* cmd = app.add_subcommand(spec.name, spec.description);
        cmd->add_option("--server", c->server, "radiosity-server address, HOST:PORT")
            ->envname("RADIOSITY_SERVER")
            ->required();
        AddSecurityOptions(cmd, &c->tls_ca, &c->token_file);
        spec.add(cmd, c.get());
        c->commands.emplace_back(cmd, spec.run);
    }
    return c;
}

bool RunRemoteCommand(RemoteCommands& c, int* exit_status) {
    for (const auto& [cmd, run] : c.commands) {
        if (!cmd->parsed()) continue;
        RemoteClient client(c.server, SecurityFromFlags(c.tls_ca, c.token_file));
        *exit_status = run(c, *cmd, client);
        return true;
    }
    return false;
}

void ResetRemoteCommands(RemoteCommands& c) {
    // The subcommands stay; only the values bound to their options go back.
    std::vector<std::pair<CLI::App*, RemoteCommands::Handler>> commands =
        std::move(c.commands);
    c = RemoteCommands{};
    c.commands = std::move(commands);
}

int ExitStatusFor(const std::exception& error) {
    if (const auto* r = dynamic_cast<const RemoteError*>(&error)) {
        switch (r->code()) {
            case grpc::StatusCode::INVALID_ARGUMENT:
            case grpc::StatusCode::NOT_FOUND:
            case grpc::StatusCode::RESOURCE_EXHAUSTED:
            case grpc::StatusCode::FAILED_PRECONDITION:
            case grpc::StatusCode::OUT_OF_RANGE:
                return 2;
            default:
                return 1;
        }
    }
    if (const auto* e = dynamic_cast<const rad::Error*>(&error)) {
        return e->code() == rad::ErrorCode::kInternal ? 1 : 2;
    }
    return 1;
}

}  // namespace rad::cli
