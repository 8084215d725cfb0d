// File: tests/progressive_solve_test.cc
// The one progressive solve (engine/progressive_solve.h): the same sums as one batch of
// the plain Solver whatever its batches, its stopping rules, the radiosity-driven pilot,
// scheduled changes landing at their path count, variance verdicts computed beside the
// walks, and the reported error against the error measured against the exact answer.
#include "engine/progressive_solve.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <cstring>

#include "engine/error.h"
#include "test_util.h"

namespace rad::testing {
namespace {

const std::string kBox = "builtin:box:w=1.0,h=0.8,d=1.3";

SolveOptions Options(Estimator estimator, const std::string& policy, uint64_t paths,
                     uint64_t seed = 7) {
    SolveOptions o;
    o.walk.estimator = estimator;
    o.walk.seed = seed;
    o.policy = PolicySpec::Parse(policy);
    o.stopping.max_paths = paths;
    return o;
}

// Runs to a stopping rule on `threads` threads; returns the stop reason.
std::string RunToEnd(ProgressiveSolve& solve, int threads = 2) {
    tbb::task_arena arena(threads);
    for (;;) {
        const std::string reason = solve.StopReason(0);
        if (!reason.empty()) return reason;
        arena.execute([&] { solve.RunBatch(); });
    }
}

TEST(ProgressiveSolve, AutomaticBatchesGiveTheSumsOfOneBatch) {
    Loaded l = LoadForTest("builtin:cornell", 0.2);
    SceneAnalysis analysis(*l.scene, *l.caster);
    for (Estimator estimator : {Estimator::kShooting, Estimator::kGathering}) {
        const SolveOptions o = Options(estimator, "constant:0.8", 150000);
        SolveSpec spec;
        spec.walk = o.walk;
        spec.policy = "constant:0.8";
        spec.paths = 150000;
        spec.threads = 1;
        const std::vector<PatchResult> one = SolveForTest(l, spec)->Results();
        for (int threads : {1, 2}) {
            ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
            EXPECT_EQ(RunToEnd(solve, threads), "path budget reached (150000 paths)");
            EXPECT_GT(solve.Progress(0).batch_index, 2u);  // several batches
            EXPECT_TRUE(SameResultBits(solve.Results(), one)) << threads << " threads";
        }
    }
}

TEST(ProgressiveSolve, TheErrorAfterABatchIsTheSerialSumToTheBit) {
    // Read by the solve's threads, a block of 2,048 at a time: more than one block here
    // (3,708 patches), and one process, 2 threads, against the serial sum.
    Loaded l = LoadForTest("builtin:cornell", 0.025);
    ASSERT_GT(l.scene->num_patches(), 2048u);
    SceneAnalysis analysis(*l.scene, *l.caster);
    for (int threads : {1, 2}) {
        ProgressiveSolve solve(*l.scene, *l.caster, analysis,
                               Options(Estimator::kShooting, "reflectance", 40000));
        RunToEnd(solve, threads);
        const double batch = solve.Progress(0).relative_error;
        const double serial = solve.RelativeError();
        EXPECT_GT(serial, 0);
        EXPECT_EQ(std::memcmp(&batch, &serial, sizeof batch), 0)
            << threads << " threads: " << batch << " against " << serial;
    }
}

TEST(ProgressiveSolve, AutomaticBatchesOutgrowTheirOwnWork) {
    // 10^5 paths in 0.1 s: 0.2 s of them is 2*10^5 (in whole chunks of 1,024).
    EXPECT_EQ(NextAutoBatch(100000, 100000, 0.1, 0), 199680u);
    EXPECT_EQ(NextAutoBatch(100000, 100000, 0.1, 0.005), 199680u);  // 20 x 5 ms < 0.2 s
    // 30 ms of work per batch: batches of 0.6 s, 6*10^5 paths.
    EXPECT_EQ(NextAutoBatch(100000, 100000, 0.1, 0.03), 599040u);
    // Growth is at most 8-fold, and a batch is at least a chunk.
    EXPECT_EQ(NextAutoBatch(10000, 100000, 0.1, 1.0), 79872u);
    EXPECT_EQ(NextAutoBatch(1024, 10, 1.0, 0), kChunkPaths);
    EXPECT_EQ(NextAutoBatch(kMaxAutoBatch, kMaxAutoBatch, 0.01, 0), kMaxAutoBatch);
}

TEST(ProgressiveSolve, RadiosityDrivenStartsWithAPilotWhoseSamplesPool) {
    Loaded l = LoadForTest(kBox);
    SceneAnalysis analysis(*l.scene, *l.caster);
    const uint64_t budget = 60000;
    ProgressiveSolve solve(*l.scene, *l.caster, analysis,
                           Options(Estimator::kGathering, "radiosity-driven", budget));
    EXPECT_EQ(solve.pilot_paths(), ProgressiveSolve::PilotPaths(budget));
    EXPECT_EQ(solve.Progress(0).walk.estimator, Estimator::kShooting);
    RunToEnd(solve);
    const uint64_t pilot = ProgressiveSolve::PilotPaths(budget);
    EXPECT_EQ(pilot, 6000u);

    // The same by hand: the pilot's batch, then the walk and the policy from its
    // estimate.
    WalkOptions walk;
    walk.seed = 7;
    Solver by_hand(*l.scene, *l.caster, walk,
                   MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true));
    by_hand.RunBatch(pilot);
    const std::vector<RgbD> coarse = by_hand.ReflectedEstimate();
    PolicyContext context;
    context.reflected = &coarse;
    walk.estimator = Estimator::kGathering;
    by_hand.SetWalkOptions(walk);
    by_hand.SetPolicy(MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("radiosity-driven"),
                                         true, context));
    by_hand.RunBatch(budget - pilot);
    EXPECT_TRUE(SameResultBits(solve.Results(), by_hand.Results()));

    bool noted = false, switched = false;
    for (const SolveNotice& n : solve.TakeNotices()) {
        noted = noted || (n.kind == SolveNotice::Kind::kNote &&
                          n.text.find("6000 pilot paths") != std::string::npos);
        if (n.kind == SolveNotice::Kind::kPolicyChanged) {
            switched = true;
            EXPECT_EQ(n.paths, pilot);
            EXPECT_EQ(n.epoch, 1u);
        }
    }
    EXPECT_TRUE(noted);
    EXPECT_TRUE(switched);
    EXPECT_EQ(solve.Progress(0).walk.estimator, Estimator::kGathering);
}

// A budget the pilot uses up leaves nothing for the policy: no switch (and no verdict to
// wait for); the run is the pilot's, alpha = R.
TEST(ProgressiveSolve, APilotThatIsTheWholeBudgetSwitchesToNothing) {
    Loaded l = LoadForTest(kBox);
    SceneAnalysis analysis(*l.scene, *l.caster);
    ProgressiveSolve solve(*l.scene, *l.caster, analysis,
                           Options(Estimator::kShooting, "radiosity-driven", 500));
    RunToEnd(solve);
    EXPECT_EQ(solve.paths_done(), 500u);
    EXPECT_EQ(solve.Progress(0).policy_epoch, 0u);
    EXPECT_EQ(solve.Progress(0).policy, "reflectance");
    SolveSpec spec;
    spec.walk.sampler = Sampler::kAuto;  // as the solve's options
    spec.walk.seed = 7;
    spec.paths = 500;
    EXPECT_TRUE(SameResultBits(solve.Results(), SolveForTest(l, spec)->Results()));
    // Gathering after a pilot needs a sweep beyond it.
    try {
        ProgressiveSolve(*l.scene, *l.caster, analysis,
                         Options(Estimator::kGathering, "radiosity-driven", 1000));
        ADD_FAILURE() << "a gathering budget the pilot uses up was accepted";
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
        EXPECT_NE(std::string(e.what()).find("after the pilot's 1000"), std::string::npos)
            << e.what();
    }
}

TEST(ProgressiveSolve, AScheduledChangeLandsAtItsPathCount) {
    Loaded l = LoadForTest("builtin:cornell", 0.2);
    SceneAnalysis analysis(*l.scene, *l.caster);
    const uint64_t at = 5000, budget = 40000;
    ProgressiveSolve solve(*l.scene, *l.caster, analysis,
                           Options(Estimator::kShooting, "reflectance", budget));
    SolveChange change;
    change.policy = PolicySpec::Parse("constant:0.9");
    change.at_paths = at;
    solve.ScheduleChange(change);
    EXPECT_TRUE(solve.change_pending());
    RunToEnd(solve);
    EXPECT_FALSE(solve.change_pending());
    EXPECT_EQ(solve.Progress(0).policy_epoch, 1u);
    EXPECT_EQ(solve.Progress(0).epoch_paths, budget - at);

    WalkOptions walk;
    walk.seed = 7;
    Solver by_hand(*l.scene, *l.caster, walk,
                   MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true));
    by_hand.RunBatch(at);
    by_hand.SetPolicy(
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("constant:0.9"), true));
    by_hand.RunBatch(budget - at);
    EXPECT_TRUE(SameResultBits(solve.Results(), by_hand.Results()));
}

TEST(ProgressiveSolve, AChangeThatCannotApplyIsDroppedWithAWarning) {
    Loaded l = LoadForTest(kBox);
    SceneAnalysis analysis(*l.scene, *l.caster);
    ProgressiveSolve solve(*l.scene, *l.caster, analysis,
                           Options(Estimator::kShooting, "reflectance", 10000));
    solve.TakeNotices();
    SolveChange change;
    change.walk = WalkChange{Estimator::kGathering, {}, {}, std::string("patches:99"), {}};
    solve.ScheduleChange(change);  // due at once
    const std::vector<SolveNotice> notices = solve.TakeNotices();
    ASSERT_EQ(notices.size(), 1u);
    EXPECT_EQ(notices[0].kind, SolveNotice::Kind::kWarning);
    EXPECT_NE(notices[0].text.find("not applied (nor the walk change)"),
              std::string::npos)
        << notices[0].text;
    EXPECT_NE(notices[0].text.find("99"), std::string::npos) << notices[0].text;
    EXPECT_EQ(solve.Progress(0).policy_epoch, 0u);
    EXPECT_EQ(solve.Progress(0).walk.estimator, Estimator::kShooting);
}

// A solve started with quasi-random paths asked for by name cannot turn to gathering,
// which has none: the walk change is dropped, and says why; with the default sampler the
// same change applies, gathering pseudo-randomly.
TEST(ProgressiveSolve, AnRqmcSolveRefusesToGather) {
    Loaded l = LoadForTest(kBox);
    SceneAnalysis analysis(*l.scene, *l.caster);
    for (Sampler sampler : {Sampler::kRqmc, Sampler::kAuto}) {
        SolveOptions o = Options(Estimator::kShooting, "reflectance", 10000);
        o.walk.sampler = sampler;
        ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
        RunToEnd(solve);
        EXPECT_TRUE(solve.solver().walker().quasi_random());
        solve.TakeNotices();
        SolveChange change;
        change.walk = WalkChange{Estimator::kGathering, {}, {}, {}, {}};
        solve.ScheduleChange(change);  // due at once
        const std::vector<SolveNotice> notices = solve.TakeNotices();
        ASSERT_FALSE(notices.empty());
        if (sampler == Sampler::kRqmc) {
            EXPECT_EQ(notices[0].kind, SolveNotice::Kind::kWarning);
            EXPECT_NE(notices[0].text.find("rqmc sampler is for shooting only"),
                      std::string::npos)
                << notices[0].text;
            EXPECT_EQ(solve.Progress(0).walk.estimator, Estimator::kShooting);
        } else {
            EXPECT_EQ(solve.Progress(0).walk.estimator, Estimator::kGathering);
            EXPECT_FALSE(solve.solver().walker().quasi_random());
            EXPECT_NE(solve.Progress(0).walk_text.find("pseudo-random paths"),
                      std::string::npos);
        }
    }
}

TEST(ProgressiveSolve, StoppingRulesAndTheEta) {
    Loaded l = LoadForTest(kBox);
    SceneAnalysis analysis(*l.scene, *l.caster);
    {
        SolveOptions o = Options(Estimator::kShooting, "reflectance", 0);
        o.stopping.target_relative_error = 0.01;
        ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
        EXPECT_EQ(solve.EtaSeconds(0), -1);  // no rate yet
        const std::string reason = RunToEnd(solve);
        EXPECT_EQ(reason.rfind("target relative error reached", 0), 0u) << reason;
        EXPECT_LE(solve.RelativeError(), 0.01);
        EXPECT_GE(solve.paths_done(), kMinShootingPathsForTarget);
    }
    {
        SolveOptions o = Options(Estimator::kShooting, "reflectance", 0);
        o.stopping.max_seconds = 1e-3;
        ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
        EXPECT_EQ(solve.StopReason(0.5e-3), "");
        EXPECT_EQ(solve.StopReason(1e-3), "time budget reached");
    }
    {
        ProgressiveSolve solve(*l.scene, *l.caster, analysis,
                               Options(Estimator::kShooting, "reflectance", 100000));
        tbb::task_arena(1).execute([&] { solve.RunBatch(); });
        // At one batch per second, the rest of the budget takes (100000 - done) / done s.
        const double done = double(solve.paths_done());
        EXPECT_NEAR(solve.EtaSeconds(1.0), (100000 - done) / done, 1e-9);
        EXPECT_EQ(solve.NextBatchPaths() + done <= 100000, true);
    }
    EXPECT_THROW(ProgressiveSolve(*l.scene, *l.caster, analysis,
                                  Options(Estimator::kGathering, "reflectance", 3)),
                 Error);
}

// A batch that would run well past the target error is cut where 1/sqrt(paths) puts it.
// Fixed batches of B paths, the target set so that the first batch's error is sqrt(1.5)
// times it: the target is about 1.53 B paths away, so the solve ends before 2 B, where an
// uncut second batch would have ended it at about 0.87 times the target. Pseudo-random
// paths, whose error estimate has millions of degrees of freedom and moves with the paths
// as predicted. Deterministic: fixed batches and a seed.
TEST(ProgressiveSolve, ATargetErrorCutsTheBatchThatWouldOvershootIt) {
    Loaded l = LoadForTest(kBox);
    SceneAnalysis analysis(*l.scene, *l.caster);
    constexpr uint64_t kBatch = uint64_t(1) << 18;
    SolveOptions o = Options(Estimator::kShooting, "reflectance", 0);
    o.walk.sampler = Sampler::kRandom;
    o.batch_paths = kBatch;
    double first_error;
    {
        SolveOptions one = o;
        one.stopping.max_paths = kBatch;
        ProgressiveSolve solve(*l.scene, *l.caster, analysis, one);
        RunToEnd(solve);
        first_error = solve.RelativeError();
    }
    o.stopping.target_relative_error = first_error / std::sqrt(1.5);
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
    EXPECT_EQ(solve.NextBatchPaths(), kBatch);  // no error yet: nothing to cut at
    tbb::task_arena(2).execute([&] { solve.RunBatch(); });
    EXPECT_DOUBLE_EQ(solve.RelativeError(), first_error);
    const uint64_t cut = solve.NextBatchPaths();
    EXPECT_GT(cut, kBatch / 2);
    EXPECT_LT(cut, kBatch * 6 / 10);
    EXPECT_EQ(cut % kChunkPaths, 0u);
    const std::string reason = RunToEnd(solve);
    EXPECT_EQ(reason.rfind("target relative error reached", 0), 0u) << reason;
    EXPECT_LT(solve.paths_done(), 2 * kBatch);
    EXPECT_LE(solve.RelativeError(), o.stopping.target_relative_error);
    EXPECT_GT(solve.RelativeError(), 0.95 * o.stopping.target_relative_error);
}

// alpha = 0.2 < R^2 = 0.25 unclamped on the furnace: the bounds fail, so the verdict is
// pending (and the variance flagged) until the radii come in: rho = 1.25, INFINITE.
TEST(ProgressiveSolve, VerdictsComeInBesideTheWalksAndSpoilThePool) {
    Loaded l = LoadForTest("builtin:furnace");
    SceneAnalysis analysis(*l.scene, *l.caster);
    SolveOptions o = Options(Estimator::kShooting, "constant:0.2", 0);
    o.clamp = false;
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
    const VarianceVerdict first = solve.Progress(0).variance;
    EXPECT_TRUE(first.unreliable);
    if (first.pending) {
        EXPECT_NE(first.warning.find("pending"), std::string::npos);
    }
    tbb::task_arena(2).execute([&] { solve.RunBatch(); });
    SolveChange back;
    back.policy = PolicySpec::Parse("reflectance");
    solve.ScheduleChange(back);
    tbb::task_arena(2).execute([&] { solve.RunBatch(); });
    solve.WaitForVerdicts();
    const VarianceVerdict v = solve.Progress(0).variance;
    EXPECT_FALSE(v.pending);
    EXPECT_DOUBLE_EQ(v.rho, 0.5);  // the policy in force: alpha = R, settled by bounds
    EXPECT_TRUE(v.unreliable);     // but epoch 0's samples stay in the pool
    EXPECT_NE(v.warning.find("epoch 0"), std::string::npos) << v.warning;
    int infinite = 0;
    for (const SolveNotice& n : solve.TakeNotices()) {
        if (n.kind == SolveNotice::Kind::kWarning &&
            n.text.find("INFINITE") != std::string::npos) {
            ++infinite;
            EXPECT_EQ(n.epoch, 0u);
        }
    }
    EXPECT_EQ(infinite, 1);
    // The verdict is kept per scene and policy: the second check casts no ray.
    const size_t bytes = analysis.MemoryBytes();
    EXPECT_GT(bytes, 0u);
    SurvivalPolicy p =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("constant:0.2"), false);
    const VarianceCheck again = analysis.CheckVariance(p);
    EXPECT_TRUE(again.estimated);
    EXPECT_NEAR(again.rho, 1.25, 1e-3);
    EXPECT_EQ(analysis.MemoryBytes(), bytes);
}

// The reported error sqrt(sum A Var B / sum A B^2) estimates the relative L2 error
// against the exact B. Over 240 independent solves of 4,000 paths each on the exact box
// (non-emitting patches: 5 patches x 3 channels), the RMS of the measured error and the
// RMS of the reported one agree within 10%. The mean of the measured squared error over
// 240 runs has a relative standard deviation of about 4% (weighted chi-square terms,
// some 1,000 effective degrees of freedom), about 2% on the RMS: 10% is 5 of them, so a
// false failure has odds below 1e-6 (the seeds are fixed, so the test never flakes).
TEST(ProgressiveSolve, ReportedErrorPredictsTheMeasuredError) {
    Loaded l = LoadForTest(kBox);
    const Scene& s = *l.scene;
    SceneAnalysis analysis(s, *l.caster);
    const std::vector<std::vector<double>> exact =
        ExactBoxRadiosity(s, 1.0, 0.8, 1.3, false);
    // Quasi-random shooting reports the spread of its 8 randomizations, a block each.
    struct Walk {
        Estimator estimator;
        Sampler sampler;
        uint64_t paths;
    };
    for (const Walk& w : {Walk{Estimator::kShooting, Sampler::kRandom, 4002},
                          Walk{Estimator::kShooting, Sampler::kRqmc, 8 * kBlockPaths},
                          Walk{Estimator::kGathering, Sampler::kRandom, 4002}}) {
        const Estimator estimator = w.estimator;
        double measured2 = 0, reported2 = 0;
        const int runs = 240;
        for (int run = 0; run < runs; ++run) {
            SolveOptions o = Options(estimator, "reflectance", w.paths, 1000 + run);
            o.walk.sampler = w.sampler;
            ProgressiveSolve solve(s, *l.caster, analysis, o);
            RunToEnd(solve);
            double num = 0, den = 0;
            const std::vector<PatchResult> r = solve.Results();
            for (uint32_t i : solve.measured_patches()) {
                for (int c = 0; c < 3; ++c) {
                    const double d = r[i].radiosity[c] - exact[c][i];
                    num += s.area(i) * d * d;
                    den += s.area(i) * exact[c][i] * exact[c][i];
                }
            }
            measured2 += num / den;
            const double e = solve.RelativeError();
            reported2 += e * e;
        }
        const double ratio = std::sqrt(reported2 / measured2);
        std::printf("%s %s: reported / measured RMS error %.3f\n", Name(estimator),
                    Name(w.sampler), ratio);
        EXPECT_NEAR(ratio, 1.0, 0.10)
            << (estimator == Estimator::kShooting ? "shooting" : "gathering") << " "
            << Name(w.sampler) << ": reported RMS " << std::sqrt(reported2 / runs) << ", measured RMS "
            << std::sqrt(measured2 / runs);
    }
}

}  // namespace
}  // namespace rad::testing
