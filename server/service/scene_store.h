// File: scene_store.h
// The scenes a server holds. A LoadedScene is the engine's immutable Scene plus its ray
// caster, built once and shared read-only by every solve on it (shared_ptr): deleting a
// scene only removes it from the store, and its memory goes when the last solve that
// holds it is deleted. Adaptive solves run on the scene's grouped version (coplanar
// neighbouring faces of one material as one patch, scene_grouping.h), which the scene
// builds on the first adaptive solve and shares with the later ones.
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
#include "engine/scene_grouping.h"
#include "service/limits.h"

namespace rad::service {

// A scene's grouped version with what solves need beside it, as the loaded scene has
// them. Immutable once built (the analysis is thread-safe), and not movable: the caster
// and the analysis refer to the scene.
struct GroupedScene {
    GroupedScene(const rad::Scene& input, size_t max_form_factor_bytes);
    GroupedScene(const GroupedScene&) = delete;
    GroupedScene& operator=(const GroupedScene&) = delete;

    // Scene arrays + ray caster + what the analysis has computed so far.
    size_t MemoryBytes() const;

    rad::Grouping grouping;  // grouping.scene is the scene solves run on
    std::unique_ptr<rad::RayCaster> caster;
    std::unique_ptr<rad::SceneAnalysis> analysis;
    size_t base_bytes = 0;  // scene arrays + ray caster
    double build_seconds = 0;
};

struct LoadedScene {
    LoadedScene(std::string id, rad::Scene scene, double max_edge);

    // Scene arrays + ray caster + what the analysis has computed so far, and the same of
    // the grouped version once it is built.
    size_t MemoryBytes() const;

    // The grouped version, built on the first call (by one caller; others wait for it)
    // and shared afterwards. Throws what building it throws (the next call tries again).
    std::shared_ptr<const GroupedScene> Grouped() const;
    // The grouped version if it has been built, else null; never waits.
    std::shared_ptr<const GroupedScene> GroupedIfBuilt() const;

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
    size_t max_form_factor_bytes = 0;    // the server's limit, for the grouped analysis
    mutable std::atomic<int> solves{0};  // solves holding it

  private:
    mutable std::mutex build_mu_;    // held while the grouped version is built
    mutable std::mutex grouped_mu_;  // guards grouped_ (held only to read or set it)
    mutable std::shared_ptr<const GroupedScene> grouped_;
};

// The files of one upload: the OBJ's name and every file's bytes by name.
struct UploadedFiles {
    std::string obj_file;
    std::map<std::string, std::string> files;
    double max_edge = 0;
};

// Gives the memory that a large request freed (an upload's text, a deleted scene) back to
// the system. glibc keeps freed memory in its arenas for reuse; a buffer of tens of MiB
// freed in the middle of a heap, or in another thread's arena, otherwise stays resident
// for good, and RSS only grows over upload and delete rounds (issue 12, defect 5). A
// no-op where the C library has no malloc_trim.
void TrimFreedMemory();

class ClusterLink;
class StateDir;
struct SceneSource;

class SceneStore {
  public:
    explicit SceneStore(const Limits& limits) : limits_(limits) {}

    // Keeps every scene's source in `dir` from now on (state_dir.h), and removes it
    // there when the scene is deleted.
    void KeepIn(std::shared_ptr<StateDir> dir) { state_dir_ = std::move(dir); }
    // Under mpirun (cluster_link.h): every scene added from now on is made on the other
    // ranks too, from its source, and dropped there when it is freed here (deleted, and
    // no solve holds it). Before any scene is added.
    void ReplicateOn(ClusterLink* link) { cluster_ = link; }
    // The next new scene gets a number past `number` (a state directory's scenes).
    void ReserveNumbers(uint64_t number);
    // Makes scene `id` again from a state directory's source, under the same id.
    std::shared_ptr<const LoadedScene> Restore(const std::string& id,
                                               const SceneSource& source);

    // Build a scene and add it; throw rad::Error (INVALID_ARGUMENT for a bad scene,
    // NOT_FOUND for an unknown built-in, RESOURCE_EXHAUSTED past a limit). They run on
    // a background thread: building a large scene takes seconds.
    std::shared_ptr<const LoadedScene> LoadBuiltin(const std::string& spec,
                                                   double max_edge);
    // An upload's files are taken: their text is freed once parsed, before the ray
    // caster is built, so that the text and the scene's structures do not peak together.
    std::shared_ptr<const LoadedScene> LoadUpload(UploadedFiles&& upload);

    // Throw NOT_FOUND for an unknown id.
    std::shared_ptr<const LoadedScene> Get(const std::string& id) const;
    void Delete(const std::string& id);
    std::vector<std::shared_ptr<const LoadedScene>> List() const;

    // The bytes uploads in progress hold, across all of them: an upload reserves each
    // chunk before it keeps it and releases what it holds when it ends. Throws
    // RESOURCE_EXHAUSTED past Limits::max_upload_bytes_in_flight.
    void ReserveUpload(uint64_t bytes);
    void ReleaseUpload(uint64_t bytes);
    uint64_t upload_bytes_in_flight() const;

  private:
    void CheckRoom() const;
    // Under mpirun the other ranks are sent `source` before the scene is listed here.
    std::shared_ptr<const LoadedScene> Add(rad::Scene scene, double max_edge,
                                           std::chrono::steady_clock::time_point t0,
                                           const SceneSource& source);

    // Saves a new scene's source in the state directory, if any; returns `loaded`.
    std::shared_ptr<const LoadedScene> Keep(std::shared_ptr<const LoadedScene> loaded,
                                            SceneSource&& source);

    const Limits limits_;
    std::shared_ptr<StateDir> state_dir_;
    ClusterLink* cluster_ = nullptr;
    mutable std::mutex mu_;
    uint64_t next_id_ = 1;
    uint64_t upload_bytes_ = 0;  // held by uploads in progress
    std::map<uint64_t, std::shared_ptr<const LoadedScene>>
        scenes_;  // by number, in order
};

}  // namespace rad::service
