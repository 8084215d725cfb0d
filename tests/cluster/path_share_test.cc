// File: tests/cluster/path_share_test.cc
// The engine's hook for a solve played by several processes (walk.h, PathShare), with
// the processes played by threads of this one and an in-memory exchange in place of MPI:
// K solves, each playing its share of every batch and merging everyone's, end with the
// results of one solve, bit for bit, and all K agree. It needs no MPI, so it also runs
// in builds without it; the MPI transport itself is tested by the scripts beside it.
#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <barrier>
#include <bit>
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

// What the "ranks" (threads) exchange through: every rank's parts of the run, rank 0's
// agreed value and, partitioned, the running sums passed from owner to owner and each
// owner's packed range or open sums.
struct Hub {
    explicit Hub(int ranks)
        : parts(static_cast<size_t>(ranks)),
          packed(static_cast<size_t>(ranks)),
          open(static_cast<size_t>(ranks)),
          sync(ranks) {}
    std::vector<std::vector<KeptPart>> parts;
    uint64_t value = 0;
    std::vector<double> running;
    std::vector<std::vector<char>> packed;
    std::vector<std::vector<BlockEntry>> open;
    std::barrier<> sync;
    std::atomic<uint64_t> polls{0};  // PathShare::Poll's calls, every rank's
};

// Chunks dealt as rank k mod K (the MPI share deals by rate; any deal must give the same
// sums, which is what this test checks with the simplest one).
// Partitioned, a rank keeps of each part only the entries of its own range, as the MPI
// share's owners receive them.
class ThreadShare : public PathShare {
  public:
    ThreadShare(Hub& hub, int rank, int ranks, bool partitioned)
        : hub_(hub), rank_(rank), ranks_(ranks), partitioned_(partitioned) {}
    void BeginRun(uint64_t chunks, size_t slots) override {
        chunks_ = chunks;
        slots_ = slots;
    }
    bool Plays(uint64_t chunk) override { return chunk % ranks_ == uint64_t(rank_); }
    void Poll() override { ++hub_.polls; }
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
        const IndexRange own = Owned(slots_);
        for (uint64_t k = 0; k < chunks; ++k) {
            const KeptPart& p = hub_.parts[k % ranks_][k / ranks_];
            received_.push_back({{}, p.part});
            for (const BlockEntry& e : p.entries) {
                if (own.contains(e.patch)) received_.back().entries.push_back(e);
            }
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

    bool partitioned() const override { return partitioned_; }
    IndexRange Owned(size_t slots) const override {
        if (!partitioned_) return {0, slots};
        return {rank_ * slots / ranks_, (rank_ + 1) * slots / ranks_};
    }
    void SumInIndexOrder(std::span<double> running,
                         const std::function<void(std::span<double>)>& add_own) override {
        if (!partitioned_) return add_own(running);
        // The ranks take their turns in rank order, each going on from the last.
        for (uint64_t turn = 0; turn < ranks_; ++turn) {
            if (turn == uint64_t(rank_)) {
                if (turn > 0)
                    std::copy(hub_.running.begin(), hub_.running.end(), running.begin());
                add_own(running);
                hub_.running.assign(running.begin(), running.end());
            }
            hub_.sync.arrive_and_wait();
        }
        std::copy(hub_.running.begin(), hub_.running.end(), running.begin());
        hub_.sync.arrive_and_wait();
    }
    void GatherEstimate(Accumulator& acc, GatherTo to) override {
        if (!partitioned_) return;
        const IndexRange own = Owned(acc.size());
        hub_.packed[size_t(rank_)].clear();
        acc.PackRange(own.begin, own.end, hub_.packed[size_t(rank_)]);
        hub_.sync.arrive_and_wait();
        if (to == GatherTo::kEveryProcess || rank_ == 0) {
            for (uint64_t r = 0; r < ranks_; ++r) {
                if (r == uint64_t(rank_)) continue;
                acc.UnpackRange(r * acc.size() / ranks_, (r + 1) * acc.size() / ranks_,
                                hub_.packed[r]);
            }
            acc.RebuildOpenList();
        }
        hub_.sync.arrive_and_wait();
    }
    void ShareOpenBlock(Accumulator& acc) override {
        if (!partitioned_) return;
        const IndexRange own = Owned(acc.size());
        hub_.open[size_t(rank_)] = acc.OpenEntries(own.begin, own.end);
        hub_.sync.arrive_and_wait();
        for (const auto& entries : hub_.open) acc.SetOpen(entries);
        hub_.sync.arrive_and_wait();
    }

  private:
    Hub& hub_;
    uint64_t rank_;
    uint64_t ranks_;
    bool partitioned_;
    size_t slots_ = 0;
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

// A solve's results and its reported error after each batch.
struct Played {
    std::vector<PatchResult> results;
    std::vector<double> errors;
};

// Plays `options` alone on 2 threads, with `change` scheduled (if it has a policy).
Played Alone(const Loaded& l, const SolveOptions& options, const SolveChange& change) {
    SceneAnalysis analysis(*l.scene, *l.caster);
    ProgressiveSolve solve(*l.scene, *l.caster, analysis, options);
    if (change.policy) solve.ScheduleChange(change);
    tbb::task_arena arena(2);
    Played out;
    while (solve.StopReason(0).empty()) {
        arena.execute([&] { solve.RunBatch(); });
        out.errors.push_back(solve.Progress(0).relative_error);
    }
    out.results = solve.Results();
    return out;
}

// Plays it as `ranks` threads sharing the batches, one walk thread each; what every rank
// played, the estimate gathered at the end to rank 0 alone, as for the outputs.
// `polls`, if given, gets the count of PathShare::Poll's calls.
std::vector<Played> Shared(const Loaded& l, const SolveOptions& options,
                           const SolveChange& change, int ranks, bool partitioned,
                           uint64_t* polls = nullptr) {
    Hub hub(ranks);
    std::vector<Played> played(static_cast<size_t>(ranks));
    std::vector<std::thread> threads;
    for (int r = 0; r < ranks; ++r) {
        threads.emplace_back([&, r] {
            ThreadShare share(hub, r, ranks, partitioned);
            SceneAnalysis analysis(*l.scene, *l.caster);
            SolveOptions o = options;
            o.variance_checks = r == 0;
            ProgressiveSolve solve(*l.scene, *l.caster, analysis, o);
            solve.SetShare(&share);
            if (change.policy) solve.ScheduleChange(change);
            tbb::task_arena arena(1);
            // Whether to stop is rank 0's (its clock would decide a time budget).
            Played& out = played[size_t(r)];
            while (share.Agree(solve.StopReason(0).empty() ? 0 : 1) == 0) {
                arena.execute([&] { solve.RunBatch(); });
                out.errors.push_back(solve.Progress(0).relative_error);
            }
            solve.GatherEstimate(GatherTo::kFirstProcess);
            out.results = solve.Results();
        });
    }
    for (std::thread& t : threads) t.join();
    if (polls) *polls = hub.polls;
    return played;
}

// Rank 0's results (every rank's, all-gathered) and every rank's final reported error are
// one process's, bit for bit, reduced all-gathered and by owner, and the ranks reported
// the same error after every batch. By owner, the other ranks hold their own patches'
// sums alone.
// Automatic batches are sized by the clock, so the shared solve may cut its paths into
// other batches than the lone one; the final sums, and so the final error, do not
// depend on the cut.
void ExpectSameAsAlone(const Loaded& l, const SolveOptions& options,
                       const SolveChange& change = {}) {
    const Played alone = Alone(l, options, change);
    ASSERT_FALSE(alone.errors.empty());
    for (bool partitioned : {false, true}) {
        for (int ranks : {2, 3}) {
            const auto shared = Shared(l, options, change, ranks, partitioned);
            const char* how = partitioned ? ", by owner" : ", all-gathered";
            for (int r = 0; r < ranks; ++r) {
                const Played& p = shared[size_t(r)];
                EXPECT_EQ(SameResultBits(p.results, alone.results),
                          r == 0 || !partitioned)
                    << "rank " << r << " of " << ranks << how;
                ASSERT_FALSE(p.errors.empty());
                EXPECT_EQ(std::bit_cast<uint64_t>(p.errors.back()),
                          std::bit_cast<uint64_t>(alone.errors.back()))
                    << "the final error: " << p.errors.back() << " against "
                    << alone.errors.back() << ", rank " << r << " of " << ranks << how;
                ASSERT_EQ(p.errors.size(), shared[0].errors.size());
                for (size_t b = 0; b < p.errors.size(); ++b) {
                    EXPECT_EQ(std::bit_cast<uint64_t>(p.errors[b]),
                              std::bit_cast<uint64_t>(shared[0].errors[b]))
                        << "the error after batch " << b << ", rank " << r << " against "
                        << "rank 0 of " << ranks << how;
                }
            }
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

TEST(PathShare, RadiosityDrivenPolicyFromThePilotsEstimate) {
    // The pilot's estimate decides the policy: by owner, every rank gathers it first.
    Loaded l = LoadForTest("builtin:cornell", 0.2);
    SolveOptions o = Options(Estimator::kShooting, "radiosity-driven", 30000);
    o.walk.sampler = Sampler::kRandom;
    ExpectSameAsAlone(l, o);
}

TEST(PathShare, IsPolledEvery64PathsOfEachChunkPlayed) {
    // Rank 0 answers the others' requests there as well as between its chunks. One
    // batch of 2,500 paths: chunks of 1,024, 1,024 and 452 paths, polled after 64, 128,
    // ... paths of each but not at its end (15, 15 and 7 times), whichever rank plays it
    // and with several paths in flight per thread.
    Loaded l = LoadForTest("builtin:cornell", 0.2);
    SolveOptions o = Options(Estimator::kShooting, "reflectance", 2500);
    o.batch_paths = 2500;
    for (int ranks : {1, 2}) {
        uint64_t polls = 0;
        Shared(l, o, {}, ranks, /*partitioned=*/true, &polls);
        EXPECT_EQ(polls, 15u + 15u + 7u) << ranks << " ranks";
    }
}

}  // namespace
}  // namespace rad::testing
