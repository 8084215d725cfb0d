#include "service/prediction.h"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include "engine/error.h"
#include "engine/linear_solve.h"
#include "engine/variance_prediction.h"
#include "engine/walk.h"

namespace rad::service {
namespace {

using Clock = std::chrono::steady_clock;

PredictionReport Unavailable(const PredictionJob& job, std::string why) {
    PredictionReport r;
    r.state = PredictionReport::State::kUnavailable;
    r.epoch = job.epoch;
    r.note = std::move(why);
    return r;
}

}  // namespace

PredictionJob MakePredictionJob(const rad::Solver& solver) {
    PredictionJob job;
    job.epoch = uint32_t(solver.policy_epoch());
    job.policy = solver.policy();
    job.adaptive = solver.elements() != nullptr;
    const rad::Walker& walker = solver.walker();
    job.estimator = walker.options().estimator;
    job.light_sampling = walker.options().light_sampling;
    const bool every_patch_once = walker.options().start_patches.empty() &&
                                  walker.options().starts == rad::Starts::kUniform;
    if (job.estimator == rad::Estimator::kGathering && !every_patch_once) {
        const size_t n = solver.scene().num_patches();
        const double sweep = double(walker.sweep_paths());
        job.start_share.resize(n);
        for (size_t i = 0; i < n; ++i) {
            job.start_share[i] = double(walker.starts_per_sweep(i)) / sweep;
        }
    }
    return job;
}

PredictionReport ComputePrediction(const LoadedScene& loaded, const PredictionJob& job,
                                   const PredictionLimits& limits, std::stop_token stop) {
    const auto t0 = Clock::now();
    const rad::Scene& scene = loaded.scene;
    const size_t n = scene.num_patches();
    if (job.adaptive) {
        return Unavailable(job,
                           "the closed-form prediction is of per-patch estimates; an "
                           "adaptive solve estimates B on its elements");
    }
    if (n > limits.max_patches) {
        return Unavailable(job, "the scene has " + std::to_string(n) +
                                    " patches, above the server's limit for "
                                    "predictions (--max-predict-patches " +
                                    std::to_string(limits.max_patches) + ")");
    }
    if (job.light_sampling) {
        // Its variance needs per-pair integrals of the MIS weights (README.md, "Gathering
        // with light sampling") that the sparse form factors do not give; a prediction
        // of plain gathering would be wrong by orders of magnitude on small lights.
        return Unavailable(job,
                           "the closed-form prediction does not model light sampling");
    }
    const bool shooting = job.estimator == rad::Estimator::kShooting;
    if (shooting && scene.emitters().empty()) {
        return Unavailable(job, "the scene has no emitters");
    }
    if (!job.start_share.empty() && job.policy.biased()) {
        return Unavailable(job,
                           "the closed forms for gathering from a region or with area "
                           "starts are for uncapped policies, not " +
                               job.policy.description);
    }
    PredictionReport r;
    r.epoch = job.epoch;
    try {
        const rad::SparseRows& f = loaded.analysis->PredictionFormFactors(stop);
        const rad::ReferenceSolution& reference = loaded.analysis->Reference(stop);
        const rad::Prediction even =
            rad::Predict(scene, f, reference, job.policy, job.estimator, {}, stop);
        // Predict spreads a gathering budget evenly over all patches; other start counts
        // reweigh it.
        const rad::Prediction p =
            job.start_share.empty()
                ? even
                : rad::PredictForStartShares(scene, f, job.policy, even, job.start_share,
                                             stop);
        r.rho = p.rho;
        r.rho_fourth = p.rho_fourth;
        r.ratio_ave = p.ratio_ave;
        r.cost = p.cost;
        r.area_variance = p.area_variance;
        r.efficiency = p.efficiency;
        if (job.policy.biased()) {
            r.note =
                "the closed forms are for the uncapped walk: the length cap lowers the "
                "observed variance and cost";
        } else if (!p.variance_exists()) {
            r.note = "the variance is infinite (rho >= 1)";
        } else if (!p.variance_estimate_reliable()) {
            r.note =
                "the observed variance is an unreliable estimate (rho_fourth >= 1) and "
                "need not come near the prediction";
        }
    } catch (const rad::Error& e) {
        if (e.code() == rad::ErrorCode::kResourceExhausted) {
            return Unavailable(
                job, std::string(e.what()) + " (the server's --max-form-factor-bytes)");
        }
        return Unavailable(job, e.what());
    } catch (const std::exception& e) {
        return Unavailable(job, e.what());
    }
    r.state = PredictionReport::State::kReady;
    r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    return r;
}

std::string DescribePrediction(const PredictionReport& r) {
    char buf[400];
    if (r.state == PredictionReport::State::kUnavailable) {
        std::snprintf(buf, sizeof buf, "no prediction for epoch %u: %s", r.epoch,
                      r.note.c_str());
        return buf;
    }
    std::snprintf(buf, sizeof buf,
                  "prediction for epoch %u: rho %.4g, fourth-moment rho %.4g, "
                  "(R^2/alpha)_ave %.4g, cost %.4g rays/path, area-weighted variance "
                  "%.4g per path, efficiency %.4g (%.2f s)%s%s",
                  r.epoch, r.rho, r.rho_fourth, r.ratio_ave, r.cost,
                  r.area_variance.Sum() / 3, r.efficiency, r.seconds,
                  r.note.empty() ? "" : "; ", r.note.c_str());
    return buf;
}

void EpochObserver::Begin(const rad::Solver& solver) {
    const rad::Accumulator& acc = solver.accumulator();
    const size_t n = acc.size();
    sum_.resize(n);
    sum_sq_.resize(n);
    paths_.resize(n);
    for (size_t i = 0; i < n; ++i) {
        sum_[i] = acc.sum(i);
        sum_sq_[i] = acc.sum_sq(i);
        paths_[i] = acc.paths(i);
    }
    rays_ = solver.stats().rays;
    paths_done_ = solver.paths_done();
}

void EpochObserver::Measure(const rad::Solver& solver, Progress* progress) const {
    const rad::Accumulator& acc = solver.accumulator();
    const rad::Scene& scene = solver.scene();
    const uint64_t epoch_paths = solver.paths_done() - paths_done_;
    progress->solve.epoch_paths = epoch_paths;
    progress->observed_cost =
        epoch_paths ? double(solver.stats().rays - rays_) / double(epoch_paths) : 0;
    double area = 0;
    rad::RgbD weighted;
    for (size_t i = 0; i < sum_.size(); ++i) {
        const uint64_t m = acc.paths(i) - paths_[i];
        if (m < 2) continue;  // not estimated in this epoch (yet)
        const rad::RgbD s1 = acc.sum(i) - sum_[i], s2 = acc.sum_sq(i) - sum_sq_[i];
        const double md = double(m);
        for (int c = 0; c < 3; ++c) {
            // Sample variance of the epoch's scores, over m for the variance of their
            // mean.
            const double var = std::max(0.0, (s2[c] - s1[c] * s1[c] / md) / (md - 1));
            weighted[c] += scene.area(i) * var / md;
        }
        area += scene.area(i);
    }
    progress->observed_area_variance =
        area > 0 ? double(epoch_paths) * weighted.Sum() / 3 / area : 0;
}

}  // namespace rad::service
