// Regions of interest and the adaptive survival policies of the paper: radiosity-driven
// gathering (alpha ~ b) and importance-driven shooting (alpha ~ I - V).
#include <gtest/gtest.h>

#include <cmath>

#include "engine/error.h"
#include "engine/region.h"
#include "engine/scene_analysis.h"
#include "engine/sparse_form_factors.h"
#include "exact_box.h"
#include "test_util.h"

namespace rad::testing {
namespace {

const std::string kBox = "builtin:box:w=1.0,h=0.8,d=1.3";

std::vector<std::vector<double>> ExactBox(const Scene& s) {
    return ExactBoxRadiosity(s, 1.0, 0.8, 1.3, false);
}

std::vector<RgbD> ExactReflected(const Scene& s) {
    auto b = ExactBox(s);
    std::vector<RgbD> out(6);
    for (size_t i = 0; i < 6; ++i) {
        for (int c = 0; c < 3; ++c) out[i][c] = b[c][i] - s.emission(i)[c];
    }
    return out;
}

SparseRows Rows(const Loaded& l, uint32_t rays) {
    FormFactorOptions o;
    o.rays_per_patch = rays;
    SparseRows f;
    tbb::task_arena(2).execute([&] { f = EstimateFormFactors(*l.scene, *l.caster, o); });
    return f;
}

TEST(Region, ParsesEveryForm) {
    Loaded l = LoadForTest("builtin:cornell", 0.1);
    const Scene& s = *l.scene;
    EXPECT_EQ(ParseRegion(s, "patches:0-4,7,3").patches,
              (std::vector<uint32_t>{0, 1, 2, 3, 4, 7}));
    Region light = ParseRegion(s, "material:light");
    for (uint32_t i : light.patches) EXPECT_FALSE(s.emission(i).IsZero());
    Region walls = ParseRegion(s, "material:red+green");
    Region face = ParseRegion(s, "faces:6");  // the green wall
    EXPECT_GT(walls.patches.size(), face.patches.size());
    for (uint32_t i : face.patches) EXPECT_EQ(s.patch(i).face, 6u);
}

TEST(Region, Errors) {
    Loaded l = LoadForTest("builtin:cornell");
    auto expect = [&](const std::string& text, const std::string& part) {
        try {
            ParseRegion(*l.scene, text);
            FAIL() << text;
        } catch (const Error& e) {
            EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
            EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
        }
    };
    expect("patches:19", "patch 19 is out of range (the scene has 19 patches)");
    expect("patches:x", "'x' is not an index");
    expect("material:blue",
           "no material named 'blue' (the scene has: white, red, green, light)");
    expect("patches:", "expected patches:LIST");
    expect("walls", "expected patches:LIST, faces:LIST or material:NAME");
}

TEST(Adaptive, RadiosityDrivenFollowsBAtTheCostOfAlphaEqualR) {
    Loaded l = LoadForTest(kBox);
    const Scene& s = *l.scene;
    std::vector<RgbD> b = ExactReflected(s);
    PolicyContext ctx;
    ctx.reflected = &b;
    SurvivalPolicy p =
        MakeSurvivalPolicy(s, PolicySpec::Parse("radiosity-driven"), false, ctx);
    double mean_alpha = 0, mean_r = 0;
    for (size_t i = 0; i < 6; ++i) {
        const float r = s.reflectance(i).MaxComponent();
        EXPECT_GE(p.alpha[i],
                  std::min(1.0f, std::pow(r, 4.0f / 3) + kClampEpsilon) - 1e-6f);
        EXPECT_LE(p.alpha[i], 1.0f);
        mean_alpha += s.area(i) * p.alpha[i];
        mean_r += s.area(i) * r;
        for (size_t j = 0; j < 6; ++j) {
            // Where neither bound binds, alpha is proportional to b: order is preserved.
            if (b[i].MaxComponent() > b[j].MaxComponent()) {
                EXPECT_GE(p.alpha[i], p.alpha[j]);
            }
        }
    }
    EXPECT_NEAR(mean_alpha / mean_r, 1.0, 1e-4);
    // Without a coarse solution the policy cannot be evaluated.
    try {
        MakeSurvivalPolicy(s, PolicySpec::Parse("radiosity-driven"), true);
        FAIL();
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition);
    }
}

TEST(Adaptive, AdaptivePoliciesAreUnbiased) {
    // z-tests against the box's exact solution (|z| < 5 on every patch and channel).
    Loaded l = LoadForTest(kBox);
    const Scene& s = *l.scene;
    std::vector<RgbD> b = ExactReflected(s);
    SparseRows f = Rows(l, 20000);
    std::vector<double> importance =
        ReceivedImportance(s, f, ParseRegion(s, "patches:0").patches);
    PolicyContext ctx;
    ctx.reflected = &b;
    ctx.importance = &importance;
    for (auto [estimator, policy] :
         {std::pair{Estimator::kGathering, std::string("radiosity-driven")},
          std::pair{Estimator::kShooting, std::string("importance-driven:patches:0")}}) {
        WalkOptions wo = PseudoRandomWalk();
        wo.estimator = estimator;
        wo.seed = 17;
        Solver solver(s, *l.caster, wo,
                      MakeSurvivalPolicy(s, PolicySpec::Parse(policy), true, ctx));
        tbb::task_arena(2).execute([&] { solver.RunBatch(600000); });
        ZStats z = CompareWithExact(solver, ExactBox(s));
        EXPECT_LT(z.max_abs_z, 5.0) << policy;
        EXPECT_LT(z.max_rel_se, 0.01) << policy;
    }
}

TEST(Adaptive, ShootCoarseThenGatherOnTheRegion) {
    // A coarse shooting solve with alpha = R, then radiosity-driven gathering from the
    // region {floor, ceiling} with alpha from the running estimate: the pooled estimate
    // is unbiased on every patch (the region pools both estimators, the rest keeps
    // shooting).
    Loaded l = LoadForTest(kBox);
    const Scene& s = *l.scene;
    WalkOptions shoot;
    shoot.seed = 23;
    Solver solver(s, *l.caster, shoot,
                  MakeSurvivalPolicy(s, PolicySpec::Parse("reflectance"), true));
    tbb::task_arena arena(2);
    arena.execute([&] { solver.RunBatch(300000); });
    WalkOptions gather = shoot;
    gather.estimator = Estimator::kGathering;
    gather.start_patches = ParseRegion(s, "patches:0-1").patches;
    std::vector<RgbD> coarse = solver.ReflectedEstimate();
    PolicyContext ctx;
    ctx.reflected = &coarse;
    solver.SetWalkOptions(gather);
    solver.SetPolicy(
        MakeSurvivalPolicy(s, PolicySpec::Parse("radiosity-driven"), true, ctx));
    arena.execute([&] { solver.RunBatch(300000); });
    EXPECT_EQ(solver.accumulator().paths(0), 300000u + 150000u);
    EXPECT_EQ(solver.accumulator().paths(3), 300000u);
    ZStats z = CompareWithExact(solver, ExactBox(s));
    EXPECT_LT(z.max_abs_z, 5.0);
}

// Inverse efficiency on a region: (variance of one path's area-weighted estimate over the
// region, averaged over channels) x (rays per path).
double InverseEfficiency(const Solver& solver, const Region& region) {
    const Scene& s = solver.scene();
    double var = 0;
    for (uint32_t i : region.patches) {
        PatchResult r = solver.Result(i);
        var += s.area(i) * r.variance.Sum() / 3 * double(solver.accumulator().paths(i));
    }
    var /= region.Area(s);
    return var * solver.stats().mean_path_length();
}

TEST(Adaptive, ImportanceDrivenShootingBeatsAlphaEqualROnTheRegion) {
    // builtin:rooms (the paper's Figure 2): the region of interest is the far wall of
    // room b; room a, with R = 0.9, holds half the light but sends little of it through
    // the window. With alpha = R a shooting path from room a bounces ~10 times there for
    // nothing; importance-driven survival cuts those paths short and lets paths live
    // where they can still reach the region. Measured: 1.17x the efficiency of alpha = R
    // for seeds 1, 2, 3 and 31 (400k paths each; the closed forms on the sparse F predict
    // 1.17x; rho(diag(R^4/alpha^3) F) = 0.92 < 1, so the variance estimates are reliable,
    // with ~1% relative error): 1.1x is the bound.
    Loaded l = LoadForTest("builtin:rooms", 0.25);
    const Scene& s = *l.scene;
    SparseRows f = Rows(l, 2000);
    Region region = ParseRegion(s, "material:far_wall");
    std::vector<double> importance = ReceivedImportance(s, f, region.patches);
    PolicyContext ctx;
    ctx.importance = &importance;
    WalkOptions wo;
    wo.seed = 31;
    double inv_eff[2];
    std::vector<PatchResult> results[2];
    const std::string policies[2] = {"reflectance",
                                     "importance-driven:material:far_wall"};
    for (int k = 0; k < 2; ++k) {
        Solver solver(s, *l.caster, wo,
                      MakeSurvivalPolicy(s, PolicySpec::Parse(policies[k]), true, ctx));
        tbb::task_arena(2).execute([&] { solver.RunBatch(400000); });
        inv_eff[k] = InverseEfficiency(solver, region);
        results[k] = solver.Results();
    }
    const double gain = inv_eff[0] / inv_eff[1];
    ::testing::Test::RecordProperty("efficiency_gain", std::to_string(gain));
    EXPECT_GT(gain, 1.1);
    // Both are unbiased for the same B: they agree on the region within |z| < 5.
    for (uint32_t i : region.patches) {
        for (int c = 0; c < 3; ++c) {
            double d = results[0][i].radiosity[c] - results[1][i].radiosity[c];
            double se = std::sqrt(results[0][i].variance[c] + results[1][i].variance[c]);
            EXPECT_LT(std::abs(d) / se, 5.0) << "patch " << i;
        }
    }
}

TEST(Adaptive, RegionGatheringStartsOnlyThere) {
    Loaded l = LoadForTest(kBox);
    WalkOptions wo;
    wo.estimator = Estimator::kGathering;
    wo.start_patches = {2, 4};
    Walker w(*l.scene, *l.caster, wo);
    EXPECT_EQ(w.sweep_paths(), 2u);
    EXPECT_EQ(w.start_patch(0), 2u);
    EXPECT_EQ(w.start_patch(1), 4u);
    EXPECT_EQ(w.starts_per_sweep(0), 0u);
}

}  // namespace
}  // namespace rad::testing
