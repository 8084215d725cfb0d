#include "service/solve.h"

#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "engine/error.h"
#include "engine/solve_checkpoint.h"
#include "service/cluster_link.h"
#include "service/metrics.h"
#include "service/state_dir.h"

namespace rad::service {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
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

}  // namespace

ThreadShares::ThreadShares(int total, bool whole)
    : total_(std::max(1, total)), whole_(whole) {}

void ThreadShares::Enter() {
    std::lock_guard lock(mu_);
    ++running_;
}

void ThreadShares::Leave() {
    std::lock_guard lock(mu_);
    --running_;
}

int ThreadShares::ShareLocked(int cap) const {
    const int share = whole_ ? total_ : std::max(1, total_ / std::max(1, running_));
    return cap > 0 ? std::min(share, cap) : share;
}

int ThreadShares::ShareFor(int cap) const {
    std::lock_guard lock(mu_);
    return ShareLocked(cap);
}

int ThreadShares::Acquire(int cap, std::stop_token stop) {
    std::unique_lock lock(mu_);
    const uint64_t ticket = next_ticket_++;
    queue_.push_back(ticket);
    const bool ready = freed_.wait(
        lock, stop, [&] { return queue_.front() == ticket && in_use_ < total_; });
    queue_.remove(ticket);
    if (!ready) {
        freed_.notify_all();  // the next in the queue may be first now
        return 0;
    }
    const int share = std::min(ShareLocked(cap), total_ - in_use_);
    in_use_ += share;
    peak_ = std::max(peak_, in_use_);
    lock.unlock();
    freed_.notify_all();  // threads may be left for the next in the queue
    return share;
}

void ThreadShares::Release(int threads) {
    {
        std::lock_guard lock(mu_);
        in_use_ -= threads;
    }
    freed_.notify_all();
}

int ThreadShares::peak_in_use() const {
    std::lock_guard lock(mu_);
    return peak_;
}

rad::SolveOptions CoreOptionsFor(const SolveSettings& settings) {
    rad::SolveOptions options;
    options.walk = settings.walk;  // the core takes the start patches from the region
    options.policy = settings.policy;
    options.clamp = !settings.no_clamp;
    options.region = settings.region_text;
    options.stopping = settings.stopping;
    options.batch_paths = settings.batch_paths;
    options.adaptive = settings.adaptive;
    return options;
}

Solve::Solve(std::string id, std::shared_ptr<const LoadedScene> scene,
             SolveSettings settings, std::vector<std::string> warnings,
             ThreadShares* shares, const SolveRestore* restore)
    : id_(std::move(id)),
      scene_(std::move(scene)),
      settings_(settings),
      grouped_(settings_.adaptive.enabled ? scene_->Grouped() : nullptr),
      shares_(shares) {
    rad::SolveOptions options = CoreOptionsFor(settings_);
    // The variance check shares the solve's threads with its walks.
    options.threads = shares_->ShareFor(settings_.threads);
    rad::SceneAnalysis& analysis = grouped_ ? *grouped_->analysis : *scene_->analysis;
    if (restore) {
        options.stopping = restore->stopping;
        core_ = rad::RestoreSolveState(restore->core, id_, solve_scene(), solve_caster(),
                                       analysis, options);
    } else {
        core_ = std::make_unique<rad::ProgressiveSolve>(solve_scene(), solve_caster(),
                                                        analysis, options);
    }
    stopping_ = options.stopping;
    warnings_ = std::move(warnings);
    state_ = settings_.start_paused ? SolveState::kPaused : SolveState::kRunning;
    if (restore) {
        state_ = restore->state;
        stop_reason_ = restore->stop_reason;
        elapsed_before_ = restore->running_seconds;
        restored_final_ = rad::service::IsFinal(state_);
    }
    const rad::SurvivalPolicy& p = core_->solver().policy();
    std::ostringstream start;
    start << "started: " << rad::Name(settings_.walk.estimator) << ", policy "
          << p.description << " ((R^2/alpha)_ave " << p.ratio_ave << ")";
    if (core_->pilot_paths() > 0) {
        start << " as the pilot of " << settings_.policy.text << " (shooting, "
              << core_->pilot_paths() << " paths)";
    }
    if (grouped_) {
        start << ", adaptive elements (at most " << settings_.adaptive.max_elements
              << " leaves) on the grouped scene (" << solve_scene().num_patches()
              << " patches from " << scene_->scene.num_patches() << ")";
    }
    start << ", seed " << settings_.walk.seed << ", " << DescribeStopping(stopping_)
          << (settings_.region_text.empty() ? "" : ", region " + settings_.region_text)
          << (settings_.predict ? ", with predictions" : "")
          << (settings_.start_paused ? ", paused" : "");
    std::lock_guard lock(mu_);
    AddEvent(EventKind::kStarted, start.str());
    for (const std::string& w : warnings_) AddEvent(EventKind::kWarning, w);
    if (restore) {
        AddEvent(EventKind::kResumed, "restored from the state directory at " +
                                          std::to_string(core_->paths_done()) +
                                          " paths (" + StateName(state_) + ")");
    }
    HandleNotices();  // the policy's warnings, and its verdict if the bounds settle it
    BeginEpoch();
    scene_->solves.fetch_add(1);
}

Solve::~Solve() {
    {
        std::lock_guard lock(mu_);
        if (!rad::service::IsFinal(state_)) {
            cancel_wanted_ = true;
            cancel_reason_ = "the solve was dropped";
            batch_stop_.request_stop();
            change_stop_.request_stop();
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

void Solve::KeepIn(std::shared_ptr<StateDir> dir, std::string request) {
    state_dir_ = std::move(dir);
    request_ = std::move(request);
}

void Solve::ReplicateOn(ClusterLink* link, std::string request) {
    cluster_link_ = link;
    request_ = std::move(request);
}

void Solve::Forget() {
    std::lock_guard lock(checkpoint_mu_);
    forgotten_ = true;
    if (state_dir_) state_dir_->Remove(id_);
}

void Solve::Checkpoint(bool force) {
    if (!state_dir_ || !core_) return;
    const auto now = Clock::now();
    if (!force &&
        std::chrono::duration<double>(now - last_checkpoint_).count() <
            std::max(kSolveCheckpointSeconds, checkpoint_gap_)) {
        return;
    }
    last_checkpoint_ = now;
    SolveRecord r;
    r.id = id_;
    r.scene_id = scene_->id;
    r.request = request_;
    {
        std::lock_guard lock(mu_);
        r.state = state_;
        r.stop_reason = stop_reason_;
        r.running_seconds = RunningSeconds();
        r.stopping = stopping_;
    }
    if (r.state == SolveState::kCancelled && state_dir_->closing()) {
        // Cancelled by the server's shutdown, not by a client: it goes on next time.
        r.state = cancelled_from_;
        r.stop_reason.clear();
    }
    try {
        r.core = rad::SolveStateBytes(*core_);
        std::lock_guard lock(checkpoint_mu_);
        if (!forgotten_) state_dir_->SaveSolve(r);
    } catch (const std::exception& e) {
        spdlog::error("solve checkpoint failed id={} error=\"{}\"", id_, e.what());
    }
    const double cost = std::chrono::duration<double>(Clock::now() - now).count();
    checkpoint_gap_ = kSolveCheckpointCostFactor * cost;
}

void Solve::Start() {
    if (restored_final_) {
        // Nothing to play: its results, once, for whoever asks.
        PublishSnapshot(/*with_patches=*/true);
        core_.reset();
        hub_.Close();
        return;
    }
    // A solve created paused publishes nothing until it is resumed, so its first snapshot
    // carries the (empty) per-patch estimate for whoever asks.
    PublishSnapshot(/*with_patches=*/settings_.start_paused);
    const rad::Scene& s = solve_scene();
    spdlog::info(
        "solve started id={} scene={} patches={} estimator={} policy=\"{}\" seed={} "
        "batch_paths={} threads={} stopping=\"{}\" adaptive={}",
        id_, scene_->id, s.num_patches(), rad::Name(settings_.walk.estimator),
        core_->solver().policy().description, settings_.walk.seed, settings_.batch_paths,
        settings_.threads, DescribeStopping(stopping_), adaptive());
    // An adaptive solve's prediction is unavailable from the start (BeginEpoch): no job
    // ever comes.
    if (settings_.predict && !adaptive()) {
        predictor_ = std::thread([this] { PredictLoop(); });
    }
    Checkpoint(/*force=*/true);  // listed after a crash even before its first batch
    worker_ = std::thread([this] { Run(); });
}

void Solve::BeginEpoch() {
    if (!settings_.predict) return;
    const uint32_t epoch = uint32_t(core_->solver().policy_epoch());
    prediction_arrived_ = false;
    if (adaptive() || scene_->scene.num_patches() > settings_.max_predict_patches) {
        // Says why at once; no baseline either, as nothing would be compared with it.
        PredictionJob job;
        job.epoch = epoch;
        job.adaptive = adaptive();
        prediction_ = ComputePrediction(
            *scene_, job, PredictionLimits{settings_.max_predict_patches}, {});
        prediction_arrived_ = true;
        return;
    }
    observer_.Begin(core_->solver());
    prediction_ = PredictionReport();
    prediction_.state = PredictionReport::State::kPending;
    prediction_.epoch = epoch;
    prediction_job_ = MakePredictionJob(core_->solver());
    predictor_wake_.notify_one();
}

bool Solve::PredictionBusy() const { return prediction_job_ || prediction_running_; }

void Solve::PredictLoop() {
    const PredictionLimits limits{settings_.max_predict_patches};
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
        change_stop_.request_stop();
    }
    wake_.notify_all();
}

void Solve::ChangePolicy(PolicyRequest policy, std::optional<uint64_t> at_paths) {
    rad::SolveChange change;
    change.policy = std::move(policy.spec);
    change.clamp = policy.clamp;
    if (policy.walk) {
        const WalkRequest& w = *policy.walk;
        change.walk =
            rad::WalkChange{w.estimator, w.starts, w.transition, {}, w.light_sampling};
        if (w.region) change.walk->region = w.region->text;
    }
    change.at_paths = at_paths.value_or(0);
    {
        std::lock_guard lock(mu_);
        CheckActive("change the policy of");
        // Not interrupting the batch keeps the switch at a boundary the batch size (or
        // at_paths) fixes, so a run with a policy change is as reproducible as one
        // without.
        pending_change_ = std::move(change);
    }
    wake_.notify_all();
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
    AddEvent(kind, std::move(description), core_ ? core_->paths_done() : 0,
             core_ ? uint32_t(core_->solver().policy_epoch()) : 0);
}

void Solve::AddEvent(EventKind kind, std::string description, uint64_t paths,
                     uint32_t epoch) {
    SolveEvent e;
    e.sequence = uint32_t(events_.size() + 1);
    e.kind = kind;
    e.batch_index = batch_index_;
    e.paths = paths;
    e.policy_epoch = epoch;
    e.description = std::move(description);
    events_.push_back(std::move(e));
    events_view_ = std::make_shared<const std::vector<SolveEvent>>(events_);
}

bool Solve::HandleNotices() {
    bool any = false, new_epoch = false;
    for (rad::SolveNotice& n : core_->TakeNotices()) {
        any = true;
        using Kind = rad::SolveNotice::Kind;
        switch (n.kind) {
            case Kind::kWarning:
                warnings_.push_back(n.text);
                AddEvent(EventKind::kWarning, std::move(n.text), n.paths, n.epoch);
                break;
            case Kind::kWalkChanged:
                spdlog::info("solve walk changed id={} epoch={} \"{}\"", id_, n.epoch,
                             n.text);
                AddEvent(EventKind::kWalkChanged, std::move(n.text), n.paths, n.epoch);
                break;
            case Kind::kPolicyChanged:
                spdlog::info("solve policy changed id={} epoch={} \"{}\"", id_, n.epoch,
                             n.text);
                AddEvent(EventKind::kPolicyChanged, std::move(n.text), n.paths, n.epoch);
                new_epoch = true;
                break;
            case Kind::kNote:
            case Kind::kVerdict:
                spdlog::info("solve note id={} epoch={} \"{}\"", id_, n.epoch, n.text);
                break;
        }
    }
    // Once per boundary, for the epoch now in force (a pilot's end and a scheduled change
    // can land on the same one).
    if (new_epoch) BeginEpoch();
    return any;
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
    const rad::WalkStats& st = core_->solver().stats();
    spdlog::info(
        "solve {} id={} reason=\"{}\" paths={} rays={} seconds={:.3f} error={:.4g} "
        "epochs={}",
        state == SolveState::kCancelled ? "cancelled" : "ended", id_, stop_reason_,
        st.paths, st.rays, RunningSeconds(), core_->RelativeError(),
        core_->solver().policy_epoch() + 1);
}

void Solve::PublishSnapshot(bool with_patches) {
    const auto t0 = Clock::now();
    auto snap = std::make_shared<Snapshot>();
    Progress& p = snap->progress;
    // The batch ended now: update latencies are measured from here.
    p.unix_nanos = std::chrono::duration_cast<std::chrono::nanoseconds>(
                       std::chrono::system_clock::now().time_since_epoch())
                       .count();
    // The core belongs to the worker (or to the constructor, before the worker exists),
    // so it is read without the lock; only the fields clients change need it.
    double running_seconds;
    {
        std::lock_guard lock(mu_);
        running_seconds = RunningSeconds();
    }
    p.solve = core_->Progress(running_seconds);
    p.solve.batch_index = batch_index_;
    p.threads = uint32_t(threads_);
    if (settings_.predict && !adaptive() &&
        scene_->scene.num_patches() <= settings_.max_predict_patches) {
        observer_.Measure(core_->solver(), &p);
    }
    if (adaptive()) {
        UpdateMeshView();
        snap->mesh = mesh_view_;
    }
    if (with_patches) {
        const rad::Solver& solver = core_->solver();
        snap->results =
            std::make_shared<const std::vector<rad::PatchResult>>(solver.Results());
        // An element's estimate is over the paths since its parent was split, so an
        // adaptive solve has no one path count per patch.
        if (adaptive()) {
            snap->element_results = std::make_shared<const std::vector<rad::PatchResult>>(
                core_->ElementResults());
        } else {
            auto paths =
                std::make_shared<std::vector<uint64_t>>(solver.scene().num_patches());
            for (size_t i = 0; i < paths->size(); ++i) {
                (*paths)[i] = solver.accumulator().paths(i);
            }
            snap->paths = std::move(paths);
        }
    }
    {
        std::lock_guard lock(mu_);
        p.prediction = prediction_;
        snap->sequence = ++sequence_;
        snap->state = state_;
        snap->stop_reason = stop_reason_;
        snap->events = events_view_;
        if (rad::service::IsFinal(state_)) p.solve.eta_seconds = 0;
    }
    hub_.Publish(std::move(snap));
    publish_seconds_ = SecondsSince(t0);
}

void Solve::UpdateMeshView() {
    const rad::ElementMesh* mesh = core_->elements();
    // The mesh changes only at a refinement pass (splits, and leaves marked
    // discontinuous), so a view serves every snapshot until the next one.
    if (!mesh || (mesh_view_ && mesh->passes().size() == mesh_passes_)) return;
    auto view = std::make_shared<MeshView>();
    if (mesh_view_) view->blocks = mesh_view_->blocks;
    const uint32_t first = uint32_t(view->size());
    if (first < mesh->size()) {
        auto block = std::make_shared<ElementBlock>();
        block->first = first;
        block->elements.reserve(mesh->size() - first);
        for (uint32_t e = first; e < mesh->size(); ++e) {
            const rad::Element& el = mesh->element(e);
            ElementGeometry g;
            g.parent = el.parent;
            g.patch = el.patch;
            g.level = el.level;
            g.area = el.area;
            if (!el.empty()) g.polygon = mesh->Polygon(e);
            block->elements.push_back(std::move(g));
        }
        view->blocks.push_back(std::move(block));
    }
    view->scene = std::shared_ptr<const rad::Scene>(grouped_, &grouped_->grouping.scene);
    view->mesh = std::make_shared<const rad::ElementMesh>(*mesh);
    view->leaves = mesh->Leaves();
    mesh_passes_ = mesh->passes().size();
    mesh_view_ = std::move(view);
}

void Solve::Run() {
    try {
        if (cluster_link_) {
            // The replicas start from the core's state as it is now, before any batch.
            StoppingRule stopping;
            {
                std::lock_guard lock(mu_);
                stopping = stopping_;
            }
            cluster_ = cluster_link_->Replicate(id_, scene_->id, request_,
                                                rad::SolveStateBytes(*core_), stopping);
            core_->SetShare(cluster_->share());
        }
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
    Checkpoint(/*force=*/true);  // the final state, with the results' sums
    cluster_.reset();            // the replicas go
    core_.reset();  // the final snapshot keeps the results; the accumulators can go
    {
        std::lock_guard lock(mu_);
        predictor_quit_ = true;  // nothing would publish what it found now
    }
    predictor_stop_.request_stop();
    predictor_wake_.notify_all();
    hub_.Close();
}

bool Solve::ApplyRequests(std::unique_lock<std::mutex>& lock) {
    bool changed = false;  // something a paused solve must tell its watchers
    for (;;) {
        if (TakePrediction()) changed = true;
        if (HandleNotices()) changed = true;  // verdicts that came in meanwhile
        if (pending_change_) {
            rad::SolveChange change = std::move(*pending_change_);
            pending_change_.reset();
            // A cancel stops the evaluation (it requests the same source).
            change_stop_ = std::stop_source();
            const std::stop_source stop = change_stop_;
            // The core applies it at its path count (now, if that has passed): evaluating
            // a policy is O(patches), and ray casting for importance, so without the
            // lock, which gRPC threads take.
            lock.unlock();
            if (cluster_) cluster_->ScheduleChange(change);
            core_->ScheduleChange(std::move(change), stop.get_token());
            lock.lock();
            HandleNotices();
            changed = true;
        }
        if (stopping_changed_) {
            stopping_changed_ = false;
            if (cluster_) {
                const StoppingRule stopping = stopping_;
                lock.unlock();  // it may wait for another solve's batch
                cluster_->SetStopping(stopping);
                lock.lock();
            }
            core_->SetStopping(stopping_);
            AddEvent(EventKind::kStoppingChanged,
                     "stopping rule: " + DescribeStopping(stopping_));
            spdlog::info("solve stopping changed id={} stopping=\"{}\"", id_,
                         DescribeStopping(stopping_));
            changed = true;
        }
        if (cancel_wanted_) {
            cancelled_from_ = state_;
            Finish(SolveState::kCancelled, cancel_reason_);
            return false;
        }
        if (pause_wanted_) {
            pause_wanted_ = false;
            LeaveRunning();
            state_ = SolveState::kPaused;
            AddEvent(EventKind::kPaused, "paused");
            spdlog::info("solve paused id={} paths={}", id_, core_->paths_done());
            changed = true;
        }
        if (state_ == SolveState::kPaused) {
            if (changed) {
                lock.unlock();
                PublishSnapshot(/*with_patches=*/true);
                Checkpoint(/*force=*/true);
                lock.lock();
                changed = false;
            }
            auto woken = [&] {
                return cancel_wanted_ || resume_wanted_ || pending_change_ ||
                       stopping_changed_ || prediction_arrived_;
            };
            if (core_->verdict_pending()) {
                // A verdict computed beside the (paused) walks is published when it
                // comes.
                wake_.wait_for(lock, std::chrono::milliseconds(100), woken);
            } else {
                wake_.wait(lock, woken);
            }
            if (resume_wanted_) {
                resume_wanted_ = false;
                state_ = SolveState::kRunning;
                EnterRunning();
                AddEvent(EventKind::kResumed, "resumed");
                spdlog::info("solve resumed id={} paths={}", id_, core_->paths_done());
                // Watchers learn at once, not after the next batch.
                lock.unlock();
                PublishSnapshot(/*with_patches=*/false);
                lock.lock();
            }
            continue;
        }
        // Running: does a stopping rule hold?
        std::string reason = core_->StopReason(RunningSeconds());
        if (!reason.empty()) {
            Finish(SolveState::kDone, std::move(reason));
            return false;
        }
        return true;
    }
}

void Solve::RunLoop() {
    std::optional<tbb::task_arena> arena;
    int arena_threads = 0;
    std::unique_lock lock(mu_);
    if (state_ == SolveState::kRunning) EnterRunning();
    while (ApplyRequests(lock)) {
        batch_stop_ = std::stop_source();
        std::stop_source stop = batch_stop_;
        const double seconds_before = RunningSeconds();
        lock.unlock();

        // Queued here while other solves hold every thread; a cancel or pause ends the
        // wait (the batch then stops at once).
        const int threads = shares_->Acquire(settings_.threads, stop.get_token());
        if (threads == 0) {
            lock.lock();
            continue;
        }
        threads_ = threads;
        if (!arena || arena_threads != threads_) {
            arena.emplace(threads_);
            arena_threads = threads_;
        }
        const BatchMeter meter(core_->paths_done(), core_->solver().stats());
        if (cluster_) {
            // Played with every rank, whole: a pause or a cancel waits for its end (the
            // replicas could not stop where this rank does).
            std::unique_lock held = cluster_->BeginBatch(seconds_before);
            try {
                arena->execute([&] { core_->RunBatch({}, seconds_before); });
            } catch (const std::exception& e) {
                cluster_link_->Abort("solve " + id_ + " failed in a batch: " + e.what());
            } catch (...) {
                cluster_link_->Abort("solve " + id_ + " failed in a batch");
            }
        } else {
            try {
                arena->execute(
                    [&] { core_->RunBatch(stop.get_token(), seconds_before); });
            } catch (...) {
                shares_->Release(threads);
                throw;
            }
        }
        meter.End(core_->paths_done(), core_->solver().stats());
        shares_->Release(threads);
        lock.lock();
        ++batch_index_;
        HandleNotices();  // what the core applied at the new boundary
        lock.unlock();
        PublishSnapshot(hub_.TakePatchDemand());
        Checkpoint(/*force=*/false);
        core_->SetBatchOverhead(publish_seconds_);
        lock.lock();
    }
    // The final update carries the verdicts and the prediction for the last epoch, even
    // when the solve ended before they were ready.
    if (state_ == SolveState::kDone) {
        lock.unlock();
        core_->WaitForVerdicts(predictor_stop_.get_token());
        lock.lock();
        HandleNotices();
        wake_.wait(lock, [&] { return !PredictionBusy() || predictor_quit_; });
    }
    TakePrediction();
    lock.unlock();
    PublishSnapshot(/*with_patches=*/true);
}

}  // namespace rad::service
