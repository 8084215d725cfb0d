// File: solver.h
// A progressive solve: one scene, one estimator, batches of paths played one after the
// other into one accumulator, with a survival policy that may change between batches. The
// offline command runs it to a path budget; the service runs it batch by batch, streaming
// estimates and applying refinements at batch boundaries.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <stop_token>
#include <vector>

#include "engine/accumulator.h"
#include "engine/elements.h"
#include "engine/patch_result.h"
#include "engine/ray_caster.h"
#include "engine/scene.h"
#include "engine/survival.h"
#include "engine/walk.h"

namespace rad {

class CheckpointReader;
class CheckpointWriter;

class Solver {
  public:
    // With `adaptive` enabled, shooting paths score on adaptive elements (elements.h)
    // and the accumulator holds the elements' slots; the results per patch are then the
    // area-weighted means of their elements.
    Solver(const Scene& scene, const RayCaster& caster, const WalkOptions& options,
           SurvivalPolicy policy, const AdaptiveOptions& adaptive = {});

    // Plays the next `paths` paths (path indices continue from the previous batch).
    // Returns the number played, fewer only if `stop` was requested. With `share`, the
    // batch is played by several processes together (walk.h, PathShare).
    uint64_t RunBatch(uint64_t paths, std::stop_token stop = {},
                      const std::function<void(uint64_t)>& on_chunk = {},
                      PathShare* share = nullptr);

    // Replaces the survival policy from the next batch on. Samples already taken are
    // kept: every policy's paths are unbiased for the same b, so they pool
    // (accumulator.h).
    void SetPolicy(SurvivalPolicy policy);
    // Replaces the estimator (or its starts, region, transition) from the next batch on;
    // the samples pool as above. Path indices go on from where they were (from the next
    // block, when the change is between quasi-random and independent paths).
    void SetWalkOptions(const WalkOptions& options);
    const SurvivalPolicy& policy() const { return policy_; }
    int policy_epoch() const { return epoch_; }

    const Scene& scene() const { return scene_; }
    const Walker& walker() const { return *walker_; }
    // The adaptive elements, or null.
    const ElementMesh* elements() const { return elements_.get(); }
    // A refinement pass of the elements at the paths played (which must end a block);
    // returns the splits made.
    size_t Refine();
    const Accumulator& accumulator() const { return acc_; }
    // For a partitioned share's gathers (walk.h, PathShare): its state is set from the
    // other processes'.
    Accumulator& accumulator() { return acc_; }
    const WalkStats& stats() const { return stats_; }
    uint64_t paths_done() const { return paths_done_; }

    // Checkpoints (checkpoint.h): the walk and policy in force, the epoch, the path
    // counts, the statistics, the adaptive elements (their options and mesh) if any, and
    // the accumulator. Restore builds the solver that Save saw, on the same scene;
    // `adaptive` says whether it had elements (the solve's options say).
    void Save(CheckpointWriter& out) const;
    static std::unique_ptr<Solver> Restore(const Scene& scene, const RayCaster& caster,
                                           CheckpointReader& in, bool adaptive = false);

    PatchResult Result(size_t patch) const;
    // The running estimate of b = B - E (zero where a patch has no samples yet).
    std::vector<RgbD> ReflectedEstimate() const;
    std::vector<PatchResult> Results() const;

  private:
    const Scene& scene_;
    const RayCaster& caster_;
    std::unique_ptr<ElementMesh> elements_;
    std::unique_ptr<Walker> walker_;
    SurvivalPolicy policy_;
    Accumulator acc_;
    WalkStats stats_;
    uint64_t paths_done_ = 0;
    // The next path's index: paths_done_, or further on after a change between
    // quasi-random and independent paths, which start a block of their own.
    uint64_t next_path_ = 0;
    int epoch_ = 0;
};

}  // namespace rad
