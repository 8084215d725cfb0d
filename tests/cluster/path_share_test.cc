// File: tests/cluster/path_share_test.cc
// The engine's hook for a solve played by several processes (walk.h, PathShare), with
// the processes played by threads of this one and an in-memory exchange in place of MPI:
// K solves, each playing its share of every batch and merging everyone's, end with the
// results of one solve, bit for bit, and all K agree. It needs no MPI, so it also runs
// in builds without it; the MPI transport itself is tested by the scripts beside it.
#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <barrier>
#include <cstring>
#include <memory>
#include <thread>
#include <vector>

#include "engine/progressive_solve.h"
#include "test_util.h"

namespace rad::testing {
namespace {

// A chunk's part as a rank keeps it: its entries copied, since the walker reuses the view.
struct KeptPart {
    std::vector<BlockEntry> entries;
    ChunkPart part;  // its entries a view of the above
};

// What the "ranks" (threads) exchange through: every rank's parts of the run, and rank
// 0's agreed value.
struct Hub {
    explicit Hub(int ranks) : parts(static_cast<size_t>(ranks)), sync(ranks) {}
    std::vector<std::vector<KeptPart>> parts;
    uint64_t value = 0;
    std::barrier<> sync;
};

// Chunks dealt as rank k mod K (the MPI share deals by rate; any deal must give the same
// sums, which is what this test checks with the simplest one).
class ThreadShare : public PathShare {
  public:
    ThreadShare(Hub& hub, int rank, int ranks) : hub_(hub), rank_(rank), ranks_(ranks) {}
    void BeginRun(uint64_t chunks) override { chunks_ = chunks; }
    bool Plays(uint64_t chunk) override { return chunk % ranks_ == uint64_t(rank_); }
    void Keep(const ChunkPart& part) override {
        EXPECT_EQ(part.chunk % ranks_, uint64_t(rank_)) << "a part of another rank's chunk";
        KeptPart kept{{part.entries.begin(), part.entries.end()}, part};
        kept.part.entries = kept.entries;
        mine_.push_back(std::move(kept));  // the vector's buffer moves with it
    }
    std::vector<ChunkPart> Exchange(uint64_t chunks) override {
        EXPECT_EQ(chunks, chunks_) << "the walker counted its run's chunks otherwise";
        hub_.parts[size_t(rank_)] = std::move(mine_);
        mine_.clear();
        hub_.sync.arrive_and_wait();
        // Copies of every rank's parts: the next run's Keep may replace them.
        received_.clear();
        for (uint64_t k = 0; k < chunks; ++k) {
            const KeptPart& p = hub_.parts[k % ranks_][k / ranks_];
            received_.push_back({p.entries, p.part});
        }
        hub_.sync.arrive_and_wait();
        std::vector<ChunkPart> all;
        for (KeptPart& p : received_) {
            p.part.entries = p.entries;
            all.push_back(p.part);
        }
        return all;
    }
    uint64_t Agree(uint64_t value) override {
        if (rank_ == 0) hub_.value = value;
        hub_.sync.arrive_and_wait();
        const uint64_t agreed = hub_.value;
        hub_.sync.arrive_and_wait();
        return agreed;
    }

  private:
    Hub& hub_;
    int rank_;
    uint64_t ranks_;
    std::vector<KeptPart> mine_, received_;
    uint64_t chunks_ = 0;
};

SolveOptions Options(Estimator estimator, const std::string& policy, uint64_t paths) {
    SolveOptions o;
    o.walk.estimator = estimator;
    o.walk.seed = 13;
    o.policy = PolicySpec::Parse(policy);
    o.stopping.max_paths = paths;
    return o;
}

// Plays `options` alone on 2 threads, with `change` scheduled (if it has a policy).
std::vector<PatchResult> Alone(const Loaded& l, const SolveOptions& options,
                               const SolveChange& change) {
    SceneAnalysis analysis(*l.scene, *l.caster);
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, options);
    if (change.policy) solve.ScheduleChange(change);
    tbb::task_arena arena(2);
    while (solve.StopReason(0).empty()) arena.execute([&] { solve.RunBatch(); });
    return solve.Results();
}

// Plays it as `ranks` threads sharing the batches, one walk thread each; every rank's
// results.
std::vector<std::vector<PatchResult>> Shared(const Loaded& l, const SolveOptions& options,
                                             const SolveChange& change, int ranks) {
    Hub hub(ranks);
    std::vector<std::vector<PatchResult>> results(static_cast<size_t>(ranks));
    std::vector<std::thread> threads;
    for (int r = 0; r < ranks; ++r) {
        threads.emplace_back([&, r] {
            ThreadShare share(hub, r, ranks);
            SceneAnalysis analysis(*l.scene, *l.caster);
            SolveOptions o = options;
            o.variance_checks = r == 0;
            ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
            solve.SetShare(&share);
            if (change.policy) solve.ScheduleChange(change);
            tbb::task_arena arena(1);
            // Whether to stop is rank 0's (its clock would decide a time budget).
            while (share.Agree(solve.StopReason(0).empty() ? 0 : 1) == 0) {
                arena.execute([&] { solve.RunBatch(); });
            }
            results[size_t(r)] = solve.Results();
        });
    }
    for (std::thread& t : threads) t.join();
    return results;
}

void ExpectSameAsAlone(const Loaded& l, const SolveOptions& options,
                       const SolveChange& change = {}) {
    const std::vector<PatchResult> alone = Alone(l, options, change);
    for (int ranks : {2, 3}) {
        const auto shared = Shared(l, options, change, ranks);
        for (int r = 0; r < ranks; ++r) {
            EXPECT_TRUE(SameResultBits(shared[size_t(r)], alone))
                << "rank " << r << " of " << ranks;
        }
    }
}

TEST(PathShare, ShootingWithQuasiRandomPathsAndABudgetInsideABlock) {
    Loaded l = LoadForTest("builtin:cornell", 0.2);
    SolveOptions o = Options(Estimator::kShooting, "reflectance", 20001);
    o.walk.sampler = Sampler::kRqmc;
    ExpectSameAsAlone(l, o);
}

TEST(PathShare, BatchesThatEndInsideBlocks) {
    Loaded l = LoadForTest("builtin:cornell", 0.2);
    SolveOptions o = Options(Estimator::kShooting, "constant:0.7", 15000);
    o.walk.sampler = Sampler::kRandom;
    o.batch_paths = 1300;  // every batch but a few cuts a block, which the next continues
    ExpectSameAsAlone(l, o);
}

TEST(PathShare, GatheringWithAPolicyChangeMidRun) {
    Loaded l = LoadForTest("builtin:cornell", 0.2);
    SolveOptions o = Options(Estimator::kGathering, "reflectance", 24000);
    SolveChange change;
    change.policy = PolicySpec::Parse("constant:0.9");
    change.walk = WalkChange{};
    change.walk->estimator = Estimator::kShooting;
    change.at_paths = 9500;  // inside a block and inside an automatic batch
    ExpectSameAsAlone(l, o, change);
}

}  // namespace
}  // namespace rad::testing
