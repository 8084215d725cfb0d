// File: form_factors.h
// Form factors estimated by ray casting, stored as sparse rows, and what they make
// computable without random walks: a deterministic reference solution of B = E + R F B, the
// closed-form variances of the estimators (README.md, "The method"), the expected cost of
// a path, and the spectral radii that decide whether a variance (and its estimate) exists.
//
// Row i of F holds the fraction of K cosine rays from uniform points of patch i whose first
// hit is the front of patch j; rays that escape or hit a back face are the row's deficit.
// Columns of small emitters are estimated from point pairs instead (far more accurate for a
// small light, which cosine rays rarely find).
// Only the entries a ray found are stored, so memory is at most N x min(N, K) and usually
// far less: no dense N x N matrix is ever formed.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <stop_token>
#include <vector>

#include "engine/ray_caster.h"
#include "engine/scene.h"
#include "engine/survival.h"
#include "engine/vec.h"

namespace rad {

struct SparseRows {
    std::vector<uint64_t> row_begin;  // N + 1 offsets into col/value
    std::vector<uint32_t> col;
    std::vector<float> value;
    size_t rows() const { return row_begin.empty() ? 0 : row_begin.size() - 1; }
    size_t nonzeros() const { return col.size(); }
    size_t MemoryBytes() const {
        return row_begin.size() * sizeof(uint64_t) + col.size() * (sizeof(uint32_t) + sizeof(float));
    }
    // y = F x
    void Multiply(std::span<const double> x, std::span<double> y) const;
    // y = F^T x
    void MultiplyTransposed(std::span<const double> x, std::span<double> y) const;
};

struct FormFactorOptions {
    uint32_t rays_per_patch = 4096;
    uint64_t seed = 0x5eed;
    // Refuse when the worst case N * min(N, K) entries would need more than this.
    size_t max_bytes = size_t(4) << 30;
    // Form factors to emitters from sampled point pairs rather than the K rays, where the
    // emitters cover under a tenth of the scene (see EstimateFormFactors).
    bool sample_emitters = true;
};

// Casts K rays from every patch (in parallel; deterministic for a given seed and K).
SparseRows EstimateFormFactors(const Scene& scene, const RayCaster& caster,
                               const FormFactorOptions& options, std::stop_token stop = {});

// Per channel, x solving x = v + diag(r) F x by Jacobi iteration to relative change
// `tolerance`; needs rho(diag(r) F) < 1. Throws rad::Error if it does not converge.
std::vector<double> SolveNeumann(const SparseRows& f, std::span<const double> r,
                                 std::span<const double> v, double tolerance = 1e-12,
                                 int max_iterations = 100000);

struct ReferenceSolution {
    std::vector<RgbD> radiosity;  // B per patch
    int iterations = 0;
};
// B = E + R F B for all three channels.
ReferenceSolution SolveReference(const Scene& scene, const SparseRows& f,
                                 double tolerance = 1e-12);

// Largest eigenvalue of diag(d) F (nonnegative, so the power method finds the Perron root).
double SpectralRadius(const SparseRows& f, std::span<const double> d, int iterations = 300);

// Predicted statistics of one policy, per channel and summarised over the scene.
struct Prediction {
    std::vector<RgbD> variance;   // of one path's score, per patch
    RgbD area_variance;           // sum_i A_i Var_i / A_T (of B_i, one path)
    double cost = 0;              // expected rays per path
    double efficiency = 0;        // 1 / (mean over channels of area_variance x cost)
    double rho = 0;               // max over channels of rho(diag(R^2/alpha) F)
    double rho_fourth = 0;        // max over channels of rho(diag(R^4/alpha^3) F)
    double ratio_ave = 0;         // (R^2/alpha)_ave, for comparison with rho
    bool variance_exists() const { return rho < 1; }
    bool variance_estimate_reliable() const { return rho_fourth < 1; }
};

enum class Estimator;
struct PredictOptions {
    // Analog walks per patch on the sparse chain to estimate lambda_i, the expected returns
    // of a particle leaving i (the one term with no cheap linear-solve form).
    uint32_t return_walks_per_patch = 2000;
    uint64_t seed = 0x1a3b;
};

// Closed-form variances for `estimator` (shooting with p_s proportional to power summed over
// channels; gathering with every path started at its patch) under `policy`, using the
// reference B for b. A policy with rho >= 1 gets infinite variances.
Prediction Predict(const Scene& scene, const SparseRows& f, const ReferenceSolution& reference,
                   const SurvivalPolicy& policy, Estimator estimator,
                   const PredictOptions& options = {});

// Only the two spectral radii.
void SpectralRadii(const Scene& scene, const SparseRows& f, const SurvivalPolicy& policy,
                   double* rho, double* rho_fourth);

// Whether a policy's variance, and the estimate of it, exist. Since the rows of F sum to at
// most 1, rho(diag(d) F) <= max_i d_i: when max R^2/alpha and max R^4/alpha^3 are both below
// 1 that settles it with no ray cast. Otherwise the radii are estimated on a sparse F of
// `rays_per_patch` rays (0: about 4 million rays in all, 16 to 256 per patch).
struct VarianceCheck {
    double rho = 0;          // rho(diag(R^2/alpha) F), or the bound max R^2/alpha
    double rho_fourth = 0;   // rho(diag(R^4/alpha^3) F), or its bound
    bool estimated = false;  // radii estimated on a sparse F (else they are the bounds)
    bool variance_exists() const { return rho < 1; }
    bool variance_estimate_reliable() const { return rho_fourth < 1; }
    // Empty when both hold; otherwise what a user must be told.
    std::vector<std::string> Warnings() const;
};
VarianceCheck CheckVariance(const Scene& scene, const RayCaster& caster,
                            const SurvivalPolicy& policy, uint32_t rays_per_patch = 0);

}  // namespace rad
