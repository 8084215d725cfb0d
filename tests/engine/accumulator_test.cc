// File: tests/engine/accumulator_test.cc
// The accumulator's promises (engine/accumulator.h): per patch and channel it sums each
// path's total score and its square, within a block of kBlockPaths paths in path order
// and then block by block in index order; a block cut by the end of a batch stays open
// and the next batch carries on summing into it, so the sums are the same bit for bit
// however the paths were cut into batches. Paths count for every patch (shooting) or for
// the patch they started at (gathering), and Estimate() gives the sample mean and the
// variance of that mean.
#include "engine/accumulator.h"

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "engine/checkpoint.h"
#include "engine/error.h"
#include "engine/rng.h"

namespace rad {
namespace {

constexpr uint32_t kPatches = 9;

// One path's total score on each patch it reached, as a walk would produce it: a path
// misses some patches, and the scores span many orders of magnitude, so that summing them
// in another order changes the last bits (the tests below would see it). Gathering paths
// start at patch path % kPatches.
std::map<uint32_t, RgbD> PathScores(uint64_t path) {
    Pcg32 rng = Pcg32::ForPath(2024, path);
    std::map<uint32_t, RgbD> scores;
    for (uint32_t p = 0; p < kPatches; ++p) {
        if (rng.Next() % 3 == 0) continue;
        RgbD s;
        for (int c = 0; c < 3; ++c) {
            s[c] = std::ldexp(1.0 + rng.Uniform(), int(rng.Next() % 41) - 20);
        }
        scores[p] = s;
    }
    return scores;
}

// Adds paths [first, end), which lie in one block, as one part, the way a chunk of a
// walk does: each patch's sums start from the open block's sums.
void AddPart(Accumulator* acc, uint64_t first, uint64_t end, bool gathering) {
    std::map<uint32_t, BlockEntry> parts;
    for (uint64_t path = first; path < end; ++path) {
        for (const auto& [p, s] : PathScores(path)) {
            auto [it, fresh] = parts.try_emplace(p);
            BlockEntry& e = it->second;
            if (fresh) e = BlockEntry{p, 0, acc->open_sum(p), acc->open_sum_sq(p)};
            e.sum += s;
            e.sum_sq += s * s;
        }
        if (gathering) {
            const uint32_t start = uint32_t(path % kPatches);
            auto [it, fresh] = parts.try_emplace(start);
            if (fresh) {
                it->second =
                    BlockEntry{start, 0, acc->open_sum(start), acc->open_sum_sq(start)};
            }
            ++it->second.paths;
        }
    }
    std::vector<BlockEntry> entries;
    for (const auto& [p, e] : parts) entries.push_back(e);
    const bool closes_block = end % kBlockPaths == 0;
    acc->AddBlockPart(entries, closes_block);
    if (!gathering) acc->CountPaths(end - first);
}

// Plays paths [0, n) in batches that end at `cuts` (ascending, the last one n), each
// batch split into its parts at block boundaries.
Accumulator Play(uint64_t n, const std::vector<uint64_t>& cuts, bool gathering = false) {
    Accumulator acc(kPatches);
    uint64_t first = 0;
    for (uint64_t end : cuts) {
        while (first < end) {
            const uint64_t block_end = (first / kBlockPaths + 1) * kBlockPaths;
            const uint64_t part_end = std::min(end, block_end);
            AddPart(&acc, first, part_end, gathering);
            first = part_end;
        }
    }
    EXPECT_EQ(first, n);
    return acc;
}

// The documented sums, written out: within each block path by path in index order, then
// the blocks' sums added to the total in index order (a last, partial block last).
struct Sums {
    std::vector<RgbD> sum, sum_sq;
};
Sums DocumentedSums(uint64_t n) {
    Sums total{std::vector<RgbD>(kPatches), std::vector<RgbD>(kPatches)};
    for (uint64_t block = 0; block < n; block += kBlockPaths) {
        std::vector<RgbD> sum(kPatches), sum_sq(kPatches);
        for (uint64_t path = block; path < std::min(n, block + kBlockPaths); ++path) {
            for (const auto& [p, s] : PathScores(path)) {
                sum[p] += s;
                sum_sq[p] += s * s;
            }
        }
        for (uint32_t p = 0; p < kPatches; ++p) {
            total.sum[p] += sum[p];
            total.sum_sq[p] += sum_sq[p];
        }
    }
    return total;
}

// Bit-for-bit equality of two doubles (EXPECT_EQ would also equate 0 and -0).
::testing::AssertionResult SameBits(double a, double b) {
    if (std::bit_cast<uint64_t>(a) == std::bit_cast<uint64_t>(b)) {
        return ::testing::AssertionSuccess();
    }
    return ::testing::AssertionFailure()
           << std::hexfloat << a << " and " << b << " differ in their bits";
}

void ExpectSameSums(const Accumulator& a, const Accumulator& b) {
    for (uint32_t p = 0; p < kPatches; ++p) {
        for (int c = 0; c < 3; ++c) {
            EXPECT_TRUE(SameBits(a.sum(p)[c], b.sum(p)[c]))
                << "patch " << p << " channel " << c;
            EXPECT_TRUE(SameBits(a.sum_sq(p)[c], b.sum_sq(p)[c]))
                << "patch " << p << " channel " << c;
        }
        EXPECT_EQ(a.paths(p), b.paths(p)) << "patch " << p;
    }
}

TEST(Accumulator, ScoresDependOnTheOrderOfSumming) {
    // The premise of the bit-for-bit tests: summing these scores in reverse order gives
    // other bits, so an accumulator that merged out of order would be caught.
    bool differs = false;
    for (uint32_t p = 0; p < kPatches && !differs; ++p) {
        double forward = 0, backward = 0;
        for (uint64_t path = 0; path < kBlockPaths; ++path) {
            auto s = PathScores(path);
            if (s.count(p)) forward += s[p][0];
        }
        for (uint64_t path = kBlockPaths; path-- > 0;) {
            auto s = PathScores(path);
            if (s.count(p)) backward += s[p][0];
        }
        differs = std::bit_cast<uint64_t>(forward) != std::bit_cast<uint64_t>(backward);
    }
    EXPECT_TRUE(differs);
}

TEST(Accumulator, WholeBlocksInIndexOrderGiveTheDocumentedSums) {
    const uint64_t n = 3 * kBlockPaths;
    Accumulator acc = Play(n, {n});
    Sums want = DocumentedSums(n);
    for (uint32_t p = 0; p < kPatches; ++p) {
        for (int c = 0; c < 3; ++c) {
            EXPECT_TRUE(SameBits(acc.sum(p)[c], want.sum[p][c])) << "patch " << p;
            EXPECT_TRUE(SameBits(acc.sum_sq(p)[c], want.sum_sq[p][c])) << "patch " << p;
        }
        EXPECT_EQ(acc.paths(p), n);
    }
    EXPECT_EQ(acc.shared_paths(), n);
}

TEST(Accumulator, AnOpenBlockCountsInTheSums) {
    // 2.5 blocks: the third block stays open, and sum() is the closed blocks plus it.
    const uint64_t n = 2 * kBlockPaths + kBlockPaths / 2;
    Accumulator acc = Play(n, {n});
    Sums want = DocumentedSums(n);
    for (uint32_t p = 0; p < kPatches; ++p) {
        for (int c = 0; c < 3; ++c) {
            EXPECT_TRUE(SameBits(acc.sum(p)[c], want.sum[p][c])) << "patch " << p;
            EXPECT_TRUE(SameBits(acc.sum_sq(p)[c], want.sum_sq[p][c])) << "patch " << p;
        }
    }
}

TEST(Accumulator, BatchSplitsInsideBlocksGiveBitIdenticalSums) {
    const uint64_t n = 4 * kBlockPaths;
    const Accumulator whole = Play(n, {n});
    const std::vector<std::vector<uint64_t>> splits = {
        {1, n},                // a block of one path, then the rest
        {500, 1500, 2600, n},  // every block cut once
        {kBlockPaths - 1, kBlockPaths, kBlockPaths + 1, n},  // around a block's end
        {100, 200, 300, 400, 1000, 1030, 3000, 3071, 3072, n},
    };
    for (const auto& cuts : splits) {
        SCOPED_TRACE(::testing::Message()
                     << "batch ends: " << ::testing::PrintToString(cuts));
        ExpectSameSums(Play(n, cuts), whole);
    }
    // Many batches of 37 paths, so that every block closes in a part of its own.
    std::vector<uint64_t> small;
    for (uint64_t end = 37; end < n; end += 37) small.push_back(end);
    small.push_back(n);
    ExpectSameSums(Play(n, small), whole);
}

TEST(Accumulator, BatchSplitsGiveBitIdenticalSumsForGathering) {
    const uint64_t n = 3 * kBlockPaths + 10;
    const Accumulator whole = Play(n, {n}, /*gathering=*/true);
    ExpectSameSums(Play(n, {7, 1100, 2047, 2049, n}, /*gathering=*/true), whole);
}

TEST(Accumulator, GatheringPathsCountOnlyAtTheirStartPatch) {
    const uint64_t n = kBlockPaths + 100;  // the second block stays open
    Accumulator acc = Play(n, {300, n}, /*gathering=*/true);
    EXPECT_EQ(acc.shared_paths(), 0u);
    for (uint32_t p = 0; p < kPatches; ++p) {
        uint64_t started = 0;
        for (uint64_t path = 0; path < n; ++path) started += path % kPatches == p;
        EXPECT_EQ(acc.paths(p), started) << "patch " << p;
        EXPECT_EQ(acc.Estimate(p).paths, started) << "patch " << p;
    }
    // Shooting paths pooled with them count for every patch.
    acc.CountPaths(5);
    EXPECT_EQ(acc.shared_paths(), 5u);
    EXPECT_EQ(acc.paths(0), (n + kPatches - 1) / kPatches + 5);
}

TEST(Accumulator, EstimateIsTheSampleMeanAndTheVarianceOfTheMean) {
    // Four shooting paths score 1, 2, 3, 4 on patch 0 and nothing elsewhere: mean 2.5,
    // sample variance 5/3, variance of the mean 5/12.
    Accumulator acc(2);
    std::vector<BlockEntry> entries = {{0, 0, RgbD(0), RgbD(0)}};
    for (double s : {1.0, 2.0, 3.0, 4.0}) {
        entries[0].sum += RgbD(s, 2 * s, 0);
        entries[0].sum_sq += RgbD(s * s, 4 * s * s, 0);
    }
    acc.AddBlockPart(entries, /*closes_block=*/true);
    acc.CountPaths(4);
    PatchEstimate e = acc.Estimate(0);
    EXPECT_EQ(e.paths, 4u);
    EXPECT_DOUBLE_EQ(e.mean[0], 2.5);
    EXPECT_DOUBLE_EQ(e.variance[0], 5.0 / 12.0);
    EXPECT_DOUBLE_EQ(e.mean[1], 5.0);
    EXPECT_DOUBLE_EQ(e.variance[1], 4 * 5.0 / 12.0);
    EXPECT_EQ(e.mean[2], 0.0);
    EXPECT_EQ(e.variance[2], 0.0);
    // A patch no path reached: zero mean and variance over the same four paths.
    PatchEstimate none = acc.Estimate(1);
    EXPECT_EQ(none.paths, 4u);
    EXPECT_TRUE(none.mean.IsZero());
    EXPECT_TRUE(none.variance.IsZero());
}

TEST(Accumulator, EstimateWithoutPathsOrWithOneIsFinite) {
    Accumulator acc(1);
    PatchEstimate empty = acc.Estimate(0);
    EXPECT_EQ(empty.paths, 0u);
    EXPECT_TRUE(empty.mean.IsZero());
    EXPECT_TRUE(empty.variance.IsZero());

    std::vector<BlockEntry> one = {{0, 1, RgbD(3.0), RgbD(9.0)}};  // one gathering path
    acc.AddBlockPart(one, /*closes_block=*/true);
    PatchEstimate e = acc.Estimate(0);
    EXPECT_EQ(e.paths, 1u);
    EXPECT_EQ(e.mean[0], 3.0);
    EXPECT_EQ(e.variance[0], 0.0);  // one sample has no sample variance: reported as 0
}

// A restored state that counts quasi-random paths must hold their sums: Estimate() and the
// block close index them. The file below is a fresh accumulator's with only its counts
// changed, as a damaged file that still seals would be.
TEST(Accumulator, RestoreRefusesQuasiRandomCountsWithoutTheirSums) {
    Accumulator fresh(kPatches);
    CheckpointWriter w;
    fresh.Save(w);
    const std::string bytes = w.Take();
    // From the end: paths (8), the per-patch counts (8 + 8 n), the open block's patches
    // (8, none), then the quasi-random path count (8) and the 8 randomizations' (64).
    const size_t rqmc_at = bytes.size() - 8 - (8 + 8 * kPatches) - 8 - 8;
    const size_t replicates_at = rqmc_at - 8 * kRqmcReplicates;
    const size_t paths_at = bytes.size() - 8;
    auto with = [&](uint64_t replicate0, uint64_t rqmc, uint64_t paths) {
        std::string b = bytes;
        std::memcpy(b.data() + replicates_at, &replicate0, 8);
        std::memcpy(b.data() + rqmc_at, &rqmc, 8);
        std::memcpy(b.data() + paths_at, &paths, 8);
        return b;
    };
    auto error_of = [&](const std::string& b) -> std::string {
        Accumulator a(kPatches);
        CheckpointReader in(b, "state.ckpt");
        try {
            a.Restore(in);
        } catch (const Error& e) {
            return e.what();
        }
        return "";
    };
    // The unchanged file, and its counts changed consistently with paths but no sums.
    EXPECT_EQ(error_of(with(0, 0, 0)), "");
    EXPECT_NE(error_of(with(5, 5, 5)).find("no quasi-random sums"), std::string::npos)
        << error_of(with(5, 5, 5));
    EXPECT_NE(error_of(with(0, 5, 5)).find("do not add up"), std::string::npos);
    EXPECT_NE(error_of(with(5, 5, 4)).find("do not add up"), std::string::npos);
}

// Parts of blocks over `patches` indices, each part touching each index at most once (as
// a walk's part does): an independent block cut in three, a whole quasi-random block, a
// quasi-random block in two parts and an independent block left open.
std::vector<std::vector<BlockEntry>> MixedParts(uint32_t patches, size_t per_part,
                                                std::vector<BlockPart>* parts) {
    Pcg32 rng(42, 7);
    const struct {
        bool closes;
        int replicate;
    } shape[] = {{false, -1}, {false, -1}, {true, -1}, {true, 2},
                 {false, 5},  {true, 5},   {false, -1}};
    std::vector<std::vector<BlockEntry>> entries;
    for (const auto& sh : shape) {
        std::vector<char> used(patches, 0);
        std::vector<BlockEntry>& e = entries.emplace_back();
        while (e.size() < per_part) {
            const uint32_t p = uint32_t(rng.Uniform() * float(patches)) % patches;
            if (used[p]) continue;
            used[p] = 1;
            const double v = rng.Uniform();
            e.push_back({p, uint32_t(p % 3), RgbD(v, 2 * v, 0.5), RgbD(v * v, 0.25, 1)});
        }
        parts->push_back({{}, sh.closes, sh.replicate});
    }
    for (size_t k = 0; k < entries.size(); ++k) (*parts)[k].entries = entries[k];
    return entries;
}

std::vector<char> Packed(const Accumulator& a, size_t begin, size_t end) {
    std::vector<char> out;
    a.PackRange(begin, end, out);
    return out;
}

// Adds `parts` part by part to `one`, and by AddBlockParts on `tasks` tasks to `split`
// (every index) and to `own` (an owner's range [lo, hi) only): each holds one's state of
// its indices, bit for bit.
void ExpectOneTasksSums(std::span<const BlockPart> parts, int tasks, size_t lo, size_t hi,
                        Accumulator& one, Accumulator& split, Accumulator& own) {
    for (const BlockPart& p : parts)
        one.AddBlockPart(p.entries, p.closes_block, p.replicate);
    split.AddBlockParts(parts, 0, one.size(), tasks);
    EXPECT_TRUE(Packed(one, 0, one.size()) == Packed(split, 0, one.size()));
    EXPECT_EQ(one.has_open_block(), split.has_open_block());
    own.AddBlockParts(parts, lo, hi, tasks);
    EXPECT_TRUE(Packed(one, lo, hi) == Packed(own, lo, hi));
}

TEST(Accumulator, PartsAddedByRangesInParallelGiveOneTasksSums) {
    // 40,000 entries a part over 100,000 indices: enough for AddBlockParts to cut the
    // range among 4 tasks (16,384 entries a task at least).
    constexpr uint32_t kMany = 100000;
    std::vector<BlockPart> parts;
    const auto entries = MixedParts(kMany, 40000, &parts);
    Accumulator one(kMany), split(kMany), own(kMany);
    ExpectOneTasksSums(parts, 4, 30000, 70000, one, split, own);
    EXPECT_EQ(own.OpenEntries(0, kMany).size(), one.OpenEntries(30000, 70000).size());
    // Closed where they are, the open sums agree again.
    one.CloseOpenBlock();
    split.CloseOpenBlock();
    EXPECT_TRUE(Packed(one, 0, kMany) == Packed(split, 0, kMany));
    for (uint32_t i : {0u, 12345u, 99999u}) {
        EXPECT_EQ(std::bit_cast<uint64_t>(one.Estimate(i).variance[1]),
                  std::bit_cast<uint64_t>(split.Estimate(i).variance[1]));
    }
}

TEST(Accumulator, ManySmallPartsAddedBy16TasksGiveOneTasksSums) {
    // 15,000 parts of 20 entries over 100,000 indices, as an owner gets them from many
    // ranks: 16 tasks, and most parts hold none of a given task's indices, so the parts
    // that only close a task's open sums must still reach it. Blocks of 3 parts, the
    // shapes in turn: independent, quasi-random (randomizations in turn), and one left
    // open at the end.
    constexpr uint32_t kMany = 100000;
    constexpr size_t kParts = 15000, kPerPart = 20;
    Pcg32 rng(9, 3);
    std::vector<std::vector<BlockEntry>> entries(kParts);
    std::vector<BlockPart> parts(kParts);
    for (size_t k = 0; k < kParts; ++k) {
        std::vector<BlockEntry>& e = entries[k];
        while (e.size() < kPerPart) {
            const uint32_t p = uint32_t(rng.Uniform() * float(kMany)) % kMany;
            bool seen = false;
            for (const BlockEntry& x : e) seen |= x.patch == p;
            if (seen) continue;
            const double v = rng.Uniform();
            e.push_back({p, uint32_t(p % 2), RgbD(v, 0.5, 3 * v), RgbD(v * v, 1, 0.25)});
        }
        const size_t block = k / 3;
        const int replicate = block % 2 == 0 ? -1 : int(block / 2 % kRqmcReplicates);
        parts[k] = {e, k % 3 == 2 && k + 1 < kParts, replicate};
    }
    Accumulator one(kMany), split(kMany), own(kMany);
    ExpectOneTasksSums(parts, 16, 20000, 90000, one, split, own);
}

TEST(Accumulator, AnotherOwnersOpenSumsLastUntilTheBlockCloses) {
    // Set for a chunk that continued the block, they are dropped when it closes.
    Accumulator a(10);
    const BlockEntry theirs{8, 0, RgbD(1, 1, 1), RgbD(1, 1, 1)};
    a.SetOpen({&theirs, 1});
    EXPECT_EQ(a.open_sum(8)[0], 1.0);
    const BlockEntry mine{2, 0, RgbD(3, 3, 3), RgbD(9, 9, 9)};
    std::vector<BlockPart> open{{{&mine, 1}, false, -1}};
    a.AddBlockParts(open, 0, 5, 2);
    EXPECT_EQ(a.open_sum(8)[0], 1.0) << "the block is still open";
    std::vector<BlockPart> close{{{}, true, -1}};
    a.AddBlockParts(close, 0, 5, 2);
    EXPECT_EQ(a.open_sum(8)[0], 0.0);
    EXPECT_FALSE(a.has_open_block());
    EXPECT_EQ(a.sum(2)[0], 3.0);
    EXPECT_EQ(a.sum(8)[0], 0.0) << "another owner's sums are never closed here";
}

TEST(Accumulator, RangesPackedAndUnpackedMoveTheWholeState) {
    constexpr uint32_t kMany = 5000;
    std::vector<BlockPart> parts;
    const auto entries = MixedParts(kMany, 2000, &parts);
    Accumulator full(kMany), halves(kMany);
    for (const BlockPart& p : parts)
        full.AddBlockPart(p.entries, p.closes_block, p.replicate);
    // Each half merged by its owner, then the other half unpacked from the full one.
    halves.AddBlockParts(parts, 0, 2500, 1);
    halves.UnpackRange(2500, kMany, Packed(full, 2500, kMany));
    halves.RebuildOpenList();
    EXPECT_TRUE(Packed(full, 0, kMany) == Packed(halves, 0, kMany));
    EXPECT_EQ(full.OpenEntries(0, kMany).size(), halves.OpenEntries(0, kMany).size());
    EXPECT_THROW(halves.UnpackRange(0, 10, Packed(full, 0, 9)), Error);
}

}  // namespace
}  // namespace rad
