// File: variance_prediction.h
// The closed-form statistics of a policy before any walk is played: the variance of one
// path's score per patch for shooting and gathering, the expected rays per path, and the
// efficiency 1 / (variance x cost) they give (README.md, "The method", "Variances"). All
// of it is computed on the sparse form factors and the reference solution, so a policy
// can be judged, or two compared, in a fraction of the time a measurement would take.
#pragma once

#include <cstdint>
#include <span>
#include <stop_token>
#include <vector>

#include "engine/linear_solve.h"
#include "engine/scene.h"
#include "engine/sparse_form_factors.h"
#include "engine/survival.h"
#include "engine/vec.h"
#include "engine/walk_options.h"

namespace rad {

// Predicted statistics of one policy, per channel and summarised over the scene.
struct Prediction {
    std::vector<RgbD> variance;  // of one path's score, per patch
    RgbD area_variance;          // sum_i A_i Var_i / A_T (of B_i, one path)
    double cost = 0;             // expected rays per path
    double efficiency = 0;       // 1 / (mean over channels of area_variance x cost)
    double rho = 0;              // max over channels of rho(diag(R^2/alpha) F)
    double rho_fourth = 0;       // max over channels of rho(diag(R^4/alpha^3) F)
    double ratio_ave = 0;        // (R^2/alpha)_ave, for comparison with rho
    bool variance_exists() const { return rho < 1; }
    bool variance_estimate_reliable() const { return rho_fourth < 1; }
};

struct PredictOptions {
    // Analog walks per patch on the sparse chain to estimate lambda_i, the expected
    // returns of a particle leaving i (the one term with no cheap linear-solve form).
    uint32_t return_walks_per_patch = 2000;
    uint64_t seed = 0x1a3b;
};

// Closed-form variances for `estimator` (shooting with p_s proportional to power summed
// over channels; gathering with every path started at its patch) under `policy`, using
// the reference B for b. A policy with rho >= 1 gets infinite variances. On a large scene
// this takes seconds (shooting's return walks most), so `stop` is polled throughout;
// throws rad::Error: kCancelled when it is requested, kFailedPrecondition if a series
// does not converge.
Prediction Predict(const Scene& scene, const SparseRows& f,
                   const ReferenceSolution& reference, const SurvivalPolicy& policy,
                   Estimator estimator, const PredictOptions& options = {},
                   std::stop_token stop = {});

// Gathering whose paths do not start equally often at every patch (from a region, or with
// area starts), from the prediction `even` for every patch started alike: a patch that
// gets a share w_i = start_share[i] of the paths has variance of the mean Var_i / (w_i P)
// after P paths, and a path costs what a path from its start patch costs on average.
// Returns `even` with area_variance (over the patches that start paths; left infinite
// where the variance does not exist), cost and efficiency for those shares. The closed
// forms are for uncapped policies. Throws as Predict.
Prediction PredictForStartShares(const Scene& scene, const SparseRows& f,
                                 const SurvivalPolicy& policy, const Prediction& even,
                                 std::span<const double> start_share,
                                 std::stop_token stop = {});

// Expected rays of a path leaving each patch, h = (I - F diag(alpha))^-1 1, or its first
// L terms when paths are capped at L rays. Throws as Predict.
std::vector<double> ExpectedRays(const SparseRows& f, const SurvivalPolicy& policy,
                                 std::stop_token stop = {});

// 1 / (mean over channels of area_variance x cost), the efficiency of a prediction; 0
// where that is not a finite positive number (an infinite variance, no cost).
double Efficiency(const RgbD& area_variance, double cost);

}  // namespace rad
