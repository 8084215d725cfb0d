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
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "engine/vec.h"

namespace rad {

// Large enough that a block's paths share many of their patches, which keeps the entries
// merged per path few; small enough that a batch of a few thousand paths still spreads
// over the threads (a block is played by one thread).
inline constexpr uint64_t kBlockPaths = 1024;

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
    // end.
    void AddBlockPart(std::span<const BlockEntry> entries, bool closes_block);
    // Counts n paths for every patch (shooting).
    void CountPaths(uint64_t n) { paths_ += n; }

    PatchEstimate Estimate(size_t i) const;
    RgbD sum(size_t i) const { return closed_[i].sum + open_[i].sum; }
    RgbD sum_sq(size_t i) const { return closed_[i].sum_sq + open_[i].sum_sq; }

  private:
    // A patch's two sums side by side: adding a block to them is one or two cache lines.
    struct Sums {
        RgbD sum, sum_sq;
    };
    std::vector<Sums> closed_;  // closed blocks
    std::vector<Sums> open_;    // the open block
    std::vector<char> open_mark_;
    std::vector<uint32_t> open_patches_;
    std::vector<uint64_t> count_;
    uint64_t paths_ = 0;
};

}  // namespace rad
