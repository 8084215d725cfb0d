// File: state_dir.h
// radiosity-server --state-dir DIR (README.md, "Checkpoints"): the server's scenes and
// solves kept on disk, so that after a crash (kill -9 included) and a restart on the same
// directory the server lists the same scenes and solves, running solves go on from their
// last checkpoint, paused ones stay paused and finished ones keep their results.
//
//   DIR/scenes/scene-N.scene   how scene-N was made: a built-in spec, or the uploaded
//                              OBJ and MTL files' bytes; and its max_edge
//   DIR/solves/solve-N.solve   solve-N's StartSolveRequest, its state (running, paused,
//                              final; stop reason, running time, stopping rule in force)
//                              and its core's state (ProgressiveSolve::Save)
//
// Every file is a sealed checkpoint (engine/checkpoint.h: magic, version, length,
// checksum) written atomically, so a kill -9 leaves each file whole, old or new. A
// solve's file is written by its worker at batch boundaries every
// kSolveCheckpointSeconds (longer for a state that is slow to write, see
// kSolveCheckpointCostFactor), when it pauses and when it ends, so a killed solve loses
// at most those seconds of paths, and a solve resumed from its file ends with the same sums,
// bit for bit, as one that never stopped. A file that cannot be read (truncated, corrupt,
// of a scene that is gone) is logged as an error naming it and what is wrong, renamed to
// NAME.corrupt so that it is not read again, and skipped; the rest load.
//
// Adaptive solves are kept like the others: their core's state holds the mesh
// (engine/elements.h), and restoring one builds its scene's grouped version as their
// first start did. Not kept: a solve's events before the restart, and a solve whose scene
// was deleted (the scene's file goes with DeleteScene).
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "engine/checkpoint.h"
#include "engine/solve_options.h"
#include "service/snapshot.h"

namespace rad::service {

// A solve's file is written at most this often while it runs (and at its pauses and end).
inline constexpr double kSolveCheckpointSeconds = 2;
// ...and never sooner than this many times what the last one cost the solve's worker,
// so that a large state (an adaptive mesh of many thousands of elements, say) keeps
// checkpoints under 1% of the solve's time, at the price of longer gaps.
inline constexpr double kSolveCheckpointCostFactor = 100;

// How a scene was made, enough to make it again.
struct SceneSource {
    std::string builtin;   // a built-in spec (builtin:...), or empty for an upload
    std::string obj_file;  // an upload's OBJ name, and every uploaded file by name
    std::map<std::string, std::string> files;
    double max_edge = 0;
};

// A source in the bytes a scene's file holds it in (after the scene's id), also what the
// service's MPI ranks are sent (cluster_link.h); ReadSceneSource throws what
// CheckpointReader throws for bytes that are not one.
void WriteSceneSource(CheckpointWriter& out, const SceneSource& source);
SceneSource ReadSceneSource(CheckpointReader& in);

// What a solve's file holds.
struct SolveRecord {
    std::string id, scene_id;
    std::string request;  // the StartSolveRequest it was started with, serialized
    SolveState state = SolveState::kRunning;
    std::string stop_reason;
    double running_seconds = 0;
    StoppingRule stopping;  // as clients last set it
    std::string core;       // rad::SolveStateBytes of its ProgressiveSolve
};

class StateDir {
  public:
    // Creates DIR, DIR/scenes and DIR/solves as needed; throws rad::Error naming what
    // cannot be made.
    explicit StateDir(std::string dir);
    const std::string& dir() const { return dir_; }

    // Written on a thread of the directory's own (AsyncFileWriter), so that a solve does
    // not wait for the disk. Throw rad::Error (kInternal) naming the file and the
    // system's reason for an earlier write that failed.
    void SaveScene(const std::string& id, const SceneSource& source);
    void SaveSolve(const SolveRecord& record);
    // Removes scene-N's or solve-N's file, if any.
    void Remove(const std::string& id);
    // Renames a file that could not be used to NAME.corrupt, logging why.
    void Quarantine(const std::string& id, const std::string& why);

    // What the directory holds, in number order. Files that cannot be read are
    // quarantined (above) and left out. `highest`: the largest number of a file found,
    // read or not, so that its id is never given again.
    std::vector<std::pair<std::string, SceneSource>> LoadScenes(uint64_t* highest);
    std::vector<SolveRecord> LoadSolves(uint64_t* highest);

    // Set as the server begins to shut down: the solves its shutdown cancels are then
    // saved as they were (running or paused), to go on at the next start.
    void Close() { closing_ = true; }
    bool closing() const { return closing_; }

  private:
    std::string PathOf(const std::string& id) const;

    const std::string dir_;
    std::atomic<bool> closing_{false};
    AsyncFileWriter writer_;  // last: its destructor writes what still waits
};

}  // namespace rad::service
