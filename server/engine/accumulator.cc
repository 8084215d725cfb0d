#include "engine/accumulator.h"

#include <algorithm>

namespace rad {

void Accumulator::AddBlockPart(std::span<const BlockEntry> entries, bool closes_block) {
    if (closes_block) {
        // Entries already hold the open sums of their patches; the open patches they do
        // not mention close with their open sums as they are. In a large scene the
        // patches' sums are far from cache, and with several threads they were last
        // written by another core: fetch well ahead so that the misses overlap.
        constexpr size_t kAhead = 16;
        const bool any_open = !open_patches_.empty();
        for (size_t k = 0; k < entries.size(); ++k) {
            if (k + kAhead < entries.size()) {
                const uint32_t q = entries[k + kAhead].patch;
                const char* c = reinterpret_cast<const char*>(&closed_[q]);
                __builtin_prefetch(c, 1);
                __builtin_prefetch(c + sizeof(Sums) - 1, 1);
                if (any_open) __builtin_prefetch(&open_mark_[q]);
            }
            const BlockEntry& e = entries[k];
            if (e.paths != 0) count_[e.patch] += e.paths;
            Sums& c = closed_[e.patch];
            c.sum += e.sum;
            c.sum_sq += e.sum_sq;
            if (any_open && open_mark_[e.patch]) open_[e.patch] = Sums{};
        }
        for (uint32_t p : open_patches_) {
            Sums& o = open_[p];
            if (!o.sum.IsZero() || !o.sum_sq.IsZero()) {
                closed_[p].sum += o.sum;
                closed_[p].sum_sq += o.sum_sq;
            }
            o = Sums{};
            open_mark_[p] = 0;
        }
        open_patches_.clear();
        return;
    }
    for (const BlockEntry& e : entries) {
        if (e.paths != 0) count_[e.patch] += e.paths;
        open_[e.patch] = Sums{e.sum, e.sum_sq};
        if (!open_mark_[e.patch]) {
            open_mark_[e.patch] = 1;
            open_patches_.push_back(e.patch);
        }
    }
}

PatchEstimate Accumulator::Estimate(size_t i) const {
    PatchEstimate e;
    e.paths = paths(i);
    if (e.paths == 0) return e;
    const double n = double(e.paths);
    const RgbD s = sum(i), s2 = sum_sq(i);
    for (int c = 0; c < 3; ++c) {
        double mean = s[c] / n;
        e.mean[c] = mean;
        // Unbiased sample variance of one path's score, divided by n for the mean.
        if (e.paths > 1) {
            double ss = std::max(0.0, s2[c] - s[c] * mean);
            e.variance[c] = ss / (n - 1) / n;
        }
    }
    return e;
}

}  // namespace rad
