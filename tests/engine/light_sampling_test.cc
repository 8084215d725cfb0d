// Gathering with light sampling (README.md, "Gathering with light sampling") against
// exact answers: its estimate of b on builtin:box and builtin:furnace, the variance of
// one path's score against the closed form of exact_box.h, and the same sums for any
// thread count and batch split.
//
// Tolerances. The estimates are z-tests as in estimator_test.cc: |estimate - exact| < 5
// reported standard errors per patch and channel (5.7e-7 per comparison under the
// normal approximation; this file makes about 60, so a correct walk fails one with odds
// below 4e-5 for a fresh seed), and each demands a relative standard error below 1% so
// that passing is not the trivial result of a huge variance. The seeds are fixed, so the
// suite never flakes.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "engine/error.h"
#include "engine/progressive_solve.h"
#include "exact_box.h"
#include "test_util.h"

namespace rad::testing {
namespace {

const double kW = 1.0, kH = 0.8, kD = 1.3;
const std::string kSpec = "builtin:box:w=1.0,h=0.8,d=1.3";

std::unique_ptr<Solver> LightSamplingSolve(
    const Loaded& l, const std::string& policy, uint64_t paths, uint64_t seed,
    Transition transition = Transition::kDiscrete) {
    SolveSpec s;
    s.walk.estimator = Estimator::kGathering;
    s.walk.light_sampling = true;
    s.walk.transition = transition;
    s.walk.seed = seed;
    s.policy = policy;
    s.paths = paths;
    return SolveForTest(l, s);
}

void ExpectUnbiased(const Solver& solver, const std::vector<std::vector<double>>& exact) {
    ZStats z = CompareWithExact(solver, exact);
    EXPECT_LT(z.max_abs_z, 5.0);
    EXPECT_LT(z.max_rel_se, 0.01);
    ::testing::Test::RecordProperty("max_abs_z", std::to_string(z.max_abs_z));
}

TEST(LightSampling, UnbiasedOnTheBoxForSeveralPolicies) {
    // alpha = R, a constant alpha, and an arbitrary alpha per patch (each above R^2).
    Loaded l = LoadForTest(kSpec);
    const auto exact = ExactBoxRadiosity(*l.scene, kW, kH, kD, false);
    for (const char* policy : {"reflectance", "constant:0.6"}) {
        SCOPED_TRACE(policy);
        auto solver = LightSamplingSolve(l, policy, 300000, 31);
        EXPECT_GT(solver->stats().shadow_rays, 0u);
        ExpectUnbiased(*solver, exact);
    }
    PolicySpec spec;
    spec.kind = PolicySpec::Kind::kArray;
    spec.text = "array";
    spec.values = {0.9f, 0.35f, 0.5f, 0.95f, 0.4f, 0.75f};
    WalkOptions wo;
    wo.estimator = Estimator::kGathering;
    wo.light_sampling = true;
    wo.seed = 6;
    Solver solver(*l.scene, *l.caster, wo, MakeSurvivalPolicy(*l.scene, spec, true));
    tbb::task_arena(2).execute([&] { solver.RunBatch(300000); });
    ExpectUnbiased(solver, exact);
}

TEST(LightSampling, UnbiasedInTheFurnaceBothTransitions) {
    // Every face emits, so the light sample picks among six emitters by power, and a
    // path's own ray always lands on an emitter: B = 2 exactly. In the furnace the
    // continuous walk agrees with the discrete one (estimator_test.cc).
    Loaded l = LoadForTest("builtin:furnace");
    for (Transition t : {Transition::kDiscrete, Transition::kContinuous}) {
        SCOPED_TRACE(Name(t));
        auto solver = LightSamplingSolve(l, "reflectance", 120000, 3, t);
        ExpectUnbiased(*solver,
                       std::vector<std::vector<double>>(3, std::vector<double>(6, 2.0)));
    }
}

// Reported variance x paths (the variance of one path's score) over the closed form. With
// n = 1.2 million paths (200,000 per patch) the per-path sample variance scatters by
// about 0.6% (measured: over seeds 1-5 the worst of the 36 comparisons was 1.0-1.6% off,
// and the mean deviation changed sign from seed to seed, -0.4% to +0.5%, so there is no
// bias to see), so the 4% bound is more than 6 standard errors: false-failure odds
// below 1e-8 per comparison. The closed form's light shares come from quadrature with
// relative error below 1e-4 (ExactBox.LightSharesConverge), far below that.
void ExpectVarianceMatchesClosedForm(const std::string& policy) {
    Loaded l = LoadForTest(kSpec);
    auto solver = LightSamplingSolve(l, policy, 1200000, 41);
    const Scene& scene = *l.scene;
    const Matrix f = BoxFormFactors(kW, kH, kD, false);
    // One emitter (the ceiling): it is picked with probability 1.
    std::vector<double> p(scene.num_patches(), 0.0);
    p[kCeiling] = 1.0;
    const Matrix shares = BoxLightShares(kW, kH, kD, false, p);
    const std::vector<double> alpha(solver->policy().alpha.begin(),
                                    solver->policy().alpha.end());
    double worst = 0;
    for (int c = 0; c < 3; ++c) {
        Channel ch = ChannelOf(scene, c);
        ASSERT_LT(FourthMomentSpectralRadius(f, ch.r, alpha), 1.0);
        const std::vector<double> predicted =
            LightSamplingGatheringVariance(f, shares, ch.r, ch.e, alpha);
        const std::vector<double> plain = GatheringVariance(f, ch.r, ch.e, alpha);
        for (size_t i = 0; i < scene.num_patches(); ++i) {
            const double per_path =
                solver->Result(i).variance[c] * solver->accumulator().paths(i);
            const double ratio = per_path / predicted[i];
            worst = std::max(worst, std::abs(ratio - 1));
            EXPECT_NEAR(ratio, 1.0, 0.04) << "patch " << i << " channel " << c;
            // Power: on this box light sampling changes the variance by more than the
            // tolerance on most patches (it could pass as plain gathering otherwise).
            ::testing::Test::RecordProperty(
                "plain_over_light_p" + std::to_string(i) + "_c" + std::to_string(c),
                std::to_string(plain[i] / predicted[i]));
        }
    }
    ::testing::Test::RecordProperty("worst_relative_difference", std::to_string(worst));
}

TEST(LightSampling, VarianceMatchesClosedFormReflectance) {
    ExpectVarianceMatchesClosedForm("reflectance");
}
TEST(LightSampling, VarianceMatchesClosedFormConstant) {
    ExpectVarianceMatchesClosedForm("constant:0.5");
}

TEST(LightSampling, ClosedFormDiffersFromPlainGathering) {
    // The variance test above has power only if light sampling changes the variance by
    // well over its 4% tolerance: on the floor (which sees the whole ceiling) it must.
    Loaded l = LoadForTest(kSpec);
    const Matrix f = BoxFormFactors(kW, kH, kD, false);
    std::vector<double> p(6, 0.0);
    p[kCeiling] = 1.0;
    const Matrix shares = BoxLightShares(kW, kH, kD, false, p);
    Channel ch = ChannelOf(*l.scene, 0);
    const std::vector<double> alpha = ch.r;
    const auto light = LightSamplingGatheringVariance(f, shares, ch.r, ch.e, alpha);
    const auto plain = GatheringVariance(f, ch.r, ch.e, alpha);
    EXPECT_LT(light[kFloor], 0.8 * plain[kFloor]);
    // With no light share the formula is plain gathering's.
    const Matrix none(6, std::vector<double>(6, 0.0));
    const auto same = LightSamplingGatheringVariance(f, none, ch.r, ch.e, alpha);
    for (size_t i = 0; i < 6; ++i) EXPECT_NEAR(same[i], plain[i], 1e-12 * plain[i]);
}

TEST(LightSampling, SameSumsForAnyThreadCountBatchSplitAndLanes) {
    Loaded l = LoadForTest("builtin:cornell:light=0.05", 0.1);
    WalkOptions wo;
    wo.estimator = Estimator::kGathering;
    wo.light_sampling = true;
    wo.seed = 17;
    const SurvivalPolicy p =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true);
    const uint64_t total = 60000 + 77;
    Solver one(*l.scene, *l.caster, wo, p);
    tbb::task_arena(1).execute([&] { one.RunBatch(total); });
    Solver two(*l.scene, *l.caster, wo, p);
    tbb::task_arena(2).execute([&] {
        for (uint64_t b : {1u, 999u, 20001u}) two.RunBatch(b);
        two.RunBatch(total - two.paths_done());
    });
    EXPECT_TRUE(SameSums(one.accumulator(), two.accumulator()));
    EXPECT_EQ(one.stats().rays, two.stats().rays);
    EXPECT_EQ(one.stats().shadow_rays, two.stats().shadow_rays);
    // Several paths in flight per thread: the same sums again, both transitions.
    for (Transition t : {Transition::kDiscrete, Transition::kContinuous}) {
        WalkOptions a = wo, b = wo;
        a.transition = b.transition = t;
        a.lanes = 1;
        b.lanes = kMaxLanes;
        Solver sa(*l.scene, *l.caster, a, p), sb(*l.scene, *l.caster, b, p);
        tbb::task_arena(2).execute([&] {
            sa.RunBatch(20000);
            sb.RunBatch(20000);
        });
        EXPECT_TRUE(SameSums(sa.accumulator(), sb.accumulator())) << Name(t);
        EXPECT_EQ(sa.stats().shadow_rays, sb.stats().shadow_rays) << Name(t);
    }
    // And a different seed differs.
    wo.seed = 18;
    Solver other(*l.scene, *l.caster, wo, p);
    tbb::task_arena(2).execute([&] { other.RunBatch(total); });
    EXPECT_FALSE(SameSums(one.accumulator(), other.accumulator()));
}

TEST(LightSampling, RefusedWithShooting) {
    Loaded l = LoadForTest(kSpec);
    WalkOptions wo;
    wo.estimator = Estimator::kShooting;
    wo.light_sampling = true;
    try {
        Walker w(*l.scene, *l.caster, wo);
        FAIL() << "shooting with light sampling was accepted";
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
        EXPECT_NE(std::string(e.what()).find("light sampling"), std::string::npos);
        EXPECT_NE(std::string(e.what()).find("shooting"), std::string::npos);
    }
}

TEST(LightSampling, WalkChanges) {
    // A switch to shooting ends light sampling; a switch to gathering can turn it on.
    Loaded l = LoadForTest(kSpec);
    SceneAnalysis analysis(*l.scene, *l.caster);
    SolveOptions o;
    o.walk.estimator = Estimator::kGathering;
    o.walk.light_sampling = true;
    o.stopping.max_paths = 20000;
    o.batch_paths = 6000;
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
    tbb::task_arena(2).execute([&] { solve.RunBatch(); });
    EXPECT_NE(solve.Progress(0).walk_text.find("light sampling"), std::string::npos);
    SolveChange change;
    change.walk = WalkChange{Estimator::kShooting, {}, {}, {}, {}};
    solve.ScheduleChange(change);
    tbb::task_arena(2).execute([&] { solve.RunBatch(); });
    const SolveProgress p = solve.Progress(0);
    EXPECT_EQ(p.walk.estimator, Estimator::kShooting);
    EXPECT_FALSE(p.walk.light_sampling);
    // Turning it on while shooting is in force is not applied (with a warning)...
    solve.TakeNotices();
    change.walk = WalkChange{{}, {}, {}, {}, true};
    solve.ScheduleChange(change);
    bool warned = false;
    for (const SolveNotice& n : solve.TakeNotices()) {
        warned = warned || (n.kind == SolveNotice::Kind::kWarning &&
                            n.text.find("light sampling") != std::string::npos);
    }
    EXPECT_TRUE(warned);
    EXPECT_FALSE(solve.Progress(0).walk.light_sampling);
    // ... and with a switch back to gathering it is.
    change.walk = WalkChange{Estimator::kGathering, {}, {}, {}, true};
    solve.ScheduleChange(change);
    EXPECT_TRUE(solve.Progress(0).walk.light_sampling);
    EXPECT_EQ(solve.Progress(0).walk.estimator, Estimator::kGathering);
    // And a solve asked for shooting with light sampling is refused up front.
    o.walk.estimator = Estimator::kShooting;
    EXPECT_THROW(ProgressiveSolve(*l.scene, *l.caster, analysis, o), Error);
}

}  // namespace
}  // namespace rad::testing
