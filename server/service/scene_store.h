// File: scene_store.h
// The scenes a server holds. A LoadedScene is the engine's immutable Scene plus its ray
// caster, built once and shared read-only by every solve on it (shared_ptr): deleting a
// scene only removes it from the store, and its memory goes when the last solve that
// holds it is deleted.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "engine/ray_caster.h"
#include "engine/scene.h"
#include "engine/scene_analysis.h"
#include "service/limits.h"

namespace rad::service {

struct LoadedScene {
    LoadedScene(std::string id, rad::Scene scene, double max_edge);

    // Scene arrays + ray caster + what the analysis has computed so far.
    size_t MemoryBytes() const;

    std::string id;
    rad::Scene scene;
    std::unique_ptr<rad::RayCaster> caster;
    // What the solves' policies, variance checks and predictions are computed from
    // (sparse F, reference), built on first use and shared by every solve on the scene
    // (SceneAnalysis is thread-safe).
    std::unique_ptr<rad::SceneAnalysis> analysis;
    double max_edge = 0;
    double load_seconds = 0;
    size_t base_bytes = 0;               // scene arrays + ray caster
    mutable std::atomic<int> solves{0};  // solves holding it
};

// The files of one upload: the OBJ's name and every file's bytes by name.
struct UploadedFiles {
    std::string obj_file;
    std::map<std::string, std::string> files;
    double max_edge = 0;
};

class SceneStore {
  public:
    explicit SceneStore(const Limits& limits) : limits_(limits) {}

    // Build a scene and add it; throw rad::Error (INVALID_ARGUMENT for a bad scene,
    // NOT_FOUND for an unknown built-in, RESOURCE_EXHAUSTED past a limit). They run on
    // a background thread: building a large scene takes seconds.
    std::shared_ptr<const LoadedScene> LoadBuiltin(const std::string& spec,
                                                   double max_edge);
    std::shared_ptr<const LoadedScene> LoadUpload(const UploadedFiles& upload);

    // Throw NOT_FOUND for an unknown id.
    std::shared_ptr<const LoadedScene> Get(const std::string& id) const;
    void Delete(const std::string& id);
    std::vector<std::shared_ptr<const LoadedScene>> List() const;

  private:
    void CheckRoom() const;
    std::shared_ptr<const LoadedScene> Add(rad::Scene scene, double max_edge,
                                           std::chrono::steady_clock::time_point t0);

    const Limits limits_;
    mutable std::mutex mu_;
    uint64_t next_id_ = 1;
    std::map<uint64_t, std::shared_ptr<const LoadedScene>>
        scenes_;  // by number, in order
};

}  // namespace rad::service
