// File: cluster_link.h
// The service over the ranks of an MPI job (README.md, "The service under mpirun"): rank
// 0 serves the API and runs every solve as it does alone; each other rank holds a
// replica of every running solve's core, made from the same scene and the same state,
// and plays a share of each of its batches (engine/walk.h, PathShare), so that after a
// batch every rank holds the one-process sums and rank 0 streams them. Rank 0 hands its
// replicas, in order, whatever changes its core between batches (a scheduled change, a
// stopping rule, the batch itself): so policy changes, pauses and cancels reach every
// rank at the same boundary, and a solve's epochs and bytes are those of one process.
// The cluster plays one batch at a time, so the solves take turns at it batch by batch.
//
// No MPI here: the link is made by server/cluster/service_cluster.h, which the server
// links when built with RADIOSITY_MPI, and the service sees only these interfaces.
#pragma once

#include <memory>
#include <mutex>
#include <string>

#include "engine/progressive_solve.h"
#include "engine/solve_options.h"
#include "engine/walk.h"
#include "service/state_dir.h"

namespace rad::service {

// One solve's replicas, as rank 0's solve drives them. Destroying it drops them.
class ClusterSolve {
  public:
    virtual ~ClusterSolve() = default;
    // What rank 0's core plays its batches with (ProgressiveSolve::SetShare).
    virtual PathShare* share() = 0;
    // Hand the replicas what rank 0's core is given, before it is given it.
    virtual void ScheduleChange(const rad::SolveChange& change) = 0;
    virtual void SetStopping(const StoppingRule& stopping) = 0;
    // The cluster for one batch: waits for any other solve's batch to end, then tells
    // the replicas to play the next (rank 0's core was `running_seconds` into its run).
    // The caller plays its own share (the core's RunBatch, never stopped: a batch played
    // by several processes is played whole) while it holds the lock.
    [[nodiscard]] virtual std::unique_lock<std::mutex> BeginBatch(
        double running_seconds) = 0;
};

class ClusterLink {
  public:
    virtual ~ClusterLink() = default;
    virtual int ranks() const = 0;
    // The scene store's (SceneStore::ReplicateOn): every rank makes each scene from its
    // source, as a state directory would, and drops it when rank 0 frees it (the scene
    // deleted and no solve left on it, so that a solve started just before a deletion
    // still finds it everywhere). SceneFreed never waits, and may be called on any
    // thread but one holding a batch (BeginBatch).
    virtual void SceneAdded(const std::string& id, const SceneSource& source) = 0;
    virtual void SceneFreed(const std::string& id) noexcept = 0;
    // Replicas of a solve on `scene_id`, started with `request` (a StartSolveRequest,
    // serialized), from its core's state now (rad::SolveStateBytes) under `stopping`.
    virtual std::unique_ptr<ClusterSolve> Replicate(const std::string& solve_id,
                                                    const std::string& scene_id,
                                                    const std::string& request,
                                                    const std::string& core_state,
                                                    const StoppingRule& stopping) = 0;
    // Ends the job: for a failure on rank 0 in the middle of a batch, which the other
    // ranks would wait for forever.
    [[noreturn]] virtual void Abort(const std::string& why) = 0;
};

}  // namespace rad::service
