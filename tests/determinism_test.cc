// The same seed gives the same sums, bit for bit, for any thread count and any way of
// cutting the paths into batches.
#include <gtest/gtest.h>

#include <cstring>
#include <sstream>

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

bool SameSums(const Accumulator& a, const Accumulator& b) {
    if (a.size() != b.size()) return false;
    for (size_t i = 0; i < a.size(); ++i) {
        const RgbD sa = a.sum(i), sb = b.sum(i), qa = a.sum_sq(i), qb = b.sum_sq(i);
        if (std::memcmp(&sa, &sb, sizeof(RgbD)) != 0 ||
            std::memcmp(&qa, &qb, sizeof(RgbD)) != 0 ||
            a.paths(i) != b.paths(i)) {
            return false;
        }
    }
    return true;
}

class DeterminismTest : public ::testing::TestWithParam<Estimator> {};

TEST_P(DeterminismTest, SameResultForAnyThreadCount) {
    Loaded l = LoadForTest("builtin:cornell", 0.1);
    SolveSpec s;
    s.walk.estimator = GetParam();
    s.walk.seed = 99;
    s.paths = 150000;
    s.threads = 1;
    auto one = SolveForTest(l, s);
    for (int threads : {2, 3, 8}) {
        s.threads = threads;
        auto many = SolveForTest(l, s);
        EXPECT_TRUE(SameSums(one->accumulator(), many->accumulator())) << threads << " threads";
        EXPECT_EQ(Csv(*one), Csv(*many)) << threads << " threads";
        EXPECT_EQ(one->stats().rays, many->stats().rays);
    }
}

TEST_P(DeterminismTest, SameResultForAnyBatchSplit) {
    Loaded l = LoadForTest("builtin:cornell", 0.1);
    const uint64_t total = 100000;
    WalkOptions wo;
    wo.estimator = GetParam();
    wo.seed = 4;
    SurvivalPolicy p = MakeSurvivalPolicy(*l.scene, PolicySpec::Parse("reflectance"), true);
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
    s.walk.estimator = GetParam();
    s.paths = 20000;
    auto a = SolveForTest(l, s);
    s.walk.seed = 2;
    auto b = SolveForTest(l, s);
    EXPECT_NE(Csv(*a), Csv(*b));
}

INSTANTIATE_TEST_SUITE_P(Estimators, DeterminismTest,
                         ::testing::Values(Estimator::kShooting, Estimator::kGathering),
                         [](const auto& info) {
                             return info.param == Estimator::kShooting ? "Shooting"
                                                                       : "Gathering";
                         });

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
                const std::string what = std::string(e == Estimator::kShooting ? "shooting "
                                                                               : "gathering ") +
                                         (t == Transition::kDiscrete ? "discrete " : "continuous ") +
                                         policy;
                EXPECT_EQ(one->walker().lanes(), 1) << what;
                EXPECT_EQ(many->walker().lanes(), kMaxLanes) << what;
                EXPECT_TRUE(SameSums(one->accumulator(), many->accumulator())) << what;
                EXPECT_EQ(one->stats().rays, many->stats().rays) << what;
                EXPECT_EQ(one->stats().escaped, many->stats().escaped) << what;
                EXPECT_EQ(one->stats().truncated, many->stats().truncated) << what;
                EXPECT_EQ(std::memcmp(&one->stats().escaped_power, &many->stats().escaped_power,
                                      sizeof(RgbD)),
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
        ASSERT_EQ(s.paths % solver->walker().sweep_paths(), 0u) << "whole sweeps expected";
        for (size_t i = 0; i < l.scene->num_patches(); ++i) {
            EXPECT_EQ(solver->accumulator().paths(i), sweeps * solver->walker().starts_per_sweep(i))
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

TEST(Cancellation, StopsBetweenChunks) {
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
    // Chunks already handed out finish; no new one starts. With 4 tokens per thread at most
    // 2 x 4 chunks can be in flight when the stop is seen.
    EXPECT_GE(done, 10 * kChunkPaths);
    EXPECT_LE(done, 20 * kChunkPaths);
    EXPECT_EQ(done % kChunkPaths, 0u);
    EXPECT_EQ(solver.paths_done(), done);
}

}  // namespace
}  // namespace rad::testing
