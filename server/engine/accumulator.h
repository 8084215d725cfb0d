// File: accumulator.h
// Per-patch sample statistics of the walks. For every patch and channel the accumulator
// holds, in double, the sum of each path's total score for that patch and the sum of its
// square (a path that hits a patch twice contributes one summed score), and the number of
// paths that could score there: a shooting path counts for every patch, a gathering path
// only for the patch it started from. Mean and variance of the mean are then exact sample
// statistics, with no assumption about the scores' distribution.
//
// Sums are formed in blocks of consecutive path indices (kBlockPaths, aligned to
// multiples of it): within a block, path by path in index order; blocks are then added to
// the totals in index order. A block cut by the end of a batch stays open, and the next
// batch carries on summing into it. So the sums are the same, bit for bit, however the
// paths were cut into batches or spread over threads.
//
// Samples of different survival policies, or of both estimators, may be pooled in one
// accumulator: each path's score is unbiased for the same b_i, so the pooled mean is
// unbiased, and the pooled sample variance over n paths estimates sum_e n_e Var_e / n,
// the variance of one pooled path, so that dividing by n gives the variance of the mean.
//
// Randomized quasi-Monte Carlo paths (sobol.h) are not independent of one another: the
// paths of one scramble are spread evenly on purpose. Their blocks belong to one of
// kRqmcReplicates independent randomizations (walk.h says which), and their sums are
// kept per randomization as well, so that the variance of their mean comes from the
// spread of the randomizations' means (Estimate()). A patch's estimate may pool such
// paths with independent ones (a walk switched to gathering, say): the variance of the
// pooled mean then adds the two parts' variances, each weighted by its share of paths.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/vec.h"

namespace rad {

class CheckpointReader;
class CheckpointWriter;

// Large enough that a block's paths share many of their patches, which keeps the entries
// merged per path few; small enough that a batch of a few thousand paths still spreads
// over the threads (a block is played by one thread).
inline constexpr uint64_t kBlockPaths = 1024;

// Independent randomizations of the quasi-random paths: block b of them belongs to
// randomization b mod kRqmcReplicates. Their means' spread has kRqmcReplicates - 1
// degrees of freedom per patch and channel.
inline constexpr int kRqmcReplicates = 8;

struct PatchEstimate {
    RgbD mean;      // mean score over paths: the estimate of the reflected radiosity b
    RgbD variance;  // estimated variance of that mean (sample variance / paths)
    uint64_t paths = 0;  // paths the mean is over
};

// What part of one block of paths adds to one patch, summed in path order.
struct BlockEntry {
    uint32_t patch;
    uint32_t paths;  // gathering paths of this part that started at the patch
    RgbD sum, sum_sq;
};

// One part of a block as AddBlockParts takes it (AddBlockPart's arguments).
struct BlockPart {
    std::span<const BlockEntry> entries;
    bool closes_block = false;
    int replicate = -1;
};

class Accumulator {
  public:
    explicit Accumulator(size_t num_patches)
        : closed_(num_patches),
          open_(num_patches),
          open_mark_(num_patches, 0),
          count_(num_patches) {}

    size_t size() const { return closed_.size(); }
    // Paths that counted for every patch (shooting).
    uint64_t shared_paths() const { return paths_; }
    // Paths the estimate of patch i is over.
    uint64_t paths(size_t i) const { return paths_ + count_[i]; }

    // The open block's sums so far: a part that continues the block starts from these.
    const RgbD& open_sum(size_t i) const { return open_[i].sum; }
    const RgbD& open_sum_sq(size_t i) const { return open_[i].sum_sq; }
    // Adds one part of a block. A part that continues an open block must have started
    // its sums from open_sum()/open_sum_sq(); `closes_block` when it reaches the block's
    // end. `replicate` is the randomization of a block of quasi-random paths, in [0,
    // kRqmcReplicates), or -1 for independent paths; every part of a block has the same.
    void AddBlockPart(std::span<const BlockEntry> entries, bool closes_block,
                      int replicate = -1);
    // Adds `parts` in order, as AddBlockPart would one after another, to the indices in
    // [begin, end) (an owner's range, walk.h: entries of other indices are skipped, and
    // another owner's open sums, set by SetOpen, are dropped when the block closes): the
    // range is cut into up to `tasks` pieces that TBB tasks add at once, each piece's
    // indices taking the parts in order, so the sums are those of one task, bit for bit.
    void AddBlockParts(std::span<const BlockPart> parts, size_t begin, size_t end,
                       int tasks);
    // Closes the open block where it is: the next part starts a block of its own (the
    // walker's next path index must then be a multiple of kBlockPaths). For a change
    // between quasi-random and independent paths, which must not share a block.
    void CloseOpenBlock();
    // Counts n paths for every patch (shooting), of randomization `replicate` or
    // independent (-1).
    void CountPaths(uint64_t n, int replicate = -1);

    PatchEstimate Estimate(size_t i) const { return Estimate(i, PathMark{}); }

    // The path counts at one moment: sums started then (adaptive elements made at a
    // refinement pass) are estimated over the paths since, Estimate(i, mark).
    struct PathMark {
        uint64_t paths = 0, rqmc_paths = 0;
        std::array<uint64_t, kRqmcReplicates> replicate_paths{};
    };
    PathMark Mark() const { return {paths_, rqmc_paths_, replicate_paths_}; }
    // The estimate of index i whose sums started at `since` (shooting paths only: no
    // per-index counts).
    PatchEstimate Estimate(size_t i, const PathMark& since) const;
    // Whether a block is open (a part was added that did not close it).
    bool has_open_block() const { return !open_patches_.empty(); }
    // Grows the index space to n (new indices have no sums). No block may be open.
    void Grow(size_t n);
    // Adds the closed sums of index `from` to those of `to` (adaptive elements: a child
    // starts from its parent's quadrant). No block may be open.
    void CopySums(size_t from, size_t to);
    // Sums over every path, of the scores and of their squares.
    RgbD sum(size_t i) const;
    RgbD sum_sq(size_t i) const;
    // Quasi-random paths counted so far.
    uint64_t rqmc_paths() const { return rqmc_paths_; }

    // The owner-partitioned reduction (walk.h, PathShare), where each process merges the
    // entries of its own range of indices only. PackRange appends the whole state of
    // indices [begin, end) to `out`; UnpackRange puts such bytes (from another process's
    // accumulator of the same size and kind) in place of this one's state of the range
    // and throws rad::Error (kInternal) when they do not fit it. After unpacking ranges,
    // RebuildOpenList lists the open block's indices again, in index order (the order
    // does not change a sum: each index closes on its own).
    void PackRange(size_t begin, size_t end, std::vector<char>& out) const;
    void UnpackRange(size_t begin, size_t end, std::span<const char> bytes);
    // The bytes PackRange writes per index.
    size_t PackedIndexBytes() const;
    void RebuildOpenList();
    // The open block's sums of the indices in [begin, end), and such sums of other
    // processes' indices set as this one's (without counting their paths again), so that
    // a chunk continuing the block may be played here.
    std::vector<BlockEntry> OpenEntries(size_t begin, size_t end) const;
    void SetOpen(std::span<const BlockEntry> entries);

    // Checkpoints (checkpoint.h): every sum and count, the open block's too, so that a
    // restored accumulator goes on summing exactly as this one would. Restore checks the
    // saved size against this one's (throws kInvalidArgument through the reader).
    void Save(CheckpointWriter& out) const;
    void Restore(CheckpointReader& in);

  private:
    // A patch's two sums side by side: adding a block to them is one or two cache lines.
    struct Sums {
        RgbD sum, sum_sq;
    };
    // AddBlockPart on the indices in [lo, hi) only, `open` listing the open ones among
    // them.
    void AddPartIn(std::span<const BlockEntry> entries, bool closes_block, int replicate,
                   size_t lo, size_t hi, std::vector<uint32_t>& open);
    // A part that leaves its block open: its entries in [lo, hi) become the open sums.
    void AddToOpen(std::span<const BlockEntry> entries, size_t lo, size_t hi,
                   std::vector<uint32_t>& open);
    // Closes the open indices `open` into the closed sums or randomization `replicate`'s.
    void CloseOpen(std::vector<uint32_t>& open, int replicate);
    // Makes room for the quasi-random sums, once a part of randomization `replicate` >= 0
    // comes.
    void ReserveReplicates(int replicate);
    PatchEstimate PooledEstimate(size_t i, const PathMark& since) const;
    void CloseInto(uint32_t patch, const RgbD& sum, const RgbD& sum_sq, int replicate);

    std::vector<Sums> closed_;  // closed blocks of independent paths
    std::vector<Sums> open_;    // the open block
    int open_replicate_ = -1;   // the open block's randomization, or -1
    // Closed blocks of quasi-random paths: per patch the sums of each randomization
    // (patch-major), and the sum of their paths' squared scores.
    std::vector<RgbD> replicate_sum_;
    std::vector<RgbD> rqmc_sum_sq_;
    std::array<uint64_t, kRqmcReplicates> replicate_paths_{};
    uint64_t rqmc_paths_ = 0;
    std::vector<char> open_mark_;
    std::vector<uint32_t> open_patches_;
    // AddBlockParts' scratch with several tasks, kept for its capacity: per scanner s
    // (a run of consecutive parts) and task u, split_[s * n + u] holds the run's entries
    // of u's indices in the parts' order, and after each part of the run where they end.
    struct Split {
        std::vector<BlockEntry> entries;
        std::vector<size_t> ends;
    };
    std::vector<Split> split_;
    std::vector<uint64_t> count_;
    uint64_t paths_ = 0;
};

}  // namespace rad
