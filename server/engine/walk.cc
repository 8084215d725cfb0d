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

// What one chunk of paths produced: per patch touched, the chunk's sums in path order
// (starting from the accumulator's open sums when the chunk continues an open block).
struct ChunkResult {
    std::vector<BlockEntry> entries;
    bool closes_block = false;
    WalkStats stats;
};

// The chunk's entry index per patch, per thread; marks tell which slots belong to the
// current chunk, so nothing needs clearing between chunks.
class ChunkSlots {
public:
    void Begin(size_t num_patches) {
        if (mark_.size() != num_patches) {
            mark_.assign(num_patches, 0);
            slot_.assign(num_patches, 0);
            serial_ = 0;
        }
        if (++serial_ == 0) {
            std::fill(mark_.begin(), mark_.end(), 0);
            serial_ = 1;
        }
    }
    // The chunk's entry for `patch`, created on first use from `init` (the open sums).
    BlockEntry& Entry(uint32_t patch, ChunkResult* out, const Accumulator* init) {
        if (mark_[patch] != serial_) {
            mark_[patch] = serial_;
            slot_[patch] = uint32_t(out->entries.size());
            out->entries.push_back({patch, 0, init ? init->open_sum(patch) : RgbD(),
                                    init ? init->open_sum_sq(patch) : RgbD()});
        }
        return out->entries[slot_[patch]];
    }
    size_t Bytes() const { return (mark_.capacity() + slot_.capacity()) * sizeof(uint32_t); }

private:
    std::vector<uint32_t> mark_, slot_;
    uint32_t serial_ = 0;
};

// A path's per-patch scores, so that its visits to one patch add up to one score. Paths
// are short (a few rays), so a list searched linearly is fastest and touches no per-patch
// memory; a path that scores on many patches switches to a dense index, allocated per
// thread the first time it is needed.
class PathScores {
public:
    void Begin() {
        list_.clear();
        dense_ = false;
    }
    void Add(uint32_t patch, const RgbD& s) {
        if (!dense_) {
            for (PathScore& e : list_) {
                if (e.patch == patch) {
                    e.score += s;
                    return;
                }
            }
            list_.push_back({patch, s});
            if (list_.size() > kListLimit) GoDense();
            return;
        }
        if (mark_[patch] == serial_) {
            list_[slot_[patch]].score += s;
        } else {
            mark_[patch] = serial_;
            slot_[patch] = uint32_t(list_.size());
            list_.push_back({patch, s});
        }
    }
    // Adds the finished path's per-patch totals to the chunk's sums, in path order.
    void End(ChunkSlots& slots, ChunkResult* out, const Accumulator* init) const {
        for (const PathScore& e : list_) {
            BlockEntry& b = slots.Entry(e.patch, out, init);
            b.sum += e.score;
            b.sum_sq += e.score * e.score;
        }
    }
    void Resize(size_t num_patches) { num_patches_ = num_patches; }
    size_t Bytes() const { return (mark_.capacity() + slot_.capacity()) * sizeof(uint32_t); }

private:
    static constexpr size_t kListLimit = 24;
    void GoDense() {
        if (mark_.empty()) {
            mark_.assign(num_patches_, 0);
            slot_.assign(num_patches_, 0);
        }
        if (++serial_ == 0) {  // wrapped: forget all marks
            std::fill(mark_.begin(), mark_.end(), 0);
            serial_ = 1;
        }
        for (uint32_t k = 0; k < list_.size(); ++k) {
            mark_[list_[k].patch] = serial_;
            slot_[list_[k].patch] = k;
        }
        dense_ = true;
    }
    std::vector<PathScore> list_;
    bool dense_ = false;
    size_t num_patches_ = 0;
    std::vector<uint32_t> mark_, slot_;
    uint32_t serial_ = 0;
};

// What the walk reads at every hit of a triangle: its patch's data, copied into one
// 32-byte record per triangle. Indexed by the hit triangle itself, it is fetched at the same
// time as the triangles the next ray leaves from, rather than after a patch lookup.
struct alignas(32) WalkTriangle {
    float alpha;          // survival probability of the patch
    Rgb weight_factor;    // R / alpha
    Rgb score_factor;     // shooting: R / A (score = w R / A); gathering: E (score = w E)
    uint32_t first_triangle;  // of the patch
};
static_assert(sizeof(WalkTriangle) == 32);

}  // namespace

struct Walker::Impl {
    // Shooting: sources by power, as a CDF over the emitters, and each one's start weight.
    std::vector<double> source_cdf;
    std::vector<RgbD> source_weight;  // Phi_s / p_s per channel
    HugeVector<WalkTriangle> records;  // per triangle
    tbb::enumerable_thread_specific<PathScores> scores;
    tbb::enumerable_thread_specific<ChunkSlots> slots;
};

Walker::Walker(const Scene& scene, const RayCaster& caster, const WalkOptions& options)
    : scene_(scene), caster_(caster), options_(options), impl_(std::make_unique<Impl>()) {
    const size_t n = scene.num_patches();
    const auto& triangle_patch = scene.triangle_patches();
    impl_->records.resize(triangle_patch.size());
    for (size_t t = 0; t < triangle_patch.size(); ++t) {
        const uint32_t i = triangle_patch[t];
        WalkTriangle& rec = impl_->records[t];
        const Rgb r = scene.reflectance(i);
        const float a = scene.area(i);
        rec.score_factor = options.estimator == Estimator::kShooting
                               ? Rgb(r[0] / a, r[1] / a, r[2] / a)
                               : scene.emission(i);
        rec.first_triangle = scene.patch(i).first_triangle;
        rec.alpha = 0;
    }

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
    } else {
        // Area starts: a patch of mean area gets 4 starts per sweep, others in proportion
        // to area, rounded, and at least 1 (so every patch gets an estimate).
        std::vector<char> starts(n, options.start_patches.empty() ? 1 : 0);
        for (uint32_t i : options.start_patches) {
            if (i >= n) throw Error(ErrorCode::kInvalidArgument, "start patch out of range");
            starts[i] = 1;
        }
        sweep_offsets_.resize(n + 1, 0);
        const double unit = scene.total_area() / (4.0 * n);
        for (size_t i = 0; i < n; ++i) {
            uint64_t c = starts[i];
            if (c && options.starts == Starts::kArea) {
                c = std::max<uint64_t>(1, uint64_t(std::llround(scene.area(i) / unit)));
            }
            sweep_offsets_[i + 1] = sweep_offsets_[i] + c;
        }
    }
}

Walker::~Walker() = default;

void Walker::SetPolicy(const SurvivalPolicy& policy) {
    if (policy.alpha.size() != scene_.num_patches()) {
        throw Error(ErrorCode::kInternal, "walker: the policy does not fit the scene");
    }
    const auto& triangle_patch = scene_.triangle_patches();
    for (size_t t = 0; t < triangle_patch.size(); ++t) {
        impl_->records[t].alpha = policy.alpha[triangle_patch[t]];
        impl_->records[t].weight_factor = policy.weight_factor[triangle_patch[t]];
    }
    max_length_ = policy.max_length;
}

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
    for (const PathScores& s : impl_->scores) b += s.Bytes();
    for (const ChunkSlots& s : impl_->slots) b += s.Bytes();
    return b;
}

namespace {

// One path's walk through the scene from `origin` on triangle `tri` with weight `w`.
// `score(patch, w, factor)` is called at each hit with the weight on arrival (before the
// survival test). Returns when the path ends.
template <Transition kTransition, typename ScoreFn>
inline void Walk(const Scene& scene, const RayCaster& caster, const WalkTriangle* records,
                 const uint32_t* triangle_patch, uint32_t max_length, Pcg32& rng,
                 const Triangle* tri, Vec3 origin, RgbD w, WalkStats& stats, ScoreFn&& score) {
    const Triangle* triangles = scene.triangles().data();
    const float offset = scene.ray_offset();
    for (uint32_t length = 1;; ++length) {
        Ray ray{origin + tri->normal * offset, CosineDirection(*tri, rng)};
        Hit hit = caster.Intersect(ray);
        ++stats.rays;
        if (hit.miss()) {
            ++stats.escaped;
            stats.escaped_power += w;
            return;
        }
        if (Dot(ray.direction, hit.ng) >= 0) {
            ++stats.back_faces;
            return;
        }
        // The next bounce leaves from this patch's triangles, which are stored next to
        // the hit one: start fetching them now, so that the miss overlaps the one on the
        // patch record below instead of following it.
        __builtin_prefetch(triangles + hit.triangle);
        if constexpr (kTransition == Transition::kDiscrete) {
            __builtin_prefetch(triangles + (hit.triangle > 0 ? hit.triangle - 1 : 0));
        }
        const uint32_t j = triangle_patch[hit.triangle];
        const WalkTriangle& p = records[hit.triangle];
        score(j, w, p.score_factor);
        if (max_length != 0 && length >= max_length) {
            ++stats.truncated;
            return;
        }
        // Survival test at j; on survival the weight is corrected by R_j / alpha_j.
        if (rng.Uniform() >= p.alpha) return;
        w *= RgbD(p.weight_factor);
        if constexpr (kTransition == Transition::kContinuous) {
            origin = ray.origin + ray.direction * hit.t;
            tri = &triangles[hit.triangle];
        } else {
            tri = &PickTriangle(triangles + p.first_triangle, rng.Uniform());
            float a = rng.Uniform(), b = rng.Uniform();
            origin = UniformPointOnTriangle(*tri, a, b);
        }
    }
}

}  // namespace

uint64_t Walker::Run(uint64_t first, uint64_t count, Accumulator* acc, WalkStats* stats,
                     std::stop_token stop, const std::function<void(uint64_t)>& on_chunk) {
    if (acc->size() != scene_.num_patches()) {
        throw Error(ErrorCode::kInternal, "walker: the accumulator does not fit the scene");
    }
    const uint64_t end = first + count;
    uint64_t next = first;
    uint64_t done = 0;
    const bool shooting = options_.estimator == Estimator::kShooting;
    const bool continuous = options_.transition == Transition::kContinuous;
    const Scene& scene = scene_;
    const RayCaster& caster = caster_;
    Impl& impl = *impl_;
    const WalkTriangle* records = impl.records.data();
    const uint32_t* triangle_patch = scene.triangle_patches().data();
    const uint32_t max_length = max_length_;
    const Triangle* triangles = scene.triangles().data();

    auto walk = [&](Pcg32& rng, const Triangle* tri, const RgbD& w, WalkStats& st,
                    auto&& score) {
        float a = rng.Uniform(), b = rng.Uniform();
        Vec3 origin = UniformPointOnTriangle(*tri, a, b);
        if (continuous) {
            Walk<Transition::kContinuous>(scene, caster, records, triangle_patch, max_length,
                                          rng, tri, origin, w, st, score);
        } else {
            Walk<Transition::kDiscrete>(scene, caster, records, triangle_patch, max_length,
                                        rng, tri, origin, w, st, score);
        }
    };

    auto play_chunk = [&](uint64_t c0, uint64_t c1) {
        FlushDenormals ftz;
        auto result = std::make_unique<ChunkResult>();
        result->closes_block = c1 % kChunkPaths == 0;
        // Only a batch's first chunk can continue a block; the accumulator's open sums are
        // not touched until that chunk is merged, so reading them here is safe.
        const Accumulator* init = c0 % kChunkPaths != 0 ? acc : nullptr;
        PathScores& scores = impl.scores.local();
        scores.Resize(scene.num_patches());
        ChunkSlots& slots = impl.slots.local();
        slots.Begin(scene.num_patches());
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
                const Triangle* tri =
                    &PickTriangle(triangles + scene.patch(s).first_triangle, rng.Uniform());
                scores.Begin();
                walk(rng, tri, impl.source_weight[k], st,
                     [&](uint32_t j, const RgbD& w, const Rgb& r_over_a) {
                         scores.Add(j, w * RgbD(r_over_a));
                     });
                scores.End(slots, result.get(), init);
            } else {
                const uint32_t i = start_patch(path);
                const Rgb r = scene.reflectance(i);
                RgbD x;
                if (!r.IsZero()) {  // otherwise b_i = 0 exactly: nothing to trace
                    const Triangle* tri =
                        &PickTriangle(triangles + scene.patch(i).first_triangle, rng.Uniform());
                    walk(rng, tri, RgbD(r), st,
                         [&](uint32_t, const RgbD& w, const Rgb& e) { x += w * RgbD(e); });
                }
                // Every gathering path counts for its start patch, zero score or not.
                BlockEntry& e = slots.Entry(i, result.get(), init);
                ++e.paths;
                e.sum += x;
                e.sum_sq += x * x;
            }
        }
        return result;
    };

    auto merge_chunk = [&](std::unique_ptr<ChunkResult> r) {
        acc->AddBlockPart(r->entries, r->closes_block);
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
                // A chunk never crosses a block boundary.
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
