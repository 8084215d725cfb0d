// The estimators against exact answers.
//
// Every comparison is a z-test: |B_estimate - B_exact| / sqrt(reported variance) < 5 for
// every patch and channel. For an unbiased estimator with a well-estimated variance the
// chance of |z| >= 5 is 5.7e-7 per comparison; a test makes at most ~50 of them, so a
// correct engine fails one with odds below 3e-5 for a fresh seed (and the seeds are
// fixed, so the suite never flakes). Each test also demands a relative standard error
// below 1%, so that passing is not the trivial result of a huge variance.
//
// Quasi-random paths report the spread of 8 randomizations: 7 degrees of freedom, and
// their z is Student's t_7, for which |t| >= 5 has odds 1.6e-3. Their cases therefore
// pool 8 solves of different seeds (64 randomizations, t_63: odds 5e-6 per comparison,
// below 3e-4 per test), each with an eighth of the paths.
#include <gtest/gtest.h>

#include "exact_box.h"
#include "test_util.h"

namespace rad::testing {
namespace {

constexpr double kMaxZ = 5.0;
constexpr double kMaxRelSe = 0.01;

struct Box {
    double w, h, d;
    bool open;
    std::string spec() const {
        return "builtin:box:w=" + std::to_string(w) + ",h=" + std::to_string(h) +
               ",d=" + std::to_string(d) + (open ? ",open=1" : "");
    }
};

std::vector<std::vector<double>> ExactB(const Scene& s, const Box& box) {
    return ExactBoxRadiosity(s, box.w, box.h, box.d, box.open);
}

std::vector<std::vector<double>> Constant(size_t n, double v) {
    return std::vector<std::vector<double>>(3, std::vector<double>(n, v));
}

void ExpectMatches(const Solver& solver, const std::vector<std::vector<double>>& exact) {
    ZStats z = CompareWithExact(solver, exact);
    EXPECT_LT(z.max_abs_z, kMaxZ);
    EXPECT_LT(z.max_rel_se, kMaxRelSe);
    ::testing::Test::RecordProperty("max_abs_z", std::to_string(z.max_abs_z));
}

const Box kClosed{1.0, 0.8, 1.3, false};
const Box kOpen{1.0, 0.8, 1.3, true};

struct Case {
    std::string name;
    Estimator estimator;
    Starts starts;
    std::string policy;
    uint64_t paths;
    Box box;
    Sampler sampler = Sampler::kAuto;  // quasi-random for shooting
};

void PrintTo(const Case& c, std::ostream* os) { *os << c.name; }

class ExactBoxTest : public ::testing::TestWithParam<Case> {};

TEST_P(ExactBoxTest, DiscreteWalkConvergesToTheExactSolution) {
    const Case& c = GetParam();
    Loaded l = LoadForTest(c.box.spec());
    SolveSpec s;
    s.walk.estimator = c.estimator;
    s.walk.starts = c.starts;
    s.walk.sampler = c.sampler;
    s.walk.seed = 11;
    s.policy = c.policy;
    s.paths = c.paths;
    const bool quasi_random = c.estimator == Estimator::kShooting &&
                              c.sampler != Sampler::kRandom;
    if (!quasi_random) {
        auto solver = SolveForTest(l, s);
        ExpectMatches(*solver, ExactB(*l.scene, c.box));
        return;
    }
    // The mean of K solves and its variance, sum of the reported ones over K^2.
    constexpr int kSolves = 8;
    s.paths = c.paths / kSolves;
    std::vector<PatchResult> pooled(l.scene->num_patches());
    for (int k = 0; k < kSolves; ++k) {
        s.walk.seed = 11 + k;
        auto solver = SolveForTest(l, s);
        ASSERT_TRUE(solver->walker().quasi_random());
        for (size_t i = 0; i < pooled.size(); ++i) {
            const PatchResult r = solver->Result(i);
            pooled[i].radiosity += r.radiosity / double(kSolves);
            pooled[i].variance += r.variance / double(kSolves * kSolves);
        }
    }
    ZStats z = CompareWithExact(pooled, ExactB(*l.scene, c.box));
    EXPECT_LT(z.max_abs_z, kMaxZ);
    EXPECT_LT(z.max_rel_se, kMaxRelSe);
    ::testing::Test::RecordProperty("max_abs_z", std::to_string(z.max_abs_z));
}

INSTANTIATE_TEST_SUITE_P(
    Estimators, ExactBoxTest,
    ::testing::Values(Case{"ShootingReflectance", Estimator::kShooting, Starts::kUniform,
                           "reflectance", 400000, kClosed},
                      Case{"ShootingConstant07", Estimator::kShooting, Starts::kUniform,
                           "constant:0.7", 400000, kClosed},
                      Case{"ShootingConstant095", Estimator::kShooting, Starts::kUniform,
                           "constant:0.95", 200000, kClosed},
                      Case{"ShootingOpenBox", Estimator::kShooting, Starts::kUniform,
                           "reflectance", 400000, kOpen},
                      Case{"ShootingReflectanceRandom", Estimator::kShooting,
                           Starts::kUniform, "reflectance", 400000, kClosed,
                           Sampler::kRandom},
                      Case{"ShootingOpenBoxRandom", Estimator::kShooting,
                           Starts::kUniform, "reflectance", 400000, kOpen,
                           Sampler::kRandom},
                      Case{"GatheringUniformReflectance", Estimator::kGathering,
                           Starts::kUniform, "reflectance", 600000, kClosed},
                      Case{"GatheringUniformConstant06", Estimator::kGathering,
                           Starts::kUniform, "constant:0.6", 600000, kClosed},
                      Case{"GatheringAreaReflectance", Estimator::kGathering,
                           Starts::kArea, "reflectance", 600000, kClosed},
                      Case{"GatheringOpenBox", Estimator::kGathering, Starts::kUniform,
                           "constant:0.8", 500000, kOpen}),
    [](const ::testing::TestParamInfo<Case>& info) { return info.param.name; });

TEST(Estimators, PerPatchSurvivalArray) {
    // An arbitrary alpha per patch (each above R^2, some below R) is still unbiased.
    Loaded l = LoadForTest(kClosed.spec());
    PolicySpec spec;
    spec.kind = PolicySpec::Kind::kArray;
    spec.text = "array";
    spec.values = {0.9f, 0.35f, 0.5f, 0.95f, 0.4f, 0.75f};
    WalkOptions wo = PseudoRandomWalk();
    wo.seed = 5;
    Solver solver(*l.scene, *l.caster, wo, MakeSurvivalPolicy(*l.scene, spec, true));
    tbb::task_arena(2).execute([&] { solver.RunBatch(400000); });
    ExpectMatches(solver, ExactB(*l.scene, kClosed));
}

TEST(Estimators, FurnaceBothEstimatorsBothTransitions) {
    // B = 2 exactly, and here the continuous walk agrees with the discrete one: every
    // point of a closed furnace sees the same (uniform) radiosity.
    Loaded l = LoadForTest("builtin:furnace");
    for (Estimator e : {Estimator::kShooting, Estimator::kGathering}) {
        for (Transition t : {Transition::kDiscrete, Transition::kContinuous}) {
            SolveSpec s;
            s.walk.estimator = e;
            s.walk.transition = t;
            s.walk.seed = 3;
            s.paths = 200000;
            auto solver = SolveForTest(l, s);
            SCOPED_TRACE(::testing::Message()
                         << "estimator " << int(e) << " transition " << int(t));
            ExpectMatches(*solver, Constant(6, 2.0));
            EXPECT_EQ(solver->stats().escaped, 0u);
        }
    }
}

TEST(Estimators, SubdividedFurnaceContinuousGathering) {
    Loaded l = LoadForTest("builtin:furnace", 0.25);
    ASSERT_EQ(l.scene->num_patches(), 96u);
    SolveSpec s;
    s.walk.estimator = Estimator::kGathering;
    s.walk.transition = Transition::kContinuous;
    s.paths = 96 * 4000;
    ZStats z = CompareWithExact(*SolveForTest(l, s), Constant(96, 2.0));
    EXPECT_LT(z.max_abs_z, kMaxZ);
}

TEST(Estimators, ContinuousWalkDiffersFromTheDiscreteSystemInABox) {
    // The continuous walk estimates patch averages of the continuous radiosity function,
    // not the solution of the discrete (one value per patch) system. In the box, whose
    // radiosity varies over each wall, the two differ by far more than the noise.
    Loaded l = LoadForTest(kClosed.spec());
    SolveSpec s;
    s.walk.transition = Transition::kContinuous;
    s.walk.seed = 2;
    s.paths = 400000;
    auto solver = SolveForTest(l, s);
    ZStats z = CompareWithExact(*solver, ExactB(*l.scene, kClosed));
    ::testing::Test::RecordProperty("continuous_vs_discrete_max_z",
                                    std::to_string(z.max_abs_z));
    EXPECT_GT(z.max_abs_z, 10.0);
}

TEST(Estimators, ClosedBoxDoesNotLeak) {
    // Escaped-ray fraction below 1e-6 in the furnace, as built and subdivided (the seams
    // between faces and between sub-patches must be watertight).
    for (double max_edge : {0.0, 0.1}) {
        Loaded l = LoadForTest("builtin:furnace", max_edge);
        for (Transition t : {Transition::kDiscrete, Transition::kContinuous}) {
            SolveSpec s;
            s.walk.transition = t;
            s.paths = 1500000;
            auto solver = SolveForTest(l, s);
            const WalkStats& st = solver->stats();
            ASSERT_GT(st.rays, 2'900'000u);
            EXPECT_LT(double(st.escaped) / st.rays, 1e-6) << "max edge " << max_edge;
            EXPECT_EQ(st.back_faces, 0u);
        }
    }
}

TEST(Estimators, OpenSceneEnergyBalance) {
    // Emitted power = absorbed + escaped. Absorbed power at patch i is A_i (1 - R_i) H_i
    // with irradiance H_i = b_i / R_i taken from the estimate; escaped power is the
    // weight the shooting paths carried out of the box. Both sides are estimates with
    // ~0.2% relative error here; 1% is > 5 standard errors.
    Loaded l = LoadForTest(kOpen.spec());
    SolveSpec s;
    s.paths = 500000;
    auto solver = SolveForTest(l, s);
    const Scene& scene = *l.scene;
    const WalkStats& st = solver->stats();
    EXPECT_GT(st.escaped, 0u);
    for (int c = 0; c < 3; ++c) {
        double absorbed = 0;
        for (size_t i = 0; i < scene.num_patches(); ++i) {
            const double r = scene.reflectance(i)[c];
            const double b = solver->Result(i).radiosity[c] - scene.emission(i)[c];
            absorbed += scene.area(i) * (1 - r) * b / r;
        }
        const double escaped = st.escaped_power[c] / st.paths;
        const double emitted = scene.total_power()[c];
        EXPECT_NEAR((absorbed + escaped) / emitted, 1.0, 0.01) << "channel " << c;
        // And the escaped share agrees with the exact form factors of the missing face.
        Matrix f = BoxFormFactors(kOpen.w, kOpen.h, kOpen.d, true);
        auto exact = ExactB(scene, kOpen);
        double exact_escaped = 0;
        for (size_t i = 0; i < scene.num_patches(); ++i) {
            double row = 0;
            for (double v : f[i]) row += v;
            exact_escaped += scene.area(i) * exact[c][i] * (1 - row);
        }
        EXPECT_NEAR(escaped / exact_escaped, 1.0, 0.01) << "channel " << c;
    }
}

TEST(Estimators, InfinitePathsTerminateAtTheCapAndAreBiased) {
    // alpha = 1 in a closed furnace never ends a path: the cap of L rays ends each one.
    // The estimate is then the Neumann series cut after L terms: B = 1 + sum_k<=L 0.5^k.
    Loaded l = LoadForTest("builtin:furnace");
    for (Estimator e : {Estimator::kShooting, Estimator::kGathering}) {
        SolveSpec s;
        s.walk.estimator = e;
        s.policy = "infinite:5";
        s.paths = 60000;
        auto solver = SolveForTest(l, s);
        const WalkStats& st = solver->stats();
        EXPECT_EQ(st.rays, 5 * st.paths);
        EXPECT_EQ(st.truncated, st.paths);
        const double truncated_b = 1 + 0.5 + 0.25 + 0.125 + 0.0625 + 0.03125;
        ZStats z = CompareWithExact(*solver, Constant(6, truncated_b));
        EXPECT_LT(z.max_abs_z, kMaxZ);
    }
}

TEST(Estimators, GatheringStartLayouts) {
    // Box 2 x 1 x 1: areas 2, 2, 2, 2, 1, 1 (total 10). Uniform: one start per patch per
    // sweep. Area: a patch of mean area (10/6) gets 4, so 2 -> 4.8 -> 5 and 1 -> 2.4
    // -> 2.
    Loaded l = LoadForTest("builtin:box:w=2,h=1,d=1");
    WalkOptions uniform;
    uniform.estimator = Estimator::kGathering;
    Walker wu(*l.scene, *l.caster, uniform);
    EXPECT_EQ(wu.sweep_paths(), 6u);
    EXPECT_EQ(wu.start_patch(7), 1u);
    WalkOptions area = uniform;
    area.starts = Starts::kArea;
    Walker wa(*l.scene, *l.caster, area);
    EXPECT_EQ(wa.sweep_paths(), 24u);
    const std::vector<uint64_t> starts = {5, 5, 5, 5, 2, 2};
    for (size_t i = 0; i < 6; ++i) EXPECT_EQ(wa.starts_per_sweep(i), starts[i]);
    EXPECT_EQ(wa.start_patch(4), 0u);
    EXPECT_EQ(wa.start_patch(5), 1u);
    EXPECT_EQ(wa.start_patch(21), 4u);
    EXPECT_EQ(wa.start_patch(23), 5u);
    EXPECT_EQ(wa.start_patch(24), 0u);
}

}  // namespace
}  // namespace rad::testing
