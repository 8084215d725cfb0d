// File: solve_checkpoint.h
// A solve's checkpoint as a whole (README.md, "Checkpoints"): the solve's state
// (ProgressiveSolve::Save) with its fingerprint, a hash of the scene and the options
// that decide its paths (estimator, seed, policy, path budget...), each by name, so that
// resuming with other options is refused with a message naming what differs. What only
// decides when a solve stops early (a time budget, a target error) or how fast it runs
// (threads, lanes) is left out: a resumed solve may be given others. An adaptive solve's
// fingerprint also names the options of its elements, the target error among them (it
// ends the refinement), and its state holds the mesh (elements.h).
//
// The fingerprint hashes the whole scene: a front end computes it once per solve and
// hands it to every checkpoint it writes.
#pragma once

#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "engine/checkpoint.h"
#include "engine/progressive_solve.h"
#include "engine/ray_caster.h"
#include "engine/scene.h"
#include "engine/scene_analysis.h"
#include "engine/solve_options.h"

namespace rad {

// A solve's fingerprint: the scene's hash and the options that decide its paths, as
// (name, value) pairs in a fixed order.
using Fingerprint = std::vector<std::pair<std::string, std::string>>;
Fingerprint FingerprintOf(const Scene& scene, const SolveOptions& options);
void WriteFingerprint(CheckpointWriter& out, const Fingerprint& f);
Fingerprint ReadFingerprint(CheckpointReader& in);
// Throws kInvalidArgument naming every field that differs (saved and now), for `what`.
void CheckFingerprint(const Fingerprint& saved, const Fingerprint& now,
                      const std::string& what);

// The offline checkpoint (`radiosity solve --checkpoint FILE`): the fingerprint (the
// solve's FingerprintOf), the running seconds so far and the solve's state, sealed;
// written into `buffer`'s memory (AsyncFileWriter::TakeSpare).
std::string OfflineCheckpointBytes(const Fingerprint& fingerprint,
                                   const ProgressiveSolve& solve, double running_seconds,
                                   std::string buffer = {});
struct RestoredSolve {
    std::unique_ptr<ProgressiveSolve> solve;
    double running_seconds = 0;
};
// Restores a solve from an offline checkpoint's bytes, refusing one written for another
// scene or other options (a fingerprint other than `fingerprint`, FingerprintOf(scene,
// options), which the second form computes). `options` are the solve's as asked now
// (its stopping rule is the one in force from here on).
RestoredSolve RestoreOfflineCheckpoint(std::string_view file, const std::string& what,
                                       const Fingerprint& fingerprint, const Scene& scene,
                                       const RayCaster& caster, SceneAnalysis& analysis,
                                       const SolveOptions& options);
RestoredSolve RestoreOfflineCheckpoint(std::string_view file, const std::string& what,
                                       const Scene& scene, const RayCaster& caster,
                                       SceneAnalysis& analysis,
                                       const SolveOptions& options);

// The solve's state alone, sealed (kSolveState), and a solve restored from it; for front
// ends that keep the options and the fingerprint themselves (the service).
std::string SolveStateBytes(const ProgressiveSolve& solve);
std::unique_ptr<ProgressiveSolve> RestoreSolveState(
    std::string_view sealed, const std::string& what, const Scene& scene,
    const RayCaster& caster, SceneAnalysis& analysis, const SolveOptions& options);

}  // namespace rad
