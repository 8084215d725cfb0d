#include "engine/accumulator.h"

#include <algorithm>

namespace rad {

void Accumulator::Merge(const Accumulator& other) {
    for (size_t i = 0; i < sum_.size(); ++i) {
        sum_[i] += other.sum_[i];
        sum_sq_[i] += other.sum_sq_[i];
    }
    for (size_t i = 0; i < count_.size(); ++i) count_[i] += other.count_[i];
    paths_ += other.paths_;
}

PatchEstimate Accumulator::Estimate(size_t i) const {
    PatchEstimate e;
    e.paths = paths(i);
    if (e.paths == 0) return e;
    const double n = double(e.paths);
    for (int c = 0; c < 3; ++c) {
        double mean = sum_[i][c] / n;
        e.mean[c] = mean;
        // Unbiased sample variance of one path's score, divided by n for the mean.
        if (e.paths > 1) {
            double ss = std::max(0.0, sum_sq_[i][c] - sum_[i][c] * mean);
            e.variance[c] = ss / (n - 1) / n;
        }
    }
    return e;
}

}  // namespace rad
