// Predictions under a stop token: Predict throws kCancelled once a stop is requested, and
// a shooting prediction (whose return walks take most of its time) ends soon after the
// request.
#include "engine/variance_prediction.h"

#include <gtest/gtest.h>

#include <chrono>
#include <stop_token>
#include <vector>

#include "cancel_util.h"
#include "engine/linear_solve.h"
#include "engine/sparse_form_factors.h"
#include "test_util.h"

namespace rad::testing {
namespace {

using std::chrono::milliseconds;

struct Prepared {
    Loaded l;
    SparseRows f;
    ReferenceSolution reference;
    SurvivalPolicy policy;
};

Prepared Prepare(double max_edge) {
    Prepared p;
    p.l = LoadForTest("builtin:furnace", max_edge);
    FormFactorOptions o;
    o.rays_per_patch = 1000;
    p.f = EstimateFormFactors(*p.l.scene, *p.l.caster, o);
    p.reference = SolveReference(*p.l.scene, p.f);
    p.policy = MakeSurvivalPolicy(*p.l.scene, PolicySpec::Parse("constant:0.3"), true);
    return p;
}

TEST(Predict, StoppedTokenCancelsIt) {
    const Prepared p = Prepare(0);
    for (Estimator estimator : {Estimator::kShooting, Estimator::kGathering}) {
        SecondsUntilCancelled(
            [&](std::stop_token stop) {
                Predict(*p.l.scene, p.f, p.reference, p.policy, estimator, {}, stop);
            },
            milliseconds(0));
    }
}

TEST(Predict, StopFromAnotherThreadEndsItEarly) {
    // 96 patches x 20,000 return walks: several tenths of a second uncancelled on two
    // cores. A stop after 20 ms must end it at the next patch's walks; half of the
    // uncancelled run's time leaves room for a loaded machine.
    const Prepared p = Prepare(0.25);
    PredictOptions options;
    options.return_walks_per_patch = 20000;
    Prediction full_prediction;
    const double full = SecondsOf([&](std::stop_token stop) {
        full_prediction = Predict(*p.l.scene, p.f, p.reference, p.policy,
                                  Estimator::kShooting, options, stop);
    });
    EXPECT_TRUE(full_prediction.variance_exists());
    const double cancelled = SecondsUntilCancelled(
        [&](std::stop_token stop) {
            Predict(*p.l.scene, p.f, p.reference, p.policy, Estimator::kShooting, options,
                    stop);
        },
        milliseconds(20));
    EXPECT_LT(cancelled, 0.5 * full) << "uncancelled " << full << " s";
}

TEST(PredictForStartShares, EqualSharesGiveTheEvenPrediction) {
    // Every patch starting 1/N of the paths is the case Predict's gathering forms are
    // written for, so the reweighed figures must be Predict's up to rounding.
    Prepared p = Prepare(0.5);
    const Prediction even =
        Predict(*p.l.scene, p.f, p.reference, p.policy, Estimator::kGathering);
    const size_t n = p.l.scene->num_patches();
    const std::vector<double> shares(n, 1.0 / double(n));
    const Prediction q = PredictForStartShares(*p.l.scene, p.f, p.policy, even, shares);
    for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR(q.area_variance[c], even.area_variance[c],
                    1e-12 * even.area_variance[c]);
    }
    EXPECT_NEAR(q.cost, even.cost, 1e-12 * even.cost);
    EXPECT_NEAR(q.efficiency, even.efficiency, 1e-12 * even.efficiency);
    EXPECT_EQ(q.rho, even.rho);
}

TEST(PredictForStartShares, StartsOnOnePatchCostWhatItsPathsCost) {
    // All paths from patch 0: the cost is h_0 and the area variance patch 0's own.
    Prepared p = Prepare(0.5);
    const Prediction even =
        Predict(*p.l.scene, p.f, p.reference, p.policy, Estimator::kGathering);
    std::vector<double> shares(p.l.scene->num_patches(), 0.0);
    shares[0] = 1;
    const Prediction q = PredictForStartShares(*p.l.scene, p.f, p.policy, even, shares);
    EXPECT_EQ(q.cost, ExpectedRays(p.f, p.policy)[0]);
    for (int c = 0; c < 3; ++c) EXPECT_DOUBLE_EQ(q.area_variance[c], even.variance[0][c]);
}

}  // namespace
}  // namespace rad::testing
