// Where the methods fail: survival below R^2, reflectance near 1, a tiny light for
// gathering. (The open scene's energy balance is in estimator_test.)
#include <gtest/gtest.h>

#include <cmath>

#include "engine/linear_solve.h"
#include "engine/progressive_solve.h"
#include "test_util.h"

namespace rad::testing {
namespace {

TEST(Stability, SurvivalBelowRSquaredIsFlagged) {
    Loaded l = LoadForTest("builtin:furnace");
    SurvivalPolicy below =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("constant:0.2"), false);
    VarianceCheck c = CheckVariance(*l.scene, *l.caster, below);
    EXPECT_TRUE(c.estimated);
    EXPECT_NEAR(c.rho, 1.25, 1e-3);  // R^2/alpha on every patch of a closed box
    EXPECT_FALSE(c.variance_exists());
    ASSERT_EQ(c.Warnings().size(), 1u);
    EXPECT_NE(c.Warnings()[0].find("INFINITE"), std::string::npos);
    // The clamp lifts alpha to R^2 + eps: the variance exists, its estimate does not.
    SurvivalPolicy clamped =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("constant:0.2"), true);
    VarianceCheck cc = CheckVariance(*l.scene, *l.caster, clamped);
    EXPECT_TRUE(cc.variance_exists());
    EXPECT_FALSE(cc.variance_estimate_reliable());
    EXPECT_NE(cc.Warnings()[0].find("UNRELIABLE"), std::string::npos);
    // alpha = R needs no ray: both bounds are max R < 1.
    SurvivalPolicy r =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true);
    VarianceCheck cr = CheckVariance(*l.scene, *l.caster, r);
    EXPECT_FALSE(cr.estimated);
    EXPECT_TRUE(cr.Warnings().empty());
}

TEST(Stability, ReportedVarianceDoesNotSettleBelowRSquared) {
    // With rho = 1.25 a path's score has infinite variance: the running estimate of the
    // variance of one path (reported variance x paths) keeps growing as rare heavy paths
    // arrive, instead of settling as it does for alpha = R. Paths double from 10k
    // to 1.28M. Measured on patch 0 (seeds 1, 2, 3): alpha = R moves by at most 3% over
    // the run; alpha = 0.2 grows by a factor 2.8, 1.6 and 13.7. Bounds: 5% and 1.4 (seed
    // 1).
    Loaded l = LoadForTest("builtin:furnace");
    auto growth = [&](const std::string& policy) {
        WalkOptions walk;
        walk.sampler = Sampler::kRandom;  // the running sample variance of one path
        Solver s(*l.scene, *l.caster, walk,
                 MakeSurvivalPolicy(*l.scene, PolicySpec::Parse(policy), false));
        double first = 0, last = 0;
        tbb::task_arena(2).execute([&] {
            for (int k = 0; k < 8; ++k) {
                s.RunBatch(k == 0 ? 10000 : s.paths_done());
                last = s.Result(0).variance[0] * double(s.paths_done());
                if (k == 0) first = last;
            }
        });
        return last / first;
    };
    EXPECT_NEAR(growth("reflectance"), 1.0, 0.05);
    EXPECT_GT(growth("constant:0.2"), 1.4);
}

TEST(Stability, ReflectanceNearOne) {
    // R = 0.99, alpha = R: paths are 1/(1-R) = 100 rays long on average, B = 1/(1-R) =
    // 100, and the estimate is still unbiased (|z| < 5).
    Loaded l = LoadForTest("builtin:furnace:r=0.99");
    SolveSpec s;
    s.paths = 40000;
    auto solver = SolveForTest(l, s);
    EXPECT_NEAR(solver->stats().mean_path_length() / 100.0, 1.0, 0.03);
    ZStats z = CompareWithExact(*solver, std::vector<std::vector<double>>(
                                             3, std::vector<double>(6, 1 / (1 - 0.99f))));
    EXPECT_LT(z.max_abs_z, 5.0);
}

TEST(Stability, GatheringFailsWithATinyLight) {
    // Cornell box with the light's side scaled by 0.1 at the same power: a gathering path
    // reaches the light 100 times less often and scores 100 times more when it does, so
    // at equal paths its relative error grows ~10x while shooting's barely changes.
    // Measured (200k paths, the reported relative errors): gathering / shooting 10.9 at S
    // = 1 and 92 at S = 0.1, a factor 8.5 worse; the bound is 5.
    auto ratio = [](const std::string& spec) {
        Loaded l = LoadForTest(spec);
        SolveSpec s;
        s.paths = 200000;
        double rse[2];
        for (int k = 0; k < 2; ++k) {
            s.walk.estimator = k == 0 ? Estimator::kShooting : Estimator::kGathering;
            rse[k] = RelativeError(*SolveForTest(l, s), NonEmittingPatches(*l.scene));
        }
        return rse[1] / rse[0];
    };
    const double big = ratio("builtin:cornell"),
                 tiny = ratio("builtin:cornell:light=0.1");
    ::testing::Test::RecordProperty("ratio_light_1", std::to_string(big));
    ::testing::Test::RecordProperty("ratio_light_0.1", std::to_string(tiny));
    EXPECT_GT(tiny, 5 * big);
}

}  // namespace
}  // namespace rad::testing
