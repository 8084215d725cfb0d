// Ray-cast sparse form factors, the reference solver and the predicted variances, against
// the closed forms of the box (tests/engine/exact_box.h).
#include <gtest/gtest.h>

#include <cmath>

#include "engine/error.h"
#include "engine/linear_solve.h"
#include "engine/sparse_form_factors.h"
#include "engine/variance_prediction.h"
#include "exact_box.h"
#include "test_util.h"

namespace rad::testing {
namespace {

const double kW = 1.0, kH = 0.8, kD = 1.3;
const std::string kSpec = "builtin:box:w=1.0,h=0.8,d=1.3";
constexpr uint32_t kRays = 200000;

SparseRows BoxRows(const Loaded& l, uint32_t rays = kRays) {
    FormFactorOptions o;
    o.rays_per_patch = rays;
    SparseRows f;
    tbb::task_arena(2).execute([&] { f = EstimateFormFactors(*l.scene, *l.caster, o); });
    return f;
}

double At(const SparseRows& f, size_t i, size_t j) {
    for (uint64_t k = f.row_begin[i]; k < f.row_begin[i + 1]; ++k) {
        if (f.col[k] == j) return f.value[k];
    }
    return 0;
}

TEST(FormFactors, RayCastRowsMatchClosedForms) {
    // Each entry is a binomial proportion over K rays: SE = sqrt(F (1 - F) / K) ~ 1e-3.
    // |z| < 5 per entry, 30 entries: false-failure odds < 2e-5.
    for (bool open : {false, true}) {
        Loaded l = LoadForTest(kSpec + (open ? ",open=1" : ""));
        SparseRows f = BoxRows(l);
        Matrix exact = BoxFormFactors(kW, kH, kD, open);
        for (size_t i = 0; i < exact.size(); ++i) {
            for (size_t j = 0; j < exact.size(); ++j) {
                const double se = std::sqrt(exact[i][j] * (1 - exact[i][j]) / kRays);
                if (i == j) {
                    EXPECT_EQ(At(f, i, j), 0.0);
                    continue;
                }
                EXPECT_LT(std::abs(At(f, i, j) - exact[i][j]), 5 * se) << i << "," << j;
            }
        }
    }
}

TEST(FormFactors, SameRowsForAnyThreadCount) {
    Loaded l = LoadForTest("builtin:cornell", 0.1);
    FormFactorOptions o;
    o.rays_per_patch = 500;
    SparseRows a, b;
    tbb::task_arena(1).execute([&] { a = EstimateFormFactors(*l.scene, *l.caster, o); });
    tbb::task_arena(2).execute([&] { b = EstimateFormFactors(*l.scene, *l.caster, o); });
    EXPECT_EQ(a.row_begin, b.row_begin);
    EXPECT_EQ(a.col, b.col);
    EXPECT_EQ(a.value, b.value);
}

TEST(FormFactors, MemoryLimitIsEnforced) {
    Loaded l = LoadForTest("builtin:cornell", 0.05);
    FormFactorOptions o;
    o.rays_per_patch = 100000;
    o.max_bytes = 1 << 20;
    try {
        EstimateFormFactors(*l.scene, *l.caster, o);
        FAIL();
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kResourceExhausted);
        EXPECT_NE(std::string(e.what()).find("use fewer rays per patch"),
                  std::string::npos);
    }
}

TEST(Reference, MatchesTheExactBoxSolution) {
    // The error of B from F estimated with K = 2e5 rays per patch is a few 1e-4 relative
    // (propagated binomial noise); 0.5% is a wide margin.
    Loaded l = LoadForTest(kSpec);
    SparseRows f = BoxRows(l);
    ReferenceSolution ref = SolveReference(*l.scene, f);
    auto b = ExactBoxRadiosity(*l.scene, kW, kH, kD, false);
    for (int c = 0; c < 3; ++c) {
        for (size_t i = 0; i < 6; ++i) {
            EXPECT_NEAR(ref.radiosity[i][c] / b[c][i], 1.0, 5e-3) << i << " " << c;
        }
    }
}

TEST(Reference, FurnaceIsTwo) {
    Loaded l = LoadForTest("builtin:furnace", 0.25);
    SparseRows f = BoxRows(l, 2000);
    ReferenceSolution ref = SolveReference(*l.scene, f);
    // Closed box: every ray hits a front face (no leaks), so each row sums to 1 up to the
    // rounding of its entries to float, and B = 2 to that precision.
    for (size_t i = 0; i < f.rows(); ++i) {
        double sum = 0;
        for (uint64_t k = f.row_begin[i]; k < f.row_begin[i + 1]; ++k) sum += f.value[k];
        EXPECT_NEAR(sum, 1.0, 1e-6);
    }
    for (const RgbD& b : ref.radiosity) EXPECT_NEAR(b[1], 2.0, 1e-5);
}

TEST(Predict, SpectralRadiusAgreesWithTheExactOne) {
    Loaded l = LoadForTest(kSpec);
    SparseRows f = BoxRows(l);
    Matrix exact = BoxFormFactors(kW, kH, kD, false);
    SurvivalPolicy p =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("constant:0.6"), true);
    double rho = 0, rho4 = 0;
    SpectralRadii(*l.scene, f, p, &rho, &rho4);
    double exact_rho = 0, exact_rho4 = 0;
    std::vector<double> alpha(p.alpha.begin(), p.alpha.end());
    for (int c = 0; c < 3; ++c) {
        std::vector<double> r;
        for (size_t i = 0; i < 6; ++i) r.push_back(l.scene->reflectance(i)[c]);
        exact_rho = std::max(exact_rho, VarianceSpectralRadius(exact, r, alpha));
        exact_rho4 = std::max(exact_rho4, FourthMomentSpectralRadius(exact, r, alpha));
    }
    EXPECT_NEAR(rho, exact_rho, 2e-3 * exact_rho);
    EXPECT_NEAR(rho4, exact_rho4, 2e-3 * exact_rho4);
}

void ExpectPredictionMatchesClosedForm(Estimator estimator, const std::string& policy) {
    Loaded l = LoadForTest(kSpec);
    SparseRows f = BoxRows(l);
    ReferenceSolution ref = SolveReference(*l.scene, f);
    SurvivalPolicy p = MakeSurvivalPolicy(*l.scene, PolicySpec::Parse(policy), true);
    PredictOptions po;
    po.return_walks_per_patch = 200000;
    Prediction pred;
    tbb::task_arena(2).execute(
        [&] { pred = Predict(*l.scene, f, ref, p, estimator, po); });
    Matrix exact = BoxFormFactors(kW, kH, kD, false);
    std::vector<double> alpha(p.alpha.begin(), p.alpha.end());
    const std::vector<double> area = Areas(*l.scene);
    for (int c = 0; c < 3; ++c) {
        Channel ch = ChannelOf(*l.scene, c);
        std::vector<double> v = estimator == Estimator::kShooting
                                    ? ShootingVariance(exact, ch.r, ch.e, area, alpha)
                                    : GatheringVariance(exact, ch.r, ch.e, alpha);
        // F noise (K = 2e5) and the Monte Carlo return counts move the prediction by well
        // under 1%; 2% is the bound.
        for (size_t i = 0; i < 6; ++i) {
            EXPECT_NEAR(pred.variance[i][c] / v[i], 1.0, 0.02)
                << "patch " << i << " ch " << c;
        }
    }
    std::vector<double> h = ExpectedCost(exact, alpha);
    double cost = 0;
    if (estimator == Estimator::kShooting) {
        cost = h[kCeiling];  // the only source
    } else {
        for (double x : h) cost += x / 6;
    }
    EXPECT_NEAR(pred.cost / cost, 1.0, 0.01);
    EXPECT_TRUE(pred.variance_exists());
    EXPECT_TRUE(pred.variance_estimate_reliable());
}

TEST(Predict, ShootingReflectance) {
    ExpectPredictionMatchesClosedForm(Estimator::kShooting, "reflectance");
}
TEST(Predict, ShootingConstant) {
    ExpectPredictionMatchesClosedForm(Estimator::kShooting, "constant:0.85");
}
TEST(Predict, GatheringReflectance) {
    ExpectPredictionMatchesClosedForm(Estimator::kGathering, "reflectance");
}
TEST(Predict, GatheringConstant) {
    ExpectPredictionMatchesClosedForm(Estimator::kGathering, "constant:0.5");
}

TEST(Predict, SurvivalBelowRSquaredHasNoVariance) {
    // Unclamped alpha = 0.1 < R^2 = 0.25 in the furnace: rho = 2.5, the variance is
    // infinite and the prediction says so.
    Loaded l = LoadForTest("builtin:furnace");
    SparseRows f = BoxRows(l, 20000);
    ReferenceSolution ref = SolveReference(*l.scene, f);
    SurvivalPolicy p =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("constant:0.1"), false);
    Prediction pred = Predict(*l.scene, f, ref, p, Estimator::kShooting);
    EXPECT_NEAR(pred.rho, 2.5, 1e-3);
    EXPECT_FALSE(pred.variance_exists());
    EXPECT_TRUE(std::isinf(pred.variance[0][0]));
    EXPECT_NEAR(pred.cost, 1 / (1 - 0.1), 1e-6);
    // alpha = 0.3 > R^2: the variance exists, but its estimate does not
    // (R^4/alpha^3 = 0.0625 / 0.027 > 1).
    SurvivalPolicy q =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("constant:0.3"), true);
    Prediction pq = Predict(*l.scene, f, ref, q, Estimator::kShooting);
    EXPECT_TRUE(pq.variance_exists());
    EXPECT_FALSE(pq.variance_estimate_reliable());
}

}  // namespace
}  // namespace rad::testing
