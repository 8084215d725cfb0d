// File: bench.h
// Throughput of the walks against the ray caster they stand on. Raw: pre-generated rays
// (uniform points on patches chosen by area, cosine directions) cast with nothing else
// done. Walk: shooting walks with alpha = R, every ray counted. Both run for 1 and 2
// threads (or the given counts) in the same process, alternating, and the best of several
// repetitions is kept, so that the ratios compare like with like on a noisy machine.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/ray_caster.h"
#include "engine/scene.h"

namespace rad {

struct BenchOptions {
    std::vector<int> threads = {1, 2};
    uint64_t rays = 1u << 21;  // rays per measurement (raw), about the same for walks
    int repetitions = 3;
    uint64_t seed = 1;
};

struct BenchRow {
    int threads = 0;
    double raw_rays_per_second = 0;
    double walk_rays_per_second = 0;  // pseudo-random paths (Sampler::kRandom)
    double rqmc_rays_per_second = 0;  // quasi-random paths (Sampler::kRqmc)
    int walk_lanes = 0;  // paths each thread kept in flight (Walker::lanes)
};

std::vector<BenchRow> RunBenchmark(const Scene& scene, const RayCaster& caster,
                                   const BenchOptions& options);

}  // namespace rad
