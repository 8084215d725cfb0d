#include "service/state_dir.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <system_error>

#include "engine/checkpoint.h"
#include "engine/error.h"

namespace rad::service {
namespace {

namespace fs = std::filesystem;

// "scene-12" -> 12; 0 for a name that is not PREFIX and a number.
uint64_t NumberOf(const std::string& name, const std::string& prefix) {
    if (name.rfind(prefix, 0) != 0 || name.size() == prefix.size() ||
        name.size() > prefix.size() + 18) {
        return 0;
    }
    uint64_t n = 0;
    for (size_t i = prefix.size(); i < name.size(); ++i) {
        if (name[i] < '0' || name[i] > '9') return 0;
        n = n * 10 + uint64_t(name[i] - '0');
    }
    return n;
}

// The ids of the files DIR/SUB/PREFIXN.EXT, by number.
std::vector<std::pair<uint64_t, std::string>> Listed(const std::string& dir,
                                                     const std::string& prefix,
                                                     const std::string& ext) {
    std::vector<std::pair<uint64_t, std::string>> out;
    for (const fs::directory_entry& e : fs::directory_iterator(dir)) {
        if (!e.is_regular_file() || e.path().extension() != ext) continue;
        const std::string id = e.path().stem().string();
        if (const uint64_t n = NumberOf(id, prefix)) out.emplace_back(n, id);
    }
    std::sort(out.begin(), out.end());
    return out;
}

}  // namespace

StateDir::StateDir(std::string dir) : dir_(std::move(dir)) {
    std::error_code error;
    for (const char* sub : {"", "/scenes", "/solves"}) {
        fs::create_directories(dir_ + sub, error);
        if (error || !fs::is_directory(dir_ + sub)) {
            throw Error(ErrorCode::kInvalidArgument,
                        "--state-dir: cannot make " + dir_ + sub + ": " +
                            (error ? error.message() : "it is not a directory"));
        }
    }
}

std::string StateDir::PathOf(const std::string& id) const {
    if (NumberOf(id, "scene-")) return dir_ + "/scenes/" + id + ".scene";
    return dir_ + "/solves/" + id + ".solve";
}

void WriteSceneSource(CheckpointWriter& out, const SceneSource& s) {
    out.Str(s.builtin);
    out.Str(s.obj_file);
    out.U64(s.files.size());
    for (const auto& [name, bytes] : s.files) {
        out.Str(name);
        out.Str(bytes);
    }
    out.F64(s.max_edge);
}

SceneSource ReadSceneSource(CheckpointReader& in) {
    SceneSource s;
    s.builtin = in.Str();
    s.obj_file = in.Str();
    const uint64_t files = in.U64();
    if (files > in.left() / 16) in.Fail("it lists " + std::to_string(files) + " files");
    for (uint64_t k = 0; k < files; ++k) {
        std::string name = in.Str();
        s.files[name] = in.Str();
    }
    s.max_edge = in.F64();
    return s;
}

void StateDir::SaveScene(const std::string& id, const SceneSource& s) {
    CheckpointWriter out;
    out.Str(id);
    WriteSceneSource(out, s);
    writer_.Submit(PathOf(id),
                   SealCheckpoint(CheckpointKind::kServiceScene, out.bytes()));
}

void StateDir::SaveSolve(const SolveRecord& r) {
    // Sealed in place, in memory of the record's size: the core's state, which dominates
    // it, is copied once.
    CheckpointWriter out = CheckpointWriter::ForSealing();
    out.Reserve(r.core.size() + r.request.size() + r.stop_reason.size() + 256);
    out.Str(r.id);
    out.Str(r.scene_id);
    out.Str(r.request);
    out.U8(uint8_t(r.state));
    out.Str(r.stop_reason);
    out.F64(r.running_seconds);
    out.U64(r.stopping.max_paths);
    out.F64(r.stopping.max_seconds);
    out.F64(r.stopping.target_relative_error);
    out.Str(r.core);
    writer_.Submit(PathOf(r.id),
                   SealInPlace(CheckpointKind::kServiceSolve, std::move(out)));
}

void StateDir::Remove(const std::string& id) { writer_.Remove(PathOf(id)); }

void StateDir::Quarantine(const std::string& id, const std::string& why) {
    const std::string path = PathOf(id);
    spdlog::error("state dir: {} not restored: {} (the file is kept as {}.corrupt)", path,
                  why, path);
    std::error_code ignored;
    fs::rename(path, path + ".corrupt", ignored);
}

std::vector<std::pair<std::string, SceneSource>> StateDir::LoadScenes(uint64_t* highest) {
    std::vector<std::pair<std::string, SceneSource>> out;
    for (const auto& [number, id] : Listed(dir_ + "/scenes", "scene-", ".scene")) {
        *highest = std::max(*highest, number);
        const std::string path = PathOf(id);
        try {
            const std::string file = ReadWholeFile(path);
            CheckpointReader in(OpenCheckpoint(file, CheckpointKind::kServiceScene, path),
                                path);
            if (in.Str() != id) in.Fail("it holds another scene's id");
            SceneSource s = ReadSceneSource(in);
            in.ExpectEnd();
            out.emplace_back(id, std::move(s));
        } catch (const std::exception& e) {
            Quarantine(id, e.what());
        }
    }
    return out;
}

std::vector<SolveRecord> StateDir::LoadSolves(uint64_t* highest) {
    std::vector<SolveRecord> out;
    for (const auto& [number, id] : Listed(dir_ + "/solves", "solve-", ".solve")) {
        *highest = std::max(*highest, number);
        const std::string path = PathOf(id);
        try {
            const std::string file = ReadWholeFile(path);
            CheckpointReader in(OpenCheckpoint(file, CheckpointKind::kServiceSolve, path),
                                path);
            SolveRecord r;
            r.id = in.Str();
            if (r.id != id) in.Fail("it holds another solve's id");
            r.scene_id = in.Str();
            r.request = in.Str();
            const uint8_t state = in.U8();
            if (state > uint8_t(SolveState::kFailed)) {
                in.Fail("its state holds " + std::to_string(state));
            }
            r.state = SolveState(state);
            r.stop_reason = in.Str();
            r.running_seconds = in.F64();
            r.stopping.max_paths = in.U64();
            r.stopping.max_seconds = in.F64();
            r.stopping.target_relative_error = in.F64();
            r.core = in.Str();
            in.ExpectEnd();
            out.push_back(std::move(r));
        } catch (const std::exception& e) {
            Quarantine(id, e.what());
        }
    }
    return out;
}

}  // namespace rad::service
