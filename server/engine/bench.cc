#include "engine/bench.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <utility>

#include "engine/rng.h"
#include "engine/sampling.h"
#include "engine/solver.h"

namespace rad {
namespace {

double Seconds(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::vector<Ray> MakeRays(const Scene& scene, uint64_t count, uint64_t seed) {
    std::vector<double> cdf;
    double acc = 0;
    for (size_t i = 0; i < scene.num_patches(); ++i) cdf.push_back(acc += scene.area(i));
    for (double& c : cdf) c /= acc;
    cdf.back() = 1.0;
    const CdfTable by_area(std::move(cdf));
    std::vector<Ray> rays(count);
    Pcg32 rng(seed, 7);
    for (Ray& r : rays) {
        const size_t i = by_area.Sample(rng.Uniform());
        const Triangle& t = PickTriangle(scene, scene.patch(i), rng.Uniform());
        float a = rng.Uniform(), b = rng.Uniform();
        r.origin = UniformPointOnTriangle(t, a, b) + t.normal * scene.ray_offset();
        r.direction = CosineDirection(t, rng);
    }
    return rays;
}

}  // namespace

std::vector<BenchRow> RunBenchmark(const Scene& scene, const RayCaster& caster,
                                   const BenchOptions& options) {
    const std::vector<Ray> rays = MakeRays(scene, options.rays, options.seed);
    std::vector<Hit> hits(rays.size());
    std::vector<BenchRow> rows;
    SurvivalPolicy policy = MakeSurvivalPolicy(scene, PolicySpec{}, true);
    for (int threads : options.threads) {
        tbb::task_arena arena(threads);
        BenchRow row;
        row.threads = threads;
        // Paths per walk measurement, sized from a short pilot to cast about as many
        // rays.
        uint64_t walk_paths = 0;
        for (int rep = 0; rep < options.repetitions; ++rep) {
            arena.execute([&] {
                auto t0 = std::chrono::steady_clock::now();
                tbb::parallel_for(tbb::blocked_range<size_t>(0, rays.size(), 4096),
                                  [&](const tbb::blocked_range<size_t>& r) {
                                      caster.IntersectAll(
                                          std::span(rays).subspan(r.begin(), r.size()),
                                          std::span(hits).subspan(r.begin(), r.size()));
                                  });
                row.raw_rays_per_second =
                    std::max(row.raw_rays_per_second, rays.size() / Seconds(t0));

                WalkOptions wo;
                wo.seed = options.seed + rep;
                wo.sampler = Sampler::kRandom;
                if (walk_paths == 0) {
                    Solver pilot(scene, caster, wo, policy);
                    pilot.RunBatch(16 * kChunkPaths);
                    double per_path = pilot.stats().mean_path_length();
                    walk_paths = std::max<uint64_t>(
                        kChunkPaths, uint64_t(options.rays / std::max(per_path, 1.0)));
                }
                // The same walk with each sampler, one after the other.
                for (Sampler sampler : {Sampler::kRandom, Sampler::kRqmc}) {
                    wo.sampler = sampler;
                    Solver solver(scene, caster, wo, policy);
                    t0 = std::chrono::steady_clock::now();
                    solver.RunBatch(walk_paths);
                    double& best = sampler == Sampler::kRqmc ? row.rqmc_rays_per_second
                                                             : row.walk_rays_per_second;
                    best = std::max(best, solver.stats().rays / Seconds(t0));
                    row.walk_lanes = solver.walker().lanes();
                }
            });
        }
        rows.push_back(row);
    }
    return rows;
}

}  // namespace rad
