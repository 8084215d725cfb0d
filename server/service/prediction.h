// File: prediction.h
// What a solve says about the statistics of its policy beyond the running estimate
// (issue 4): whether the policy's variance, and the estimate of it, exist (checked when
// the policy takes effect); the closed-form prediction of its variance and cost per path
// (the engine's Predict and PredictForStartShares on the scene's shared form factors, on
// a background thread); and the same two figures measured on the paths of the current
// policy epoch, so that the predicted and the observed efficiency 1 / (variance x cost)
// can be put side by side. The maths is the engine's (variance_prediction.h); what is
// here turns a solve's state into a job and the engine's answer into a report.
#pragma once

#include <cstdint>
#include <stop_token>
#include <string>
#include <vector>

#include "engine/solver.h"
#include "engine/survival.h"
#include "engine/walk_options.h"
#include "service/scene_store.h"
#include "service/snapshot.h"

namespace rad::service {

// What one epoch's prediction is computed from, taken where the epoch begins.
struct PredictionJob {
    uint32_t epoch = 0;
    rad::SurvivalPolicy policy;
    rad::Estimator estimator = rad::Estimator::kShooting;
    // Gathering with light sampling: the closed forms of the engine's predictions do not
    // model it, so the prediction is unavailable.
    bool light_sampling = false;
    // Gathering: the fraction of paths that start at each patch. Empty when every patch
    // starts equally many (the case the engine's closed forms are written for).
    std::vector<double> start_share;
    // The solve refines adaptive elements: the closed forms, per patch of the discrete
    // system, do not describe it, so the prediction is unavailable.
    bool adaptive = false;
};
// The job for the walk and policy `solver` has now.
PredictionJob MakePredictionJob(const rad::Solver& solver);

struct PredictionLimits {
    size_t max_patches = 0;
};

// Builds the scene's form factors and reference on first use (shared by every solve on
// the scene), then predicts. Returns kUnavailable with the reason for whatever a scene or
// policy makes impossible (too many patches, form factors past the limit, a series that
// does not converge, `stop` requested); it does not throw.
PredictionReport ComputePrediction(const LoadedScene& scene, const PredictionJob& job,
                                   const PredictionLimits& limits, std::stop_token stop);

// One line for events and logs, e.g. "prediction for epoch 1: rho 0.54, ...".
std::string DescribePrediction(const PredictionReport& report);

// The sample statistics of the current policy epoch alone: the accumulator pools all
// epochs, so the epoch's own sums are the pooled ones minus those at its start.
class EpochObserver {
  public:
    // Remembers the sums at the start of an epoch (O(patches) memory).
    void Begin(const rad::Solver& solver);
    // Fills progress->epoch_paths, observed_area_variance and observed_cost with the
    // figures of the paths since Begin (see Progress in the proto for the definitions).
    void Measure(const rad::Solver& solver, Progress* progress) const;

  private:
    std::vector<rad::RgbD> sum_, sum_sq_;
    std::vector<uint64_t> paths_;
    uint64_t rays_ = 0, paths_done_ = 0;
};

}  // namespace rad::service
