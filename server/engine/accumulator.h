// File: accumulator.h
// Per-patch sample statistics of the walks. For every patch and channel the accumulator
// holds, in double, the sum of each path's total score for that patch and the sum of its
// square (a path that hits a patch twice contributes one summed score), and the number of
// paths that could score there: a shooting path counts for every patch, a gathering path only
// for the patch it started from. Mean and variance of the mean are then exact sample
// statistics, with no assumption about the scores' distribution.
//
// Samples of different survival policies, or of both estimators, may be pooled in one
// accumulator: each path's score is unbiased for the same b_i, so the pooled mean is
// unbiased, and the pooled sample variance over n paths estimates sum_e n_e Var_e / n, the
// variance of one pooled path, so that dividing by n gives the variance of the mean.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/vec.h"

namespace rad {

struct PatchEstimate {
    RgbD mean;          // mean score over paths: the estimate of the reflected radiosity b
    RgbD variance;      // estimated variance of that mean (sample variance / paths)
    uint64_t paths = 0; // paths the mean is over
};

class Accumulator {
public:
    explicit Accumulator(size_t num_patches)
        : sum_(num_patches), sum_sq_(num_patches), count_(num_patches) {}

    size_t size() const { return sum_.size(); }
    // Paths that counted for every patch (shooting).
    uint64_t shared_paths() const { return paths_; }
    // Paths the estimate of patch i is over.
    uint64_t paths(size_t i) const { return paths_ + count_[i]; }

    void Add(size_t i, const RgbD& score) {
        sum_[i] += score;
        sum_sq_[i] += score * score;
    }
    void AddSums(size_t i, const RgbD& sum, const RgbD& sum_sq) {
        sum_[i] += sum;
        sum_sq_[i] += sum_sq;
    }
    // Counts n paths for patch i alone (gathering).
    void CountPath(size_t i, uint64_t n) { count_[i] += n; }
    // Counts n paths for every patch (shooting).
    void CountPaths(uint64_t n) { paths_ += n; }
    // Adds another accumulator's samples (same scene, same kind).
    void Merge(const Accumulator& other);

    PatchEstimate Estimate(size_t i) const;
    const RgbD& sum(size_t i) const { return sum_[i]; }
    const RgbD& sum_sq(size_t i) const { return sum_sq_[i]; }

private:
    std::vector<RgbD> sum_, sum_sq_;
    std::vector<uint64_t> count_;
    uint64_t paths_ = 0;
};

}  // namespace rad
