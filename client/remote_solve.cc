#include "client/remote_solve.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>

#include "client/console.h"
#include "client/remote_client.h"
#include "client/remote_watch.h"
#include "client/summary.h"
#include "engine/accumulator.h"
#include "engine/survival.h"

namespace rad::cli {

int RemoteSolve(const SolveArgs& a, const RemoteSolveArgs& r) {
    using Clock = std::chrono::steady_clock;
    const auto t_start = Clock::now();
    RemoteClient client(r.server);
    const rad::SolveOptions options = ToSolveOptions(a, &r);
    // A policy that follows the solve's own estimate needs a coarse solution first. As
    // offline, a pilot of a tenth of the paths (shooting, alpha = R) gives it; here the
    // solve starts paused with the pilot's walk and switches walk and policy at the
    // pilot's last path, which makes the run the same, bit for bit, as the offline one.
    const bool pilot = options.policy.needs_estimate();
    const uint64_t pilot_paths =
        pilot ? std::min(a.paths, std::max<uint64_t>(rad::kBlockPaths, a.paths / 10)) : 0;
    pb::StartSolveRequest start = ToStartRequest(options, "", a.threads, r.predict);
    if (pilot) {
        start.mutable_options()->set_estimator(pb::ESTIMATOR_SHOOTING);
        ToProto(rad::PolicySpec::Parse("reflectance"), /*clamp=*/true,
                start.mutable_options()->mutable_policy());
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
        ToProto(options.policy, options.clamp, change.mutable_policy());
        pb::WalkChange* walk = change.mutable_walk();
        walk->set_estimator(ToProto(options.walk.estimator));
        walk->set_starts(ToProto(options.walk.starts));
        walk->set_transition(ToProto(options.walk.transition));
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
    rad::SolveProgress progress = FromProto(last.progress());
    // The progress names the estimator in force; the rest of the walk is what was asked
    // for (no one else changes this solve's walk).
    progress.walk.starts = options.walk.starts;
    progress.walk.transition = options.walk.transition;
    PrintSummary(stdout,
                 SceneLine{scene.name(), scene.patch_count(), scene.face_count(),
                           scene.emitter_count()},
                 progress, std::chrono::duration<double>(Clock::now() - t_start).count());
    std::fputs(PredictionText(last.progress()).c_str(), stdout);
    if (!a.csv.empty()) WriteFile(a.csv, client.Export(id, pb::EXPORT_FORMAT_CSV));
    if (!a.png.empty()) WriteFile(a.png, client.Export(id, pb::EXPORT_FORMAT_PNG));
    return 0;
}

}  // namespace rad::cli
