// The state directory's side of RadiosityServiceImpl (radiosity_service.h, state_dir.h):
// making the scenes and solves a directory holds again at start, apart from the RPC
// handlers so that they stay about serving; and a solve's settings from its request,
// which the other ranks under mpirun make them from too (cluster_link.h).
#include <spdlog/spdlog.h>

#include <algorithm>

#include "engine/error.h"
#include "service/proto_convert.h"
#include "service/radiosity_service.h"
#include "service/resource_id.h"
#include "service/state_dir.h"

namespace rad::service {

void RadiosityServiceImpl::UseStateDir(std::shared_ptr<StateDir> dir) {
    size_t scenes = 0, solves = 0, running = 0;
    uint64_t highest_scene = 0, highest_solve = 0;
    for (const auto& [id, source] : dir->LoadScenes(&highest_scene)) {
        try {
            scenes_.Restore(id, source);
            ++scenes;
        } catch (const std::exception& e) {
            dir->Quarantine(id, e.what());
        }
    }
    // A number found is never given again, whether its file could be read or not.
    scenes_.ReserveNumbers(highest_scene);
    state_dir_ = dir;
    scenes_.KeepIn(dir);
    const std::vector<SolveRecord> records = dir->LoadSolves(&highest_solve);
    {
        std::lock_guard lock(mu_);
        next_solve_ = std::max(next_solve_, highest_solve + 1);
    }
    for (const SolveRecord& r : records) {
        try {
            RestoreSolve(r);
            ++solves;
            running += r.state == SolveState::kRunning;
        } catch (const std::exception& e) {
            dir->Quarantine(r.id, e.what());
        }
    }
    spdlog::info("state dir restored dir={} scenes={} solves={} running={}", dir->dir(),
                 scenes, solves, running);
}

SolveSettings SettingsForRequest(const pb::StartSolveRequest& request,
                                 const LoadedScene& scene, const Limits& limits) {
    SolveSettings settings =
        SettingsFromProto(request.options(), request.stopping(), request.start_paused(),
                          limits.max_patches);
    settings.predict = request.predict();
    settings.max_predict_patches = limits.max_predict_patches;
    std::shared_ptr<const GroupedScene> grouped;
    if (settings.adaptive.enabled) grouped = scene.Grouped();
    const rad::Scene& solved = grouped ? grouped->grouping.scene : scene.scene;
    SetRegion(request.options().region(), solved, &settings);
    settings.policy = *PolicyFromProto(request.options().policy(), solved).spec;
    return settings;
}

void RadiosityServiceImpl::RestoreSolve(const SolveRecord& r) {
    pb::StartSolveRequest request;
    if (!request.ParseFromString(r.request)) {
        ThrowInvalid("its StartSolveRequest does not parse");
    }
    std::shared_ptr<const LoadedScene> scene;
    try {
        scene = scenes_.Get(r.scene_id);
    } catch (const rad::Error&) {
        ThrowInvalid("its scene " + r.scene_id + " is not on this server (deleted?)");
    }
    // As StartSolve made them: an adaptive solve's on the scene's grouped version, which
    // this builds (once per scene, as the first adaptive solve there does); its elements'
    // options, a budget resolved from this server's limit among them, are the saved ones.
    const SolveSettings settings = SettingsForRequest(request, *scene, limits_);
    std::vector<std::string> warnings;
    for (const std::string& w : scene->scene.warnings()) {
        warnings.push_back(scene->scene.name() + ": " + w);
    }
    SolveRestore restore;
    restore.core = r.core;
    restore.state = r.state;
    restore.stop_reason = r.stop_reason;
    restore.running_seconds = r.running_seconds;
    restore.stopping = r.stopping;
    auto solve = std::make_shared<Solve>(r.id, scene, settings, std::move(warnings),
                                         &shares_, &restore);
    solve->KeepIn(state_dir_, r.request);
    if (cluster_) solve->ReplicateOn(cluster_, r.request);
    {
        std::lock_guard lock(mu_);
        solves_.emplace(ResourceNumber("solve-", r.id), solve);
    }
    solve->Start();
    spdlog::info("solve restored id={} scene={} state={}", r.id, r.scene_id,
                 StateName(r.state));
}

}  // namespace rad::service
