#include "service/solve.h"

#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "engine/error.h"

namespace rad::service {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

const char* EstimatorName(rad::Estimator e) {
    return e == rad::Estimator::kShooting ? "shooting" : "gathering";
}

std::string DescribeWalk(const rad::WalkOptions& w, const std::string& region,
                         size_t region_patches) {
    std::ostringstream s;
    const bool gathering = w.estimator == rad::Estimator::kGathering;
    s << EstimatorName(w.estimator);
    if (gathering) {
        s << (w.starts == rad::Starts::kArea ? ", area starts" : ", uniform starts");
    }
    s << (w.transition == rad::Transition::kContinuous ? ", continuous transitions"
                                                       : ", discrete transitions");
    if (!region.empty()) {
        s << (gathering ? ", from region " : ", region ") << region << " ("
          << region_patches << " patches" << (gathering ? ")" : ", for reports)");
    }
    return s.str();
}

std::string DescribeStopping(const StoppingRule& r) {
    std::ostringstream s;
    const char* sep = "";
    if (r.max_paths) s << sep << "path budget " << r.max_paths, sep = ", ";
    if (r.max_seconds > 0)
        s << sep << "time budget " << r.max_seconds << " s", sep = ", ";
    if (r.target_relative_error > 0) {
        s << sep << "target relative error " << r.target_relative_error, sep = ", ";
    }
    if (!*sep) s << "no stopping rule (runs until cancelled)";
    return s.str();
}

// First batch of an automatic solve: small, so that the first update comes quickly and
// the throughput it measures sizes the next one.
constexpr uint64_t kFirstAutoBatch = 4 * rad::kChunkPaths;
constexpr uint64_t kMaxAutoBatch = uint64_t(1) << 24;
// Shooting paths before a target error may end a solve: every path counts for every
// patch, but an error estimated from a handful of paths is itself too noisy to trust.
constexpr uint64_t kMinShootingPathsForTarget = 512;

}  // namespace

ThreadShares::ThreadShares(int total) : total_(std::max(1, total)) {}

void ThreadShares::Enter() {
    std::lock_guard lock(mu_);
    ++running_;
}

void ThreadShares::Leave() {
    std::lock_guard lock(mu_);
    --running_;
}

int ThreadShares::ShareFor(int cap) const {
    std::lock_guard lock(mu_);
    int share = std::max(1, total_ / std::max(1, running_));
    return cap > 0 ? std::min(share, cap) : share;
}

Solve::Solve(std::string id, std::shared_ptr<const LoadedScene> scene,
             SolveSettings settings, rad::SurvivalPolicy policy,
             std::vector<std::string> warnings, ThreadShares* shares)
    : id_(std::move(id)), scene_(std::move(scene)), settings_(settings), shares_(shares) {
    solver_ = std::make_unique<rad::Solver>(scene_->scene, *scene_->caster,
                                            settings_.walk, std::move(policy));
    const bool gathering = settings_.walk.estimator == rad::Estimator::kGathering;
    const uint64_t sweep = solver_->walker().sweep_paths();
    const StoppingRule& rule = settings_.stopping;
    if (gathering && rule.max_paths > 0 && rule.max_paths < sweep) {
        ThrowInvalid("gathering on this scene needs a path budget of at least " +
                     std::to_string(sweep) +
                     " paths, so that every patch gets a path (got " +
                     std::to_string(rule.max_paths) + ")");
    }
    // A variance needs two paths per patch; before that the error would read as zero.
    min_paths_for_target_ = gathering ? 2 * sweep : kMinShootingPathsForTarget;
    stopping_ = rule;
    warnings_ = std::move(warnings);
    state_ = settings_.start_paused ? SolveState::kPaused : SolveState::kRunning;
    region_text_ = settings_.region_text;
    region_patches_ = settings_.region_patches;
    // Off the gRPC threads (StartSolve builds a solve on a job thread), and before the
    // first snapshot, so that the StartSolve response and every update carry it.
    variance_ = CheckPolicyVariance(*scene_, solver_->policy());
    if (variance_.unreliable) warnings_.push_back(variance_.warning);
    const rad::SurvivalPolicy& p = solver_->policy();
    std::ostringstream start;
    start << "started: " << EstimatorName(settings_.walk.estimator) << ", policy "
          << p.description << " ((R^2/alpha)_ave " << p.ratio_ave << "), seed "
          << settings_.walk.seed << ", " << DescribeStopping(rule)
          << (region_text_.empty() ? "" : ", region " + region_text_)
          << (settings_.predict ? ", with predictions" : "")
          << (settings_.start_paused ? ", paused" : "");
    AddEvent(EventKind::kStarted, start.str());
    for (const std::string& w : warnings_) AddEvent(EventKind::kWarning, w);
    {
        std::lock_guard lock(mu_);
        BeginEpoch();
    }
    scene_->solves.fetch_add(1);
}

Solve::~Solve() {
    {
        std::lock_guard lock(mu_);
        if (!rad::service::IsFinal(state_)) {
            cancel_wanted_ = true;
            cancel_reason_ = "the solve was dropped";
            batch_stop_.request_stop();
        }
        predictor_quit_ = true;
    }
    predictor_stop_.request_stop();
    wake_.notify_all();
    predictor_wake_.notify_all();
    Join();
    if (predictor_.joinable()) predictor_.join();
    hub_.Close();
    scene_->solves.fetch_sub(1);
}

void Solve::Start() {
    // A solve created paused publishes nothing until it is resumed, so its first snapshot
    // carries the (empty) per-patch estimate for whoever asks.
    PublishSnapshot(/*with_patches=*/settings_.start_paused);
    const rad::Scene& s = scene_->scene;
    spdlog::info(
        "solve started id={} scene={} patches={} estimator={} policy=\"{}\" seed={} "
        "batch_paths={} threads={} stopping=\"{}\"",
        id_, scene_->id, s.num_patches(), EstimatorName(settings_.walk.estimator),
        solver_->policy().description, settings_.walk.seed, settings_.batch_paths,
        settings_.threads, DescribeStopping(stopping_));
    if (settings_.predict) predictor_ = std::thread([this] { PredictLoop(); });
    worker_ = std::thread([this] { Run(); });
}

void Solve::BeginEpoch() {
    if (!settings_.predict) return;
    const uint32_t epoch = uint32_t(solver_->policy_epoch());
    prediction_arrived_ = false;
    if (scene_->scene.num_patches() > settings_.max_predict_patches) {
        // Says why at once; no baseline either, as nothing would be compared with it.
        PredictionJob job;
        job.epoch = epoch;
        prediction_ = ComputePrediction(*scene_, job,
                                        PredictionLimits{settings_.max_predict_patches,
                                                         settings_.max_form_factor_bytes},
                                        {});
        prediction_arrived_ = true;
        return;
    }
    observer_.Begin(*solver_);
    prediction_ = PredictionReport();
    prediction_.state = PredictionReport::State::kPending;
    prediction_.epoch = epoch;
    prediction_job_ = MakePredictionJob(*solver_);
    predictor_wake_.notify_one();
}

bool Solve::PredictionBusy() const { return prediction_job_ || prediction_running_; }

void Solve::PredictLoop() {
    const PredictionLimits limits{settings_.max_predict_patches,
                                  settings_.max_form_factor_bytes};
    std::unique_lock lock(mu_);
    for (;;) {
        predictor_wake_.wait(lock, [&] { return predictor_quit_ || prediction_job_; });
        if (predictor_quit_) return;
        PredictionJob job = std::move(*prediction_job_);
        prediction_job_.reset();
        prediction_running_ = true;
        // It shares the solve's threads: the walks slow down while it runs, no more.
        const int threads = shares_->ShareFor(settings_.threads);
        lock.unlock();
        PredictionReport report;
        tbb::task_arena arena(threads);
        arena.execute([&] {
            report = ComputePrediction(*scene_, job, limits, predictor_stop_.get_token());
        });
        spdlog::info("solve prediction id={} {}", id_, DescribePrediction(report));
        lock.lock();
        prediction_running_ = false;
        // A report for an epoch that has ended meanwhile is of no use to anyone.
        if (!prediction_job_ && report.epoch == prediction_.epoch) {
            prediction_ = std::move(report);
            prediction_arrived_ = true;
        }
        wake_.notify_all();
    }
}

bool Solve::TakePrediction() {
    if (!prediction_arrived_) return false;
    prediction_arrived_ = false;
    AddEvent(EventKind::kPrediction, DescribePrediction(prediction_));
    return true;
}

void Solve::Join() {
    if (worker_.joinable() && worker_.get_id() != std::this_thread::get_id())
        worker_.join();
}

bool Solve::IsFinal() const {
    std::lock_guard lock(mu_);
    return rad::service::IsFinal(state_);
}

Solve::Status Solve::GetStatus() const {
    std::lock_guard lock(mu_);
    return {state_, stopping_, hub_.Latest(), warnings_};
}

void Solve::CheckActive(const char* what) const {
    if (rad::service::IsFinal(state_)) {
        throw rad::Error(
            ErrorCode::kFailedPrecondition,
            id_ + " has finished (" + StateName(state_) + "); cannot " + what + " it");
    }
}

void Solve::Pause() {
    {
        std::lock_guard lock(mu_);
        CheckActive("pause");
        if ((state_ == SolveState::kPaused && !resume_wanted_) || pause_wanted_) {
            throw rad::Error(ErrorCode::kFailedPrecondition, id_ + " is already paused");
        }
        if (resume_wanted_) {
            resume_wanted_ = false;  // a resume not yet applied: stay paused
        } else {
            pause_wanted_ = true;
            batch_stop_.request_stop();
        }
    }
    wake_.notify_all();
}

void Solve::Resume() {
    {
        std::lock_guard lock(mu_);
        CheckActive("resume");
        if (pause_wanted_) {
            pause_wanted_ = false;  // a pause not yet applied: keep running
        } else if (state_ != SolveState::kPaused || resume_wanted_) {
            throw rad::Error(ErrorCode::kFailedPrecondition,
                             id_ + " is not paused (" + StateName(state_) + ")");
        } else {
            resume_wanted_ = true;
        }
    }
    wake_.notify_all();
}

void Solve::Cancel(const std::string& reason) {
    {
        std::lock_guard lock(mu_);
        CheckActive("cancel");
        cancel_wanted_ = true;
        cancel_reason_ = reason;
        batch_stop_.request_stop();
    }
    wake_.notify_all();
}

void Solve::ChangePolicy(PolicyRequest policy, std::optional<uint64_t> at_paths) {
    {
        std::lock_guard lock(mu_);
        CheckActive("change the policy of");
        // Not interrupting the batch keeps the switch at a boundary the batch size (or
        // at_paths) fixes, so a run with a policy change is as reproducible as one
        // without.
        pending_policy_ = std::move(policy);
        pending_policy_at_ = at_paths.value_or(0);
    }
    wake_.notify_all();
}

bool Solve::PolicyDue() const {
    return pending_policy_ && solver_->paths_done() >= pending_policy_at_;
}

void Solve::ChangeStopping(std::optional<uint64_t> max_paths,
                           std::optional<double> max_seconds,
                           std::optional<double> target_relative_error) {
    {
        std::lock_guard lock(mu_);
        CheckActive("change the stopping rule of");
        if (max_paths) stopping_.max_paths = *max_paths;
        if (max_seconds) stopping_.max_seconds = *max_seconds;
        if (target_relative_error)
            stopping_.target_relative_error = *target_relative_error;
        stopping_changed_ = true;
    }
    wake_.notify_all();
}

void Solve::AddEvent(EventKind kind, std::string description) {
    SolveEvent e;
    e.sequence = uint32_t(events_.size() + 1);
    e.kind = kind;
    e.batch_index = batch_index_;
    e.paths = solver_ ? solver_->paths_done() : 0;
    e.policy_epoch = solver_ ? uint32_t(solver_->policy_epoch()) : 0;
    e.description = std::move(description);
    events_.push_back(std::move(e));
    events_view_ = std::make_shared<const std::vector<SolveEvent>>(events_);
}

double Solve::RunningSeconds() const {
    double t = elapsed_before_;
    if (running_since_) t += SecondsSince(*running_since_);
    return t;
}

void Solve::EnterRunning() {
    running_since_ = Clock::now();
    shares_->Enter();
}

void Solve::LeaveRunning() {
    if (!running_since_) return;
    elapsed_before_ += SecondsSince(*running_since_);
    running_since_.reset();
    shares_->Leave();
}

void Solve::Finish(SolveState state, std::string reason) {
    LeaveRunning();
    state_ = state;
    stop_reason_ = std::move(reason);
    AddEvent(EventKind::kFinished, std::string(StateName(state)) + ": " + stop_reason_);
    const rad::WalkStats& st = solver_->stats();
    spdlog::info(
        "solve {} id={} reason=\"{}\" paths={} rays={} seconds={:.3f} rse={:.4g} "
        "epochs={}",
        state == SolveState::kCancelled ? "cancelled" : "ended", id_, stop_reason_,
        st.paths, st.rays, RunningSeconds(), latest_rse_, solver_->policy_epoch() + 1);
}

void Solve::PublishSnapshot(bool with_patches) {
    const auto t0 = Clock::now();
    auto snap = std::make_shared<Snapshot>();
    Progress& p = snap->progress;
    // The batch ended now: update latencies are measured from here.
    p.unix_nanos = std::chrono::duration_cast<std::chrono::nanoseconds>(
                       std::chrono::system_clock::now().time_since_epoch())
                       .count();
    // The solver belongs to the worker (or to Start, before the worker exists), so it is
    // read without the lock; only the fields clients change need it.
    const rad::WalkStats& st = solver_->stats();
    p.batch_index = batch_index_;
    p.paths = solver_->paths_done();
    p.rays = st.rays;
    p.escaped_rays = st.escaped;
    p.back_face_hits = st.back_faces;
    p.truncated_paths = st.truncated;
    p.relative_standard_error = latest_rse_ = solver_->RelativeStandardError();
    p.policy = solver_->policy().description;
    p.ratio_ave = solver_->policy().ratio_ave;
    p.biased = solver_->policy().biased();
    p.policy_epoch = uint32_t(solver_->policy_epoch());
    p.threads = uint32_t(threads_);
    p.variance = variance_;
    if (!inherited_warning_.empty()) {
        p.variance.unreliable = true;
        p.variance.warning +=
            (p.variance.warning.empty() ? "" : "; ") + inherited_warning_;
    }
    const rad::WalkOptions& walk = solver_->walker().options();
    p.estimator = walk.estimator;
    p.walk = DescribeWalk(walk, region_text_, region_patches_.size());
    p.region = region_text_;
    p.region_patches = region_patches_.size();
    p.epoch_paths = p.paths - epoch_start_paths_;
    if (!region_patches_.empty()) {
        p.region_relative_standard_error =
            solver_->RelativeStandardError(region_patches_);
    }
    if (settings_.predict &&
        scene_->scene.num_patches() <= settings_.max_predict_patches) {
        observer_.Measure(*solver_, &p);
    }
    if (with_patches) {
        snap->results =
            std::make_shared<const std::vector<rad::PatchResult>>(solver_->Results());
        auto paths =
            std::make_shared<std::vector<uint64_t>>(solver_->scene().num_patches());
        for (size_t i = 0; i < paths->size(); ++i) {
            (*paths)[i] = solver_->accumulator().paths(i);
        }
        snap->paths = std::move(paths);
    }
    {
        std::lock_guard lock(mu_);
        p.prediction = prediction_;
        snap->sequence = ++sequence_;
        snap->state = state_;
        snap->stop_reason = stop_reason_;
        snap->events = events_view_;
        p.elapsed_seconds = RunningSeconds();
        // ETA to the first rule that will hold, at the rate so far.
        const double rate = p.elapsed_seconds > 0 ? p.paths / p.elapsed_seconds : 0;
        double eta = std::numeric_limits<double>::infinity();
        if (stopping_.max_seconds > 0) {
            eta = std::min(eta, std::max(0.0, stopping_.max_seconds - p.elapsed_seconds));
        }
        if (rate > 0 && stopping_.max_paths > 0) {
            eta = std::min(
                eta, double(stopping_.max_paths > p.paths ? stopping_.max_paths - p.paths
                                                          : 0) /
                         rate);
        }
        if (rate > 0 && stopping_.target_relative_error > 0 &&
            p.relative_standard_error > 0) {
            const double ratio =
                p.relative_standard_error / stopping_.target_relative_error;
            const double needed =
                double(std::max(p.paths, min_paths_for_target_)) * ratio * ratio;
            eta = std::min(eta, std::max(0.0, needed - double(p.paths)) / rate);
        }
        p.eta_seconds = rad::service::IsFinal(state_) ? 0 : std::isfinite(eta) ? eta : -1;
    }
    hub_.Publish(std::move(snap));
    publish_seconds_ = SecondsSince(t0);
}

void Solve::Run() {
    try {
        RunLoop();
    } catch (...) {
        std::string message = "internal error";
        try {
            throw;
        } catch (const std::exception& e) {
            message = e.what();
        } catch (...) {
        }
        {
            std::lock_guard lock(mu_);
            Finish(SolveState::kFailed, "error: " + message);
        }
        spdlog::error("solve failed id={} error=\"{}\"", id_, message);
        PublishSnapshot(/*with_patches=*/true);
    }
    solver_.reset();  // the final snapshot keeps the results; the accumulators can go
    {
        std::lock_guard lock(mu_);
        predictor_quit_ = true;  // nothing would publish what it found now
    }
    predictor_stop_.request_stop();
    predictor_wake_.notify_all();
    hub_.Close();
}

Solve::PreparedChange Solve::PrepareChange(PolicyRequest request) const {
    PreparedChange c;
    if (request.walk) {
        const WalkRequest& r = *request.walk;
        rad::WalkOptions w = solver_->walker().options();
        if (r.estimator) w.estimator = *r.estimator;
        if (r.starts) w.starts = *r.starts;
        if (r.transition) w.transition = *r.transition;
        c.region_text = region_text_;
        c.region_patches = region_patches_;
        if (r.region) {
            // Shooting ignores start patches; keeping them lets a later switch back to
            // gathering find the region in force.
            w.start_patches = r.region->patches;
            c.region_text = r.region->text;
            c.region_patches = r.region->patches;
        }
        c.walk = std::move(w);
    }
    c.kept = request.keep_policy;
    if (request.keep_policy) {
        c.policy = solver_->policy();
    } else if (request.policy) {
        c.policy = std::move(*request.policy);
    } else {
        // radiosity-driven: alpha from the estimate of b the solve has now.
        const std::vector<rad::RgbD> reflected = solver_->ReflectedEstimate();
        rad::PolicyContext context;
        context.reflected = &reflected;
        c.policy = rad::MakeSurvivalPolicy(scene_->scene, request.deferred, request.clamp,
                                           context);
    }
    c.variance = CheckPolicyVariance(*scene_, c.policy);
    return c;
}

void Solve::ApplyChange(PreparedChange c) {
    const uint64_t paths = solver_->paths_done();
    if (variance_.unreliable && paths > epoch_start_paths_ &&
        inherited_warning_.empty()) {
        // The pooled variance is sum_e n_e Var_e / n^2: one epoch without a finite
        // (or estimable) Var_e that played paths spoils it for good.
        std::ostringstream w;
        w << "epoch " << solver_->policy_epoch() << " (policy "
          << solver_->policy().description << ", paths " << epoch_start_paths_ << " to "
          << paths << ") had rho " << variance_.rho << ", fourth-moment rho "
          << variance_.rho_fourth
          << " and its samples stay in the pooled estimate, so the reported variance "
             "stays UNRELIABLE";
        inherited_warning_ = w.str();
    }
    if (c.walk) {
        solver_->SetWalkOptions(*c.walk);
        region_text_ = std::move(c.region_text);
        region_patches_ = std::move(c.region_patches);
        if (c.walk->estimator == rad::Estimator::kGathering) {
            // The target error waits until every start patch has two paths of its own.
            min_paths_for_target_ = std::max(min_paths_for_target_,
                                             paths + 2 * solver_->walker().sweep_paths());
        }
    }
    std::vector<std::string> warnings;
    if (!c.kept) {
        warnings = c.policy.Warnings();
        if (c.variance.unreliable) warnings.push_back(c.variance.warning);
    }
    solver_->SetPolicy(std::move(c.policy));
    variance_ = std::move(c.variance);
    epoch_start_paths_ = paths;
    const rad::SurvivalPolicy& p = solver_->policy();
    if (c.walk) {
        const std::string walk =
            DescribeWalk(*c.walk, region_text_, region_patches_.size());
        AddEvent(EventKind::kWalkChanged,
                 "walk " + walk + " from path " + std::to_string(paths) + " (epoch " +
                     std::to_string(solver_->policy_epoch()) + ")");
        spdlog::info("solve walk changed id={} epoch={} walk=\"{}\" paths={}", id_,
                     solver_->policy_epoch(), walk, paths);
    }
    std::ostringstream d;
    d << "policy " << p.description << " from path " << paths << " (epoch "
      << solver_->policy_epoch() << ", (R^2/alpha)_ave " << p.ratio_ave << ")";
    AddEvent(EventKind::kPolicyChanged, d.str());
    for (std::string& w : warnings) {
        warnings_.push_back(w);
        AddEvent(EventKind::kWarning, std::move(w));
    }
    spdlog::info(
        "solve policy changed id={} epoch={} policy=\"{}\" ratio_ave={:.4f} rho={:.4g} "
        "rho_fourth={:.4g} paths={}",
        id_, solver_->policy_epoch(), p.description, p.ratio_ave, variance_.rho,
        variance_.rho_fourth, paths);
    BeginEpoch();
}

bool Solve::ApplyRequests(std::unique_lock<std::mutex>& lock) {
    bool changed = false;  // something a paused solve must tell its watchers
    for (;;) {
        if (TakePrediction()) changed = true;
        if (PolicyDue()) {
            PolicyRequest request = std::move(*pending_policy_);
            pending_policy_.reset();
            changed = true;
            const std::string text = request.keep_policy ? "in force"
                                     : request.policy    ? request.policy->description
                                                         : request.deferred.text;
            const bool with_walk = request.walk.has_value();
            // Evaluating a policy and checking its variance take O(patches), and ray
            // casting when the bounds fail: without the lock, which gRPC threads take.
            lock.unlock();
            std::optional<PreparedChange> change;
            std::string error;
            try {
                change = PrepareChange(std::move(request));
            } catch (const rad::Error& e) {
                error = e.what();
            }
            lock.lock();
            if (!change) {
                AddEvent(EventKind::kWarning,
                         "policy " + text + " not applied" +
                             (with_walk ? " (nor the walk change)" : "") + ": " + error);
                spdlog::warn("solve policy not applied id={} policy=\"{}\" error=\"{}\"",
                             id_, text, error);
                continue;
            }
            ApplyChange(std::move(*change));
        }
        if (stopping_changed_) {
            stopping_changed_ = false;
            AddEvent(EventKind::kStoppingChanged,
                     "stopping rule: " + DescribeStopping(stopping_));
            spdlog::info("solve stopping changed id={} stopping=\"{}\"", id_,
                         DescribeStopping(stopping_));
            changed = true;
        }
        if (cancel_wanted_) {
            Finish(SolveState::kCancelled, cancel_reason_);
            return false;
        }
        if (pause_wanted_) {
            pause_wanted_ = false;
            LeaveRunning();
            state_ = SolveState::kPaused;
            AddEvent(EventKind::kPaused, "paused");
            spdlog::info("solve paused id={} paths={}", id_, solver_->paths_done());
            changed = true;
        }
        if (state_ == SolveState::kPaused) {
            if (changed) {
                lock.unlock();
                PublishSnapshot(/*with_patches=*/true);
                lock.lock();
                changed = false;
            }
            wake_.wait(lock, [&] {
                return cancel_wanted_ || resume_wanted_ || PolicyDue() ||
                       stopping_changed_ || prediction_arrived_;
            });
            if (resume_wanted_) {
                resume_wanted_ = false;
                state_ = SolveState::kRunning;
                EnterRunning();
                AddEvent(EventKind::kResumed, "resumed");
                spdlog::info("solve resumed id={} paths={}", id_, solver_->paths_done());
                // Watchers learn at once, not after the next batch.
                lock.unlock();
                PublishSnapshot(/*with_patches=*/false);
                lock.lock();
            }
            continue;
        }
        // Running: does a stopping rule hold?
        const uint64_t paths = solver_->paths_done();
        const StoppingRule& r = stopping_;
        if (r.max_paths > 0 && paths >= r.max_paths) {
            Finish(SolveState::kDone,
                   "path budget reached (" + std::to_string(paths) + " paths)");
            return false;
        }
        if (r.max_seconds > 0 && RunningSeconds() >= r.max_seconds) {
            Finish(SolveState::kDone, "time budget reached");
            return false;
        }
        if (r.target_relative_error > 0 && paths >= min_paths_for_target_ &&
            latest_rse_ <= r.target_relative_error) {
            std::ostringstream d;
            d << "target relative error reached (" << latest_rse_
              << " <= " << r.target_relative_error << ")";
            Finish(SolveState::kDone, d.str());
            return false;
        }
        return true;
    }
}

void Solve::RunLoop() {
    std::optional<tbb::task_arena> arena;
    int arena_threads = 0;
    uint64_t auto_batch = kFirstAutoBatch;
    std::unique_lock lock(mu_);
    if (state_ == SolveState::kRunning) EnterRunning();
    while (ApplyRequests(lock)) {
        uint64_t n = settings_.batch_paths ? settings_.batch_paths : auto_batch;
        const StoppingRule rule = stopping_;
        const uint64_t done_before = solver_->paths_done();
        if (rule.max_paths > 0) n = std::min(n, rule.max_paths - done_before);
        if (pending_policy_ && pending_policy_at_ > done_before) {
            n = std::min(n,
                         pending_policy_at_ - done_before);  // end a batch at the switch
        }
        batch_stop_ = std::stop_source();
        std::stop_source stop = batch_stop_;
        const double seconds_before = RunningSeconds();
        lock.unlock();

        threads_ = shares_->ShareFor(settings_.threads);
        if (!arena || arena_threads != threads_) {
            arena.emplace(threads_);
            arena_threads = threads_;
        }
        const auto t0 = Clock::now();
        auto on_chunk = [&](uint64_t) {
            if (rule.max_seconds > 0 &&
                seconds_before + SecondsSince(t0) >= rule.max_seconds) {
                stop.request_stop();
            }
        };
        arena->execute([&] { solver_->RunBatch(n, stop.get_token(), on_chunk); });
        const double batch_seconds = SecondsSince(t0);
        const uint64_t played = solver_->paths_done() - done_before;
        ++batch_index_;
        PublishSnapshot(hub_.TakePatchDemand());

        if (!settings_.batch_paths && played == n && batch_seconds > 0) {
            // Size the next batch for kAutoBatchSeconds (or 20 times the snapshot's cost,
            // for scenes so large that computing a snapshot takes a while), growing at
            // most 8-fold per batch, in whole chunks.
            const double target = std::max(kAutoBatchSeconds, 20 * publish_seconds_);
            double want =
                std::min(double(8 * auto_batch), played / batch_seconds * target);
            auto_batch =
                std::clamp<uint64_t>(uint64_t(want) / rad::kChunkPaths * rad::kChunkPaths,
                                     rad::kChunkPaths, kMaxAutoBatch);
        }
        lock.lock();
    }
    // The final update carries the prediction for the last epoch, even when the solve
    // ended before it was ready.
    if (state_ == SolveState::kDone) {
        wake_.wait(lock, [&] { return !PredictionBusy() || predictor_quit_; });
    }
    TakePrediction();
    lock.unlock();
    PublishSnapshot(/*with_patches=*/true);
}

}  // namespace rad::service
