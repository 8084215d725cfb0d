#include "client/remote_solve.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>

#include "client/console.h"
#include "client/remote_client.h"
#include "client/remote_watch.h"
#include "client/summary.h"
#include "engine/error.h"
#include "engine/survival.h"

namespace rad::cli {

int RemoteSolve(const SolveArgs& a, const RemoteSolveArgs& r) {
    using Clock = std::chrono::steady_clock;
    const auto t_start = Clock::now();
    const rad::SolveOptions options = ToSolveOptions(a, &r);
    if (a.adaptive && a.flat && !a.png.empty()) {
        // ExportResult has no shading option: the server draws the smooth picture.
        ThrowInvalid(
            "--flat with --adaptive is not available with --server: the service "
            "exports the smooth picture; drop --flat, or solve locally");
    }
    RemoteClient client(r.server, SecurityFromFlags(r.tls_ca, r.token_file));
    // A policy that follows the solve's own estimate starts with a pilot on the server,
    // as offline (ProgressiveSolve): the same request, the same bytes.
    pb::StartSolveRequest start = ToStartRequest(options, "", a.threads, r.predict);
    // With --adaptive, --max-edge sizes the first elements, not the patches.
    pb::SceneInfo scene = client.LoadScene(a.scene, a.adaptive ? 0 : a.max_edge);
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
    const std::string id = status.solve_id();
    std::cerr << "radiosity: solving on " << r.server << " as " << id << "\n";
    if (status.has_grouped_scene() &&
        status.grouped_scene().patch_count() < scene.patch_count()) {
        // As the local solve says it.
        std::cerr << "radiosity: note: adaptive elements: " << scene.patch_count()
                  << " patches grouped into " << status.grouped_scene().patch_count()
                  << " (coplanar neighbours of one material)\n";
    }

    CancelOnInterrupt interrupt;
    // The solve's warnings (the scene's, the policy's, its variance verdict) come as
    // events, printed as they arrive.
    pb::SolveUpdate last =
        WatchToEnd(client, id, status.stopping().max_paths(), /*delay=*/1.0,
                   /*interval=*/0, /*print_events=*/false, &interrupt,
                   /*print_warnings=*/true);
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
    // An adaptive solve ran on the grouped scene, which the local summary describes too.
    const pb::SceneInfo& solved =
        status.has_grouped_scene() ? status.grouped_scene() : scene;
    PrintSummary(stdout,
                 SceneLine{solved.name(), solved.patch_count(), solved.face_count(),
                           solved.emitter_count()},
                 progress, std::chrono::duration<double>(Clock::now() - t_start).count());
    std::fputs(PredictionText(last.progress()).c_str(), stdout);
    if (!a.csv.empty()) WriteFile(a.csv, client.Export(id, pb::EXPORT_FORMAT_CSV));
    if (!a.png.empty()) WriteFile(a.png, client.Export(id, pb::EXPORT_FORMAT_PNG));
    if (!a.ply.empty()) WriteFile(a.ply, client.Export(id, pb::EXPORT_FORMAT_PLY));
    if (!a.gltf.empty()) WriteFile(a.gltf, client.Export(id, pb::EXPORT_FORMAT_GLTF));
    if (!a.exr.empty()) WriteFile(a.exr, client.Export(id, pb::EXPORT_FORMAT_EXR));
    return 0;
}

}  // namespace rad::cli
