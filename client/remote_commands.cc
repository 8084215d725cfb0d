#include "client/remote_commands.h"

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <regex>
#include <sstream>

#include "client/remote_client.h"
#include "engine/accumulator.h"
#include "engine/error.h"
#include "engine/survival.h"

namespace rad::cli {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

// ---------------------------------------------------------------------------------------
// Ctrl-C during a remote solve cancels the solve on the server instead of leaving it
// running; a second Ctrl-C quits at once.

std::atomic<bool> g_interrupted{false};

extern "C" void OnInterrupt(int) { g_interrupted = true; }

class CancelOnInterrupt {
  public:
    CancelOnInterrupt() {
        struct sigaction sa = {};
        sa.sa_handler = OnInterrupt;
        sa.sa_flags = SA_RESETHAND;
        sigemptyset(&sa.sa_mask);
        sigaction(SIGINT, &sa, &saved_);
    }
    ~CancelOnInterrupt() { sigaction(SIGINT, &saved_, nullptr); }
    bool interrupted() const { return g_interrupted; }

  private:
    struct sigaction saved_ = {};
};

// ---------------------------------------------------------------------------------------
// Names and formats.

const char* StateName(pb::SolveState s) {
    switch (s) {
        case pb::SOLVE_STATE_RUNNING:
            return "running";
        case pb::SOLVE_STATE_PAUSED:
            return "paused";
        case pb::SOLVE_STATE_DONE:
            return "done";
        case pb::SOLVE_STATE_CANCELLED:
            return "cancelled";
        case pb::SOLVE_STATE_FAILED:
            return "failed";
        default:
            return "unknown";
    }
}

std::string Duration(double seconds) {
    char buf[32];
    if (seconds < 0) return "?";
    if (seconds < 100)
        std::snprintf(buf, sizeof buf, "%.1f s", seconds);
    else if (seconds < 6000)
        std::snprintf(buf, sizeof buf, "%.1f min", seconds / 60);
    else
        std::snprintf(buf, sizeof buf, "%.1f h", seconds / 3600);
    return buf;
}

// Observed over predicted area-weighted variance of one path; 0 when there is no pair.
double ObservedOverPredicted(const pb::Progress& p) {
    const pb::Prediction& q = p.prediction();
    if (q.state() != pb::Prediction::STATE_READY ||
        q.policy_epoch() != p.policy_epoch() || !(q.area_variance() > 0) ||
        !std::isfinite(q.area_variance())) {
        return 0;
    }
    return p.observed_area_variance() / q.area_variance();
}

std::string ProgressText(const pb::Progress& p, uint64_t max_paths) {
    std::string line = "paths " + Human(double(p.paths()));
    if (max_paths) line += "/" + Human(double(max_paths));
    char buf[160];
    std::snprintf(buf, sizeof buf,
                  "  rays %s  %s rays/s  rel.err %.3g  ETA %s  elapsed %s",
                  Human(double(p.rays())).c_str(), Human(p.rays_per_second()).c_str(),
                  p.relative_standard_error(), Duration(p.eta_seconds()).c_str(),
                  Duration(p.elapsed_seconds()).c_str());
    line += buf;
    if (const double ratio = ObservedOverPredicted(p); ratio > 0) {
        std::snprintf(buf, sizeof buf, "  var obs/pred %.3f", ratio);
        line += buf;
    }
    // Upper case, at the end of the line, so that it is not missed.
    if (p.rho() >= 1) {
        line += "  INFINITE VARIANCE";
    } else if (p.variance_unreliable()) {
        line += "  VARIANCE UNRELIABLE";
    }
    return line;
}

// The verdict on the policy in force as the offline solve prints it in its summary.
std::string VarianceNote(const pb::Progress& p) {
    const char* verdict = p.rho() >= 1 ? "INFINITE (reported variance meaningless)"
                          : p.rho_fourth() >= 1 ? "UNRELIABLE"
                                                : "ok";
    char buf[200];
    std::snprintf(buf, sizeof buf, "%s (rho %.4g, fourth-moment rho %.4g, %s)", verdict,
                  p.rho(), p.rho_fourth(), p.rho_estimated() ? "estimated" : "bounds");
    return buf;
}

// The prediction and what was observed beside it, one or two lines of text.
std::string PredictionText(const pb::Progress& p) {
    const pb::Prediction& q = p.prediction();
    char buf[400];
    switch (q.state()) {
        case pb::Prediction::STATE_UNSPECIFIED:
            return "";
        case pb::Prediction::STATE_PENDING:
            return "prediction for epoch " + std::to_string(q.policy_epoch()) +
                   ": still being computed\n";
        case pb::Prediction::STATE_UNAVAILABLE:
            return "prediction for epoch " + std::to_string(q.policy_epoch()) +
                   ": unavailable: " + q.note() + "\n";
        default:
            break;
    }
    std::string text;
    std::snprintf(
        buf, sizeof buf,
        "predicted (epoch %u): cost %.4f rays/path, area-weighted variance %.6g "
        "per path, efficiency %.6g (rho %.4f, fourth-moment rho %.4f)\n",
        q.policy_epoch(), q.cost(), q.area_variance(), q.efficiency(), q.rho(),
        q.rho_fourth());
    text += buf;
    if (q.policy_epoch() == p.policy_epoch() && p.observed_area_variance() > 0) {
        const double v = p.observed_area_variance(), c = p.observed_cost();
        std::snprintf(buf, sizeof buf,
                      "observed  (epoch %u, %llu paths): cost %.4f rays/path, "
                      "area-weighted variance %.6g per path, efficiency %.6g",
                      p.policy_epoch(), (unsigned long long)p.epoch_paths(), c, v,
                      v > 0 && c > 0 ? 1 / (v * c) : 0.0);
        text += buf;
        if (const double ratio = ObservedOverPredicted(p); ratio > 0) {
            std::snprintf(buf, sizeof buf, "; observed/predicted variance %.4f", ratio);
            text += buf;
        }
        text += "\n";
    }
    if (!q.note().empty()) text += "note: " + q.note() + "\n";
    return text;
}

// The live progress line on stderr: rewritten in place on a terminal, one line a second
// otherwise.
class ProgressLine {
  public:
    explicit ProgressLine(double delay) : delay_(delay), tty_(isatty(STDERR_FILENO)) {}
    ~ProgressLine() { End(); }
    void Show(const std::string& text) {
        const double t = Seconds(t0_);
        if (t < delay_ || (!tty_ && t < last_ + 1.0) || (tty_ && t < last_ + 0.1)) return;
        last_ = t;
        if (tty_) {
            std::fprintf(stderr, "\r%s\033[K", text.c_str());
            shown_ = true;
        } else {
            std::fprintf(stderr, "%s\n", text.c_str());
        }
    }
    // Prints a line of its own (an event) without mangling the progress line.
    void Note(const std::string& text) {
        if (shown_) std::fputs("\r\033[K", stderr);
        std::fprintf(stderr, "radiosity: %s\n", text.c_str());
    }
    void End() {
        if (shown_) std::fputc('\n', stderr);
        shown_ = false;
    }

  private:
    const Clock::time_point t0_ = Clock::now();
    const double delay_;
    const bool tty_;
    double last_ = -1e9;
    bool shown_ = false;
};

// Watches `id` to its end with a progress line; returns the final update's head.
// `max_paths` is the path budget for the progress line (0 = none).
// `warned_epoch`: the policy epoch whose variance warning the user has seen already (-1:
// none); the warning is printed once for every later epoch whose variance is unreliable.
pb::SolveUpdate WatchToEnd(RemoteClient& client, const std::string& id,
                           uint64_t max_paths, double delay, double interval,
                           bool print_events, const CancelOnInterrupt* interrupt,
                           int64_t warned_epoch = -1) {
    ProgressLine line(delay);
    pb::WatchSolveRequest request;
    request.set_solve_id(id);
    request.mutable_patches()->set_none(true);
    request.set_min_interval_seconds(interval);
    bool cancel_sent = false;
    RemoteSnapshot last = client.Watch(request, [&](const RemoteSnapshot& s) {
        if (print_events) {
            for (const pb::SolveEvent& e : s.head.events()) {
                line.Note("event " + std::to_string(e.sequence()) + " at path " +
                          std::to_string(e.paths()) + ": " + e.description());
            }
        }
        const pb::Progress& p = s.head.progress();
        if (p.variance_unreliable() && int64_t(p.policy_epoch()) != warned_epoch) {
            warned_epoch = p.policy_epoch();
            line.Note("warning: " + p.variance_warning());
        }
        line.Show(ProgressText(p, max_paths));
        if (interrupt && interrupt->interrupted() && !cancel_sent) {
            cancel_sent = true;
            line.Note("cancelling " + id + " (Ctrl-C again quits at once)");
            try {
                client.CancelSolve(id);
            } catch (const RemoteError&) {
                // it finished meanwhile
            }
        }
        return true;
    });
    line.End();
    return last.head;
}

pb::Estimator EstimatorOf(const std::string& s) {
    return s == "gathering" ? pb::ESTIMATOR_GATHERING : pb::ESTIMATOR_SHOOTING;
}

// The StartSolve request for the flags of `radiosity solve`: the same engine options,
// the path budget, and the remote-only stopping rules and batch size.
pb::StartSolveRequest StartRequest(const std::string& scene_id, const SolveArgs& a,
                                   const RemoteSolveArgs& r, bool paths_given) {
    pb::StartSolveRequest request;
    request.set_scene_id(scene_id);
    pb::SolveOptions* o = request.mutable_options();
    o->set_estimator(EstimatorOf(a.estimator));
    o->set_starts(a.starts == "area" ? pb::STARTS_AREA : pb::STARTS_UNIFORM);
    o->set_transition(a.transition == "continuous" ? pb::TRANSITION_CONTINUOUS
                                                   : pb::TRANSITION_DISCRETE);
    SetPolicy(a.policy, a.no_clamp, o->mutable_policy());
    o->set_seed(a.seed);
    o->set_batch_paths(r.batch_paths);
    o->set_threads(uint32_t(a.threads));
    o->set_region(a.region);
    request.set_predict(r.predict);
    pb::StoppingRule* s = request.mutable_stopping();
    // --paths is the budget, as offline, unless only a time or error target was given.
    const bool other_rule = r.time_budget > 0 || r.target_error > 0;
    if (paths_given || !other_rule) s->set_max_paths(a.paths);
    s->set_max_seconds(r.time_budget);
    s->set_target_relative_error(r.target_error);
    return request;
}

void WriteFile(const std::string& path, const std::string& bytes) {
    std::ofstream out(path, std::ios::binary);
    if (!out || !out.write(bytes.data(), std::streamsize(bytes.size())) || !out.flush()) {
        ThrowInvalid("cannot write " + path);
    }
}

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
    std::printf("  variance %s%s\n", VarianceNote(p).c_str(),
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

}  // namespace

// ---------------------------------------------------------------------------------------
// solve --server

void AddRemoteSolveOptions(CLI::App* solve, RemoteSolveArgs* r) {
    solve->add_option("--server", r->server,
                      "solve on this radiosity-server (HOST:PORT) instead of locally");
    solve->add_option("--batch-paths", r->batch_paths,
                      "with --server: paths per batch (default: automatic, about 0.2 s)");
    solve
        ->add_option("--time-budget", r->time_budget,
                     "with --server: stop after this many seconds of solving")
        ->check(CLI::NonNegativeNumber);
    solve
        ->add_option("--target-error", r->target_error,
                     "with --server: stop at this relative standard error")
        ->check(CLI::NonNegativeNumber);
    solve->add_flag("--predict", r->predict,
                    "with --server: predict the variance and cost of the policy and show "
                    "them beside the observed ones");
}

void CheckLocalSolve(const CLI::App* solve) {
    for (const char* name :
         {"--batch-paths", "--time-budget", "--target-error", "--predict"}) {
        if (solve->count(name)) ThrowInvalid(std::string(name) + " needs --server");
    }
}

int RemoteSolve(const SolveArgs& a, const RemoteSolveArgs& r, const CLI::App* solve) {
    const auto t_start = Clock::now();
    RemoteClient client(r.server);
    // A policy that follows the solve's own estimate needs a coarse solution first. As
    // offline, a pilot of a tenth of the paths (shooting, alpha = R) gives it; here the
    // solve starts paused with the pilot's walk and switches walk and policy at the
    // pilot's last path, which makes the run the same, bit for bit, as the offline one.
    const bool pilot = a.policy.rfind("radiosity-driven", 0) == 0 &&
                       rad::PolicySpec::Parse(a.policy).needs_estimate();
    const uint64_t pilot_paths =
        pilot ? std::min(a.paths, std::max<uint64_t>(rad::kBlockPaths, a.paths / 10)) : 0;
    pb::StartSolveRequest start = StartRequest("", a, r, solve->count("--paths"));
    if (pilot) {
        start.mutable_options()->set_estimator(pb::ESTIMATOR_SHOOTING);
        SetPolicy("reflectance", false, start.mutable_options()->mutable_policy());
        start.set_start_paused(true);
    }
    pb::SceneInfo scene = client.LoadScene(a.scene, a.max_edge);
    start.set_scene_id(scene.scene_id());
    pb::SolveStatus status;
    try {
        status = client.StartSolve(start);
    } catch (...) {
        client.DeleteScene(scene.scene_id());
        throw;
    }
    // The solve holds the scene as long as the server keeps the solve.
    client.DeleteScene(scene.scene_id());
    for (const std::string& w : status.warnings()) Warn(w);
    const std::string id = status.solve_id();
    if (pilot) {
        pb::UpdateSolveRequest change;
        change.set_solve_id(id);
        SetPolicy(a.policy, a.no_clamp, change.mutable_policy());
        pb::WalkChange* walk = change.mutable_walk();
        walk->set_estimator(EstimatorOf(a.estimator));
        walk->set_starts(a.starts == "area" ? pb::STARTS_AREA : pb::STARTS_UNIFORM);
        walk->set_transition(a.transition == "continuous" ? pb::TRANSITION_CONTINUOUS
                                                          : pb::TRANSITION_DISCRETE);
        change.set_policy_at_paths(pilot_paths);
        change.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
        try {
            client.UpdateSolve(change);
        } catch (...) {
            client.CancelSolve(id);
            throw;
        }
        std::cerr << "radiosity: note: " << pilot_paths
                  << " pilot paths (shooting, alpha = R) give the coarse solution for "
                  << a.policy << "; their samples are kept\n";
    }
    std::cerr << "radiosity: solving on " << r.server << " as " << id << "\n";

    CancelOnInterrupt interrupt;
    const pb::Progress& first = status.progress();
    pb::SolveUpdate last =
        WatchToEnd(client, id, status.stopping().max_paths(), /*delay=*/1.0,
                   /*interval=*/0, /*print_events=*/false, &interrupt,
                   first.variance_unreliable() ? int64_t(first.policy_epoch()) : -1);
    if (last.state() != pb::SOLVE_STATE_DONE) {
        std::cerr << "radiosity: error: " << id << " " << StateName(last.state()) << ": "
                  << last.stop_reason() << "\n";
        return last.state() == pb::SOLVE_STATE_CANCELLED ? 130 : 1;
    }
    const pb::Progress& p = last.progress();
    std::printf(
        "scene %s: %llu patches from %llu faces, %llu emitters\n"
        "estimator %s, transition %s, policy %s\n"
        "paths %llu, rays %llu, mean path length %.4f rays, escaped rays %llu (%.3g), "
        "back-face hits %llu, truncated paths %llu\n"
        "(R^2/alpha)_ave %.4f, relative standard error %.4g, variance %s\n"
        "wall time %.3f s (walks), %.3f s (total), %s rays/s\n",
        scene.name().c_str(), (unsigned long long)scene.patch_count(),
        (unsigned long long)scene.face_count(), (unsigned long long)scene.emitter_count(),
        a.estimator.c_str(), a.transition.c_str(), p.policy().c_str(),
        (unsigned long long)p.paths(), (unsigned long long)p.rays(), p.mean_path_length(),
        (unsigned long long)p.escaped_rays(),
        p.rays() ? double(p.escaped_rays()) / p.rays() : 0.0,
        (unsigned long long)p.back_face_hits(), (unsigned long long)p.truncated_paths(),
        p.ratio_ave(), p.relative_standard_error(), VarianceNote(p).c_str(),
        p.elapsed_seconds(), Seconds(t_start), Human(p.rays_per_second()).c_str());
    if (p.policy().rfind("infinite:", 0) == 0) {
        Warn("the reported B is biased low by the length cap");
    }
    if (p.variance_unreliable() && p.rho() < 1 && p.rho_fourth() < 1) {
        Warn(p.variance_warning());  // an earlier epoch's, not the policy in force's
    }
    if (!a.region.empty()) {
        std::printf("region %s: %llu patches, relative standard error %.4g\n",
                    a.region.c_str(), (unsigned long long)p.region_patches(),
                    p.region_relative_standard_error());
    }
    std::fputs(PredictionText(p).c_str(), stdout);
    if (!a.csv.empty()) WriteFile(a.csv, client.Export(id, pb::EXPORT_FORMAT_CSV));
    if (!a.png.empty()) WriteFile(a.png, client.Export(id, pb::EXPORT_FORMAT_PNG));
    return 0;
}

// ---------------------------------------------------------------------------------------
// The management subcommands.

class RemoteCommands {
  public:
    std::string server;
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
    bool no_clamp = false, pause = false, resume = false;
    uint64_t paths = 0, at_paths = 0;
    double time_budget = 0, target_error = 0;
    std::string csv, png, ply;
    int width = 512, height = 512;

    CLI::App *health, *upload, *scenes, *scene_cmd, *delete_scene, *start, *solves,
        *status, *watch_cmd, *refine, *cancel, *result, *delete_solve;

    int Run();
};

namespace {

CLI::Option* AddServer(CLI::App* cmd, std::string* server) {
    return cmd->add_option("--server", *server, "radiosity-server address, HOST:PORT")
        ->envname("RADIOSITY_SERVER")
        ->required();
}

}  // namespace

void RemoteCommandsDeleter::operator()(RemoteCommands* commands) const {
    delete commands;
}

RemoteCommandsPtr AddRemoteCommands(CLI::App& app) {
    RemoteCommandsPtr c(new RemoteCommands);
    c->health = app.add_subcommand("health", "Exit 0 if the server answers SERVING");
    AddServer(c->health, &c->server);
    c->health->add_option("--timeout", c->timeout, "seconds to wait for the answer")
        ->check(CLI::PositiveNumber);

    c->upload = app.add_subcommand("upload", "Load a scene on the server; prints its id");
    AddServer(c->upload, &c->server);
    c->upload
        ->add_option("SCENE", c->scene,
                     "an .obj file (sent with its MTL files) or builtin:NAME")
        ->required();
    c->upload
        ->add_option("--max-edge", c->max_edge, "subdivide faces to this edge length")
        ->check(CLI::PositiveNumber);

    c->scenes = app.add_subcommand("scenes", "List the scenes on the server");
    AddServer(c->scenes, &c->server);
    c->scene_cmd = app.add_subcommand("scene", "Describe a scene on the server");
    AddServer(c->scene_cmd, &c->server);
    c->scene_cmd->add_option("ID", c->id, "scene id")->required();
    c->delete_scene =
        app.add_subcommand("delete-scene", "Delete a scene from the server");
    AddServer(c->delete_scene, &c->server);
    c->delete_scene->add_option("ID", c->id, "scene id")->required();

    c->start = app.add_subcommand("start", "Start a solve on the server; prints its id");
    AddServer(c->start, &c->server);
    c->start
        ->add_option("SCENE", c->scene,
                     "a scene id, builtin:NAME, or an .obj file (uploaded first)")
        ->required();
    AddSolveFlags(c->start, &c->solve, /*with_outputs=*/false);
    c->start->add_option("--batch-paths", c->remote.batch_paths,
                         "paths per batch (default: automatic, about 0.2 s)");
    c->start
        ->add_option("--time-budget", c->remote.time_budget,
                     "stop after this many seconds of solving")
        ->check(CLI::NonNegativeNumber);
    c->start
        ->add_option("--target-error", c->remote.target_error,
                     "stop at this relative standard error")
        ->check(CLI::NonNegativeNumber);
    c->start->add_flag("--paused", c->paused,
                       "create it paused (resume with refine --resume)");
    c->start->add_flag("--predict", c->remote.predict,
                       "predict the variance and cost of the policy in force and report "
                       "them beside the observed ones (costs rays)");
    c->start->add_flag("--watch", c->watch, "then watch it with a progress line");

    c->solves = app.add_subcommand("solves", "List the solves on the server");
    AddServer(c->solves, &c->server);
    c->status = app.add_subcommand("status", "State, progress and events of a solve");
    AddServer(c->status, &c->server);
    c->status->add_option("ID", c->id, "solve id")->required();

    c->watch_cmd =
        app.add_subcommand("watch", "Follow a solve with a live progress line");
    AddServer(c->watch_cmd, &c->server);
    c->watch_cmd->add_option("ID", c->id, "solve id")->required();
    c->watch_cmd
        ->add_option("--interval", c->interval,
                     "at most one update per this many seconds")
        ->check(CLI::Range(0.0, 3600.0));

    c->refine = app.add_subcommand(
        "refine", "Change a running solve: policy, walk, stopping rule, pause");
    AddServer(c->refine, &c->server);
    c->refine->add_option("ID", c->id, "solve id")->required();
    c->refine->add_option(
        "--policy", c->policy,
        "new survival policy: reflectance, constant:C, infinite:L, file:PATH, "
        "importance-driven:REGION or radiosity-driven (from the solve's estimate)");
    c->refine->add_flag("--no-clamp", c->no_clamp, "with --policy: do not clamp alpha");
    c->refine
        ->add_option(
            "--estimator", c->estimator,
            "switch the walk to shooting or gathering (with --policy at the same "
            "path; alone, the policy in force goes on in a new epoch)")
        ->check(CLI::IsMember({"shooting", "gathering"}));
    c->refine
        ->add_option("--starts", c->starts, "switch gathering's starts: uniform or area")
        ->check(CLI::IsMember({"uniform", "area"}));
    c->refine
        ->add_option("--transition", c->transition,
                     "switch the transitions: discrete or continuous")
        ->check(CLI::IsMember({"discrete", "continuous"}));
    c->refine->add_option(
        "--region", c->region,
        "gathering starts only from this region from then on (patches:LIST, faces:LIST, "
        "material:A+B); 'all' = every patch again");
    c->refine->add_option(
        "--at-paths", c->at_paths,
        "with --policy or a walk change: switch when this many paths are done (a fixed "
        "switch keeps the run reproducible)");
    c->refine->add_option("--paths", c->paths, "new path budget (0 = none)");
    c->refine
        ->add_option("--time-budget", c->time_budget,
                     "new time budget, seconds (0 = none)")
        ->check(CLI::NonNegativeNumber);
    c->refine
        ->add_option("--target-error", c->target_error,
                     "new target relative standard error (0 = none)")
        ->check(CLI::NonNegativeNumber);
    auto* pause = c->refine->add_flag("--pause", c->pause, "pause it");
    c->refine->add_flag("--resume", c->resume, "resume it")->excludes(pause);

    c->cancel =
        app.add_subcommand("cancel", "Cancel a solve (its estimate so far is kept)");
    AddServer(c->cancel, &c->server);
    c->cancel->add_option("ID", c->id, "solve id")->required();

    c->result = app.add_subcommand("result", "Write a solve's current estimate");
    AddServer(c->result, &c->server);
    c->result->add_option("ID", c->id, "solve id")->required();
    c->result->add_option("--csv", c->csv, "per-patch CSV, the columns of solve --csv");
    c->result->add_option("--png", c->png, "picture, as solve --png");
    c->result->add_option("--ply", c->ply, "mesh with per-vertex colours (binary PLY)");
    c->result->add_option("--width", c->width, "PNG width, pixels")
        ->check(CLI::Range(1, 8192));
    c->result->add_option("--height", c->height, "PNG height, pixels")
        ->check(CLI::Range(1, 8192));

    c->delete_solve = app.add_subcommand("delete-solve", "Forget a finished solve");
    AddServer(c->delete_solve, &c->server);
    c->delete_solve->add_option("ID", c->id, "solve id")->required();
    return c;
}

bool RunRemoteCommand(RemoteCommands& c, int* exit_status) {
    for (CLI::App* cmd :
         {c.health, c.upload, c.scenes, c.scene_cmd, c.delete_scene, c.start, c.solves,
          c.status, c.watch_cmd, c.refine, c.cancel, c.result, c.delete_solve}) {
        if (cmd->parsed()) {
            *exit_status = c.Run();
            return true;
        }
    }
    return false;
}

int RemoteCommands::Run() {
    RemoteClient client(server);
    if (health->parsed()) {
        std::string text;
        const bool ok = client.Healthy(timeout, &text);
        std::printf("%s\n", text.c_str());
        return ok ? 0 : 1;
    }
    if (upload->parsed()) {
        pb::SceneInfo s = client.LoadScene(scene, max_edge);
        std::printf("%s\n", s.scene_id().c_str());
        PrintScene(s, true);
        return 0;
    }
    if (scenes->parsed()) {
        std::printf("%-10s %-28s %10s %8s %10s %12s %6s\n", "id", "name", "patches",
                    "emitters", "area", "memory", "solves");
        for (const pb::SceneInfo& s : client.ListScenes()) PrintScene(s, false);
        return 0;
    }
    if (scene_cmd->parsed()) {
        PrintScene(client.GetScene(id), true);
        return 0;
    }
    if (delete_scene->parsed()) {
        client.DeleteScene(id);
        return 0;
    }
    if (start->parsed()) {
        std::string scene_id = scene;
        bool loaded = false;
        if (!IsSceneId(scene)) {
            scene_id = client.LoadScene(scene, solve.max_edge).scene_id();
            loaded = true;
        } else if (start->count("--max-edge")) {
            ThrowInvalid("--max-edge applies when a scene is loaded, not to " + scene);
        }
        pb::StartSolveRequest request =
            StartRequest(scene_id, solve, remote, start->count("--paths"));
        request.set_start_paused(paused);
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
        if (!watch) return 0;
        CancelOnInterrupt interrupt;
        pb::SolveUpdate last = WatchToEnd(
            client, st.solve_id(), st.stopping().max_paths(), 0, 0, true, &interrupt);
        std::fprintf(stderr, "radiosity: %s %s: %s\n", st.solve_id().c_str(),
                     StateName(last.state()), last.stop_reason().c_str());
        return last.state() == pb::SOLVE_STATE_DONE ? 0 : 1;
    }
    if (solves->parsed()) {
        std::printf("%-10s %-10s %-9s %10s %10s  %s\n", "id", "scene", "state", "paths",
                    "rel.err", "policy");
        for (const pb::SolveStatus& s : client.ListSolves()) PrintSolve(s, false);
        return 0;
    }
    if (status->parsed()) {
        PrintSolve(client.GetSolve(id), true);
        return 0;
    }
    if (watch_cmd->parsed()) {
        const uint64_t max_paths = client.GetSolve(id).stopping().max_paths();
        pb::SolveUpdate last =
            WatchToEnd(client, id, max_paths, 0, interval, true, nullptr);
        std::fprintf(stderr, "radiosity: %s %s: %s\n", id.c_str(),
                     StateName(last.state()), last.stop_reason().c_str());
        return last.state() == pb::SOLVE_STATE_DONE ? 0 : 1;
    }
    if (refine->parsed()) {
        pb::UpdateSolveRequest request;
        request.set_solve_id(id);
        const bool walk = refine->count("--estimator") || refine->count("--starts") ||
                          refine->count("--transition") || refine->count("--region");
        if (walk) {
            pb::WalkChange* w = request.mutable_walk();
            if (!estimator.empty()) w->set_estimator(EstimatorOf(estimator));
            if (!starts.empty()) {
                w->set_starts(starts == "area" ? pb::STARTS_AREA : pb::STARTS_UNIFORM);
            }
            if (!transition.empty()) {
                w->set_transition(transition == "continuous" ? pb::TRANSITION_CONTINUOUS
                                                             : pb::TRANSITION_DISCRETE);
            }
            if (refine->count("--region")) w->set_region(region == "all" ? "" : region);
        }
        if (refine->count("--policy"))
            SetPolicy(policy, no_clamp, request.mutable_policy());
        if (no_clamp && !refine->count("--policy")) {
            ThrowInvalid("--no-clamp goes with --policy");
        }
        if (refine->count("--at-paths")) {
            if (!walk && !refine->count("--policy")) {
                ThrowInvalid("--at-paths goes with --policy or a walk change");
            }
            request.set_policy_at_paths(at_paths);
        }
        if (refine->count("--paths")) request.set_max_paths(paths);
        if (refine->count("--time-budget")) request.set_max_seconds(time_budget);
        if (refine->count("--target-error"))
            request.set_target_relative_error(target_error);
        if (pause) request.set_action(pb::UpdateSolveRequest::ACTION_PAUSE);
        if (resume) request.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
        PrintSolve(client.UpdateSolve(request), false);
        return 0;
    }
    if (cancel->parsed()) {
        PrintSolve(client.CancelSolve(id), false);
        return 0;
    }
    if (result->parsed()) {
        if (csv.empty() && png.empty() && ply.empty())
            ThrowInvalid("give --csv, --png or --ply");
        if (!csv.empty()) WriteFile(csv, client.Export(id, pb::EXPORT_FORMAT_CSV));
        if (!png.empty())
            WriteFile(png, client.Export(id, pb::EXPORT_FORMAT_PNG, width, height));
        if (!ply.empty()) WriteFile(ply, client.Export(id, pb::EXPORT_FORMAT_PLY));
        return 0;
    }
    if (delete_solve->parsed()) {
        client.DeleteSolve(id);
        return 0;
    }
    return 2;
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
