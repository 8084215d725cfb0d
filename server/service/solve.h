// File: solve.h
// One progressive solve as a server-side resource: the engine's Solver driven batch by
// batch on a worker thread of its own (never a gRPC thread), in a tbb::task_arena sized
// to the solve's fair share of the server's threads. Between batches the worker applies
// the refinements clients asked for (policy, stopping rule, pause, cancel), checks the
// stopping rule and publishes a Snapshot through the solve's SnapshotHub.
//
// Determinism: the engine seeds each path by (seed, path index) and sums paths in index
// order whatever the batches (walk.h), so a solve that ends exactly at its path budget is
// bit-identical to an offline solve with the same seed, options and budget, however it
// was cut into batches, paused or resumed. A policy switch lands at a batch boundary the
// batch size (or policy_at_paths) fixes, never at an instant, for the same reason.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <stop_token>
#include <string>
#include <thread>
#include <vector>

#include "engine/region.h"
#include "engine/solver.h"
#include "engine/survival.h"
#include "engine/walk.h"
#include "service/prediction.h"
#include "service/scene_store.h"
#include "service/snapshot.h"

namespace rad::service {

// Splits the server's worker threads evenly between the solves that are running: each
// gets max(1, total / running), recomputed at every batch boundary.
class ThreadShares {
public:
    explicit ThreadShares(int total);
    int total() const { return total_; }
    void Enter();
    void Leave();
    // The share of one running solve, at most `cap` (0 = no cap of its own).
    int ShareFor(int cap) const;

private:
    const int total_;
    mutable std::mutex mu_;
    int running_ = 0;
};

// A change of the random walk a client asked for; what is empty keeps its value.
struct WalkRequest {
    std::optional<rad::Estimator> estimator;
    std::optional<rad::Starts> starts;
    std::optional<rad::Transition> transition;
    std::optional<rad::Region> region;  // an empty region: none (every patch starts)
};

// A survival policy a client asked for: evaluated at once, or (radiosity-driven) a spec
// the solve evaluates from its own running estimate at the boundary where it applies;
// or, with only a walk change, the policy in force carried into a new epoch.
struct PolicyRequest {
    std::optional<rad::SurvivalPolicy> policy;
    rad::PolicySpec deferred;  // when `policy` is empty and not `keep_policy`
    bool clamp = true;
    bool keep_policy = false;
    std::optional<WalkRequest> walk;
};

struct SolveSettings {
    rad::WalkOptions walk;
    uint64_t batch_paths = 0;  // 0 = automatic
    int threads = 0;           // cap; 0 = the fair share
    StoppingRule stopping;
    bool start_paused = false;
    std::string policy_text;  // the initial policy as requested, for status reports
    bool no_clamp = false;
    std::string region_text;  // SolveOptions.region as given; its patches are in `walk`
    std::vector<uint32_t> region_patches;  // for reports (any estimator)
    bool predict = false;                  // StartSolveRequest.predict
    size_t max_predict_patches = 0;        // the server's limits, for predictions
    size_t max_form_factor_bytes = 0;
};

// Automatic batches aim at this much running time, so that watchers see a few updates
// per second whatever the scene, and the per-batch work stays a small fraction.
inline constexpr double kAutoBatchSeconds = 0.2;

class Solve {
public:
    // `policy` has been validated on the scene; `warnings` are the scene's and the
    // policy's, shown to users. Throws rad::Error for options the scene cannot take.
    Solve(std::string id, std::shared_ptr<const LoadedScene> scene,
          SolveSettings settings, rad::SurvivalPolicy policy,
          std::vector<std::string> warnings, ThreadShares* shares);
    ~Solve();  // cancels and joins
    Solve(const Solve&) = delete;
    Solve& operator=(const Solve&) = delete;

    void Start();

    const std::string& id() const { return id_; }
    const LoadedScene& scene() const { return *scene_; }
    const std::shared_ptr<const LoadedScene>& scene_ptr() const { return scene_; }
    const SolveSettings& settings() const { return settings_; }
    SnapshotHub& hub() { return hub_; }

    // Refinements. Each throws rad::Error with kFailedPrecondition when the solve's state
    // does not allow it; they take effect at the next batch boundary.
    void Pause();
    void Resume();
    void Cancel(const std::string& reason);
    // At the first boundary with at least `at_paths` paths played (a batch is cut there);
    // unset = the next boundary. A newer change replaces one not yet applied. A policy
    // evaluated from the running estimate (radiosity-driven) is evaluated there; if that
    // fails, the solve keeps its policy and walk and says why in a warning event. The
    // walk change, if any, applies at the same boundary; the variance check (and the
    // prediction, if asked for) is redone for what is then in force.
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
    // A policy (and walk) change ready to apply: evaluated, and its variance checked.
    struct PreparedChange {
        rad::SurvivalPolicy policy;
        bool kept = false;  // the policy in force, carried into a new epoch
        std::optional<rad::WalkOptions> walk;
        std::string region_text;  // with `walk`: the region in force after it
        std::vector<uint32_t> region_patches;
        VarianceStatus variance;
    };

    void Run();
    void RunLoop();
    // The worker, without mu_: evaluates a request against the solve's state now.
    PreparedChange PrepareChange(PolicyRequest request) const;
    void ApplyChange(PreparedChange change);  // mu_ held
    // Starts the epoch's bookkeeping: observer baseline and prediction job (mu_ held).
    void BeginEpoch();
    void PredictLoop();  // the predictor thread
    // mu_ held: adds the event for a prediction that came in; whether there was one.
    bool TakePrediction();
    bool PredictionBusy() const;  // mu_ held
    // Applies what clients asked for since the last boundary; returns false once final.
    bool ApplyRequests(std::unique_lock<std::mutex>& lock);
    void AddEvent(EventKind kind, std::string description);  // mu_ held
    void PublishSnapshot(bool with_patches);                 // mu_ not held
    double RunningSeconds() const;                           // mu_ held
    void CheckActive(const char* what) const;                // mu_ held
    void Finish(SolveState state, std::string reason);       // mu_ held
    void EnterRunning();                                     // mu_ held
    void LeaveRunning();                                     // mu_ held

    const std::string id_;
    const std::shared_ptr<const LoadedScene> scene_;
    const SolveSettings settings_;
    ThreadShares* const shares_;
    std::unique_ptr<rad::Solver> solver_;  // the worker's; freed when the solve ends
    uint64_t min_paths_for_target_ = 0;
    SnapshotHub hub_;

    mutable std::mutex mu_;
    std::condition_variable wake_;
    SolveState state_ = SolveState::kRunning;
    bool pause_wanted_ = false;
    bool resume_wanted_ = false;
    bool cancel_wanted_ = false;
    std::string cancel_reason_;
    std::optional<PolicyRequest> pending_policy_;
    uint64_t pending_policy_at_ = 0;  // paths played before it applies
    bool PolicyDue() const;           // mu_ held
    StoppingRule stopping_;  // as clients last set it; the worker reads it at boundaries
    bool stopping_changed_ = false;
    std::stop_source batch_stop_;
    std::vector<SolveEvent> events_;
    std::shared_ptr<const std::vector<SolveEvent>> events_view_;
    std::vector<std::string> warnings_;
    std::string stop_reason_;
    uint64_t sequence_ = 0;
    double elapsed_before_ = 0;  // running seconds before the current running stretch
    std::optional<std::chrono::steady_clock::time_point> running_since_;
    bool entered_shares_ = false;
    int threads_ = 0;
    uint64_t batch_index_ = 0;    // the worker's
    double latest_rse_ = 0;       // the worker's: of the latest snapshot
    double publish_seconds_ = 0;  // the worker's: time the latest snapshot took

    // The worker's (and the constructor's): the policy in force's variance check, and
    // what earlier epochs leave in the pooled estimate.
    VarianceStatus variance_;
    std::string
        inherited_warning_;  // non-empty: an earlier unreliable epoch played paths
    uint64_t epoch_start_paths_ = 0;
    std::string region_text_;  // the region in force
    std::vector<uint32_t> region_patches_;
    EpochObserver observer_;  // with settings_.predict

    // Predictions (settings_.predict): jobs from the worker to the predictor thread,
    // reports back; all under mu_.
    std::optional<PredictionJob> prediction_job_;
    bool prediction_running_ = false;
    bool prediction_arrived_ = false;  // a report the worker has not announced yet
    PredictionReport prediction_;      // for the current epoch
    bool predictor_quit_ = false;
    std::condition_variable predictor_wake_;
    std::stop_source predictor_stop_;

    std::thread worker_;
    std::thread predictor_;
};

}  // namespace rad::service
