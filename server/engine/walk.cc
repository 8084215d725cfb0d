#include "engine/walk.h"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>
#include <xmmintrin.h>
#include <pmmintrin.h>

#include <algorithm>
#include <cmath>

#include "engine/error.h"
#include "engine/rng.h"
#include "engine/sampling.h"

namespace rad {

void WalkStats::Merge(const WalkStats& o) {
    paths += o.paths;
    rays += o.rays;
    escaped += o.escaped;
    back_faces += o.back_faces;
    truncated += o.truncated;
    escaped_power += o.escaped_power;
}

namespace {

// Flush-to-zero and denormals-are-zero while tracing (Embree's advice for speed), restoring
// the thread's previous mode afterwards so that nothing else on a pool thread changes.
class FlushDenormals {
public:
    FlushDenormals() : saved_(_mm_getcsr()) {
        _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
        _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
    }
    ~FlushDenormals() { _mm_setcsr(saved_); }

private:
    unsigned saved_;
};

// One path's total score for one patch.
struct PathScore {
    uint32_t patch;
    RgbD score;
};

// What one chunk of paths produced: every path's per-patch totals, in path order. The
// merge adds them to the accumulator one path at a time, so the sums are those of a
// single thread playing all paths in index order, however the paths were cut into chunks,
// batches or threads.
struct ChunkResult {
    std::vector<PathScore> scores;
    WalkStats stats;
};

// Dense per-thread scratch, reused across paths: a path's score per patch, so that the
// path's visits to one patch add up to one score. Marks tell which slots belong to the
// current path, so nothing needs clearing between paths.
struct Scratch {
    explicit Scratch(size_t n) : path_score(n), path_mark(n, 0) {}
    std::vector<RgbD> path_score;
    std::vector<uint32_t> path_mark;
    std::vector<uint32_t> path_touched;
    uint32_t path_serial = 0;

    size_t Bytes() const {
        return path_score.size() * sizeof(RgbD) + path_mark.size() * sizeof(uint32_t);
    }
    void BeginPath() {
        path_touched.clear();
        if (++path_serial == 0) {  // wrapped: forget all marks
            std::fill(path_mark.begin(), path_mark.end(), 0);
            path_serial = 1;
        }
    }
    void Score(uint32_t patch, const RgbD& s) {
        if (path_mark[patch] != path_serial) {
            path_mark[patch] = path_serial;
            path_score[patch] = s;
            path_touched.push_back(patch);
        } else {
            path_score[patch] += s;
        }
    }
    // Appends the finished path's per-patch totals to the chunk's list.
    void EndPath(ChunkResult* out) const {
        for (uint32_t patch : path_touched) out->scores.push_back({patch, path_score[patch]});
    }
};

}  // namespace

struct Walker::Impl {
    // Shooting: sources by power, as a CDF over the emitters, and each one's start weight.
    std::vector<double> source_cdf;
    std::vector<RgbD> source_weight;  // Phi_s / p_s per channel
    std::vector<Rgb> reflectance_over_area;  // R_i / A_i
    tbb::enumerable_thread_specific<Scratch> scratch;
    explicit Impl(size_t n) : scratch([n] { return Scratch(n); }) {}
};

Walker::Walker(const Scene& scene, const RayCaster& caster, const WalkOptions& options)
    : scene_(scene), caster_(caster), options_(options),
      impl_(std::make_unique<Impl>(scene.num_patches())) {
    const size_t n = scene.num_patches();
    if (options.estimator == Estimator::kShooting) {
        // p_s = Phi_s / Phi_T with the channels' powers summed: one path carries all three
        // channels, and its start weight Phi_s / p_s makes every channel unbiased.
        double total = 0;
        for (uint32_t s : scene.emitters()) total += scene.power(s).Sum();
        double acc = 0;
        for (uint32_t s : scene.emitters()) {
            double p = scene.power(s).Sum() / total;
            acc += p;
            impl_->source_cdf.push_back(acc);
            impl_->source_weight.push_back(RgbD(scene.power(s)) / p);
        }
        impl_->source_cdf.back() = 1.0;
        impl_->reflectance_over_area.resize(n);
        for (size_t i = 0; i < n; ++i) {
            const Rgb r = scene.reflectance(i);
            const float a = scene.area(i);
            impl_->reflectance_over_area[i] = Rgb(r[0] / a, r[1] / a, r[2] / a);
        }
    } else {
        // Area starts: a patch of mean area gets 4 starts per sweep, others in proportion
        // to area, rounded, and at least 1 (so every patch gets an estimate).
        sweep_offsets_.resize(n + 1, 0);
        const double unit = scene.total_area() / (4.0 * n);
        for (size_t i = 0; i < n; ++i) {
            uint64_t c = 1;
            if (options.starts == Starts::kArea) {
                c = std::max<uint64_t>(1, uint64_t(std::llround(scene.area(i) / unit)));
            }
            sweep_offsets_[i + 1] = sweep_offsets_[i] + c;
        }
    }
}

Walker::~Walker() = default;

uint64_t Walker::starts_per_sweep(size_t patch) const {
    return sweep_offsets_.empty() ? 0 : sweep_offsets_[patch + 1] - sweep_offsets_[patch];
}

uint32_t Walker::start_patch(uint64_t path) const {
    uint64_t o = path % sweep_paths();
    auto it = std::upper_bound(sweep_offsets_.begin(), sweep_offsets_.end(), o);
    return uint32_t(it - sweep_offsets_.begin() - 1);
}

size_t Walker::ScratchBytes() const {
    size_t b = 0;
    for (const Scratch& s : impl_->scratch) b += s.Bytes();
    return b;
}

namespace {

// One path's random choices and its walk through the scene. `Score(patch, w)` is called
// at each hit with the weight on arrival; returns when the path ends.
template <Transition kTransition, typename ScoreFn>
inline void Walk(const Scene& scene, const RayCaster& caster, const SurvivalPolicy& policy,
                 Pcg32& rng, const Triangle* tri, Vec3 origin, RgbD w, WalkStats& stats,
                 ScoreFn&& score) {
    const Triangle* triangles = scene.triangles().data();
    const float offset = scene.ray_offset();
    for (uint32_t length = 1;; ++length) {
        float u1 = rng.Uniform(), u2 = rng.Uniform();
        Ray ray{origin + tri->normal * offset, CosineDirection(*tri, u1, u2)};
        Hit hit = caster.Intersect(ray);
        ++stats.rays;
        if (hit.miss()) {
            ++stats.escaped;
            stats.escaped_power += w;
            return;
        }
        const Triangle& ht = triangles[hit.triangle];
        if (Dot(ray.direction, ht.normal) >= 0) {
            ++stats.back_faces;
            return;
        }
        const uint32_t j = ht.patch;
        score(j, w);
        if (policy.max_length != 0 && length >= policy.max_length) {
            ++stats.truncated;
            return;
        }
        // Survival test at j; on survival the weight is corrected by R_j / alpha_j.
        if (rng.Uniform() >= policy.alpha[j]) return;
        w *= RgbD(policy.weight_factor[j]);
        if constexpr (kTransition == Transition::kContinuous) {
            origin = ray.origin + ray.direction * hit.t;
            tri = &ht;
        } else {
            const Patch& p = scene.patch(j);
            tri = &PickTriangle(scene, p, rng.Uniform());
            float a = rng.Uniform(), b = rng.Uniform();
            origin = UniformPointOnTriangle(*tri, a, b);
        }
    }
}

}  // namespace

uint64_t Walker::Run(const SurvivalPolicy& policy, uint64_t first, uint64_t count,
                     Accumulator* acc, WalkStats* stats, std::stop_token stop,
                     const std::function<void(uint64_t)>& on_chunk) {
    if (policy.alpha.size() != scene_.num_patches() || acc->size() != scene_.num_patches()) {
        throw Error(ErrorCode::kInternal, "walker: policy or accumulator does not fit the scene");
    }
    const uint64_t end = first + count;
    uint64_t next = first;
    uint64_t done = 0;
    const bool shooting = options_.estimator == Estimator::kShooting;
    const bool continuous = options_.transition == Transition::kContinuous;
    const Scene& scene = scene_;
    const RayCaster& caster = caster_;
    Impl& impl = *impl_;

    auto play_chunk = [&](uint64_t c0, uint64_t c1) {
        FlushDenormals ftz;
        auto result = std::make_unique<ChunkResult>();
        Scratch& sc = impl.scratch.local();
        WalkStats& st = result->stats;
        for (uint64_t path = c0; path < c1; ++path) {
            Pcg32 rng = Pcg32::ForPath(options_.seed, path);
            ++st.paths;
            if (shooting) {
                float u = rng.Uniform();
                size_t k = std::upper_bound(impl.source_cdf.begin(), impl.source_cdf.end(),
                                            double(u)) - impl.source_cdf.begin();
                k = std::min(k, impl.source_cdf.size() - 1);
                const uint32_t s = scene.emitters()[k];
                const Triangle* tri = &PickTriangle(scene, scene.patch(s), rng.Uniform());
                float a = rng.Uniform(), b = rng.Uniform();
                Vec3 origin = UniformPointOnTriangle(*tri, a, b);
                sc.BeginPath();
                auto score = [&](uint32_t j, const RgbD& w) {
                    sc.Score(j, w * RgbD(impl.reflectance_over_area[j]));
                };
                if (continuous) {
                    Walk<Transition::kContinuous>(scene, caster, policy, rng, tri, origin,
                                                  impl.source_weight[k], st, score);
                } else {
                    Walk<Transition::kDiscrete>(scene, caster, policy, rng, tri, origin,
                                                impl.source_weight[k], st, score);
                }
                sc.EndPath(result.get());
            } else {
                const uint32_t i = start_patch(path);
                const Rgb r = scene.reflectance(i);
                RgbD x;
                if (!r.IsZero()) {  // otherwise b_i = 0 exactly: nothing to trace
                    const Triangle* tri = &PickTriangle(scene, scene.patch(i), rng.Uniform());
                    float a = rng.Uniform(), b = rng.Uniform();
                    Vec3 origin = UniformPointOnTriangle(*tri, a, b);
                    auto score = [&](uint32_t j, const RgbD& w) {
                        x += w * RgbD(scene.emission(j));
                    };
                    if (continuous) {
                        Walk<Transition::kContinuous>(scene, caster, policy, rng, tri, origin,
                                                      RgbD(r), st, score);
                    } else {
                        Walk<Transition::kDiscrete>(scene, caster, policy, rng, tri, origin,
                                                    RgbD(r), st, score);
                    }
                }
                // Every gathering path counts for its start patch, zero score or not.
                result->scores.push_back({i, x});
            }
        }
        return result;
    };

    auto merge_chunk = [&](std::unique_ptr<ChunkResult> r) {
        for (const PathScore& e : r->scores) {
            acc->Add(e.patch, e.score);
            if (!shooting) acc->CountPath(e.patch, 1);
        }
        if (shooting) acc->CountPaths(r->stats.paths);
        stats->Merge(r->stats);
        done += r->stats.paths;
        if (on_chunk) on_chunk(done);
    };

    struct Range {
        uint64_t begin = 0, end = 0;
    };
    const size_t tokens = size_t(4 * tbb::this_task_arena::max_concurrency());
    tbb::parallel_pipeline(
        tokens,
        tbb::make_filter<void, Range>(
            tbb::filter_mode::serial_in_order,
            [&](tbb::flow_control& fc) -> Range {
                if (next >= end || stop.stop_requested()) {
                    fc.stop();
                    return {};
                }
                // Chunk ends fall on multiples of kChunkPaths (any cut would do: the merge
                // is per path); aligned chunks keep paths of one sweep together.
                uint64_t c1 = std::min(end, (next / kChunkPaths + 1) * kChunkPaths);
                Range r{next, c1};
                next = c1;
                return r;
            }) &
            tbb::make_filter<Range, std::unique_ptr<ChunkResult>>(
                tbb::filter_mode::parallel,
                [&](Range r) { return play_chunk(r.begin, r.end); }) &
            tbb::make_filter<std::unique_ptr<ChunkResult>, void>(
                tbb::filter_mode::serial_in_order,
                [&](std::unique_ptr<ChunkResult> r) { merge_chunk(std::move(r)); }));
    return done;
}

}  // namespace rad
