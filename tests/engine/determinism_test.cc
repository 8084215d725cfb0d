// The same seed gives the same sums, bit for bit, for any thread count and any way of
// cutting the paths into batches, stopping them or changing the policy or walk between
// them: for pseudo-random and quasi-random paths alike.
#include <gtest/gtest.h>

#include <chrono>
#include <cstring>
#include <sstream>
#include <thread>

#include "engine/error.h"
#include "engine/output.h"
#include "test_util.h"

namespace rad {
// Short names in test listings instead of the enum's bytes (found by argument lookup).
void PrintTo(Estimator e, std::ostream* os) {
    *os << (e == Estimator::kShooting ? "shooting" : "gathering");
}
}  // namespace rad

namespace rad::testing {
namespace {

std::string Csv(const Solver& s) {
    std::ostringstream out;
    WriteCsv(out, s.scene(), s.Results());
    return out.str();
}

struct Walk {
    const char* name;
    Estimator estimator;
    Sampler sampler;
};
void PrintTo(const Walk& w, std::ostream* os) { *os << w.name; }
// Shooting's default sampler is quasi-random.
const Walk kWalks[] = {{"Shooting", Estimator::kShooting, Sampler::kAuto},
                       {"ShootingRandom", Estimator::kShooting, Sampler::kRandom},
                       {"Gathering", Estimator::kGathering, Sampler::kAuto}};

class DeterminismTest : public ::testing::TestWithParam<Walk> {};

TEST_P(DeterminismTest, SameResultForAnyThreadCount) {
    Loaded l = LoadForTest("builtin:cornell", 0.1);
    SolveSpec s;
    s.walk.estimator = GetParam().estimator;
    s.walk.sampler = GetParam().sampler;
    s.walk.seed = 99;
    s.paths = 150000;
    s.threads = 1;
    auto one = SolveForTest(l, s);
    for (int threads : {2, 3, 8}) {
        s.threads = threads;
        auto many = SolveForTest(l, s);
        EXPECT_TRUE(SameSums(one->accumulator(), many->accumulator()))
            << threads << " threads";
        EXPECT_EQ(Csv(*one), Csv(*many)) << threads << " threads";
        EXPECT_EQ(one->stats().rays, many->stats().rays);
    }
}

TEST_P(DeterminismTest, SameResultForAnyBatchSplit) {
    Loaded l = LoadForTest("builtin:cornell", 0.1);
    const uint64_t total = 100000;
    WalkOptions wo;
    wo.estimator = GetParam().estimator;
    wo.sampler = GetParam().sampler;
    wo.seed = 4;
    SurvivalPolicy p =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true);
    Solver whole(*l.scene, *l.caster, wo, p);
    Solver split(*l.scene, *l.caster, wo, p);
    tbb::task_arena(2).execute([&] {
        whole.RunBatch(total);
        // Batches that do not fall on chunk boundaries.
        for (uint64_t b : {1u, 999u, 33333u, 1000u}) split.RunBatch(b);
        split.RunBatch(total - split.paths_done());
    });
    EXPECT_TRUE(SameSums(whole.accumulator(), split.accumulator()));
    EXPECT_EQ(Csv(whole), Csv(split));
}

TEST_P(DeterminismTest, DifferentSeedsDiffer) {
    Loaded l = LoadForTest("builtin:cornell");
    SolveSpec s;
    s.walk.estimator = GetParam().estimator;
    s.walk.sampler = GetParam().sampler;
    s.paths = 20000;
    auto a = SolveForTest(l, s);
    s.walk.seed = 2;
    auto b = SolveForTest(l, s);
    EXPECT_NE(Csv(*a), Csv(*b));
}

// A policy change, and walk changes between quasi-random shooting and pseudo-random
// gathering (which close the open block and go on from the next), at the same path
// counts but in batches cut differently and on other thread counts: the same sums.
TEST(Determinism, SameResultAcrossPolicyAndWalkChanges) {
    Loaded l = LoadForTest("builtin:cornell", 0.1);
    WalkOptions shoot;
    shoot.seed = 31;
    WalkOptions gather = shoot;
    gather.estimator = Estimator::kGathering;
    const SurvivalPolicy p1 =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true);
    const SurvivalPolicy p2 =
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("constant:0.8"), true);
    // Each run: (paths, threads) batches, with the changes after 30,500 and 61,000
    // paths (inside blocks) and a switch back to shooting after 90,000.
    auto run = [&](const std::vector<std::pair<uint64_t, int>>& batches) {
        auto s = std::make_unique<Solver>(*l.scene, *l.caster, shoot, p1);
        for (const auto& batch : batches) {
            // Not a structured binding: clang 14 (the sanitizer builds) cannot capture one.
            const uint64_t paths = batch.first;
            tbb::task_arena(batch.second).execute([&] { s->RunBatch(paths); });
            if (s->paths_done() == 30500) s->SetPolicy(p2);
            if (s->paths_done() == 61000) s->SetWalkOptions(gather);
            if (s->paths_done() == 90000) s->SetWalkOptions(shoot);
        }
        return s;
    };
    auto a = run({{30500, 1}, {30500, 2}, {29000, 2}, {30000, 1}});
    auto b = run({{1000, 3}, {29500, 2}, {7, 1}, {30493, 3}, {14000, 2}, {15000, 1},
                  {30000, 3}});
    ASSERT_EQ(a->paths_done(), 120000u);
    ASSERT_EQ(b->paths_done(), 120000u);
    EXPECT_TRUE(a->walker().quasi_random());
    EXPECT_EQ(a->accumulator().rqmc_paths(), 30500u + 30500u + 30000u);
    EXPECT_TRUE(SameSums(a->accumulator(), b->accumulator()));
    EXPECT_EQ(Csv(*a), Csv(*b));
}

INSTANTIATE_TEST_SUITE_P(Walks, DeterminismTest, ::testing::ValuesIn(kWalks),
                         [](const auto& info) { return std::string(info.param.name); });

// Several paths in flight per thread change only when each path's steps run: the sums
// are those of one path at a time, for both transitions, a length cap, escapes (the
// Cornell box is open) and a batch that ends inside a block.
TEST(PathsInFlight, SameSumsAsOneAtATime) {
    Loaded l = LoadForTest("builtin:cornell", 0.1);
    for (Estimator e : {Estimator::kShooting, Estimator::kGathering}) {
        for (Transition t : {Transition::kDiscrete, Transition::kContinuous}) {
            for (const char* policy : {"reflectance", "infinite:3"}) {
                SolveSpec s;
                s.walk.estimator = e;
                s.walk.transition = t;
                s.walk.seed = 12;
                s.policy = policy;
                s.paths = 40000 + 77;
                s.walk.lanes = 1;
                s.threads = 1;
                auto one = SolveForTest(l, s);
                s.walk.lanes = kMaxLanes;
                s.threads = 2;
                auto many = SolveForTest(l, s);
                const std::string what =
                    std::string(e == Estimator::kShooting ? "shooting " : "gathering ") +
                    (t == Transition::kDiscrete ? "discrete " : "continuous ") + policy;
                EXPECT_EQ(one->walker().lanes(), 1) << what;
                EXPECT_EQ(many->walker().lanes(), kMaxLanes) << what;
                EXPECT_TRUE(SameSums(one->accumulator(), many->accumulator())) << what;
                EXPECT_EQ(one->stats().rays, many->stats().rays) << what;
                EXPECT_EQ(one->stats().escaped, many->stats().escaped) << what;
                EXPECT_EQ(one->stats().truncated, many->stats().truncated) << what;
                EXPECT_EQ(std::memcmp(&one->stats().escaped_power,
                                      &many->stats().escaped_power, sizeof(RgbD)),
                          0)
                    << what;
            }
        }
    }
}

// A gathering path from a black patch traces nothing but still counts for its patch (the
// light of builtin:rooms has R = 0), however many paths are in flight.
TEST(PathsInFlight, BlackStartsCount) {
    Loaded l = LoadForTest("builtin:rooms");
    for (int lanes : {1, kMaxLanes}) {
        SolveSpec s;
        s.walk.estimator = Estimator::kGathering;
        s.walk.lanes = lanes;
        s.paths = 3000;
        auto solver = SolveForTest(l, s);
        const uint64_t sweeps = s.paths / solver->walker().sweep_paths();
        ASSERT_EQ(s.paths % solver->walker().sweep_paths(), 0u)
            << "whole sweeps expected";
        for (size_t i = 0; i < l.scene->num_patches(); ++i) {
            EXPECT_EQ(solver->accumulator().paths(i),
                      sweeps * solver->walker().starts_per_sweep(i))
                << "patch " << i << ", " << lanes << " lanes";
        }
    }
}

// Scenes that fit in cache are played one path at a time, large ones several at a time;
// anything but 1 or kMaxLanes is refused.
TEST(PathsInFlight, ChosenByScenesSize) {
    Loaded small = LoadForTest("builtin:cornell");
    Loaded large = LoadForTest("builtin:cornell", 0.01);
    WalkOptions wo;
    EXPECT_EQ(Walker(*small.scene, *small.caster, wo).lanes(), 1);
    EXPECT_EQ(Walker(*large.scene, *large.caster, wo).lanes(), kMaxLanes);
    wo.lanes = 3;
    EXPECT_THROW(Walker w(*small.scene, *small.caster, wo), Error);
}

TEST(Cancellation, StopsWithinChunks) {
    Loaded l = LoadForTest("builtin:cornell");
    WalkOptions wo;
    Solver solver(*l.scene, *l.caster, wo,
                  MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true));
    std::stop_source stop;
    uint64_t done = 0;
    tbb::task_arena(2).execute([&] {
        done = solver.RunBatch(100'000'000, stop.get_token(), [&](uint64_t d) {
            if (d >= 10 * kChunkPaths) stop.request_stop();
        });
    });
    // Chunks in flight end at their next poll; the batch ends at the first one so cut,
    // and only chunks finished before it (at most the pipeline's 4 tokens per thread)
    // count.
    EXPECT_GE(done, 10 * kChunkPaths);
    EXPECT_LE(done, 18 * kChunkPaths);
    EXPECT_EQ(done % kStopPollPaths, 0u);
    EXPECT_EQ(solver.paths_done(), done);
}

// A stop cuts chunks mid-block, on whichever paths were in flight; the solve continued to
// the same number of paths has the same sums, bit for bit, as one that never stopped.
// Both estimators, one path and several paths in flight per thread.
TEST(Cancellation, StoppedAndContinuedEqualsUninterrupted) {
    Loaded l = LoadForTest("builtin:cornell", 0.1);
    int stops = 0, cuts = 0;  // cuts: stops that left a block open
    for (const Walk& walk : kWalks) {
        for (int lanes : {1, kMaxLanes}) {
            SCOPED_TRACE(std::string(walk.name) + ", " + std::to_string(lanes) +
                         " lane(s)");
            WalkOptions wo;
            wo.estimator = walk.estimator;
            wo.sampler = walk.sampler;
            wo.lanes = lanes;
            wo.seed = 12;
            SurvivalPolicy p =
                MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true);
            Solver whole(*l.scene, *l.caster, wo, p);
            Solver stopped(*l.scene, *l.caster, wo, p);
            const uint64_t total = 64 * kChunkPaths;
            tbb::task_arena arena(2);
            arena.execute([&] { whole.RunBatch(total); });
            // Stops come from another thread, half a millisecond into each batch, as a
            // client's cancel would: the walks are then nearly always inside a chunk.
            for (int k = 0; k < 8 && stopped.paths_done() < total; ++k) {
                std::stop_source stop;
                std::thread stopper([&] {
                    std::this_thread::sleep_for(std::chrono::microseconds(500));
                    stop.request_stop();
                });
                arena.execute([&] {
                    stopped.RunBatch(total - stopped.paths_done(), stop.get_token());
                });
                stopper.join();
                ++stops;
                cuts += stopped.paths_done() % kChunkPaths != 0;
            }
            arena.execute([&] { stopped.RunBatch(total - stopped.paths_done()); });
            EXPECT_EQ(stopped.paths_done(), total);
            EXPECT_TRUE(SameSums(whole.accumulator(), stopped.accumulator()));
            EXPECT_EQ(Csv(whole), Csv(stopped));
        }
    }
    // Where a stop falls depends on timing: it can end a batch on a block boundary (when
    // the chunk it catches is past its last poll) or come after the batch ended. At least
    // one cut must have happened for the test to have tested anything.
    std::printf("stops that cut a block: %d of %d\n", cuts, stops);
    EXPECT_GT(cuts, 0);
}

}  // namespace
}  // namespace rad::testing
