// File: progressive_solve.h
// The one progressive solve every front end drives: the offline `radiosity solve`, the
// analysis commands and the service's solve resource all hold a ProgressiveSolve and call
// RunBatch until StopReason says why to stop. It owns everything a solve does between
// batches:
//   - the survival policy: built from its spec, from what it needs computed first (the
//     scene's sparse F for importance-driven survival, a result file or the running
//     estimate for radiosity-driven survival); a radiosity-driven policy without a file
//     starts with a pilot (shooting, alpha = R) whose estimate it then follows;
//   - policy epochs: changes of policy and walk scheduled for a path count and applied at
//     the batch boundary there, so a run with changes is as reproducible as one without;
//   - the variance verdict of each epoch's policy (CheckVariance), computed beside the
//     walks, off the solve's thread, and reused per scene x policy (SceneAnalysis);
//   - batch sizing, the stopping rules (paths, running time, target error) and the ETA;
//   - the reported error (RelativeError) and a plain SolveProgress.
// What remains to a front end is presentation and, in the service, the state machine
// (pause, resume, cancel), thread shares and watchers.
//
// A ProgressiveSolve belongs to one thread (the one calling RunBatch); it is not
// thread-safe. The same seed, options and path budget give the same sums, bit for bit,
// for any thread count and any batch sizes (walk.h).
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <future>
#include <memory>
#include <optional>
#include <span>
#include <stop_token>
#include <string>
#include <utility>
#include <vector>

#include "engine/ray_caster.h"
#include "engine/scene.h"
#include "engine/scene_analysis.h"
#include "engine/solve_options.h"
#include "engine/solver.h"
#include "engine/survival.h"
#include "engine/walk.h"

namespace rad {

class CheckpointReader;
class CheckpointWriter;

// A change of the walk; what is empty keeps its value.
struct WalkChange {
    std::optional<Estimator> estimator;
    std::optional<Starts> starts;
    std::optional<Transition> transition;
    std::optional<std::string> region;  // "" = none (every patch starts)
    // Gathering's light sampling; a change to shooting turns it off whatever this says.
    std::optional<bool> light_sampling;
};

// A change of policy and/or walk. Without `policy` the policy in force goes on into a new
// epoch (with the walk change, if any). A radiosity-driven spec without a file is
// evaluated from the running estimate at the boundary where the change applies.
struct SolveChange {
    std::optional<PolicySpec> policy;
    bool clamp = true;
    std::optional<WalkChange> walk;
    // The change applies at the first boundary with at least this many paths played (a
    // batch is cut there); 0 = the next boundary.
    uint64_t at_paths = 0;
};

// A change in the bytes a checkpoint keeps a scheduled one in, for a front end that
// hands changes on to other processes (the service's MPI ranks); ReadSolveChange throws
// what CheckpointReader throws for bytes that are not one.
void WriteSolveChange(CheckpointWriter& out, const SolveChange& change);
SolveChange ReadSolveChange(CheckpointReader& in);

// What happened at a boundary, in order, for a front end to show or log.
struct SolveNotice {
    enum class Kind {
        kNote,           // e.g. the pilot's end, the clamp raising alphas
        kWarning,        // a user must see it before trusting the run
        kPolicyChanged,  // a new epoch began (every change, a walk change too)
        kWalkChanged,
        kVerdict,  // the variance verdict of an epoch came in
    };
    Kind kind = Kind::kNote;
    std::string text;
    uint64_t paths = 0;  // paths played when it happened
    uint32_t epoch = 0;  // the policy epoch it concerns
};

// Automatic batches aim at this much running time, so that watchers see a few updates per
// second whatever the scene, and the per-batch work stays a small fraction.
inline constexpr double kAutoBatchSeconds = 0.2;
// ... or at this many times a batch's fixed work (a front end's, SetBatchOverhead, and
// the solve's own, own_batch_overhead), whichever is longer, so that it stays under 1/20
// of the time.
inline constexpr double kAutoBatchOverheads = 20;
// The first automatic batch: small, so that the first update comes quickly and the
// throughput it measures sizes the next one.
inline constexpr uint64_t kFirstAutoBatch = 4 * kChunkPaths;
inline constexpr uint64_t kMaxAutoBatch = uint64_t(1) << 24;
// The automatic batch after one of `last` paths that played `played` in `seconds`: sized
// for the longer of kAutoBatchSeconds and kAutoBatchOverheads times `overhead_seconds`
// (the batch's fixed work) at that rate, at most 8 times `last`, in whole chunks, within
// [kChunkPaths, kMaxAutoBatch].
uint64_t NextAutoBatch(uint64_t last, uint64_t played, double seconds,
                       double overhead_seconds);
// Shooting paths before a target error may end a solve: an error estimated from a handful
// of paths is itself too noisy to trust.
inline constexpr uint64_t kMinShootingPathsForTarget = 512;
// With a target error, a batch ends near where 1/sqrt(paths) puts it: at the paths
// predicted times this (2% more paths, about 1% less error).
inline constexpr double kTargetPathsMargin = 1.02;

// The patches the solve's error is measured on by default: those that do not emit (an
// emitter's B is mostly its exactly known E, and a small bright light would otherwise
// dominate the norm), or every patch when all emit.
std::vector<uint32_t> NonEmittingPatches(const Scene& scene);

// The reported error of a solve's estimate (see ProgressiveSolve::RelativeError), over
// `patches`.
double RelativeError(const Solver& solver, std::span<const uint32_t> patches);
// The same for results read back (a CSV): sqrt(sum A Var B / sum A B^2) over `patches`.
double RelativeError(const Scene& scene, std::span<const PatchResult> results,
                     std::span<const uint32_t> patches);
// The measured error against a reference: sqrt(sum_i A_i |B_i - B*_i|^2 / sum_i A_i
// |B*_i|^2) over `patches`, |.| over the channels; what the reported error predicts.
double MeasuredError(const Scene& scene, std::span<const PatchResult> results,
                     std::span<const RgbD> reference, std::span<const uint32_t> patches);

class ProgressiveSolve {
  public:
    // Validates `options` on the scene and builds the first policy (the pilot's, when the
    // policy follows the running estimate). Throws rad::Error for options the scene
    // cannot take. `analysis` is the scene's shared SceneAnalysis and must outlive the
    // solve.
    ProgressiveSolve(const Scene& scene, const RayCaster& caster, SceneAnalysis& analysis,
                     SolveOptions options);
    ~ProgressiveSolve();  // stops the variance checks still running and waits for them
    ProgressiveSolve(const ProgressiveSolve&) = delete;
    ProgressiveSolve& operator=(const ProgressiveSolve&) = delete;

    // Paths of a pilot of the radiosity-driven policy for a path budget (0 = none): a
    // tenth of the budget, at least one block, at most the budget.
    static uint64_t PilotPaths(uint64_t max_paths);
    // Checks what can be checked of `spec` without computing anything large (a region
    // that parses, per-patch values that fit the scene); throws rad::Error.
    static void ValidatePolicy(const Scene& scene, const PolicySpec& spec, bool clamp);

    // The size of the next batch: options.batch_paths or the automatic size, cut at the
    // path budget, the pilot's end, a scheduled change and a refinement pass, and at
    // about the paths that reach the target error (kTargetPathsMargin).
    uint64_t NextBatchPaths() const;
    // Plays the next batch (NextBatchPaths paths), ending it early when `stop` is
    // requested or the time budget runs out (`running_seconds` is the running time before
    // the batch), then applies what is due at the new boundary: the pilot's switch, a
    // scheduled change, verdicts that came in. Returns the paths played.
    uint64_t RunBatch(std::stop_token stop = {}, double running_seconds = 0);

    // Why the solve should stop now, given its running time; empty while no rule holds.
    std::string StopReason(double running_seconds) const;
    // Seconds to the first rule that will hold, at the rate so far; -1 when unknown.
    double EtaSeconds(double running_seconds) const;
    void SetStopping(const StoppingRule& rule) { options_.stopping = rule; }
    const StoppingRule& stopping() const { return options_.stopping; }
    // Time a front end spends per batch beyond the walks (e.g. the service building a
    // snapshot). Automatic batches grow to 20 times it and the solve's own work per
    // batch (own_batch_overhead), so that both stay a small share.
    void SetBatchOverhead(double seconds) { overhead_seconds_ = seconds; }
    // The solve's own work per batch that does not grow with the batch's paths (the
    // reported error, which reads every patch, above all), as automatic batches count
    // it: the smaller of the last two batches' (so that a one-off does not count).
    double own_batch_overhead() const {
        return std::min(own_overhead_[0], own_overhead_[1]);
    }
    // Plays the batches together with other processes (walk.h, PathShare; null = alone).
    // Each batch's length is then rank 0's, and a batch is not ended early by `stop` or
    // the time budget: the front end ends the solve at a boundary, as rank 0 decides.
    void SetShare(PathShare* share) { share_ = share; }
    // With a partitioned share (walk.h), brings every patch's sums from its owner, so
    // that this process holds the whole estimate: every process, or the first alone
    // (for the outputs or a checkpoint it alone writes). Collective: every process of
    // the share calls it at the same boundary. Nothing to do otherwise.
    void GatherEstimate(GatherTo to = GatherTo::kEveryProcess);

    // Schedules a change (replacing one not yet applied); applies it at once when it is
    // already due. A change that cannot be applied (a policy the estimate cannot give, a
    // bad region) is dropped with a warning notice; the solve goes on as it was.
    // Evaluating the policy can cast rays (importance-driven on a new scene): `stop` ends
    // that, and the change is then dropped with a warning.
    void ScheduleChange(SolveChange change, std::stop_token stop = {});
    bool change_pending() const { return pending_.has_value(); }

    // The reported error: the estimated relative L2 error of B,
    //   sqrt(sum_i A_i sum_c Var B_ic / sum_i A_i sum_c B_ic^2),
    // over the non-emitting patches (all patches when every one emits), which is what
    // sqrt(sum_i A_i |B_i - B*_i|^2 / sum_i A_i |B*_i|^2) against the exact B* is
    // expected to be; over `patches` only (a region of interest) in the second form.
    double RelativeError() const;
    double RelativeError(std::span<const uint32_t> patches) const;
    // The patches the first form measures.
    const std::vector<uint32_t>& measured_patches() const { return measured_; }

    SolveProgress Progress(double running_seconds) const;
    std::vector<PatchResult> Results() const { return solver_->Results(); }
    // Adaptive elements: B on every element (ElementMesh::Results); empty otherwise.
    std::vector<PatchResult> ElementResults() const;
    const ElementMesh* elements() const { return solver_->elements(); }
    // Notices since the last call, in order.
    std::vector<SolveNotice> TakeNotices();
    // Waits for every epoch's variance verdict (for a final summary); returns early,
    // leaving it pending, when `stop` is requested.
    void WaitForVerdicts(std::stop_token stop = {});

    const Solver& solver() const { return *solver_; }
    const Scene& scene() const { return scene_; }
    uint64_t paths_done() const { return solver_->paths_done(); }
    // Whether a variance verdict is still being computed (a front end that waits for
    // something else should look again now and then).
    bool verdict_pending() const;
    // While the radiosity-driven pilot runs: the path count where it ends; else 0.
    uint64_t pilot_paths() const { return pilot_paths_; }

    // Checkpoints (checkpoint.h, README.md "Checkpoints"), at a batch boundary: the
    // solver's state, the epochs with their verdicts, a change not yet applied, the
    // pilot's end and the batch sizing. A solve restored from it plays the same paths
    // into the same sums as this one would have, so it ends with the same results, bit
    // for bit. With adaptive elements, their mesh and the next refinement pass too.
    void Save(CheckpointWriter& out) const;
    // `options` must be those the saved solve was made with (solve_checkpoint.h checks a
    // fingerprint of them), but for the stopping rule, which is the one in force from
    // here on. A variance verdict still pending when saved is computed again.
    static std::unique_ptr<ProgressiveSolve> Restore(const Scene& scene,
                                                     const RayCaster& caster,
                                                     SceneAnalysis& analysis,
                                                     SolveOptions options,
                                                     CheckpointReader& in);

  private:
    struct Epoch {
        uint32_t number = 0;
        uint64_t first_path = 0;
        std::string policy;
        VarianceVerdict verdict;  // pending until `check` is read
        std::shared_future<VarianceCheck> check;
        bool announced = false;
    };

    struct RestoreTag {};
    // Restore's: the members that do not come from the checkpoint.
    ProgressiveSolve(const Scene& scene, const RayCaster& caster, SceneAnalysis& analysis,
                     SolveOptions options, RestoreTag);
    // Starts the verdict job of the policy in force for epoch `e`.
    void StartCheck(Epoch& e);
    // Gathers the estimate first when the policy follows it and the share is
    // partitioned (so every process of the share calls it together).
    SurvivalPolicy MakePolicy(const PolicySpec& spec, bool clamp, std::stop_token stop);
    // RelativeError() after a batch, inside the solve's arena: the patches' results are
    // read by its threads and added in order, so the figure is one thread's. Over a
    // partitioned share each owner reads its own patches at once (into own_results_,
    // kept for the next batch) and adds them in turn.
    double BatchError();
    // The paths at which the reported error is predicted to reach the target error (it
    // falls as 1/sqrt(paths)), counted from at least min_paths_for_target_; 0 without a
    // target or a finite error.
    double PathsForTarget() const;
    // Starts an epoch for the policy in force: its verdict job and warnings.
    void BeginEpoch(bool announce_policy_warnings);
    void EndPilot(std::stop_token stop);
    bool ChangeDue() const;
    void ApplyChange(SolveChange change, std::stop_token stop);
    // Puts `policy` (and `walk`) in force from the next path on: a new epoch.
    void ApplyChangeNow(SurvivalPolicy policy, bool kept,
                        std::optional<WalkOptions> walk);
    void PollVerdicts();
    void Notice(SolveNotice::Kind kind, std::string text);
    VarianceVerdict PooledVerdict() const;
    std::string WalkText() const;

    const Scene& scene_;
    const RayCaster& caster_;
    SceneAnalysis& analysis_;
    SolveOptions options_;  // as asked; walk and stopping as now in force
    std::unique_ptr<Solver> solver_;
    std::string region_text_;  // the region in force
    std::vector<uint32_t> region_patches_;
    std::vector<uint32_t> measured_;  // what RelativeError() measures
    uint64_t pilot_paths_ = 0;        // > 0 while the pilot runs: where it ends
    std::optional<SolveChange> pending_;
    uint64_t min_paths_for_target_ = 0;
    uint64_t auto_batch_ = kFirstAutoBatch;
    uint64_t fixed_batch_ = 0;  // options.batch_paths, grown by batch_growth
    double overhead_seconds_ = 0;
    std::array<double, 2> own_overhead_{0, 0};  // the last two batches', latest first
    PathShare* share_ = nullptr;
    uint64_t batch_index_ = 0;
    uint64_t next_refinement_ = 0;  // adaptive elements: the next pass's path count
    double latest_error_ = 0;  // RelativeError() after the latest batch
    std::vector<PatchResult> own_results_;  // BatchError's, partitioned
    std::vector<Epoch> epochs_;
    std::vector<SolveNotice> notices_;
    std::stop_source checks_stop_;  // ends the verdict jobs with the solve
};

}  // namespace rad
