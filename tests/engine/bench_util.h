// File: tests/engine/bench_util.h
// What the merging and packing benchmarks (merge_bench, pack_bench) share: their made-up
// block entries and their timing of a batch.
#pragma once

#include <algorithm>
#include <chrono>
#include <random>
#include <vector>

#include "engine/accumulator.h"

namespace rad::testing {

// `count` entries at indices drawn uniformly from [0, indices) (at 10^6 patches almost
// every hit is a patch of its own), each with a score s drawn from [0, 1) in every
// channel and s^2 as its sum of squares, from a fixed seed.
inline std::vector<BlockEntry> RandomEntries(size_t count, size_t indices) {
    std::mt19937_64 rng(1);
    std::uniform_int_distribution<uint32_t> index(0, uint32_t(indices - 1));
    std::uniform_real_distribution<double> score(0.0, 1.0);
    std::vector<BlockEntry> entries(count);
    for (BlockEntry& e : entries) {
        const double s = score(rng);
        e = {index(rng), 0, RgbD{s, s, s}, RgbD{s * s, s * s, s * s}};
    }
    return entries;
}

// Nanoseconds per entry of `batch()`, which handles `entries` entries: the median of
// `repeats` calls, after a first one that touches the pages the batch writes.
template <typename Batch>
double MedianNsPerEntry(int repeats, size_t entries, Batch batch) {
    std::vector<double> times;
    for (int k = 0; k < repeats + 1; ++k) {
        const auto t0 = std::chrono::steady_clock::now();
        batch();
        const double s =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        if (k > 0) times.push_back(s);
    }
    std::sort(times.begin(), times.end());
    return times[times.size() / 2] / double(entries) * 1e9;
}

}  // namespace rad::testing
