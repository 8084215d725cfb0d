#include "service/scene_store.h"

#include <spdlog/spdlog.h>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <optional>

#include "engine/builtin_scenes.h"
#include "engine/error.h"
#include "engine/gltf_loader.h"
#include "engine/obj_loader.h"
#include "service/cluster_link.h"
#include "service/resource_id.h"
#include "service/state_dir.h"

namespace rad::service {
namespace {

using Clock = std::chrono::steady_clock;

rad::BuildOptions BuildOptionsFor(double max_edge, const Limits& limits) {
    if (!std::isfinite(max_edge) || max_edge < 0) {
        ThrowInvalid("max_edge must be a finite length >= 0 (0 = no subdivision), got " +
                     std::to_string(max_edge));
    }
    rad::BuildOptions options;
    options.max_edge = max_edge;
    options.max_patches = limits.max_patches;
    return options;
}

// Rewords the engine's "too many patches" so that the user learns which flag sets it.
[[noreturn]] void RethrowWithLimitHint(const rad::Error& e) {
    if (e.code() == ErrorCode::kResourceExhausted) {
        throw rad::Error(e.code(),
                         std::string(e.what()) + " (the server's --max-patches limit)");
    }
    throw;
}

}  // namespace

void TrimFreedMemory() {
#if defined(__GLIBC__)
    // Releases the free pages of every arena, not only the top of the main heap. It
    // walks the arenas' free lists, so it runs after requests that freed much, not on
    // every call.
    malloc_trim(0);
#endif
}

GroupedScene::GroupedScene(const rad::Scene& input, size_t max_form_factor_bytes)
    : grouping(rad::GroupCoplanarPatches(input)),
      caster(rad::MakeEmbreeRayCaster(grouping.scene)),
      analysis(std::make_unique<rad::SceneAnalysis>(grouping.scene, *caster,
                                                    max_form_factor_bytes)) {
    base_bytes = grouping.scene.MemoryBytes() + caster->MemoryBytes() +
                 grouping.patch_group.size() * sizeof(uint32_t);
}

size_t GroupedScene::MemoryBytes() const { return base_bytes + analysis->MemoryBytes(); }

LoadedScene::LoadedScene(std::string id_, rad::Scene scene_, double max_edge_)
    : id(std::move(id_)), scene(std::move(scene_)), max_edge(max_edge_) {}

size_t LoadedScene::MemoryBytes() const {
    const std::shared_ptr<const GroupedScene> grouped = GroupedIfBuilt();
    return base_bytes + (analysis ? analysis->MemoryBytes() : 0) +
           (grouped ? grouped->MemoryBytes() : 0);
}

std::shared_ptr<const GroupedScene> LoadedScene::GroupedIfBuilt() const {
    std::lock_guard lock(grouped_mu_);
    return grouped_;
}

std::shared_ptr<const GroupedScene> LoadedScene::Grouped() const {
    // One build at a time, outside grouped_mu_, so that describing the scene (its memory)
    // does not wait for a build.
    std::lock_guard build(build_mu_);
    if (std::shared_ptr<const GroupedScene> built = GroupedIfBuilt()) return built;
    const auto t0 = Clock::now();
    auto grouped = std::make_shared<GroupedScene>(scene, max_form_factor_bytes);
    grouped->build_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    spdlog::info(
        "scene grouped id={} patches={} grouped_patches={} merged_faces={} bytes={} "
        "seconds={:.3f}",
        id, scene.num_patches(), grouped->grouping.scene.num_patches(),
        grouped->grouping.merged_faces, grouped->base_bytes, grouped->build_seconds);
    std::lock_guard lock(grouped_mu_);
    grouped_ = grouped;
    return grouped;
}

void SceneStore::CheckRoom() const {
    std::lock_guard lock(mu_);
    if (scenes_.size() >= limits_.max_scenes) {
        throw rad::Error(ErrorCode::kResourceExhausted,
                         "the server holds " + std::to_string(scenes_.size()) +
                             " scenes, its limit (--max-scenes); delete one first");
    }
}

std::shared_ptr<const LoadedScene> SceneStore::LoadBuiltin(const std::string& spec,
                                                           double max_edge) {
    if (!rad::IsBuiltinSpec(spec)) {
        ThrowInvalid("'" + spec +
                     "' is not a built-in scene spec (builtin:NAME); upload " +
                     "OBJ files with UploadScene");
    }
    const rad::BuildOptions options = BuildOptionsFor(max_edge, limits_);
    CheckRoom();
    const auto t0 = Clock::now();
    std::optional<rad::Scene> scene;
    try {
        scene.emplace(rad::MakeBuiltinScene(spec, options));
    } catch (const rad::Error& e) {
        RethrowWithLimitHint(e);
    }
    SceneSource source;
    source.builtin = spec;
    source.max_edge = max_edge;
    return Keep(Add(std::move(*scene), max_edge, t0, source), std::move(source));
}

std::shared_ptr<const LoadedScene> SceneStore::LoadUpload(UploadedFiles&& upload) {
    const rad::BuildOptions options = BuildOptionsFor(upload.max_edge, limits_);
    auto obj = upload.files.find(upload.obj_file);
    if (obj == upload.files.end()) {
        ThrowInvalid("upload: no bytes were sent for the OBJ file '" + upload.obj_file +
                     "'");
    }
    CheckRoom();
    const auto t0 = Clock::now();
    // MTL files are looked up by the name the OBJ gives them, then by that name's last
    // component (a client may upload "../mtl/a.mtl" as "a.mtl").
    std::vector<std::string> missing;
    auto read_mtl = [&](const std::string& name) -> std::optional<std::string> {
        if (auto it = upload.files.find(name); it != upload.files.end())
            return it->second;
        std::string base = std::filesystem::path(name).filename().string();
        if (auto it = upload.files.find(base); it != upload.files.end())
            return it->second;
        missing.push_back(name);
        return std::string();  // go on parsing, so that the error below can say which
    };
    auto missing_error = [&] {
        ThrowInvalid(upload.obj_file +
                     (rad::IsGltfName(upload.obj_file)
                          ? ": file '" + missing.front() + "' (a buffer or image uri)"
                          : ": material library '" + missing.front() + "' (mtllib)") +
                     " was not uploaded with the scene");
    };
    std::optional<rad::Scene> scene;
    try {
        scene.emplace(
            rad::LoadSceneFromBytes(upload.obj_file, obj->second, read_mtl, options));
    } catch (const rad::Error& e) {
        if (!missing.empty()) missing_error();
        RethrowWithLimitHint(e);
    }
    if (!missing.empty()) missing_error();
    // The text goes now, before the ray caster is built, unless the state directory is
    // to keep it (then it goes once saved) or the other ranks under mpirun are to get it.
    SceneSource source;
    source.max_edge = upload.max_edge;
    if (state_dir_ || cluster_) {
        source.obj_file = upload.obj_file;
        source.files = std::move(upload.files);
    }
    upload.files.clear();
    TrimFreedMemory();
    return Keep(Add(std::move(*scene), upload.max_edge, t0, source), std::move(source));
}

std::shared_ptr<const LoadedScene> SceneStore::Keep(
    std::shared_ptr<const LoadedScene> loaded, SceneSource&& source) {
    if (!state_dir_) return loaded;
    try {
        state_dir_->SaveScene(loaded->id, source);
    } catch (const rad::Error& e) {
        // The scene serves; it is only not kept past a restart.
        spdlog::error("scene id={} not kept in the state directory: {}", loaded->id,
                      e.what());
    }
    return loaded;
}

void SceneStore::ReserveNumbers(uint64_t number) {
    std::lock_guard lock(mu_);
    next_id_ = std::max(next_id_, number + 1);
}

std::shared_ptr<const LoadedScene> SceneStore::Restore(const std::string& id,
                                                       const SceneSource& source) {
    {
        std::lock_guard lock(mu_);
        next_id_ = std::max(next_id_, ResourceNumber("scene-", id));
    }
    if (!source.builtin.empty()) return LoadBuiltin(source.builtin, source.max_edge);
    UploadedFiles upload;
    upload.obj_file = source.obj_file;
    upload.files = source.files;
    upload.max_edge = source.max_edge;
    return LoadUpload(std::move(upload));
}

std::shared_ptr<const LoadedScene> SceneStore::Add(rad::Scene scene, double max_edge,
                                                   Clock::time_point t0,
                                                   const SceneSource& source) {
    uint64_t number;
    {
        std::lock_guard lock(mu_);
        number = next_id_++;
    }
    // Under mpirun the other ranks keep their copy as long as this one lives: while a
    // solve holds it after its deletion too (cluster_link.h).
    std::shared_ptr<LoadedScene> loaded(
        new LoadedScene("scene-" + std::to_string(number), std::move(scene), max_edge),
        [cluster = cluster_](LoadedScene* gone) {
            if (cluster) cluster->SceneFreed(gone->id);
            delete gone;
        });
    loaded->caster = rad::MakeEmbreeRayCaster(loaded->scene);
    loaded->analysis = std::make_unique<rad::SceneAnalysis>(
        loaded->scene, *loaded->caster, limits_.max_form_factor_bytes);
    loaded->base_bytes = loaded->scene.MemoryBytes() + loaded->caster->MemoryBytes();
    loaded->max_form_factor_bytes = limits_.max_form_factor_bytes;
    loaded->load_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    // The other ranks are sent it before anyone can name it here.
    if (cluster_) cluster_->SceneAdded(loaded->id, source);
    {
        std::lock_guard lock(mu_);
        if (scenes_.size() >= limits_.max_scenes) {
            throw rad::Error(ErrorCode::kResourceExhausted,
                             "the server holds " + std::to_string(scenes_.size()) +
                                 " scenes, its limit (--max-scenes); delete one first");
        }
        scenes_.emplace(number, loaded);
    }
    const rad::Scene& s = loaded->scene;
    spdlog::info(
        "scene loaded id={} name=\"{}\" patches={} faces={} emitters={} max_edge={} "
        "bytes={} seconds={:.3f}",
        loaded->id, s.name(), s.num_patches(), s.num_faces(), s.emitters().size(),
        max_edge, loaded->base_bytes, loaded->load_seconds);
    for (const std::string& w : s.warnings()) {
        spdlog::warn("scene id={} warning=\"{}\"", loaded->id, w);
    }
    return loaded;
}

std::shared_ptr<const LoadedScene> SceneStore::Get(const std::string& id) const {
    std::lock_guard lock(mu_);
    auto it = scenes_.find(ResourceNumber("scene-", id));
    if (it == scenes_.end()) {
        throw rad::Error(ErrorCode::kNotFound, "no scene '" + id + "' on this server");
    }
    return it->second;
}

void SceneStore::Delete(const std::string& id) {
    std::shared_ptr<const LoadedScene> gone;
    {
        std::lock_guard lock(mu_);
        auto it = scenes_.find(ResourceNumber("scene-", id));
        if (it == scenes_.end()) {
            throw rad::Error(ErrorCode::kNotFound,
                             "no scene '" + id + "' on this server");
        }
        gone = std::move(it->second);
        scenes_.erase(it);
    }
    if (state_dir_) state_dir_->Remove(gone->id);
    spdlog::info("scene deleted id={} held_by_solves={}", id, gone->solves.load());
    gone.reset();  // the scene's memory, unless a solve still holds it
    TrimFreedMemory();
}

std::vector<std::shared_ptr<const LoadedScene>> SceneStore::List() const {
    std::lock_guard lock(mu_);
    std::vector<std::shared_ptr<const LoadedScene>> out;
    for (const auto& [number, scene] : scenes_) out.push_back(scene);
    return out;
}

void SceneStore::ReserveUpload(uint64_t bytes) {
    std::lock_guard lock(mu_);
    if (upload_bytes_ + bytes > limits_.max_upload_bytes_in_flight) {
        throw rad::Error(ErrorCode::kResourceExhausted,
                         "upload: uploads in progress hold " +
                             std::to_string(upload_bytes_) + " bytes; " +
                             std::to_string(bytes) +
                             " more would pass the server's limit of " +
                             std::to_string(limits_.max_upload_bytes_in_flight) +
                             " bytes (--max-upload-bytes); try again when one has ended");
    }
    upload_bytes_ += bytes;
}

void SceneStore::ReleaseUpload(uint64_t bytes) {
    std::lock_guard lock(mu_);
    upload_bytes_ -= std::min(bytes, upload_bytes_);
}

uint64_t SceneStore::upload_bytes_in_flight() const {
    std::lock_guard lock(mu_);
    return upload_bytes_;
}

}  // namespace rad::service
