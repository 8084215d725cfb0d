// File: tests/service/walk_switch_test.cc
// Switching the random walk of a served solve mid-run (UpdateSolveRequest.walk), with or
// without a new policy: shoot coarse with alpha = R, then gather on a region of interest
// with radiosity-driven survival evaluated from the solve's own estimate (the paper's
// recommended sequence), or change only the region gathering starts from. Every
// estimator's paths are unbiased for the same b, so the pooled estimate must stay
// unbiased, and the run must be the offline engine's, bit for bit.
//
// Tolerances and odds. Each patch and channel of the final estimate is compared with the
// exact B of the box (closed-form form factors, tests/engine/exact_box.h): |B - B_exact|
// < 5 reported standard deviations, 18 comparisons per test, 36 in all. Under the normal
// approximation a correct service fails one with probability below 36 * 5.7e-7 = 2e-5;
// over 40 seeds per test, measured with the same calls while writing this test, the
// largest |z| of 720 per test was 3.1. The seeds and the switch paths are fixed, so every
// run computes the same numbers. Path counts, events and the offline comparison are
// exact.

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>

#include "engine/builtin_scenes.h"
#include "exact_box.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

using rad::testing::BoxFormFactors;
using rad::testing::Matrix;
using rad::testing::SolveRadiosity;

// |z| < 5 for every patch and channel of `got` against the exact B of the closed box.
void ExpectUnbiased(const rad::Scene& scene, const Matrix& f,
                    const std::vector<rad::PatchResult>& got, const char* what) {
    const size_t n = scene.num_patches();
    ASSERT_EQ(got.size(), n);
    for (int c = 0; c < 3; ++c) {
        std::vector<double> r(n), e(n);
        for (size_t i = 0; i < n; ++i) {
            r[i] = scene.reflectance(i)[c];
            e[i] = scene.emission(i)[c];
        }
        const std::vector<double> b = SolveRadiosity(f, r, e);
        for (size_t i = 0; i < n; ++i) {
            const double z = (got[i].radiosity[c] - b[i]) / std::sqrt(got[i].variance[c]);
            EXPECT_LT(std::abs(z), 5.0)
                << what << ": patch " << i << " channel " << c << ": B "
                << got[i].radiosity[c] << " exact " << b[i];
        }
    }
}

// Gathering paths in [begin, end) that start at patch i, when path p starts at patch
// p mod n (uniform starts over n patches in order).
uint64_t StartsAt(uint64_t begin, uint64_t end, uint64_t i, uint64_t n) {
    auto below = [&](uint64_t x) { return x / n + (x % n > i ? 1 : 0); };
    return below(end) - below(begin);
}

TEST(WalkSwitch, ShootingThenRadiosityDrivenGatheringOnARegionStaysUnbiased) {
    const char* kScene = "builtin:box:w=1.0,h=0.8,d=1.3";
    constexpr uint64_t kSwitch = 300'000, kPaths = 600'000, kSeed = 41;
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin(kScene, 0);
    pb::StartSolveRequest start =
        SolveRequest(info.scene_id(), kSeed, kPaths, uint64_t(1) << 17, "reflectance");
    start.set_start_paused(true);
    const pb::SolveStatus st = client.StartSolve(start);

    pb::UpdateSolveRequest change;
    change.set_solve_id(st.solve_id());
    change.mutable_policy()->set_spec("radiosity-driven");
    change.mutable_walk()->set_estimator(pb::ESTIMATOR_GATHERING);
    change.mutable_walk()->set_region("patches:0-1");
    change.set_policy_at_paths(kSwitch);
    change.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    client.UpdateSolve(change);
    const RemoteSnapshot last = WatchToEnd(client, st.solve_id());
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
    const pb::Progress& p = last.head.progress();
    EXPECT_EQ(p.paths(), kPaths);
    EXPECT_EQ(p.policy_epoch(), 1u);
    EXPECT_EQ(p.estimator(), pb::ESTIMATOR_GATHERING);
    EXPECT_EQ(p.region(), "patches:0-1");
    EXPECT_EQ(p.region_patches(), 2u);
    EXPECT_NE(p.walk().find("from region patches:0-1"), std::string::npos) << p.walk();
    EXPECT_GT(p.region_relative_standard_error(), 0);

    // The switch, as events at the path it was asked for.
    bool walk_event = false, policy_event = false;
    const pb::SolveStatus final_status = client.GetSolve(st.solve_id());
    for (const pb::SolveEvent& e : final_status.events()) {
        if (e.kind() == pb::EVENT_KIND_WALK_CHANGED) {
            walk_event = true;
            EXPECT_EQ(e.paths(), kSwitch);
            EXPECT_EQ(e.policy_epoch(), 1u);
            EXPECT_NE(e.description().find("gathering"), std::string::npos);
        }
        if (e.kind() == pb::EVENT_KIND_POLICY_CHANGED) {
            policy_event = true;
            EXPECT_EQ(e.paths(), kSwitch);
            EXPECT_NE(e.description().find("radiosity-driven"), std::string::npos);
        }
    }
    EXPECT_TRUE(walk_event);
    EXPECT_TRUE(policy_event);

    // Every shooting path counts for every patch; the gathering paths only for the two
    // region patches, half each.
    ASSERT_EQ(last.paths.size(), 6u);
    for (size_t i = 0; i < 6; ++i) {
        EXPECT_EQ(last.paths[i], i < 2 ? kSwitch + (kPaths - kSwitch) / 2 : kSwitch)
            << "patch " << i;
    }

    rad::Scene scene = rad::MakeBuiltinScene(kScene, {});
    const std::vector<rad::PatchResult> got = ToResults(last);
    ExpectUnbiased(scene, BoxFormFactors(1.0, 0.8, 1.3, /*open=*/false), got,
                   "shoot, then gather on patches 0-1");

    // The engine's own sequence, offline: the same numbers bit for bit.
    auto caster = rad::MakeEmbreeRayCaster(scene);
    std::vector<rad::PatchResult> offline;
    tbb::task_arena arena(2);
    arena.execute([&] {
        rad::WalkOptions walk;
        walk.seed = kSeed;
        rad::Solver solver(
            scene, *caster, walk,
            rad::MakeSurvivalPolicy(scene, rad::PolicySpec::Parse("reflectance"), true));
        solver.RunBatch(kSwitch);
        const std::vector<rad::RgbD> reflected = solver.ReflectedEstimate();
        rad::PolicyContext context;
        context.reflected = &reflected;
        walk.estimator = rad::Estimator::kGathering;
        walk.start_patches = {0, 1};
        solver.SetWalkOptions(walk);
        solver.SetPolicy(rad::MakeSurvivalPolicy(
            scene, rad::PolicySpec::Parse("radiosity-driven"), true, context));
        solver.RunBatch(kPaths - kSwitch);
        offline = solver.Results();
    });
    EXPECT_TRUE(BitEqual(got, offline));
}

TEST(WalkSwitch, AWalkChangeAloneKeepsThePolicyInANewEpoch) {
    constexpr uint64_t kBatch = uint64_t(1) << 18, kSeed = 42;
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:box", 0);
    // Gathering from patches 2-3 only, then from every patch, with the same policy
    // throughout. (Not continuous transitions: they estimate the patch averages of the
    // continuous equation, which the one-patch-per-face box's discrete B is not.)
    pb::StartSolveRequest start =
        SolveRequest(info.scene_id(), kSeed, 2 * kBatch, kBatch, "constant:0.7");
    start.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
    start.mutable_options()->set_region("patches:2-3");
    start.set_start_paused(true);
    const pb::SolveStatus st = client.StartSolve(start);
    EXPECT_EQ(st.options().region(), "patches:2-3");
    EXPECT_EQ(st.progress().region_patches(), 2u);

    pb::UpdateSolveRequest change;
    change.set_solve_id(st.solve_id());
    change.mutable_walk()->set_region("");
    change.set_policy_at_paths(kBatch);
    change.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    client.UpdateSolve(change);
    const RemoteSnapshot last = WatchToEnd(client, st.solve_id());
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
    const pb::Progress& p = last.head.progress();
    EXPECT_EQ(p.policy_epoch(), 1u);
    EXPECT_EQ(p.policy(), st.progress().policy());  // the same policy, a new epoch
    EXPECT_EQ(p.region(), "");
    EXPECT_EQ(p.walk(), "gathering, uniform starts, discrete transitions, pseudo-random paths");
    EXPECT_EQ(p.estimator(), pb::ESTIMATOR_GATHERING);

    ASSERT_EQ(last.paths.size(), 6u);
    for (uint64_t i = 0; i < 6; ++i) {
        // Before the switch path p started at patch 2 + p mod 2; after it, at p mod 6.
        const uint64_t before = i == 2 || i == 3 ? StartsAt(0, kBatch, i - 2, 2) : 0;
        EXPECT_EQ(last.paths[i], before + StartsAt(kBatch, 2 * kBatch, i, 6))
            << "patch " << i;
    }
    rad::Scene scene = rad::MakeBuiltinScene("builtin:box", {});
    ExpectUnbiased(scene, BoxFormFactors(1, 1, 1, /*open=*/false), ToResults(last),
                   "gather on patches 2-3, then everywhere");
}

TEST(WalkSwitch, BadWalkChangesAreRefusedNamingTheField) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:box", 0);
    std::string message;
    pb::StartSolveRequest bad_start = SolveRequest(info.scene_id(), 1, 1 << 20);
    bad_start.mutable_options()->set_region("material:nope");
    EXPECT_EQ(CodeOf([&] { client.StartSolve(bad_start); }, &message),
              grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(message.find("options.region"), std::string::npos) << message;

    pb::StartSolveRequest start = SolveRequest(info.scene_id(), 1, 1 << 20);
    start.set_start_paused(true);
    const pb::SolveStatus st = client.StartSolve(start);
    pb::UpdateSolveRequest region;
    region.set_solve_id(st.solve_id());
    region.mutable_walk()->set_region("patches:99");
    EXPECT_EQ(CodeOf([&] { client.UpdateSolve(region); }, &message),
              grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(message.find("walk.region"), std::string::npos) << message;

    pb::UpdateSolveRequest estimator;
    estimator.set_solve_id(st.solve_id());
    estimator.mutable_walk()->set_estimator(pb::Estimator(7));
    EXPECT_EQ(CodeOf([&] { client.UpdateSolve(estimator); }, &message),
              grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(message.find("walk.estimator"), std::string::npos) << message;

    pb::UpdateSolveRequest at_only;
    at_only.set_solve_id(st.solve_id());
    at_only.set_policy_at_paths(100);
    at_only.set_max_paths(200);
    EXPECT_EQ(CodeOf([&] { client.UpdateSolve(at_only); }, &message),
              grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(message.find("policy_at_paths"), std::string::npos) << message;

    client.CancelSolve(st.solve_id());
    WatchToEnd(client, st.solve_id(), {}, /*patches=*/false);  // to the final update
    pb::UpdateSolveRequest late;
    late.set_solve_id(st.solve_id());
    late.mutable_walk()->set_estimator(pb::ESTIMATOR_GATHERING);
    EXPECT_EQ(CodeOf([&] { client.UpdateSolve(late); }),
              grpc::StatusCode::FAILED_PRECONDITION);
}

}  // namespace
}  // namespace rad::service::testing
