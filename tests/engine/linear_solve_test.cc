// The deterministic solvers under a stop token: the Neumann series, the reference, the
// spectral radii and the variance check throw kCancelled once a stop is requested, and a
// check that the bounds cannot settle (it casts a sparse F) ends soon after the request.
#include "engine/linear_solve.h"

#include <gtest/gtest.h>

#include <chrono>
#include <stop_token>
#include <vector>

#include "cancel_util.h"
#include "engine/sparse_form_factors.h"
#include "test_util.h"

namespace rad::testing {
namespace {

using std::chrono::milliseconds;

SparseRows FurnaceRows(const Loaded& l) {
    FormFactorOptions o;
    o.rays_per_patch = 1000;
    return EstimateFormFactors(*l.scene, *l.caster, o);
}

TEST(LinearSolve, StoppedTokenCancelsEverySolver) {
    Loaded l = LoadForTest("builtin:furnace");
    const SparseRows f = FurnaceRows(l);
    const std::vector<double> r(f.rows(), 0.5), v(f.rows(), 1.0);
    SurvivalPolicy policy =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true);
    SecondsUntilCancelled(
        [&](std::stop_token stop) {
            SolveNeumann(f, r, v, 1e-12, kMaxNeumannIterations, stop);
        },
        milliseconds(0));
    SecondsUntilCancelled(
        [&](std::stop_token stop) { SolveReference(*l.scene, f, 1e-12, stop); },
        milliseconds(0));
    SecondsUntilCancelled(
        [&](std::stop_token stop) { SpectralRadius(f, r, kPowerIterations, stop); },
        milliseconds(0));
    SecondsUntilCancelled(
        [&](std::stop_token stop) {
            double rho, rho_fourth;
            SpectralRadii(*l.scene, f, policy, &rho, &rho_fourth, stop);
        },
        milliseconds(0));
}

TEST(LinearSolve, UnstoppedTokenChangesNothing) {
    Loaded l = LoadForTest("builtin:furnace");
    const SparseRows f = FurnaceRows(l);
    const std::vector<double> r(f.rows(), 0.5), v(f.rows(), 1.0);
    std::stop_source source;
    EXPECT_EQ(SolveNeumann(f, r, v),
              SolveNeumann(f, r, v, 1e-12, kMaxNeumannIterations, source.get_token()));
    EXPECT_EQ(SpectralRadius(f, r),
              SpectralRadius(f, r, kPowerIterations, source.get_token()));
}

// Unclamped alpha = 0.2 in the furnace (R = 0.5): R^2/alpha = 1.25 on every patch, so the
// bounds do not settle the check and it estimates the radii on a sparse F.
SurvivalPolicy BelowRSquared(const Scene& scene) {
    return MakeSurvivalPolicy(scene, PolicySpec::Parse("constant:0.2"), false);
}

TEST(CheckVariance, StoppedTokenCancelsACheckTheBoundsDoNotSettle) {
    Loaded l = LoadForTest("builtin:furnace");
    const SurvivalPolicy policy = BelowRSquared(*l.scene);
    SecondsUntilCancelled(
        [&](std::stop_token stop) {
            CheckVariance(*l.scene, *l.caster, policy, 0, stop);
        },
        milliseconds(0));
}

TEST(CheckVariance, StopFromAnotherThreadEndsItEarly) {
    // 96 patches x 20,000 rays: several tenths of a second uncancelled on two cores. A
    // stop after 20 ms must end it at the next patch, long before the uncancelled run
    // would have ended; half of that run's time leaves room for a loaded machine.
    Loaded l = LoadForTest("builtin:furnace", 0.25);
    const SurvivalPolicy policy = BelowRSquared(*l.scene);
    constexpr uint32_t kRays = 20000;
    VarianceCheck check;
    const double full = SecondsOf([&](std::stop_token stop) {
        check = CheckVariance(*l.scene, *l.caster, policy, kRays, stop);
    });
    EXPECT_TRUE(check.estimated);
    EXPECT_NEAR(check.rho, 1.25, 1e-3);
    const double cancelled = SecondsUntilCancelled(
        [&](std::stop_token stop) {
            CheckVariance(*l.scene, *l.caster, policy, kRays, stop);
        },
        milliseconds(20));
    EXPECT_LT(cancelled, 0.5 * full) << "uncancelled " << full << " s";
}

}  // namespace
}  // namespace rad::testing
