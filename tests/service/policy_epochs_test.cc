// File: tests/service/policy_epochs_test.cc
// A survival-policy change in the middle of a served solve keeps the estimate unbiased
// and its reported variance right, checked against exact answers
// (tests/engine/exact_box.h): the closed furnace (B = 2 everywhere) and the closed unit
// box of `builtin:box`, whose form factors have closed forms. The second policy is a
// constant, a per-patch array, or one of the region-of-interest policies
// (importance-driven from a region, radiosity-driven from the solve's own estimate at the
// switch).
//
// The service pools every epoch's samples (sum and sum of squares per patch), so the
// reported B is E plus the pooled mean and its variance the pooled sample variance over
// n. With n_e paths in epoch e and Var_e the exact variance of one path's score under
// epoch e's policy, the variance of the pooled mean is sum_e n_e Var_e / n^2 (gathering:
// per patch, with the paths started there). A radiosity-driven alpha depends on the first
// epoch's samples, but only the variance of the later paths depends on alpha, not their
// mean, so the pooled mean stays unbiased and the formula holds given the alpha used.
//
// Tolerances and odds. Means: |B - B_exact| < 5 reported standard deviations, per patch
// and channel, 18 comparisons per case and 90 in all; under the normal approximation the
// chance that a correct service fails one is below 90 * 5.7e-7 = 5e-5 (over 40 seeds per
// case, measured with the same engine calls while writing this test, the largest |z| of
// 3600 was 3.6). Variances: the reported variance of the mean is within 6% of the exact
// pooled one. Over those 40 seeds per case the ratio's spread (standard deviation) was
// 0.2% (shooting) and 0.4-0.8% (gathering), its largest deviation 0.8% (shooting) and
// 2.7% (gathering), so 6% is more than 7 spreads. The bound still catches a wrong
// combination rule: weighting the two epochs equally, or reporting the last epoch's
// variance alone, moves the predicted variance of the most sensitive patch by 13%
// (furnace), 16% (box, shooting, array) and 21% (box, gathering, constant). The seeds are
// fixed and the change lands at a fixed path (policy_at_paths), so every run computes the
// same numbers.

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>

#include "engine/builtin_scenes.h"
#include "engine/region.h"
#include "engine/scene_analysis.h"
#include "engine/sparse_form_factors.h"
#include "exact_box.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

using rad::testing::BoxFormFactors;
using rad::testing::GatheringVariance;
using rad::testing::Matrix;
using rad::testing::ShootingVariance;
using rad::testing::SolveRadiosity;

struct Case {
    const char* name;
    const char* scene;
    pb::Estimator estimator;
    // The second epoch's policy: a spec, or a per-patch array when empty.
    const char* second_policy;
    uint64_t seed;
};

void PrintTo(const Case& c, std::ostream* os) { *os << c.name; }

constexpr uint64_t kBatch = uint64_t(1) << 18;
constexpr uint64_t kPaths = 4 * kBatch;
const std::vector<float> kAlphaArray = {0.95f, 0.5f, 0.8f, 0.6f, 0.9f, 0.85f};

class PolicyEpochs : public ::testing::TestWithParam<Case> {};

TEST_P(PolicyEpochs, MidRunChangeKeepsThePooledEstimateUnbiasedWithTheRightVariance) {
    const Case& k = GetParam();
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin(k.scene, 0);
    pb::StartSolveRequest start = SolveRequest(info.scene_id(), k.seed, kPaths, kBatch);
    start.mutable_options()->set_estimator(k.estimator);
    // The exact variances below are those of independent paths.
    start.mutable_options()->set_sampler(pb::SAMPLER_RANDOM);
    start.set_start_paused(true);
    pb::SolveStatus st = client.StartSolve(start);

    // The switch after exactly kBatch paths; then off it goes.
    pb::UpdateSolveRequest change;
    change.set_solve_id(st.solve_id());
    change.set_policy_at_paths(kBatch);
    change.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    if (*k.second_policy) {
        change.mutable_policy()->set_spec(k.second_policy);
    } else {
        change.mutable_policy()->mutable_alpha()->Assign(kAlphaArray.begin(),
                                                         kAlphaArray.end());
    }
    client.UpdateSolve(change);
    RemoteSnapshot last = WatchToEnd(client, st.solve_id());
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
    ASSERT_EQ(last.head.progress().paths(), kPaths);
    EXPECT_EQ(last.head.progress().policy_epoch(), 1u);

    uint64_t n1 = 0;
    const pb::SolveStatus final_status = client.GetSolve(st.solve_id());
    for (const pb::SolveEvent& e : final_status.events()) {
        if (e.kind() == pb::EVENT_KIND_POLICY_CHANGED) n1 = e.paths();
    }
    ASSERT_EQ(n1, kBatch);

    // The exact answers, for the policies as the engine evaluates them on this scene.
    rad::Scene scene = rad::MakeBuiltinScene(k.scene, {});
    ASSERT_EQ(scene.num_patches(), 6u);
    rad::PolicySpec second_spec;
    if (*k.second_policy) {
        second_spec = rad::PolicySpec::Parse(k.second_policy);
    } else {
        second_spec.kind = rad::PolicySpec::Kind::kArray;
        second_spec.values = kAlphaArray;
    }
    const rad::SurvivalPolicy p1 =
        rad::MakeSurvivalPolicy(scene, rad::PolicySpec::Parse("reflectance"), true);
    // The adaptive policies as the server evaluates them: importance from the scene's
    // form factors (ray-cast deterministically), radiosity-driven from the estimate of
    // the first epoch, which an offline solve of the same seed reproduces bit for bit.
    auto caster = rad::MakeEmbreeRayCaster(scene);
    rad::SceneAnalysis analysis(scene, *caster);
    std::vector<double> importance;
    std::vector<rad::RgbD> reflected;
    rad::PolicyContext context;
    if (second_spec.needs_importance()) {
        importance = analysis.ReceivedImportance(
            rad::ParseRegion(scene, second_spec.region).patches);
        context.importance = &importance;
    }
    if (second_spec.needs_estimate()) {
        tbb::task_arena arena(2);
        arena.execute([&] {
            rad::WalkOptions walk;
            walk.seed = k.seed;
            walk.sampler = rad::Sampler::kRandom;
            walk.estimator = k.estimator == pb::ESTIMATOR_GATHERING
                                 ? rad::Estimator::kGathering
                                 : rad::Estimator::kShooting;
            rad::Solver first(scene, *caster, walk, p1);
            first.RunBatch(n1);
            reflected = first.ReflectedEstimate();
        });
        context.reflected = &reflected;
    }
    const rad::SurvivalPolicy p2 =
        rad::MakeSurvivalPolicy(scene, second_spec, true, context);
    EXPECT_EQ(last.head.progress().ratio_ave(), p2.ratio_ave);  // the same policy
    const std::vector<double> alpha1(p1.alpha.begin(), p1.alpha.end());
    const std::vector<double> alpha2(p2.alpha.begin(), p2.alpha.end());
    const Matrix f = BoxFormFactors(1, 1, 1, /*open=*/false);
    std::vector<double> area(6);
    for (size_t i = 0; i < 6; ++i) area[i] = scene.area(i);

    const bool shooting = k.estimator != pb::ESTIMATOR_GATHERING;
    const std::vector<rad::PatchResult> got = ToResults(last);
    ASSERT_EQ(got.size(), 6u);
    for (int c = 0; c < 3; ++c) {
        std::vector<double> r(6), e(6);
        for (size_t i = 0; i < 6; ++i) {
            r[i] = scene.reflectance(i)[c];
            e[i] = scene.emission(i)[c];
        }
        const std::vector<double> b = SolveRadiosity(f, r, e);
        const std::vector<double> v1 = shooting ? ShootingVariance(f, r, e, area, alpha1)
                                                : GatheringVariance(f, r, e, alpha1);
        const std::vector<double> v2 = shooting ? ShootingVariance(f, r, e, area, alpha2)
                                                : GatheringVariance(f, r, e, alpha2);
        for (size_t i = 0; i < 6; ++i) {
            // Paths that estimate patch i in each epoch: all of them for shooting; those
            // started at i for gathering (path p starts at patch p mod 6).
            auto count = [&](uint64_t end) {
                return shooting ? double(end) : double((end + 5 - i) / 6);
            };
            const double m1 = count(n1), m = count(kPaths), m2 = m - m1;
            const double exact_var = (m1 * v1[i] + m2 * v2[i]) / (m * m);
            const double B = got[i].radiosity[c], var = got[i].variance[c];
            const double z = (B - b[i]) / std::sqrt(var);
            EXPECT_LT(std::abs(z), 5.0) << k.name << " patch " << i << " channel " << c
                                        << ": B " << B << " exact " << b[i];
            EXPECT_NEAR(var / exact_var, 1.0, 0.06)
                << k.name << " patch " << i << " channel " << c;
        }
    }
}

INSTANTIATE_TEST_SUITE_P(
    Cases, PolicyEpochs,
    ::testing::Values(Case{"FurnaceShootingToConstant", "builtin:furnace",
                           pb::ESTIMATOR_SHOOTING, "constant:0.8", 21},
                      Case{"BoxShootingToArray", "builtin:box", pb::ESTIMATOR_SHOOTING,
                           "", 22},
                      Case{"BoxGatheringToConstant", "builtin:box",
                           pb::ESTIMATOR_GATHERING, "constant:0.9", 23},
                      Case{"BoxGatheringToRadiosityDriven", "builtin:box",
                           pb::ESTIMATOR_GATHERING, "radiosity-driven", 24},
                      Case{"BoxShootingToImportanceDriven", "builtin:box",
                           pb::ESTIMATOR_SHOOTING, "importance-driven:patches:0", 25}),
    [](const auto& info) { return std::string(info.param.name); });

}  // namespace
}  // namespace rad::service::testing
