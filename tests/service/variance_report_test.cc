// File: tests/service/variance_report_test.cc
// What a served solve says about its variance (issue 4): the existence flags of the
// policy in force (rho = rho(diag(R^2/alpha) F) and rho_fourth = rho(diag(R^4/alpha^3)
// F)) in every update and status, and, with StartSolveRequest.predict, the closed-form
// prediction of the area-weighted variance of one path and of the cost beside the same
// figures observed on the epoch's paths.
//
// Flags. The closed furnace has F rows that sum to 1 and R = 0.5 everywhere, so rho is
// R^2/alpha and rho_fourth R^4/alpha^3 exactly: constant:0.2 unclamped gives rho = 1.25
// (infinite variance) and reflectance gives rho = rho_fourth = 0.5 (settled by the
// per-patch bounds, no ray cast). These are deterministic checks, no tolerance.
//
// Predicted against observed, and against exact. On the closed box the exact area
// variance and cost follow from the closed-form form factors (tests/engine/exact_box.h).
// The server's prediction uses ray-cast form factors (4096 quasi-random rays per patch,
// fixed seed) and, for shooting, 2000 return walks per patch, so it is a fixed
// approximation of the exact figure: deterministic, the same rays every run. The observed
// figure is a sample variance over about a million paths of one seed. Tolerances, with
// what was measured while writing this test:
//   predicted / exact area variance within 1%  (largest deviation 0.28%, region case);
//   predicted / exact cost within 0.5%         (largest 0.05%);
//   observed / predicted area variance within 2%: over 40 seeds per case (the same
//     server calls, seeds 1001-1040) the ratio's mean was within 0.24% of 1, its spread
//     (standard deviation) 0.03% to 0.12% and its largest deviation from the mean 0.26%;
//     2% is more than 14 spreads away;
//   observed / predicted cost within 1%: spread below 0.09%, more than 11 spreads.
// Under the normal approximation the chance that a correct server fails any of them is
// far below 1e-9. The tolerances still catch a wrong definition: forgetting that a
// gathering budget is shared over the start patches moves the variance 3- to 6-fold,
// and reporting the pooled instead of the epoch's variance after a change moves it by
// the ratio of the two policies' variances. The seeds are fixed, so every run computes
// the same numbers.

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>

#include "engine/builtin_scenes.h"
#include "engine/region.h"
#include "engine/walk.h"
#include "exact_box.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

using rad::testing::BoxFormFactors;
using rad::testing::ExpectedCost;
using rad::testing::GatheringVariance;
using rad::testing::Matrix;
using rad::testing::ShootingVariance;

constexpr uint64_t kBatch = uint64_t(1) << 17;

// Every update of a solve to its end, without per-patch data.
std::vector<pb::Progress> WatchProgress(RemoteClient& client, const std::string& id) {
    std::vector<pb::Progress> all;
    WatchToEnd(
        client, id, [&](const RemoteSnapshot& s) { all.push_back(s.head.progress()); },
        /*patches=*/false);
    return all;
}

// alpha = 0.2 < R^2 = 0.25 on the furnace, unclamped: an infinite variance, 8 batches.
pb::StartSolveRequest BelowSquaredReflectance(const std::string& scene_id) {
    pb::StartSolveRequest start =
        SolveRequest(scene_id, 1, 8 * kBatch, kBatch, "constant:0.2");
    start.mutable_options()->mutable_policy()->set_no_clamp(true);
    return start;
}

TEST(VarianceFlags, InfiniteVarianceIsFlaggedInEveryUpdateAndTheStatus) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:furnace", 0);
    pb::StartSolveRequest start = BelowSquaredReflectance(info.scene_id());
    const pb::SolveStatus st = client.StartSolve(start);
    // The StartSolve response flags it at once: the bounds max R^2/alpha = 1.25 and max
    // R^4/alpha^3 = 7.8 fail, so the verdict is pending (the radii are being estimated
    // beside the walks) and the variance not to be trusted until then.
    EXPECT_TRUE(st.progress().variance_unreliable());
    if (st.progress().variance_pending()) {
        EXPECT_NE(st.progress().variance_warning().find("pending"), std::string::npos);
    }

    const std::vector<pb::Progress> updates = WatchProgress(client, st.solve_id());
    ASSERT_GE(updates.size(), 8u);  // one per batch at least
    for (const pb::Progress& p : updates) {
        EXPECT_TRUE(p.variance_unreliable()) << "at path " << p.paths();
        if (p.variance_pending()) {
            // The bounds, while the radii are being estimated.
            EXPECT_NEAR(p.rho(), 1.25, 1e-6);  // R^2 / alpha, alpha a float
            EXPECT_FALSE(p.rho_estimated());
            continue;
        }
        EXPECT_NEAR(p.rho(), 1.25, 1e-3);  // exact, up to the power iteration
        EXPECT_NEAR(p.rho_fourth(), 0.0625 / 0.008, 1e-2);
        EXPECT_TRUE(p.rho_estimated());  // the bounds fail, so the radii were estimated
        EXPECT_NE(p.variance_warning().find("INFINITE"), std::string::npos);
    }
    // A solve that ends by its budget waits for the verdict: the last update has it.
    EXPECT_FALSE(updates.back().variance_pending());
    const pb::SolveStatus done = client.GetSolve(st.solve_id());
    EXPECT_TRUE(done.progress().variance_unreliable());
    bool warned = false;
    for (const std::string& w : done.warnings()) {
        warned = warned || w.find("INFINITE") != std::string::npos;
    }
    EXPECT_TRUE(warned);
    bool event = false;
    for (const pb::SolveEvent& e : done.events()) {
        event = event || (e.kind() == pb::EVENT_KIND_WARNING &&
                          e.description().find("INFINITE") != std::string::npos);
    }
    EXPECT_TRUE(event);
}

TEST(VarianceFlags, ReflectanceIsNotFlagged) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:furnace", 0);
    const pb::SolveStatus st =
        client.StartSolve(SolveRequest(info.scene_id(), 1, 8 * kBatch, kBatch));
    EXPECT_FALSE(st.progress().variance_unreliable());
    const std::vector<pb::Progress> updates = WatchProgress(client, st.solve_id());
    ASSERT_GE(updates.size(), 8u);
    for (const pb::Progress& p : updates) {
        EXPECT_FALSE(p.variance_unreliable()) << "at path " << p.paths();
        // alpha = R: R^2/alpha = R^4/alpha^3 = R = 0.5, the bounds, with no ray cast.
        EXPECT_DOUBLE_EQ(p.rho(), 0.5);
        EXPECT_DOUBLE_EQ(p.rho_fourth(), 0.5);
        EXPECT_FALSE(p.rho_estimated());
        EXPECT_EQ(p.variance_warning(), "");
    }
}

// A verdict that comes in while the solve is paused is published then, not at the next
// batch: the solve is created paused and never resumed.
TEST(VarianceFlags, AVerdictReachesWatchersOfAPausedSolve) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:furnace", 0);
    pb::StartSolveRequest start = BelowSquaredReflectance(info.scene_id());
    start.set_start_paused(true);
    const pb::SolveStatus st = client.StartSolve(start);
    pb::WatchSolveRequest watch;
    watch.set_solve_id(st.solve_id());
    watch.mutable_patches()->set_none(true);
    pb::Progress seen;
    client.Watch(watch, [&](const RemoteSnapshot& s) {
        seen = s.head.progress();
        return seen.variance_pending();  // until the verdict is in
    });
    EXPECT_FALSE(seen.variance_pending());
    EXPECT_EQ(seen.paths(), 0u);  // still paused
    EXPECT_NEAR(seen.rho(), 1.25, 1e-3);
    EXPECT_TRUE(seen.rho_estimated());
    client.CancelSolve(st.solve_id());
}

TEST(VarianceFlags, FollowTheEpochsAndStaySetForAnUnreliableEpochsSamples) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:furnace", 0);
    // No path budget yet: the solve runs until the last change below sets one, so that
    // no change can come too late.
    pb::StartSolveRequest start = SolveRequest(info.scene_id(), 1, 0, kBatch);
    start.set_start_paused(true);
    const pb::SolveStatus st = client.StartSolve(start);
    // reflectance for 2 batches, then constant:0.2 unclamped until a pause, then
    // reflectance again for 2 batches.
    pb::UpdateSolveRequest change;
    change.set_solve_id(st.solve_id());
    change.mutable_policy()->set_spec("constant:0.2");
    change.mutable_policy()->set_no_clamp(true);
    change.set_policy_at_paths(2 * kBatch);
    change.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    client.UpdateSolve(change);
    // The update of the boundary where epoch 1 begins already shows it, with no path of it
    // played: wait for one of its batches, so that the epoch has played paths.
    auto wait_for = [&](const std::function<bool(const pb::SolveUpdate&)>& done) {
        pb::WatchSolveRequest watch;
        watch.set_solve_id(st.solve_id());
        watch.mutable_patches()->set_none(true);
        client.Watch(watch, [&](const RemoteSnapshot& s) { return !done(s.head); });
    };
    wait_for([](const pb::SolveUpdate& u) {
        return u.progress().policy_epoch() >= 1 && u.progress().epoch_paths() > 0;
    });
    pb::UpdateSolveRequest pause;
    pause.set_solve_id(st.solve_id());
    pause.set_action(pb::UpdateSolveRequest::ACTION_PAUSE);
    client.UpdateSolve(pause);
    wait_for(
        [](const pb::SolveUpdate& u) { return u.state() == pb::SOLVE_STATE_PAUSED; });
    const uint64_t paused_at = client.GetSolve(st.solve_id()).progress().paths();
    pb::UpdateSolveRequest back;
    back.set_solve_id(st.solve_id());
    back.mutable_policy()->set_spec("reflectance");
    back.set_max_paths(paused_at + 2 * kBatch);
    back.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    client.UpdateSolve(back);

    const std::vector<pb::Progress> updates = WatchProgress(client, st.solve_id());
    ASSERT_FALSE(updates.empty());
    EXPECT_EQ(updates.back().paths(), paused_at + 2 * kBatch);
    EXPECT_EQ(updates.back().policy_epoch(), 2u);
    for (const pb::Progress& p : updates) {
        EXPECT_GE(p.policy_epoch(), 1u);
        EXPECT_TRUE(p.variance_unreliable()) << "at path " << p.paths();
        if (p.policy_epoch() != 2) continue;
        // A policy with a finite variance now, but the pooled estimate keeps epoch 1's
        // samples, whose variance is infinite.
        EXPECT_DOUBLE_EQ(p.rho(), 0.5);
        EXPECT_TRUE(p.variance_unreliable()) << "at path " << p.paths();
        EXPECT_NE(p.variance_warning().find("epoch 1"), std::string::npos)
            << p.variance_warning();
    }
    // The history: epoch 0 was fine, epoch 1 drew the warning once its verdict came in
    // (computed beside the walks, so at its first boundary or a later one, possibly after
    // the epoch ended).
    const pb::SolveStatus done = client.GetSolve(st.solve_id());
    int infinite_warnings = 0;
    for (const pb::SolveEvent& e : done.events()) {
        if (e.kind() == pb::EVENT_KIND_WARNING &&
            e.description().find("INFINITE") != std::string::npos) {
            ++infinite_warnings;
            EXPECT_EQ(e.policy_epoch(), 1u);
            EXPECT_GE(e.paths(), 2 * kBatch);
        }
    }
    EXPECT_EQ(infinite_warnings, 1);
}

// Starting a solve does not wait for its variance check (defect: StartSolve with
// constant:0.7 on the 1,093-patch Cornell box took 2.7 s, the spectral radii on a fresh
// sparse F, against a few milliseconds for alpha = R). The walks start at once and the
// verdict comes with a later update; a second solve with the same policy on the scene
// gets it at once from the scene's analysis. The bound, 3x the start of an alpha = R
// solve plus 0.25 s, is far above the noise of a start (milliseconds) and far below the
// check (seconds on this scene).
TEST(VarianceFlags, StartingASolveDoesNotWaitForTheVarianceCheck) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:cornell", 0.05);
    ASSERT_EQ(info.patch_count(), 1093u);
    using Clock = std::chrono::steady_clock;
    auto start = [&](const std::string& policy, double* seconds) {
        const auto t0 = Clock::now();
        pb::SolveStatus st =
            client.StartSolve(SolveRequest(info.scene_id(), 1, 1u << 16, 0, policy));
        *seconds = std::chrono::duration<double>(Clock::now() - t0).count();
        return st;
    };
    double plain = 0, checked = 0;
    const pb::SolveStatus a = start("reflectance", &plain);
    EXPECT_FALSE(a.progress().variance_pending());  // the bounds settle alpha = R
    const pb::SolveStatus b = start("constant:0.7", &checked);
    EXPECT_LT(checked, 3 * plain + 0.25) << "alpha = R started in " << plain << " s";
    // The verdict arrives while the solve runs and the final update carries it.
    RemoteSnapshot last = WatchToEnd(
        client, b.solve_id(), [](const RemoteSnapshot&) {},
        /*patches=*/false);
    EXPECT_FALSE(last.head.progress().variance_pending());
    EXPECT_TRUE(last.head.progress().rho_estimated());
    const double rho = last.head.progress().rho();
    // Known now: the next solve with the policy starts with the verdict.
    double again = 0;
    const pb::SolveStatus c = start("constant:0.7", &again);
    EXPECT_FALSE(c.progress().variance_pending());
    EXPECT_EQ(c.progress().rho(), rho);
    WatchToEnd(
        client, a.solve_id(), [](const RemoteSnapshot&) {}, false);
    WatchToEnd(
        client, c.solve_id(), [](const RemoteSnapshot&) {}, false);
}

struct PredictCase {
    const char* name;
    const char* scene;
    pb::Estimator estimator;
    pb::Starts starts;
    const char* policy;
    const char* region;  // gathering starts only here; "" = every patch
    uint64_t paths;
    uint64_t seed;
};

void PrintTo(const PredictCase& c, std::ostream* os) { *os << c.name; }

// The box's w, h, d from its spec ("builtin:box" or "builtin:box:w=...,h=...,d=...").
void BoxSize(const std::string& spec, double* w, double* h, double* d) {
    *w = *h = *d = 1;
    for (auto [key, out] : {std::pair{"w=", w}, std::pair{"h=", h}, std::pair{"d=", d}}) {
        if (size_t at = spec.find(key); at != std::string::npos) {
            *out = std::stod(spec.substr(at + 2));
        }
    }
}

class Predicted : public ::testing::TestWithParam<PredictCase> {};

TEST_P(Predicted, MatchesTheExactFiguresAndTheObservedOnes) {
    const PredictCase& k = GetParam();
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin(k.scene, 0);
    pb::StartSolveRequest start =
        SolveRequest(info.scene_id(), k.seed, k.paths, kBatch, k.policy);
    start.mutable_options()->set_estimator(k.estimator);
    start.mutable_options()->set_starts(k.starts);
    start.mutable_options()->set_region(k.region);
    start.set_predict(true);
    const pb::SolveStatus st = client.StartSolve(start);
    EXPECT_NE(st.progress().prediction().state(), pb::Prediction::STATE_UNSPECIFIED);
    const RemoteSnapshot last = WatchToEnd(client, st.solve_id(), {}, /*patches=*/false);
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
    const pb::Progress& p = last.head.progress();
    const pb::Prediction& q = p.prediction();
    ASSERT_EQ(q.state(), pb::Prediction::STATE_READY) << q.note();
    EXPECT_EQ(q.policy_epoch(), 0u);
    EXPECT_EQ(p.epoch_paths(), k.paths);
    ASSERT_EQ(q.area_variance_rgb_size(), 3);

    // The exact figures, for the policy and start counts as the engine makes them.
    rad::Scene scene = rad::MakeBuiltinScene(k.scene, {});
    const size_t n = scene.num_patches();
    ASSERT_EQ(n, 6u);
    const rad::SurvivalPolicy policy =
        rad::MakeSurvivalPolicy(scene, rad::PolicySpec::Parse(k.policy), true);
    const bool shooting = k.estimator != pb::ESTIMATOR_GATHERING;
    rad::WalkOptions walk;
    walk.estimator = shooting ? rad::Estimator::kShooting : rad::Estimator::kGathering;
    walk.starts =
        k.starts == pb::STARTS_AREA ? rad::Starts::kArea : rad::Starts::kUniform;
    if (*k.region) walk.start_patches = rad::ParseRegion(scene, k.region).patches;
    auto caster = rad::MakeEmbreeRayCaster(scene);
    const rad::Walker walker(scene, *caster, walk);
    double w, h, d;
    BoxSize(k.scene, &w, &h, &d);
    const Matrix f = BoxFormFactors(w, h, d, /*open=*/false);
    std::vector<double> area(n), alpha(policy.alpha.begin(), policy.alpha.end()),
        share(n);
    double power = 0;
    for (size_t i = 0; i < n; ++i) {
        area[i] = scene.area(i);
        share[i] =
            shooting ? 1.0
                     : double(walker.starts_per_sweep(i)) / double(walker.sweep_paths());
        power += scene.power(i).Sum();
    }
    const std::vector<double> rays = ExpectedCost(f, alpha);
    double exact_cost = 0, exact_var = 0, covered = 0;
    for (size_t i = 0; i < n; ++i) {
        exact_cost +=
            shooting ? scene.power(i).Sum() / power * rays[i] : share[i] * rays[i];
        if (share[i] > 0) covered += area[i];
    }
    for (int c = 0; c < 3; ++c) {
        std::vector<double> r(n), e(n);
        for (size_t i = 0; i < n; ++i) {
            r[i] = scene.reflectance(i)[c];
            e[i] = scene.emission(i)[c];
        }
        const std::vector<double> v = shooting ? ShootingVariance(f, r, e, area, alpha)
                                               : GatheringVariance(f, r, e, alpha);
        double channel = 0;
        for (size_t i = 0; i < n; ++i) {
            if (share[i] > 0) channel += area[i] * v[i] / share[i];
        }
        exact_var += channel / covered / 3;
    }

    EXPECT_NEAR(q.area_variance() / exact_var, 1.0, 0.01)
        << k.name << ": predicted " << q.area_variance() << ", exact " << exact_var;
    EXPECT_NEAR(q.cost() / exact_cost, 1.0, 0.005)
        << k.name << ": predicted " << q.cost() << ", exact " << exact_cost;
    EXPECT_NEAR(p.observed_area_variance() / q.area_variance(), 1.0, 0.02)
        << k.name << ": observed " << p.observed_area_variance() << ", predicted "
        << q.area_variance();
    EXPECT_NEAR(p.observed_cost() / q.cost(), 1.0, 0.01)
        << k.name << ": observed " << p.observed_cost() << ", predicted " << q.cost();
    EXPECT_NEAR(q.efficiency() * q.area_variance() * q.cost(), 1.0, 1e-9);
    EXPECT_LT(q.rho(), 1.0);
}

INSTANTIATE_TEST_SUITE_P(
    Cases, Predicted,
    ::testing::Values(
        PredictCase{"BoxShootingReflectance", "builtin:box", pb::ESTIMATOR_SHOOTING,
                    pb::STARTS_UNIFORM, "reflectance", "", 8 * kBatch, 31},
        PredictCase{"FurnaceShootingConstant", "builtin:furnace", pb::ESTIMATOR_SHOOTING,
                    pb::STARTS_UNIFORM, "constant:0.7", "", 8 * kBatch, 32},
        PredictCase{"BoxGatheringConstant", "builtin:box", pb::ESTIMATOR_GATHERING,
                    pb::STARTS_UNIFORM, "constant:0.8", "", 8 * kBatch, 33},
        PredictCase{"OblongBoxGatheringFromARegionWithAreaStarts",
                    "builtin:box:w=1.0,h=0.8,d=1.3", pb::ESTIMATOR_GATHERING,
                    pb::STARTS_AREA, "reflectance", "patches:1-3", 8 * kBatch, 34}),
    [](const auto& info) { return std::string(info.param.name); });

TEST(Prediction, NotAskedForLeavesTheResultsAndUpdatesAsTheyWere) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:box", 0);
    std::vector<rad::PatchResult> results[2];
    for (bool predict : {false, true}) {
        pb::StartSolveRequest start =
            SolveRequest(info.scene_id(), 5, 4 * kBatch, kBatch);
        start.set_predict(predict);
        const pb::SolveStatus st = client.StartSolve(start);
        const RemoteSnapshot last = WatchToEnd(client, st.solve_id());
        const pb::Progress& p = last.head.progress();
        EXPECT_EQ(p.has_prediction(), predict);
        if (!predict) {
            EXPECT_EQ(p.observed_area_variance(), 0);
            EXPECT_EQ(p.observed_cost(), 0);
        }
        results[predict] = ToResults(last);
    }
    // A prediction costs time, never a different path.
    EXPECT_TRUE(BitEqual(results[0], results[1]));
}

TEST(Prediction, UnavailableAboveThePatchLimitAndTheFormFactorLimit) {
    for (int limit : {0, 1}) {
        Limits limits = TestLimits();
        if (limit == 0) limits.max_predict_patches = 5;      // builtin:box has 6
        if (limit == 1) limits.max_form_factor_bytes = 100;  // it needs 288
        TestServer server(limits);
        RemoteClient client = server.Tcp();
        pb::SceneInfo info = client.LoadBuiltin("builtin:box", 0);
        pb::StartSolveRequest start = SolveRequest(info.scene_id(), 5, kBatch, kBatch);
        start.set_predict(true);
        const pb::SolveStatus st = client.StartSolve(start);
        const RemoteSnapshot last = WatchToEnd(client, st.solve_id(), {}, false);
        ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
        const pb::Prediction& q = last.head.progress().prediction();
        EXPECT_EQ(q.state(), pb::Prediction::STATE_UNAVAILABLE);
        EXPECT_NE(q.note().find(limit == 0 ? "--max-predict-patches" : "MiB"),
                  std::string::npos)
            << q.note();
        bool event = false;
        const pb::SolveStatus final_status = client.GetSolve(st.solve_id());
        for (const pb::SolveEvent& e : final_status.events()) {
            event = event || e.kind() == pb::EVENT_KIND_PREDICTION;
        }
        EXPECT_TRUE(event);
    }
}

TEST(Prediction, UnavailableForLightSamplingAndSaysWhy) {
    // The closed forms are plain gathering's: for a solve with light sampling the service
    // says it has no prediction rather than showing the wrong one. The solve itself runs
    // with light sampling (its progress names it and counts shadow rays).
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:box", 0);
    pb::StartSolveRequest start = SolveRequest(info.scene_id(), 5, 2 * kBatch, kBatch);
    start.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
    start.mutable_options()->set_light_sampling(true);
    start.set_predict(true);
    const pb::SolveStatus st = client.StartSolve(start);
    EXPECT_TRUE(st.options().light_sampling());
    const RemoteSnapshot last = WatchToEnd(client, st.solve_id(), {}, false);
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
    const pb::Progress& p = last.head.progress();
    EXPECT_TRUE(p.light_sampling());
    EXPECT_GT(p.shadow_rays(), 0u);
    EXPECT_NE(p.walk().find("light sampling"), std::string::npos) << p.walk();
    EXPECT_EQ(p.prediction().state(), pb::Prediction::STATE_UNAVAILABLE);
    EXPECT_NE(p.prediction().note().find("light sampling"), std::string::npos)
        << p.prediction().note();
}

}  // namespace
}  // namespace rad::service::testing
