// File: solve.h
// One progressive solve as a server-side resource: the engine's ProgressiveSolve (which
// owns policies, epochs, batch sizing, stopping rules and the variance verdicts) driven
// batch by batch on a worker thread of its own (never a gRPC thread), in a
// tbb::task_arena sized to the solve's fair share of the server's threads. What is left
// here is serving: the state machine (running, paused, final), handing clients' requests
// to the core at batch boundaries, events, predictions and publishing a Snapshot through
// the solve's SnapshotHub.
//
// An adaptive solve (SolveSettings::adaptive) runs on its scene's grouped version
// (LoadedScene::Grouped) with that version's caster and analysis: everything per patch
// (policies, regions, per-patch values) is then of the grouped scene, and its snapshots
// carry the mesh (snapshot.h, MeshView).
//
// Determinism: the engine seeds each path by (seed, path index) and sums paths in index
// order whatever the batches (walk.h), so a solve that ends exactly at its path budget is
// bit-identical to an offline solve with the same seed, options and budget, however it
// was cut into batches, paused or resumed. A policy switch lands at a batch boundary the
// batch size (or policy_at_paths) fixes, never at an instant, for the same reason.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <list>
#include <memory>
#include <mutex>
#include <optional>
#include <stop_token>
#include <string>
#include <thread>
#include <vector>

#include "engine/progressive_solve.h"
#include "engine/region.h"
#include "engine/survival.h"
#include "engine/walk.h"
#include "service/prediction.h"
#include "service/scene_store.h"
#include "service/snapshot.h"

namespace rad::service {

// The server's worker threads (--threads), lent to solves batch by batch. A running
// solve takes its share, max(1, total / running) capped by what is free, before each
// batch and gives it back after; when none is free it queues (first come, first served),
// so that however many solves run, their walks never use more than `total` threads
// together, and solves beyond the threads take turns at batch boundaries.
//
// `whole`: every batch takes all the threads (under mpirun, where the cluster plays one
// batch at a time, cluster_link.h); the solves then take turns batch by batch.
class ThreadShares {
  public:
    explicit ThreadShares(int total, bool whole = false);
    int total() const { return total_; }
    void Enter();
    void Leave();
    // The share of one running solve, at most `cap` (0 = no cap of its own).
    int ShareFor(int cap) const;
    // Waits for a free thread and takes up to the share (at most `cap`, 0 = none of its
    // own); returns how many, or 0 if `stop` was requested while it waited.
    int Acquire(int cap, std::stop_token stop);
    void Release(int threads);
    // The most threads lent at once so far (for tests).
    int peak_in_use() const;

  private:
    int ShareLocked(int cap) const;  // ShareFor, mu_ held
    const int total_;
    const bool whole_;
    mutable std::mutex mu_;
    std::condition_variable_any freed_;
    int running_ = 0;
    int in_use_ = 0, peak_ = 0;
    uint64_t next_ticket_ = 0;
    std::list<uint64_t> queue_;  // tickets of the solves waiting, oldest first
};

// A change of the random walk a client asked for; what is empty keeps its value.
struct WalkRequest {
    std::optional<rad::Estimator> estimator;
    std::optional<rad::Starts> starts;
    std::optional<rad::Transition> transition;
    std::optional<rad::Region> region;   // an empty region: none (every patch starts)
    std::optional<bool> light_sampling;  // gathering only
};

// A survival policy a client asked for, validated (ProgressiveSolve::ValidatePolicy) and
// evaluated by the solve at the boundary where it applies; or, with only a walk change,
// the policy in force carried into a new epoch.
struct PolicyRequest {
    std::optional<rad::PolicySpec> spec;  // empty: keep the policy in force
    bool clamp = true;
    std::optional<WalkRequest> walk;
};

struct SolveSettings {
    rad::WalkOptions walk;
    rad::PolicySpec policy;    // validated; its text is the policy as requested
    uint64_t batch_paths = 0;  // 0 = automatic
    int threads = 0;           // cap; 0 = the fair share
    StoppingRule stopping;
    bool start_paused = false;
    bool no_clamp = false;
    std::string region_text;  // SolveOptions.region, validated (the core parses it)
    bool predict = false;     // StartSolveRequest.predict
    size_t max_predict_patches = 0;  // the server's limits, for predictions
    rad::AdaptiveOptions adaptive;   // validated, max_elements resolved
};

class ClusterLink;
class ClusterSolve;
class StateDir;

// The core's options for a solve with these settings (threads for its side computations
// left 0: all).
rad::SolveOptions CoreOptionsFor(const SolveSettings& settings);

// A solve as its file in the state directory left it (state_dir.h).
struct SolveRestore {
    std::string core;  // rad::SolveStateBytes
    SolveState state = SolveState::kRunning;
    std::string stop_reason;
    double running_seconds = 0;
    StoppingRule stopping;
};

class Solve {
  public:
    // `warnings` are the scene's, shown to users. Throws rad::Error for options the
    // scene cannot take. With `restore`, the solve goes on from a state directory's
    // record (its core restored, bit for bit; a final one only serves its results).
    Solve(std::string id, std::shared_ptr<const LoadedScene> scene,
          SolveSettings settings, std::vector<std::string> warnings, ThreadShares* shares,
          const SolveRestore* restore = nullptr);
    ~Solve();  // cancels and joins
    Solve(const Solve&) = delete;
    Solve& operator=(const Solve&) = delete;

    void Start();
    // Keeps the solve in a state directory (state_dir.h): its worker writes its record
    // there at batch boundaries every kSolveCheckpointSeconds, when it pauses and when it
    // ends. `request`: the StartSolveRequest, serialized. Before Start.
    void KeepIn(std::shared_ptr<StateDir> dir, std::string request);
    // Removes its record (DeleteSolve, or forgotten as one of too many finished); no
    // record is written after.
    void Forget();
    // Under mpirun (cluster_link.h): the solve's batches are played by every rank, from
    // replicas its worker makes when it starts. `request`: the StartSolveRequest,
    // serialized. Before Start.
    void ReplicateOn(ClusterLink* link, std::string request);

    const std::string& id() const { return id_; }
    const LoadedScene& scene() const { return *scene_; }
    const SolveSettings& settings() const { return settings_; }
    SnapshotHub& hub() { return hub_; }
    // Whether it refines adaptive elements; it then runs on grouped().
    bool adaptive() const { return grouped_ != nullptr; }
    const GroupedScene* grouped() const { return grouped_.get(); }
    // The scene the solve runs on, and its caster: the loaded scene's, or for an
    // adaptive solve the grouped version's. Requests naming patches are of this scene.
    const rad::Scene& solve_scene() const {
        return grouped_ ? grouped_->grouping.scene : scene_->scene;
    }
    const rad::RayCaster& solve_caster() const {
        return grouped_ ? *grouped_->caster : *scene_->caster;
    }

    // Refinements. Each throws rad::Error with kFailedPrecondition when the solve's state
    // does not allow it; they take effect at the next batch boundary.
    void Pause();
    void Resume();
    void Cancel(const std::string& reason);
    // At the first boundary with at least `at_paths` paths played (a batch is cut there);
    // unset = the next boundary. A newer change replaces one not yet applied. The policy
    // is evaluated there (radiosity-driven from the running estimate); if that fails,
    // the solve keeps its policy and walk and says why in a warning event. The walk
    // change, if any, applies at the same boundary; the variance verdict (and the
    // prediction, if asked for) follows for what is then in force.
    void ChangePolicy(PolicyRequest policy, std::optional<uint64_t> at_paths = {});
    void ChangeStopping(std::optional<uint64_t> max_paths,
                        std::optional<double> max_seconds,
                        std::optional<double> target_relative_error);

    struct Status {
        SolveState state;
        StoppingRule stopping;
        std::shared_ptr<const Snapshot> latest;
        std::vector<std::string> warnings;
    };
    Status GetStatus() const;
    bool IsFinal() const;
    // Waits for the worker to end (after a final state).
    void Join();

  private:
    void Run();
    void RunLoop();
    // mu_ held: turns the core's notices into events, warnings and epochs; whether there
    // were any.
    bool HandleNotices();
    // Starts the epoch's bookkeeping: observer baseline and prediction job (mu_ held).
    void BeginEpoch();
    void PredictLoop();  // the predictor thread
    // mu_ held: adds the event for a prediction that came in; whether there was one.
    bool TakePrediction();
    bool PredictionBusy() const;  // mu_ held
    // Applies what clients asked for since the last boundary; returns false once final.
    bool ApplyRequests(std::unique_lock<std::mutex>& lock);
    void AddEvent(EventKind kind, std::string description);  // mu_ held
    void AddEvent(EventKind kind, std::string description, uint64_t paths,
                  uint32_t epoch);                      // mu_ held
    void PublishSnapshot(bool with_patches);            // mu_ not held
    void UpdateMeshView();                              // the worker's
    double RunningSeconds() const;                      // mu_ held
    void CheckActive(const char* what) const;           // mu_ held
    void Finish(SolveState state, std::string reason);  // mu_ held
    void EnterRunning();                                // mu_ held
    void LeaveRunning();                                // mu_ held
    // The worker's: writes the record when `force` or kSolveCheckpointSeconds have
    // passed since the last one (mu_ not held).
    void Checkpoint(bool force);

    const std::string id_;
    const std::shared_ptr<const LoadedScene> scene_;
    const SolveSettings settings_;
    const std::shared_ptr<const GroupedScene> grouped_;  // adaptive solves only
    ThreadShares* const shares_;
    // The worker's (and the constructor's); freed when the solve ends.
    std::unique_ptr<rad::ProgressiveSolve> core_;
    SnapshotHub hub_;

    mutable std::mutex mu_;
    std::condition_variable wake_;
    SolveState state_ = SolveState::kRunning;
    bool pause_wanted_ = false;
    bool resume_wanted_ = false;
    bool cancel_wanted_ = false;
    std::string cancel_reason_;
    // A change not yet handed to the core (it applies it at its path count).
    std::optional<rad::SolveChange> pending_change_;
    StoppingRule stopping_;  // as clients last set it; the worker reads it at boundaries
    bool stopping_changed_ = false;
    std::stop_source batch_stop_;
    std::stop_source change_stop_;  // a change's evaluation in the core (cancel stops it)
    std::vector<SolveEvent> events_;
    std::shared_ptr<const std::vector<SolveEvent>> events_view_;
    std::vector<std::string> warnings_;
    std::string stop_reason_;
    uint64_t sequence_ = 0;
    double elapsed_before_ = 0;  // running seconds before the current running stretch
    std::optional<std::chrono::steady_clock::time_point> running_since_;
    int threads_ = 0;
    uint64_t batch_index_ = 0;    // the worker's
    double publish_seconds_ = 0;  // the worker's: time the latest snapshot took
    EpochObserver observer_;      // with settings_.predict
    // The worker's: the mesh as last published, and the refinement passes it had.
    std::shared_ptr<const MeshView> mesh_view_;
    size_t mesh_passes_ = 0;

    // Predictions (settings_.predict): jobs from the worker to the predictor thread,
    // reports back; all under mu_.
    std::optional<PredictionJob> prediction_job_;
    bool prediction_running_ = false;
    bool prediction_arrived_ = false;  // a report the worker has not announced yet
    PredictionReport prediction_;      // for the current epoch
    bool predictor_quit_ = false;
    std::condition_variable predictor_wake_;
    std::stop_source predictor_stop_;

    // The state directory, if any (KeepIn); checkpoint_mu_ orders a record's write
    // against Forget.
    std::shared_ptr<StateDir> state_dir_;
    std::string request_;  // for the state directory and the replicas
    // Under mpirun: the link, and the worker's replicas while it runs.
    ClusterLink* cluster_link_ = nullptr;
    std::unique_ptr<ClusterSolve> cluster_;
    std::mutex checkpoint_mu_;
    bool forgotten_ = false;
    std::chrono::steady_clock::time_point last_checkpoint_;
    // Seconds from one checkpoint to the next (state_dir.h's rule), once one was made.
    double checkpoint_gap_ = 0;
    SolveState cancelled_from_ = SolveState::kRunning;  // the state a cancel ended
    bool restored_final_ = false;  // restored after it ended: serves its results only

    std::thread worker_;
    std::thread predictor_;
};

}  // namespace rad::service
