#include "client/remote_watch.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>

#include "client/console.h"
#include "engine/error.h"
#include "engine/output.h"

namespace rad::cli {
namespace {

using Clock = std::chrono::steady_clock;

std::atomic<bool> g_interrupted{false};

extern "C" void OnInterrupt(int) { g_interrupted = true; }

std::string Duration(double seconds) {
    char buf[32];
    if (seconds < 0) return "?";
    if (seconds < 100)
        std::snprintf(buf, sizeof buf, "%.1f s", seconds);
    else if (seconds < 6000)
        std::snprintf(buf, sizeof buf, "%.1f min", seconds / 60);
    else
        std::snprintf(buf, sizeof buf, "%.1f h", seconds / 3600);
    return buf;
}

// Observed over predicted area-weighted variance of one path; 0 when there is no pair.
double ObservedOverPredicted(const pb::Progress& p) {
    const pb::Prediction& q = p.prediction();
    if (q.state() != pb::Prediction::STATE_READY ||
        q.policy_epoch() != p.policy_epoch() || !(q.area_variance() > 0) ||
        !std::isfinite(q.area_variance())) {
        return 0;
    }
    return p.observed_area_variance() / q.area_variance();
}

// The live progress line on stderr: rewritten in place on a terminal, one line a second
// otherwise.
class ProgressLine {
  public:
    explicit ProgressLine(double delay) : delay_(delay), tty_(isatty(STDERR_FILENO)) {}
    ~ProgressLine() { End(); }
    // Shows `text` unless the line was rewritten less than a second (0.1 s on a terminal)
    // ago; the `final` update of a solve is always shown once the delay has passed.
    void Show(const std::string& text, bool final = false) {
        const double t = Seconds(t0_);
        if (t < delay_) return;
        if (!final && ((!tty_ && t < last_ + 1.0) || (tty_ && t < last_ + 0.1))) return;
        last_ = t;
        if (tty_) {
            std::fprintf(stderr, "\r%s\033[K", text.c_str());
            shown_ = true;
        } else {
            std::fprintf(stderr, "%s\n", text.c_str());
        }
    }
    // Prints a line of its own (an event) without mangling the progress line.
    void Note(const std::string& text) {
        if (shown_) std::fputs("\r\033[K", stderr);
        std::fprintf(stderr, "radiosity: %s\n", text.c_str());
    }
    void End() {
        if (shown_) std::fputc('\n', stderr);
        shown_ = false;
    }

  private:
    const Clock::time_point t0_ = Clock::now();
    const double delay_;
    const bool tty_;
    double last_ = -1e9;
    bool shown_ = false;
};

}  // namespace

rad::SolveProgress FromProto(const pb::Progress& p) {
    rad::SolveProgress s;
    s.batch_index = p.batch_index();
    s.paths = p.paths();
    s.rays = p.rays();
    s.shadow_rays = p.shadow_rays();
    s.escaped_rays = p.escaped_rays();
    s.back_face_hits = p.back_face_hits();
    s.truncated_paths = p.truncated_paths();
    s.mean_path_length = p.mean_path_length();
    s.relative_error = p.relative_standard_error();
    s.region_relative_error = p.region_relative_standard_error();
    s.region = p.region();
    s.region_patches = size_t(p.region_patches());
    s.policy = p.policy();
    s.ratio_ave = p.ratio_ave();
    s.policy_epoch = p.policy_epoch();
    s.epoch_paths = p.epoch_paths();
    s.biased = p.biased();
    s.walk.estimator = p.estimator() == pb::ESTIMATOR_GATHERING
                           ? rad::Estimator::kGathering
                           : rad::Estimator::kShooting;
    s.walk.sampler =
        p.sampler() == pb::SAMPLER_RQMC ? rad::Sampler::kRqmc : rad::Sampler::kRandom;
    s.walk.light_sampling = p.light_sampling();
    s.walk_text = p.walk();
    s.variance.pending = p.variance_pending();
    s.variance.rho = p.rho();
    s.variance.rho_fourth = p.rho_fourth();
    s.variance.estimated = p.rho_estimated();
    s.variance.unreliable = p.variance_unreliable();
    s.variance.warning = p.variance_warning();
    s.elapsed_seconds = p.elapsed_seconds();
    s.eta_seconds = p.eta_seconds();
    s.elements = size_t(p.elements());
    s.leaves = size_t(p.leaves());
    s.refinement_passes = p.refinement_passes();
    return s;
}

const char* StateName(pb::SolveState s) {
    switch (s) {
        case pb::SOLVE_STATE_RUNNING:
            return "running";
        case pb::SOLVE_STATE_PAUSED:
            return "paused";
        case pb::SOLVE_STATE_DONE:
            return "done";
        case pb::SOLVE_STATE_CANCELLED:
            return "cancelled";
        case pb::SOLVE_STATE_FAILED:
            return "failed";
        default:
            return "unknown";
    }
}

std::string ProgressText(const pb::Progress& p, uint64_t max_paths) {
    std::string line = "paths " + Human(double(p.paths()));
    // Two appends, not "/" + Human(...): GCC 12 warns falsely (-Wrestrict) on that.
    if (max_paths) line.append("/").append(Human(double(max_paths)));
    char buf[160];
    std::snprintf(buf, sizeof buf,
                  "  rays %s  %s rays/s  rel.err %.3g  ETA %s  elapsed %s",
                  Human(double(p.rays())).c_str(), Human(p.rays_per_second()).c_str(),
                  p.relative_standard_error(), Duration(p.eta_seconds()).c_str(),
                  Duration(p.elapsed_seconds()).c_str());
    line += buf;
    if (p.leaves() > 0) {
        // An adaptive solve: how far its mesh has been refined.
        std::snprintf(buf, sizeof buf, "  leaves %s (%s elements, %u passes)",
                      Human(double(p.leaves())).c_str(),
                      Human(double(p.elements())).c_str(), p.refinement_passes());
        line += buf;
    }
    if (const double ratio = ObservedOverPredicted(p); ratio > 0) {
        std::snprintf(buf, sizeof buf, "  var obs/pred %.3f", ratio);
        line += buf;
    }
    // Upper case, at the end of the line, so that it is not missed.
    if (p.variance_pending()) {
        line += "  VARIANCE CHECK PENDING";
    } else if (p.rho() >= 1) {
        line += "  INFINITE VARIANCE";
    } else if (p.variance_unreliable()) {
        line += "  VARIANCE UNRELIABLE";
    }
    return line;
}

// The prediction and what was observed beside it, one or two lines of text.
std::string PredictionText(const pb::Progress& p) {
    const pb::Prediction& q = p.prediction();
    char buf[400];
    switch (q.state()) {
        case pb::Prediction::STATE_UNSPECIFIED:
            return "";
        case pb::Prediction::STATE_PENDING:
            return "prediction for epoch " + std::to_string(q.policy_epoch()) +
                   ": still being computed\n";
        case pb::Prediction::STATE_UNAVAILABLE:
            return "prediction for epoch " + std::to_string(q.policy_epoch()) +
                   ": unavailable: " + q.note() + "\n";
        default:
            break;
    }
    std::string text;
    std::snprintf(
        buf, sizeof buf,
        "predicted (epoch %u): cost %.4f rays/path, area-weighted variance %.6g "
        "per path, efficiency %.6g (rho %.4f, fourth-moment rho %.4f)\n",
        q.policy_epoch(), q.cost(), q.area_variance(), q.efficiency(), q.rho(),
        q.rho_fourth());
    text += buf;
    if (q.policy_epoch() == p.policy_epoch() && p.observed_area_variance() > 0) {
        const double v = p.observed_area_variance(), c = p.observed_cost();
        std::snprintf(buf, sizeof buf,
                      "observed  (epoch %u, %llu paths): cost %.4f rays/path, "
                      "area-weighted variance %.6g per path, efficiency %.6g",
                      p.policy_epoch(), (unsigned long long)p.epoch_paths(), c, v,
                      v > 0 && c > 0 ? 1 / (v * c) : 0.0);
        text += buf;
        if (const double ratio = ObservedOverPredicted(p); ratio > 0) {
            std::snprintf(buf, sizeof buf, "; observed/predicted variance %.4f", ratio);
            text += buf;
        }
        text += "\n";
    }
    if (!q.note().empty()) text += "note: " + q.note() + "\n";
    return text;
}

CancelOnInterrupt::CancelOnInterrupt() {
    struct sigaction sa = {};
    sa.sa_handler = OnInterrupt;
    sa.sa_flags = SA_RESETHAND;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &saved_);
}

CancelOnInterrupt::~CancelOnInterrupt() { sigaction(SIGINT, &saved_, nullptr); }

bool CancelOnInterrupt::interrupted() const { return g_interrupted; }

pb::SolveUpdate WatchToEnd(RemoteClient& client, const std::string& id,
                           uint64_t max_paths, double delay, double interval,
                           bool print_events, const CancelOnInterrupt* interrupt,
                           bool print_warnings) {
    ProgressLine line(delay);
    pb::WatchSolveRequest request;
    request.set_solve_id(id);
    request.mutable_patches()->set_none(true);
    request.set_min_interval_seconds(interval);
    bool cancel_sent = false;
    std::string warned;  // the variance warning shown last
    // On the credit stream (Watch's default), so that a terminal paused with Ctrl-S or
    // Ctrl-Z shows the newest progress when it goes on, not a backlog of old lines.
    RemoteSnapshot last = client.Watch(request, [&](const RemoteSnapshot& s) {
        for (const pb::SolveEvent& e : s.head.events()) {
            if (print_events) {
                line.Note("event " + std::to_string(e.sequence()) + " at path " +
                          std::to_string(e.paths()) + ": " + e.description());
            } else if (print_warnings && e.kind() == pb::EVENT_KIND_WARNING) {
                line.Note("warning: " + e.description());
            }
        }
        const pb::Progress& p = s.head.progress();
        if (print_events && p.variance_unreliable() && !p.variance_pending() &&
            p.variance_warning() != warned) {
            warned = p.variance_warning();
            line.Note("warning: " + warned);
        }
        const pb::SolveState state = s.head.state();
        line.Show(ProgressText(p, max_paths), state == pb::SOLVE_STATE_DONE ||
                                                  state == pb::SOLVE_STATE_CANCELLED ||
                                                  state == pb::SOLVE_STATE_FAILED);
        if (interrupt && interrupt->interrupted() && !cancel_sent) {
            cancel_sent = true;
            line.Note("cancelling " + id + " (Ctrl-C again quits at once)");
            try {
                client.CancelSolve(id);
            } catch (const RemoteError&) {
                // it finished meanwhile
            }
        }
        return true;
    });
    line.End();
    return last.head;
}

void WriteFile(const std::string& path, const std::string& bytes) {
    rad::WriteFileBytes(path, bytes);
}

}  // namespace rad::cli
