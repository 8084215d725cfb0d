// File: linear_solve.h
// What the sparse form factors make computable without random walks: a deterministic
// reference solution of B = E + R F B, the Neumann series it and the closed-form
// variances are solved with, and the spectral radii that decide whether a policy's
// variance (and the estimate of it) exists (README.md, "The method").
//
// Everything here that iterates takes a stop token, polled once per iteration (or per
// patch), and throws rad::Error(kCancelled) when a stop is requested: on a large scene a
// check or a prediction can take seconds, and a solve that is cancelled must not wait.
#pragma once

#include <cstdint>
#include <span>
#include <stop_token>
#include <string>
#include <vector>

#include "engine/ray_caster.h"
#include "engine/scene.h"
#include "engine/sparse_form_factors.h"
#include "engine/survival.h"
#include "engine/vec.h"

namespace rad {

inline constexpr int kMaxNeumannIterations = 100000;

// Per channel, x solving x = v + diag(r) F x by Jacobi iteration to relative change
// `tolerance`; needs rho(diag(r) F) < 1. Throws rad::Error: kFailedPrecondition if it
// does not converge, kCancelled when `stop` is requested.
std::vector<double> SolveNeumann(const SparseRows& f, std::span<const double> r,
                                 std::span<const double> v, double tolerance = 1e-12,
                                 int max_iterations = kMaxNeumannIterations,
                                 std::stop_token stop = {});

struct ReferenceSolution {
    std::vector<RgbD> radiosity;  // B per patch
    int iterations = 0;
};
// B = E + R F B for all three channels; throws as SolveNeumann.
ReferenceSolution SolveReference(const Scene& scene, const SparseRows& f,
                                 double tolerance = 1e-12, std::stop_token stop = {});

inline constexpr int kPowerIterations = 300;

// Largest eigenvalue of diag(d) F (nonnegative, so the power method finds the Perron
// root). Throws rad::Error(kCancelled) when `stop` is requested.
double SpectralRadius(const SparseRows& f, std::span<const double> d,
                      int iterations = kPowerIterations, std::stop_token stop = {});

// The two spectral radii of a policy, each the largest over the channels:
// rho(diag(R^2/alpha) F) and rho(diag(R^4/alpha^3) F). Throws as SpectralRadius.
void SpectralRadii(const Scene& scene, const SparseRows& f, const SurvivalPolicy& policy,
                   double* rho, double* rho_fourth, std::stop_token stop = {});

// Whether a policy's variance, and the estimate of it, exist. Since the rows of F sum to
// at most 1, rho(diag(d) F) <= max_i d_i: when max R^2/alpha and max R^4/alpha^3 are both
// below 1 that settles it with no ray cast. Otherwise the radii are estimated on a sparse
// F of `rays_per_patch` rays (0: about 4 million rays in all, 16 to 256 per patch); that
// can take seconds, so `stop` is polled throughout (rad::Error(kCancelled)).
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
                            const SurvivalPolicy& policy, uint32_t rays_per_patch = 0,
                            std::stop_token stop = {});
// The per-patch bounds alone (max R^2/alpha, max R^4/alpha^3, not estimated): the verdict
// when both are below 1.
VarianceCheck VarianceBounds(const Scene& scene, const SurvivalPolicy& policy);
// Rays per patch of the sparse F the radii are estimated on by default.
uint32_t VarianceCheckRaysPerPatch(size_t patches);

}  // namespace rad
