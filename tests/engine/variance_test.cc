// The reported variance of B against (a) the closed forms of the paper, evaluated exactly
// on the box with its analytic form factors, and (b) the observed spread of independent
// runs.
#include <gtest/gtest.h>

#include <cmath>

#include "exact_box.h"
#include "test_util.h"

namespace rad::testing {
namespace {

const double kW = 1.0, kH = 0.8, kD = 1.3;
const std::string kSpec = "builtin:box:w=1.0,h=0.8,d=1.3";

// Reported variance x paths (the variance of one path's score) over the predicted one.
// With n = 1e6 paths the sample variance of one score has a relative standard error of
// sqrt((kurtosis - 1) / n), below 0.5% on this box (measured by the exact_box tests for
// these estimators); a 3% bound is more than 6 standard errors, false-failure odds <
// 1e-9.
void ExpectVarianceMatchesClosedForm(Estimator estimator, const std::string& policy) {
    Loaded l = LoadForTest(kSpec);
    SolveSpec s;
    s.walk.estimator = estimator;
    s.walk.sampler = Sampler::kRandom;  // the closed forms are for independent paths
    s.walk.seed = 21;
    s.policy = policy;
    s.paths = 1'000'000;
    auto solver = SolveForTest(l, s);
    const Scene& scene = *l.scene;
    Matrix f = BoxFormFactors(kW, kH, kD, false);
    std::vector<double> alpha(solver->policy().alpha.begin(),
                              solver->policy().alpha.end());
    const std::vector<double> area = Areas(scene);
    double worst = 0;
    for (int c = 0; c < 3; ++c) {
        Channel ch = ChannelOf(scene, c);
        ASSERT_LT(FourthMomentSpectralRadius(f, ch.r, alpha), 1.0)
            << "the variance estimate itself would not be reliable";
        std::vector<double> predicted = estimator == Estimator::kShooting
                                            ? ShootingVariance(f, ch.r, ch.e, area, alpha)
                                            : GatheringVariance(f, ch.r, ch.e, alpha);
        for (size_t i = 0; i < scene.num_patches(); ++i) {
            PatchResult r = solver->Result(i);
            double per_path = r.variance[c] * solver->accumulator().paths(i);
            double ratio = per_path / predicted[i];
            worst = std::max(worst, std::abs(ratio - 1));
            EXPECT_NEAR(ratio, 1.0, 0.03) << "patch " << i << " channel " << c;
        }
    }
    ::testing::Test::RecordProperty("worst_relative_difference", std::to_string(worst));
}

TEST(Variance, ShootingReflectanceMatchesClosedForm) {
    ExpectVarianceMatchesClosedForm(Estimator::kShooting, "reflectance");
}
TEST(Variance, ShootingConstantMatchesClosedForm) {
    ExpectVarianceMatchesClosedForm(Estimator::kShooting, "constant:0.8");
}
TEST(Variance, GatheringReflectanceMatchesClosedForm) {
    ExpectVarianceMatchesClosedForm(Estimator::kGathering, "reflectance");
}
TEST(Variance, GatheringConstantMatchesClosedForm) {
    ExpectVarianceMatchesClosedForm(Estimator::kGathering, "constant:0.5");
}

// K = 40 runs with different seeds. For each patch and channel the sample variance of
// the 40 means over the mean reported variance is ~ chi^2_39 / 39: its 1e-5 and 1 - 1e-5
// quantiles are about 0.37 and 2.05, and the average of the 18 ratios (strongly
// correlated across channels, about 6 independent ones) stays within [0.7, 1.3] with
// false-failure odds below 1e-3. Quasi-random paths report the spread of their 8
// randomizations, itself a chi^2_7 / 7 estimate: averaged over 40 runs its relative
// error is about 8%, which the bounds absorb. The seeds are fixed, so the test is
// deterministic.
void ExpectReportedVarianceMatchesSpread(Sampler sampler, uint64_t paths) {
    Loaded l = LoadForTest(kSpec);
    const int kRuns = 40;
    const size_t n = l.scene->num_patches();
    std::vector<RgbD> sum(n), sum_sq(n), reported(n);
    for (int k = 0; k < kRuns; ++k) {
        SolveSpec s;
        s.walk.seed = 1000 + k;
        s.walk.sampler = sampler;
        s.paths = paths;
        auto solver = SolveForTest(l, s);
        for (size_t i = 0; i < n; ++i) {
            PatchResult r = solver->Result(i);
            sum[i] += r.radiosity;
            sum_sq[i] += r.radiosity * r.radiosity;
            reported[i] += r.variance;
        }
    }
    double mean_ratio = 0;
    for (size_t i = 0; i < n; ++i) {
        for (int c = 0; c < 3; ++c) {
            double m = sum[i][c] / kRuns;
            double observed = (sum_sq[i][c] - kRuns * m * m) / (kRuns - 1);
            double ratio = observed / (reported[i][c] / kRuns);
            EXPECT_GT(ratio, 0.37) << "patch " << i << " channel " << c;
            EXPECT_LT(ratio, 2.05) << "patch " << i << " channel " << c;
            mean_ratio += ratio / (3.0 * n);
        }
    }
    EXPECT_GT(mean_ratio, 0.7);
    EXPECT_LT(mean_ratio, 1.3);
    ::testing::Test::RecordProperty("mean_ratio", std::to_string(mean_ratio));
}

TEST(Variance, ReportedVarianceMatchesSpreadOfIndependentRuns) {
    ExpectReportedVarianceMatchesSpread(Sampler::kRandom, 20000);
}

TEST(Variance, QuasiRandomReportedVarianceMatchesSpreadOfIndependentRuns) {
    // 16 blocks per randomization.
    ExpectReportedVarianceMatchesSpread(Sampler::kRqmc, 16 * kRqmcReplicates * kBlockPaths);
}

TEST(Variance, PooledPolicyEpochsStayUnbiasedWithTheRightVariance) {
    // Half the paths with alpha = R, half with alpha = 0.9: the pooled estimate must
    // still pass the z-test against the exact answer, and its reported variance must
    // match the exact variance of the pooled mean, (n1 Var1 + n2 Var2) / n^2, within 3%.
    Loaded l = LoadForTest(kSpec);
    const Scene& scene = *l.scene;
    WalkOptions wo;
    wo.seed = 8;
    wo.sampler = Sampler::kRandom;  // the closed forms are for independent paths
    Solver solver(scene, *l.caster, wo,
                  MakeSurvivalPolicy(scene, PolicySpec::Parse("reflectance"), true));
    SurvivalPolicy second =
        MakeSurvivalPolicy(scene, PolicySpec::Parse("constant:0.9"), true);
    std::vector<double> alpha1(solver.policy().alpha.begin(),
                               solver.policy().alpha.end());
    std::vector<double> alpha2(second.alpha.begin(), second.alpha.end());
    const uint64_t n1 = 500000, n2 = 500000;
    tbb::task_arena(2).execute([&] {
        solver.RunBatch(n1);
        solver.SetPolicy(second);
        solver.RunBatch(n2);
    });
    EXPECT_EQ(solver.policy_epoch(), 1);
    Matrix f = BoxFormFactors(kW, kH, kD, false);
    const std::vector<double> area = Areas(scene);
    std::vector<std::vector<double>> exact = ExactBoxRadiosity(scene, kW, kH, kD, false);
    for (int c = 0; c < 3; ++c) {
        Channel ch = ChannelOf(scene, c);
        auto v1 = ShootingVariance(f, ch.r, ch.e, area, alpha1);
        auto v2 = ShootingVariance(f, ch.r, ch.e, area, alpha2);
        for (size_t i = 0; i < scene.num_patches(); ++i) {
            const double n = double(n1 + n2);
            double pooled = (n1 * v1[i] + n2 * v2[i]) / (n * n);
            EXPECT_NEAR(solver.Result(i).variance[c] / pooled, 1.0, 0.03)
                << "patch " << i << " channel " << c;
        }
    }
    ZStats z = CompareWithExact(solver, exact);
    EXPECT_LT(z.max_abs_z, 5.0);
}

}  // namespace
}  // namespace rad::testing
