#include "engine/progressive_solve.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>

#include "engine/checkpoint.h"
#include "engine/error.h"
#include "engine/output.h"
#include "engine/region.h"

namespace rad {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

VarianceVerdict VerdictOf(const VarianceCheck& check, const std::string& policy) {
    VarianceVerdict v;
    v.pending = false;
    v.rho = check.rho;
    v.rho_fourth = check.rho_fourth;
    v.estimated = check.estimated;
    v.unreliable = !check.variance_exists() || !check.variance_estimate_reliable();
    for (const std::string& w : check.Warnings()) {
        if (!v.warning.empty()) v.warning += "; ";
        v.warning += "policy " + policy + ": " + w;
    }
    return v;
}

}  // namespace

std::vector<uint32_t> NonEmittingPatches(const Scene& scene) {
    std::vector<uint32_t> out;
    for (size_t i = 0; i < scene.num_patches(); ++i) {
        if (scene.emission(i).IsZero()) out.push_back(uint32_t(i));
    }
    if (out.empty()) {
        for (size_t i = 0; i < scene.num_patches(); ++i) out.push_back(uint32_t(i));
    }
    return out;
}

uint64_t ProgressiveSolve::PilotPaths(uint64_t max_paths) {
    // Without a budget the pilot is ten blocks, what a tenth of 10^5 paths would be.
    if (max_paths == 0) return 10 * kBlockPaths;
    return std::min(max_paths, std::max<uint64_t>(kBlockPaths, max_paths / 10));
}

void ProgressiveSolve::ValidatePolicy(const Scene& scene, const PolicySpec& spec,
                                      bool clamp) {
    switch (spec.kind) {
        case PolicySpec::Kind::kImportanceDriven:
            ParseRegion(scene, spec.region);
            break;
        case PolicySpec::Kind::kRadiosityDriven:
            break;  // the estimate (or a file) is read where the policy applies
        default:
            MakeSurvivalPolicy(scene, spec, clamp);  // O(patches): values and ranges
    }
}

ProgressiveSolve::ProgressiveSolve(const Scene& scene, const RayCaster& caster,
                                   SceneAnalysis& analysis, SolveOptions options)
    : scene_(scene), caster_(caster), analysis_(analysis), options_(std::move(options)) {
    WalkOptions walk = options_.walk;
    if (walk.light_sampling && walk.estimator == Estimator::kShooting) {
        ThrowInvalid(
            "light sampling is a variant of gathering: it cannot be used with shooting "
            "(choose the gathering estimator, or drop light sampling)");
    }
    if (options_.adaptive.enabled) {
        if (walk.estimator != Estimator::kShooting ||
            walk.transition != Transition::kContinuous) {
            ThrowInvalid(
                "adaptive elements need the shooting estimator with continuous "
                "transitions (a hit is binned where it lands); gathering would need a "
                "start per element");
        }
        if (options_.adaptive.target_error == 0) {
            options_.adaptive.target_error = options_.stopping.target_relative_error;
        }
        next_refinement_ = options_.adaptive.first_pass_paths;
    }
    if (!options_.region.empty()) {
        Region region = ParseRegion(scene_, options_.region);
        region_text_ = region.text;
        region_patches_ = region.patches;
        // Shooting ignores start patches; keeping them lets a later switch to gathering
        // find the region in force.
        walk.start_patches = std::move(region.patches);
    }
    measured_ = NonEmittingPatches(scene_);
    fixed_batch_ = options_.batch_paths;
    const PolicySpec& spec = options_.policy;
    if (spec.needs_estimate()) {
        // A coarse solution first: shooting with alpha = R, whose samples pool with the
        // policy's own (every policy is unbiased for the same b).
        pilot_paths_ = PilotPaths(options_.stopping.max_paths);
        WalkOptions pilot = walk;
        pilot.estimator = Estimator::kShooting;
        pilot.light_sampling = false;
        solver_ = std::make_unique<Solver>(
            scene_, caster_, pilot,
            MakeSurvivalPolicy(scene_, PolicySpec::Parse("reflectance"), true),
            options_.adaptive);
    } else {
        solver_ = std::make_unique<Solver>(scene_, caster_, walk,
                                           MakePolicy(spec, options_.clamp, {}),
                                           options_.adaptive);
    }
    // The walk asked for decides (not a pilot's): gathering needs a sweep of its own.
    const bool gathering = walk.estimator == Estimator::kGathering;
    const uint64_t sweep = pilot_paths_ > 0 && gathering
                               ? Walker(scene_, caster_, walk).sweep_paths()
                               : solver_->walker().sweep_paths();
    const uint64_t budget = options_.stopping.max_paths;
    if (gathering && budget > 0 && budget < pilot_paths_ + sweep) {
        ThrowInvalid("gathering on this scene needs a path budget of at least " +
                     std::to_string(pilot_paths_ + sweep) +
                     " paths, so that every patch gets a path" +
                     (pilot_paths_ > 0
                          ? " after the pilot's " + std::to_string(pilot_paths_)
                          : std::string()) +
                     " (got " + std::to_string(budget) + ")");
    }
    // A variance needs two paths per patch; before that the error would read as zero.
    min_paths_for_target_ =
        pilot_paths_ + (gathering ? 2 * sweep : kMinShootingPathsForTarget);
    BeginEpoch(/*announce_policy_warnings=*/true);
}

ProgressiveSolve::~ProgressiveSolve() {
    checks_stop_.request_stop();
    for (Epoch& e : epochs_) {
        if (e.check.valid()) e.check.wait();
    }
}

SurvivalPolicy ProgressiveSolve::MakePolicy(const PolicySpec& spec, bool clamp,
                                            std::stop_token stop) {
    PolicyContext context;
    std::vector<RgbD> reflected;
    std::vector<double> importance;
    if (spec.kind == PolicySpec::Kind::kRadiosityDriven) {
        if (!spec.path.empty()) {
            reflected = ReadReflectedCsv(spec.path, scene_);
            context.reflected = &reflected;
        } else if (solver_) {
            GatherEstimate();
            reflected = solver_->ReflectedEstimate();
            context.reflected = &reflected;
        }
    } else if (spec.kind == PolicySpec::Kind::kImportanceDriven) {
        const Region region = ParseRegion(scene_, spec.region);
        importance = analysis_.ReceivedImportance(region.patches, stop);
        context.importance = &importance;
    }
    return MakeSurvivalPolicy(scene_, spec, clamp, context);
}

void ProgressiveSolve::BeginEpoch(bool announce_policy_warnings) {
    const SurvivalPolicy& p = solver_->policy();
    Epoch e;
    e.number = uint32_t(solver_->policy_epoch());
    e.first_path = solver_->paths_done();
    e.policy = p.description;
    const VarianceCheck bounds = VarianceBounds(scene_, p);
    if (!announce_policy_warnings && !epochs_.empty()) {
        // The policy in force goes on (a walk change alone): so does its verdict.
        e.verdict = epochs_.back().verdict;
        e.check = epochs_.back().check;
        e.announced = epochs_.back().announced;
    } else if (bounds.variance_exists() && bounds.variance_estimate_reliable()) {
        e.verdict = VerdictOf(bounds, p.description);
    } else if (std::optional<VarianceCheck> known = analysis_.KnownVariance(p)) {
        e.verdict = VerdictOf(*known, p.description);  // an earlier solve's
    } else {
        // Until the radii are in, the variance is not known to exist: flagged, with the
        // bounds that failed.
        e.verdict.pending = true;
        e.verdict.rho = bounds.rho;
        e.verdict.rho_fourth = bounds.rho_fourth;
        e.verdict.unreliable = true;
        std::ostringstream w;
        w << "policy " << p.description << ": the variance check is pending: the bounds "
          << "max R^2/alpha = " << bounds.rho
          << " and max R^4/alpha^3 = " << bounds.rho_fourth
          << " do not settle whether the variance and its estimate exist";
        e.verdict.warning = w.str();
        StartCheck(e);
    }
    epochs_.push_back(std::move(e));
    if (announce_policy_warnings) {
        for (std::string& w : p.Warnings())
            Notice(SolveNotice::Kind::kWarning, std::move(w));
        if (p.clamped_patches > 0) {
            std::ostringstream s;
            s << "the clamp alpha >= R^2 + " << kClampEpsilon << " raised alpha on "
              << p.clamped_patches << " patch(es)";
            Notice(SolveNotice::Kind::kNote, s.str());
        }
    }
    PollVerdicts();
}

void ProgressiveSolve::StartCheck(Epoch& e) {
    if (!options_.variance_checks) return;
    // Spectral radii on a sparse F: seconds on a large scene, so the walks do not wait.
    e.check =
        std::async(std::launch::async, [&analysis = analysis_, policy = solver_->policy(),
                                        stop = checks_stop_.get_token(),
                                        threads = options_.threads] {
            return analysis.CheckVariance(policy, stop, threads);
        }).share();
}

void ProgressiveSolve::PollVerdicts() {
    for (Epoch& e : epochs_) {
        if (e.verdict.pending && e.check.valid() &&
            e.check.wait_for(std::chrono::seconds(0)) == std::future_status::ready) {
            try {
                e.verdict = VerdictOf(e.check.get(), e.policy);
            } catch (const std::exception& error) {
                // Stopped with the solve, or the sparse F would not fit: say so, once.
                e.verdict.pending = false;
                e.verdict.unreliable = true;
                e.verdict.rho = e.verdict.rho_fourth =
                    std::numeric_limits<double>::quiet_NaN();
                e.verdict.warning =
                    "policy " + e.policy +
                    ": the variance check did not finish: " + error.what();
            }
        }
        if (!e.verdict.pending && !e.announced) {
            e.announced = true;
            std::ostringstream s;
            s << "variance check for epoch " << e.number << " (policy " << e.policy
              << "): rho " << e.verdict.rho << ", fourth-moment rho "
              << e.verdict.rho_fourth
              << (e.verdict.estimated ? " (estimated)" : " (bounds)");
            SolveNotice n{SolveNotice::Kind::kVerdict, s.str(), solver_->paths_done(),
                          e.number};
            notices_.push_back(std::move(n));
            if (e.verdict.unreliable) {
                notices_.push_back({SolveNotice::Kind::kWarning, e.verdict.warning,
                                    solver_->paths_done(), e.number});
            }
        }
    }
}

bool ProgressiveSolve::verdict_pending() const {
    for (const Epoch& e : epochs_) {
        if (e.verdict.pending) return true;
    }
    return false;
}

void ProgressiveSolve::WaitForVerdicts(std::stop_token stop) {
    for (Epoch& e : epochs_) {
        if (!e.check.valid()) continue;
        while (!stop.stop_requested() && e.check.wait_for(std::chrono::milliseconds(
                                             20)) != std::future_status::ready) {
        }
    }
    PollVerdicts();
}

VarianceVerdict ProgressiveSolve::PooledVerdict() const {
    VarianceVerdict v = epochs_.back().verdict;
    // The pooled variance is sum_e n_e Var_e / n^2: one earlier epoch without a finite
    // (or estimable) Var_e that played paths spoils it for good.
    for (size_t k = 0; k + 1 < epochs_.size(); ++k) {
        const Epoch& e = epochs_[k];
        const uint64_t end = epochs_[k + 1].first_path;
        if (!e.verdict.unreliable || end == e.first_path) continue;
        std::ostringstream w;
        w << "epoch " << e.number << " (policy " << e.policy << ", paths " << e.first_path
          << " to " << end << ") "
          << (e.verdict.pending ? "is still being checked (bounds: rho " : "had rho ")
          << e.verdict.rho << ", fourth-moment rho " << e.verdict.rho_fourth
          << (e.verdict.pending ? ")" : "")
          << " and its samples stay in the pooled estimate, so the reported variance "
             "stays UNRELIABLE";
        v.unreliable = true;
        v.warning += (v.warning.empty() ? "" : "; ") + w.str();
        break;
    }
    return v;
}

void ProgressiveSolve::Notice(SolveNotice::Kind kind, std::string text) {
    notices_.push_back({kind, std::move(text), solver_->paths_done(),
                        uint32_t(solver_->policy_epoch())});
}

std::vector<SolveNotice> ProgressiveSolve::TakeNotices() {
    PollVerdicts();
    return std::exchange(notices_, {});
}

uint64_t ProgressiveSolve::NextBatchPaths() const {
    const uint64_t done = solver_->paths_done();
    uint64_t n = fixed_batch_ ? fixed_batch_ : auto_batch_;
    const uint64_t budget = options_.stopping.max_paths;
    if (budget > 0) n = std::min(n, budget > done ? budget - done : 0);
    if (pilot_paths_ > done) n = std::min(n, pilot_paths_ - done);
    if (pending_ && pending_->at_paths > done) n = std::min(n, pending_->at_paths - done);
    if (next_refinement_ > done) n = std::min(n, next_refinement_ - done);
    if (done >= min_paths_for_target_ &&
        latest_error_ > options_.stopping.target_relative_error) {
        // A batch running past the paths that reach the target overshoots it, the stop
        // waiting for the batch's end. Cut a little later, in whole chunks.
        const double rest = PathsForTarget() * kTargetPathsMargin - double(done);
        if (rest > 0 && rest < double(n)) {
            const uint64_t chunks = uint64_t(rest) / kChunkPaths + 1;
            n = std::min(n, chunks * kChunkPaths);
        }
    }
    return n;
}

double ProgressiveSolve::PathsForTarget() const {
    const double target = options_.stopping.target_relative_error;
    if (!(target > 0 && latest_error_ > 0 && std::isfinite(latest_error_))) return 0;
    const double ratio = latest_error_ / target;
    return double(std::max(solver_->paths_done(), min_paths_for_target_)) * ratio * ratio;
}

uint64_t NextAutoBatch(uint64_t last, uint64_t played, double seconds,
                       double overhead_seconds) {
    const double target =
        std::max(kAutoBatchSeconds, kAutoBatchOverheads * overhead_seconds);
    const double want = std::min(double(8 * last), double(played) / seconds * target);
    return std::clamp<uint64_t>(uint64_t(want) / kChunkPaths * kChunkPaths, kChunkPaths,
                                kMaxAutoBatch);
}

uint64_t ProgressiveSolve::RunBatch(std::stop_token stop, double running_seconds) {
    uint64_t n = NextBatchPaths();
    if (n == 0) return 0;  // the path budget is played
    const auto start = Clock::now();
    // Automatic batches are sized by each process's clock: rank 0's length is everyone's.
    // It is cut by the same budget, pilot, change and refinement as every other rank's.
    if (share_) n = share_->Agree(n);
    const double max_seconds = options_.stopping.max_seconds;
    std::stop_source batch_stop;
    std::stop_callback forward(stop, [&batch_stop] { batch_stop.request_stop(); });
    const auto t0 = Clock::now();
    auto on_chunk = [&](uint64_t) {
        if (max_seconds > 0 && running_seconds + SecondsSince(t0) >= max_seconds) {
            batch_stop.request_stop();
        }
    };
    const uint64_t played = solver_->RunBatch(n, batch_stop.get_token(), on_chunk, share_);
    const double seconds = SecondsSince(t0);
    ++batch_index_;
    if (fixed_batch_ && options_.batch_growth > 1) {
        fixed_batch_ = std::max(fixed_batch_ + 1,
                                uint64_t(double(fixed_batch_) * options_.batch_growth));
    }
    if (next_refinement_ != 0 && solver_->paths_done() == next_refinement_) {
        // Passes at fixed path counts, so that the same seed makes the same splits for
        // any thread count and any batch sizes.
        solver_->Refine();
        next_refinement_ *= 2;
    }
    latest_error_ = BatchError();
    // The work of this batch that longer batches would share out: agreeing on its
    // length, a refinement pass, the reported error (which reads every patch). Not the
    // exchange and merge of the processes' parts, which grow with the batch's paths, nor
    // a change applied below, a one-off.
    own_overhead_ = {std::max(0.0, SecondsSince(start) - seconds), own_overhead_[0]};
    if (!fixed_batch_ && played == n && seconds > 0) {
        // Sized by each process's clock; under MPI rank 0's length is everyone's.
        auto_batch_ = NextAutoBatch(auto_batch_, played, seconds,
                                    overhead_seconds_ + own_batch_overhead());
    }
    if (pilot_paths_ > 0 && solver_->paths_done() >= pilot_paths_) EndPilot(stop);
    if (ChangeDue()) ApplyChange(*std::exchange(pending_, std::nullopt), stop);
    PollVerdicts();
    return played;
}

void ProgressiveSolve::EndPilot(std::stop_token stop) {
    const uint64_t pilot = std::exchange(pilot_paths_, 0);
    const uint64_t budget = options_.stopping.max_paths;
    if (budget > 0 && pilot >= budget) return;  // nothing is left for the policy to play
    // The walk asked for (the pilot shot) and the policy from the pilot's estimate. A
    // policy the estimate cannot give (zero everywhere) ends the solve: it was asked for.
    WalkOptions walk = options_.walk;
    walk.start_patches = region_patches_;
    SurvivalPolicy policy = MakePolicy(options_.policy, options_.clamp, stop);
    std::ostringstream s;
    s << pilot << " pilot paths (shooting, alpha = R) gave the coarse solution for "
      << options_.policy.text << "; their samples are kept";
    Notice(SolveNotice::Kind::kNote, s.str());
    const bool walk_changes = walk.estimator != Estimator::kShooting;
    ApplyChangeNow(std::move(policy), /*kept=*/false,
                   walk_changes ? std::optional<WalkOptions>(walk) : std::nullopt);
}

bool ProgressiveSolve::ChangeDue() const {
    return pending_ && solver_->paths_done() >= pending_->at_paths;
}

void ProgressiveSolve::ScheduleChange(SolveChange change, std::stop_token stop) {
    pending_ = std::move(change);
    if (ChangeDue()) ApplyChange(*std::exchange(pending_, std::nullopt), stop);
}

void ProgressiveSolve::ApplyChange(SolveChange change, std::stop_token stop) {
    const std::string text =
        change.policy ? change.policy->text : std::string("in force");
    WalkOptions walk = solver_->walker().options();
    std::string region_text = region_text_;
    std::vector<uint32_t> region_patches = region_patches_;
    std::optional<SurvivalPolicy> policy;
    try {
        if (change.walk) {
            const WalkChange& w = *change.walk;
            if (w.estimator) walk.estimator = *w.estimator;
            // Light sampling belongs to gathering: a switch to shooting ends it (and a
            // later switch back to gathering does not bring it back).
            if (walk.estimator == Estimator::kShooting) walk.light_sampling = false;
            if (w.starts) walk.starts = *w.starts;
            if (w.transition) walk.transition = *w.transition;
            if (solver_->elements() && (walk.estimator != Estimator::kShooting ||
                                        walk.transition != Transition::kContinuous)) {
                ThrowInvalid(
                    "this solve refines adaptive elements, which need shooting with "
                    "continuous transitions; it cannot switch to " +
                    std::string(Name(walk.estimator)) + " with " +
                    Name(walk.transition) + " transitions");
            }
            if (walk.sampler == Sampler::kRqmc && walk.estimator != Estimator::kShooting) {
                ThrowInvalid(
                    "the rqmc sampler is for shooting only; this solve was started with "
                    "it, so it cannot switch to gathering");
            }
            if (w.light_sampling) {
                if (*w.light_sampling && walk.estimator == Estimator::kShooting) {
                    ThrowInvalid(
                        "light sampling is for gathering, and the walk would be "
                        "shooting");
                }
                walk.light_sampling = *w.light_sampling;
            }
            if (w.region) {
                if (w.region->empty()) {
                    region_text.clear();
                    region_patches.clear();
                } else {
                    Region r = ParseRegion(scene_, *w.region);
                    region_text = r.text;
                    region_patches = std::move(r.patches);
                }
                walk.start_patches = region_patches;
            }
        }
        if (change.policy) policy = MakePolicy(*change.policy, change.clamp, stop);
    } catch (const Error& e) {
        Notice(SolveNotice::Kind::kWarning,
               "policy " + text + " not applied" +
                   (change.walk ? " (nor the walk change)" : "") + ": " + e.what());
        return;
    }
    region_text_ = std::move(region_text);
    region_patches_ = std::move(region_patches);
    const bool kept = !policy;
    ApplyChangeNow(kept ? solver_->policy() : std::move(*policy), kept,
                   change.walk ? std::optional<WalkOptions>(walk) : std::nullopt);
}

void ProgressiveSolve::ApplyChangeNow(SurvivalPolicy policy, bool kept,
                                      std::optional<WalkOptions> walk) {
    const uint64_t paths = solver_->paths_done();
    if (walk) {
        solver_->SetWalkOptions(*walk);
        if (walk->estimator == Estimator::kGathering) {
            // The target error waits until every start patch has two paths of its own.
            min_paths_for_target_ = std::max(min_paths_for_target_,
                                             paths + 2 * solver_->walker().sweep_paths());
        }
    }
    solver_->SetPolicy(std::move(policy));
    if (share_) share_->WalksChanged();
    const uint32_t epoch = uint32_t(solver_->policy_epoch());
    if (walk) {
        Notice(SolveNotice::Kind::kWalkChanged, "walk " + WalkText() + " from path " +
                                                    std::to_string(paths) + " (epoch " +
                                                    std::to_string(epoch) + ")");
    }
    const SurvivalPolicy& p = solver_->policy();
    std::ostringstream d;
    d << "policy " << p.description << " from path " << paths << " (epoch " << epoch
      << ", (R^2/alpha)_ave " << p.ratio_ave << ")";
    Notice(SolveNotice::Kind::kPolicyChanged, d.str());
    BeginEpoch(/*announce_policy_warnings=*/!kept);
}

std::string ProgressiveSolve::StopReason(double running_seconds) const {
    const uint64_t paths = solver_->paths_done();
    const StoppingRule& r = options_.stopping;
    if (r.max_paths > 0 && paths >= r.max_paths) {
        return "path budget reached (" + std::to_string(paths) + " paths)";
    }
    if (r.max_seconds > 0 && running_seconds >= r.max_seconds)
        return "time budget reached";
    if (r.target_relative_error > 0 && paths >= min_paths_for_target_ &&
        latest_error_ <= r.target_relative_error) {
        std::ostringstream d;
        d << "target relative error reached (" << latest_error_
          << " <= " << r.target_relative_error << ")";
        return d.str();
    }
    return "";
}

double ProgressiveSolve::EtaSeconds(double running_seconds) const {
    const uint64_t paths = solver_->paths_done();
    const StoppingRule& r = options_.stopping;
    const double rate = running_seconds > 0 ? paths / running_seconds : 0;
    double eta = std::numeric_limits<double>::infinity();
    if (r.max_seconds > 0)
        eta = std::min(eta, std::max(0.0, r.max_seconds - running_seconds));
    if (rate > 0 && r.max_paths > 0) {
        eta = std::min(eta, double(r.max_paths > paths ? r.max_paths - paths : 0) / rate);
    }
    if (const double needed = PathsForTarget(); rate > 0 && needed > 0) {
        eta = std::min(eta, std::max(0.0, needed - double(paths)) / rate);
    }
    return std::isfinite(eta) ? eta : -1;
}

double ProgressiveSolve::RelativeError() const { return RelativeError(measured_); }

void ProgressiveSolve::GatherEstimate(GatherTo to) {
    if (share_ && share_->partitioned()) {
        share_->GatherEstimate(solver_->accumulator(), to);
    }
}

std::vector<PatchResult> ProgressiveSolve::ElementResults() const {
    const ElementMesh* e = solver_->elements();
    return e ? e->Results(solver_->accumulator()) : std::vector<PatchResult>{};
}

double ProgressiveSolve::RelativeError(std::span<const uint32_t> patches) const {
    return rad::RelativeError(*solver_, patches);
}

namespace {

// Adds one patch's terms to the running sums of A Var and A B^2.
void AddReportedTerm(double area, const PatchResult& r, double& variance,
                     double& square) {
    for (int c = 0; c < 3; ++c) {
        variance += area * r.variance[c];
        square += area * r.radiosity[c] * r.radiosity[c];
    }
}

// Adds the patches' terms, in their order, to the running sums.
template <typename ResultOf>
void AddReportedTerms(const Scene& scene, std::span<const uint32_t> patches,
                      ResultOf result_of, double& variance, double& square) {
    for (uint32_t i : patches)
        AddReportedTerm(scene.area(i), result_of(i), variance, square);
}

// Adds the patches' terms, in their order, from their results read beforehand
// (results[j] patch patches[j]'s).
void AddReadTerms(const Scene& scene, std::span<const uint32_t> patches,
                  std::span<const PatchResult> results, double& variance,
                  double& square) {
    for (size_t j = 0; j < patches.size(); ++j) {
        AddReportedTerm(scene.area(patches[j]), results[j], variance, square);
    }
}

// The patches' results into out[0, patches.size()), read by the calling arena's threads
// (a result costs a pass over the patch's sums: 0.17 us at 94,224 patches, 16 ms a batch
// on one thread).
void ReadResults(const Solver& solver, std::span<const uint32_t> patches,
                 std::span<PatchResult> out) {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, patches.size(), 256),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t j = r.begin(); j != r.end(); ++j) {
                              out[j] = solver.Result(patches[j]);
                          }
                      });
}

// The patches' terms, read a block at a time (ReadResults) and added in order, so that
// the sums are AddReportedTerms' to the bit.
void AddReportedTermsInParallel(const Scene& scene, const Solver& solver,
                                std::span<const uint32_t> patches, double& variance,
                                double& square) {
    constexpr size_t kBlock = 2048;  // results, 96 KiB
    std::vector<PatchResult> results(std::min(kBlock, patches.size()));
    for (size_t at = 0; at < patches.size(); at += kBlock) {
        const std::span<const uint32_t> block =
            patches.subspan(at, std::min(kBlock, patches.size() - at));
        ReadResults(solver, block, results);
        AddReadTerms(scene, block, results, variance, square);
    }
}

double ErrorFromSums(double variance, double square) {
    return square > 0 ? std::sqrt(variance / square) : 0;
}

template <typename ResultOf>
double ReportedError(const Scene& scene, std::span<const uint32_t> patches,
                     ResultOf result_of) {
    double variance = 0, square = 0;
    AddReportedTerms(scene, patches, result_of, variance, square);
    return ErrorFromSums(variance, square);
}

}  // namespace

double ProgressiveSolve::BatchError() {
    // Adaptive elements read their leaves, not the patches' sums.
    if (solver_->elements()) {
        if (share_ && share_->partitioned()) {
            throw Error(
                ErrorCode::kInternal,
                "a partitioned reduction cannot report the error of adaptive elements");
        }
        return RelativeError();
    }
    if (!share_ || !share_->partitioned()) {
        double variance = 0, square = 0;
        AddReportedTermsInParallel(scene_, *solver_, measured_, variance, square);
        return ErrorFromSums(variance, square);
    }
    const IndexRange own = share_->Owned(solver_->accumulator().size());
    // measured_ is in index order: this process's patches are one run of it, and the
    // owners take their turns in that order, so the additions are one process's. The
    // owners read their patches' results all at once; only the additions take turns.
    const auto first = std::lower_bound(measured_.begin(), measured_.end(), own.begin);
    const auto last = std::lower_bound(first, measured_.end(), own.end);
    const std::span<const uint32_t> mine(first, last);
    std::vector<PatchResult>& results = own_results_;
    results.resize(mine.size());
    ReadResults(*solver_, mine, results);
    std::array<double, 2> sums{0, 0};
    share_->SumInIndexOrder(sums, [&](std::span<double> running) {
        AddReadTerms(scene_, mine, results, running[0], running[1]);
    });
    return ErrorFromSums(sums[0], sums[1]);
}

double RelativeError(const Solver& solver, std::span<const uint32_t> patches) {
    if (solver.elements()) return solver.elements()->RelativeError(solver.accumulator(), patches);
    return ReportedError(solver.scene(), patches,
                         [&](uint32_t i) { return solver.Result(i); });
}

double RelativeError(const Scene& scene, std::span<const PatchResult> results,
                     std::span<const uint32_t> patches) {
    return ReportedError(scene, patches, [&](uint32_t i) { return results[i]; });
}

double MeasuredError(const Scene& scene, std::span<const PatchResult> results,
                     std::span<const RgbD> reference, std::span<const uint32_t> patches) {
    double num = 0, den = 0;
    for (uint32_t i : patches) {
        for (int c = 0; c < 3; ++c) {
            const double d = results[i].radiosity[c] - reference[i][c];
            num += scene.area(i) * d * d;
            den += scene.area(i) * reference[i][c] * reference[i][c];
        }
    }
    return den > 0 ? std::sqrt(num / den) : 0;
}

std::string ProgressiveSolve::WalkText() const {
    const WalkOptions& w = solver_->walker().options();
    std::ostringstream s;
    const bool gathering = w.estimator == Estimator::kGathering;
    s << Name(w.estimator);
    if (gathering)
        s << (w.starts == Starts::kArea ? ", area starts" : ", uniform starts");
    if (w.light_sampling) s << ", " << LightSamplingName(true);
    s << (w.transition == Transition::kContinuous ? ", continuous transitions"
                                                  : ", discrete transitions");
    if (!region_text_.empty()) {
        s << (gathering ? ", from region " : ", region ") << region_text_ << " ("
          << region_patches_.size() << " patches" << (gathering ? ")" : ", for reports)");
    }
    s << (Resolved(w) == Sampler::kRqmc ? ", quasi-random paths" : ", pseudo-random paths");
    return s.str();
}

SolveProgress ProgressiveSolve::Progress(double running_seconds) const {
    SolveProgress p;
    const WalkStats& st = solver_->stats();
    p.batch_index = batch_index_;
    p.paths = solver_->paths_done();
    p.rays = st.rays;
    p.shadow_rays = st.shadow_rays;
    p.escaped_rays = st.escaped;
    p.back_face_hits = st.back_faces;
    p.truncated_paths = st.truncated;
    p.mean_path_length = st.mean_path_length();
    p.relative_error = latest_error_;
    p.region = region_text_;
    p.region_patches = region_patches_.size();
    if (!region_patches_.empty())
        p.region_relative_error = RelativeError(region_patches_);
    const SurvivalPolicy& policy = solver_->policy();
    p.policy = policy.description;
    p.ratio_ave = policy.ratio_ave;
    p.policy_epoch = uint32_t(solver_->policy_epoch());
    p.epoch_paths = p.paths - epochs_.back().first_path;
    p.biased = policy.biased();
    p.walk = solver_->walker().options();
    p.walk.start_patches.clear();
    p.walk_text = WalkText();
    p.variance = PooledVerdict();
    p.elapsed_seconds = running_seconds;
    if (const ElementMesh* e = solver_->elements()) {
        p.elements = e->size();
        p.leaves = e->num_leaves();
        p.refinement_passes = uint32_t(e->passes().size() - 1);
    }
    p.eta_seconds = EtaSeconds(running_seconds);
    return p;
}

namespace {

template <typename T, typename WriteFn>
void WriteOptional(CheckpointWriter& out, const std::optional<T>& v, WriteFn write) {
    out.Bool(v.has_value());
    if (v) write(*v);
}

template <typename T, typename ReadFn>
std::optional<T> ReadOptional(CheckpointReader& in, ReadFn read) {
    if (!in.Bool()) return std::nullopt;
    return read();
}

void Write(CheckpointWriter& out, const VarianceVerdict& v) {
    out.Bool(v.pending);
    out.F64(v.rho);
    out.F64(v.rho_fourth);
    out.Bool(v.estimated);
    out.Bool(v.unreliable);
    out.Str(v.warning);
}

VarianceVerdict ReadVerdict(CheckpointReader& in) {
    VarianceVerdict v;
    v.pending = in.Bool();
    v.rho = in.F64();
    v.rho_fourth = in.F64();
    v.estimated = in.Bool();
    v.unreliable = in.Bool();
    v.warning = in.Str();
    return v;
}

}  // namespace

void WriteSolveChange(CheckpointWriter& out, const SolveChange& c) {
    WriteOptional(out, c.policy, [&](const PolicySpec& p) { Write(out, p); });
    out.Bool(c.clamp);
    WriteOptional(out, c.walk, [&](const WalkChange& w) {
        WriteOptional(out, w.estimator, [&](Estimator e) { out.U8(uint8_t(e)); });
        WriteOptional(out, w.starts, [&](Starts e) { out.U8(uint8_t(e)); });
        WriteOptional(out, w.transition, [&](Transition e) { out.U8(uint8_t(e)); });
        WriteOptional(out, w.region, [&](const std::string& r) { out.Str(r); });
        WriteOptional(out, w.light_sampling, [&](bool b) { out.Bool(b); });
    });
    out.U64(c.at_paths);
}

SolveChange ReadSolveChange(CheckpointReader& in) {
    SolveChange c;
    auto choice = [&](uint8_t count) {
        const uint8_t v = in.U8();
        if (v >= count) in.Fail("a scheduled walk change holds " + std::to_string(v));
        return v;
    };
    c.policy = ReadOptional<PolicySpec>(in, [&] { return ReadPolicySpec(in); });
    c.clamp = in.Bool();
    c.walk = ReadOptional<WalkChange>(in, [&] {
        WalkChange w;
        w.estimator = ReadOptional<Estimator>(in, [&] { return Estimator(choice(2)); });
        w.starts = ReadOptional<Starts>(in, [&] { return Starts(choice(2)); });
        w.transition =
            ReadOptional<Transition>(in, [&] { return Transition(choice(2)); });
        w.region = ReadOptional<std::string>(in, [&] { return in.Str(); });
        w.light_sampling = ReadOptional<bool>(in, [&] { return in.Bool(); });
        return w;
    });
    c.at_paths = in.U64();
    return c;
}

void ProgressiveSolve::Save(CheckpointWriter& out) const {
    solver_->Save(out);
    out.Str(region_text_);
    out.Vector(region_patches_);
    out.U64(pilot_paths_);
    WriteOptional(out, pending_, [&](const SolveChange& c) { WriteSolveChange(out, c); });
    out.U64(min_paths_for_target_);
    out.U64(auto_batch_);
    out.U64(fixed_batch_);
    out.U64(batch_index_);
    out.F64(latest_error_);
    out.U64(epochs_.size());
    for (const Epoch& e : epochs_) {
        out.U32(e.number);
        out.U64(e.first_path);
        out.Str(e.policy);
        Write(out, e.verdict);
        out.Bool(e.announced);
    }
    if (solver_->elements()) out.U64(next_refinement_);
}

ProgressiveSolve::ProgressiveSolve(const Scene& scene, const RayCaster& caster,
                                   SceneAnalysis& analysis, SolveOptions options,
                                   RestoreTag)
    : scene_(scene), caster_(caster), analysis_(analysis), options_(std::move(options)) {
    measured_ = NonEmittingPatches(scene_);
}

std::unique_ptr<ProgressiveSolve> ProgressiveSolve::Restore(const Scene& scene,
                                                            const RayCaster& caster,
                                                            SceneAnalysis& analysis,
                                                            SolveOptions options,
                                                            CheckpointReader& in) {
    std::unique_ptr<ProgressiveSolve> s(
        new ProgressiveSolve(scene, caster, analysis, std::move(options), RestoreTag{}));
    s->solver_ = Solver::Restore(scene, caster, in, s->options_.adaptive.enabled);
    // The mesh's options as it was made (its target error may have come from a stopping
    // rule changed since).
    if (const ElementMesh* mesh = s->solver_->elements()) {
        s->options_.adaptive = mesh->options();
    }
    s->region_text_ = in.Str();
    s->region_patches_ = in.Vector<uint32_t>();
    for (uint32_t p : s->region_patches_) {
        if (p >= scene.num_patches()) in.Fail("a region patch is not of this scene");
    }
    s->pilot_paths_ = in.U64();
    s->pending_ = ReadOptional<SolveChange>(in, [&] { return ReadSolveChange(in); });
    s->min_paths_for_target_ = in.U64();
    s->auto_batch_ = std::clamp<uint64_t>(in.U64(), kChunkPaths, kMaxAutoBatch);
    s->fixed_batch_ = in.U64();
    s->batch_index_ = in.U64();
    s->latest_error_ = in.F64();
    const uint64_t epochs = in.U64();
    // An epoch takes at least 39 bytes: a count past that is damage, not a long run.
    if (epochs == 0 || epochs > in.left() / 39) {
        in.Fail("it lists " + std::to_string(epochs) + " policy epochs");
    }
    for (uint64_t k = 0; k < epochs; ++k) {
        Epoch e;
        e.number = in.U32();
        e.first_path = in.U64();
        e.policy = in.Str();
        e.verdict = ReadVerdict(in);
        e.announced = in.Bool();
        s->epochs_.push_back(std::move(e));
    }
    if (const ElementMesh* mesh = s->solver_->elements()) {
        // Passes are at the first pass's path count times 2^k (RunBatch).
        s->next_refinement_ = in.U64();
        const size_t passes = mesh->passes().size() - 1;
        const uint64_t first = mesh->options().first_pass_paths;
        if (passes >= 63 || s->next_refinement_ != first << passes) {
            in.Fail("its next refinement pass is at " +
                    std::to_string(s->next_refinement_) + " paths, after " +
                    std::to_string(passes) + " passes");
        }
    }
    in.ExpectEnd();
    for (size_t k = 0; k < s->epochs_.size(); ++k) {
        Epoch& e = s->epochs_[k];
        if (!e.verdict.pending) continue;
        if (k + 1 == s->epochs_.size()) {
            s->StartCheck(e);  // the policy in force: checked again
        } else {
            // An earlier epoch's policy is not kept; its check is lost with the process.
            e.verdict.pending = false;
            e.verdict.unreliable = true;
            e.verdict.warning = "policy " + e.policy +
                                ": the variance check had not finished when the solve "
                                "was checkpointed";
        }
    }
    std::ostringstream note;
    note << "resumed from a checkpoint at " << s->solver_->paths_done()
         << " paths (epoch " << s->solver_->policy_epoch() << ", policy "
         << s->solver_->policy().description << ")";
    s->Notice(SolveNotice::Kind::kNote, note.str());
    s->PollVerdicts();
    return s;
}

}  // namespace rad
