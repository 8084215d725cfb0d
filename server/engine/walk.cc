#include "engine/walk.h"

#include <pmmintrin.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_pipeline.h>
#include <tbb/task_arena.h>
#include <xmmintrin.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <mutex>
#include <span>

#include "engine/elements.h"
#include "engine/error.h"
#include "engine/rng.h"
#include "engine/sampling.h"
#include "engine/sobol.h"

namespace rad {

void WalkStats::Merge(const WalkStats& o) {
    paths += o.paths;
    rays += o.rays;
    shadow_rays += o.shadow_rays;
    escaped += o.escaped;
    back_faces += o.back_faces;
    truncated += o.truncated;
    escaped_power += o.escaped_power;
}

namespace {

// Flush-to-zero and denormals-are-zero while tracing (Embree's advice for speed),
// restoring the thread's previous mode afterwards so that nothing else on a pool thread
// changes.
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
// Results of chunks played at the same time on different threads never share a cache
// line.
struct alignas(64) ChunkResult {
    std::vector<BlockEntry> entries;
    bool closes_block = false;
    bool cut = false;  // a stop ended it early: it played a prefix of its range
    int replicate = -1;  // quasi-random paths: their randomization
    uint64_t chunk = 0;  // its index in the run
    WalkStats stats;
};

// A map from patch to a small index, for one thread: an array over the patches whose
// entries are stamped with the serial number of the Reset() that made them, so that
// forgetting every patch costs nothing. Stamp and index share 8 bytes: a lookup, and the
// Set() after it, is at most one cache miss.
class PatchIndex {
  public:
    static constexpr uint32_t kNone = ~0u;

    // Forgets every patch (and sizes the array on first use).
    void Reset(size_t num_patches) {
        if (slots_.size() != num_patches) {
            slots_.assign(num_patches, Slot{});
            serial_ = 0;
        }
        if (++serial_ == 0) {  // wrapped: clear the stamps for real
            std::fill(slots_.begin(), slots_.end(), Slot{});
            serial_ = 1;
        }
    }
    uint32_t Get(uint32_t patch) const {
        const Slot& s = slots_[patch];
        return s.serial == serial_ ? s.index : kNone;
    }
    void Set(uint32_t patch, uint32_t index) { slots_[patch] = Slot{serial_, index}; }
    void Prefetch(uint32_t patch) const { __builtin_prefetch(&slots_[patch], 1); }

  private:
    struct Slot {
        uint32_t serial = 0, index = 0;
    };
    std::vector<Slot> slots_;
    uint32_t serial_ = 0;
};

// The chunk's entries, one per patch touched, found through a PatchIndex.
class ChunkSlots {
  public:
    void Begin(size_t num_patches) { index_.Reset(num_patches); }
    // Adds one path's score for `patch` (and `paths` gathering paths) to the chunk's
    // entry for it. A new entry, which starts from `init`'s open sums, is written once
    // with the score already added: in a large scene nearly every entry is new.
    [[gnu::always_inline]] void Add(uint32_t patch, uint32_t paths, const RgbD& score,
                                    ChunkResult* out, const Accumulator* init) {
        const uint32_t k = index_.Get(patch);
        if (k != PatchIndex::kNone) {
            BlockEntry& b = out->entries[k];
            b.paths += paths;
            b.sum += score;
            b.sum_sq += score * score;
            return;
        }
        index_.Set(patch, uint32_t(out->entries.size()));
        RgbD sum, sum_sq;
        if (init) {
            sum = init->open_sum(patch);
            sum_sq = init->open_sum_sq(patch);
        }
        sum += score;
        sum_sq += score * score;
        out->entries.push_back({patch, paths, sum, sum_sq});
    }
    void Prefetch(uint32_t patch) const { index_.Prefetch(patch); }

  private:
    PatchIndex index_;
};

// A path's per-patch scores, so that its visits to one patch add up to one score. Paths
// are short (a few rays), so a list searched linearly is fastest and touches no per-patch
// memory; a path that scores on many patches switches to a PatchIndex, allocated per
// thread the first time it is needed. The list keeps its own length so that appending is
// a store, not a call.
class PathScores {
  public:
    void Begin() {
        size_ = 0;
        dense_ = false;
    }
    [[gnu::always_inline]] void Add(uint32_t patch, const RgbD& s) {
        if (!dense_) {
            for (size_t k = 0; k < size_; ++k) {
                if (list_[k].patch == patch) {
                    list_[k].score += s;
                    return;
                }
            }
            Append(patch, s);
            if (size_ > kListLimit) GoDense();
            return;
        }
        const uint32_t k = index_.Get(patch);
        if (k != PatchIndex::kNone) {
            list_[k].score += s;
        } else {
            index_.Set(patch, uint32_t(size_));
            Append(patch, s);
        }
    }
    // The path's per-patch totals, in the order the patches were first hit.
    std::span<const PathScore> list() const { return {list_.data(), size_}; }
    void Resize(size_t num_patches) { num_patches_ = num_patches; }

  private:
    static constexpr size_t kListLimit = 24;
    [[gnu::always_inline]] void Append(uint32_t patch, const RgbD& s) {
        if (size_ == list_.size()) [[unlikely]]
            Grow();
        list_[size_++] = PathScore{patch, s};
    }
    [[gnu::noinline]] void Grow() {
        list_.resize(std::max<size_t>(2 * size_, 2 * kListLimit));
    }
    void GoDense() {
        index_.Reset(num_patches_);
        for (size_t k = 0; k < size_; ++k) index_.Set(list_[k].patch, uint32_t(k));
        dense_ = true;
    }
    std::vector<PathScore> list_;
    size_t size_ = 0;
    bool dense_ = false;
    size_t num_patches_ = 0;
    PatchIndex index_;
};

// What the walk reads at every hit of a triangle: its patch's data, copied into one
// 32-byte record per triangle. Indexed by the hit triangle itself, it is fetched at the
// same time as the triangles the next ray leaves from, rather than after a patch lookup.
struct alignas(32) WalkTriangle {
    float alpha;        // survival probability of the patch
    Rgb weight_factor;  // R / alpha
    Rgb score_factor;   // shooting: R / A (score = w R / A); gathering: E (score = w E)
    uint32_t first_triangle;  // of the patch
};
static_assert(sizeof(WalkTriangle) == 32);

// Paths a thread keeps in flight in a large scene. After a ray is cast, the path needs
// the hit triangle's record and the triangles its next ray leaves from, which are then
// not in cache. Their fetch is started at once, and the thread casts the other paths'
// rays before it comes back, so that the misses overlap ray casting instead of stalling
// the thread. A scene whose data fits in cache is played one path at a time, which costs
// less.
inline constexpr size_t kLaneFootprint = size_t(4) << 20;  // bytes

// How one path of a chunk ended, kept until the chunk's paths are summed in index order.
struct PathOutcome {
    uint32_t first_score = 0,
             num_scores = 0;  // shooting: its span of ChunkScratch::scores
    bool escaped = false;
    RgbD escaped_weight;
    RgbD total;          // gathering: the path's score for its start patch
    uint32_t start = 0;  // gathering: the start patch
};

// One thread's working memory for chunks, kept between chunks and runs.
struct ChunkScratch {
    std::array<PathScores, kMaxLanes> lane_scores;
    std::vector<PathScore> scores;  // finished shooting paths' totals, path after path
    std::vector<PathOutcome> outcomes;  // per path of the chunk
    ChunkSlots slots;
};

}  // namespace

struct Walker::Impl {
    // Shooting, and gathering's light sampling: sources by power, as a CDF over the
    // emitters, and each one's start weight.
    CdfTable sources;
    std::vector<RgbD> source_weight;        // Phi_s / p_s per channel
    std::vector<uint32_t> source_triangle;  // each source's first triangle
    // Light sampling: per patch, the density p_s / A_s of a light sample's point on it
    // (0 for a patch that does not emit).
    std::vector<float> light_density;
    HugeVector<WalkTriangle> records;  // per triangle
    tbb::enumerable_thread_specific<ChunkScratch> scratch;
    // Chunk results already merged, kept for reuse so that their entry arrays need not
    // grow again for every chunk. Taken and returned once per chunk.
    std::mutex spare_mutex;
    std::vector<std::unique_ptr<ChunkResult>> spare;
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
    // Several paths in flight pay off once what the walk reads at random (the triangles,
    // their records and the ray caster's hierarchy) outgrows the caches: by
    // measurement, from about 10,000 patches of the Cornell box on; below, one at a time
    // is up to 5% faster.
    const size_t footprint =
        triangle_patch.size() *
            (sizeof(Triangle) + sizeof(WalkTriangle) + sizeof(uint32_t)) +
        caster.MemoryBytes();
    if (options.lanes == 0) {
        lanes_ = footprint > kLaneFootprint ? kMaxLanes : 1;
    } else if (options.lanes == 1 || options.lanes == kMaxLanes) {
        lanes_ = options.lanes;
    } else {
        throw Error(ErrorCode::kInvalidArgument,
                    "paths in flight per thread must be 1 or " +
                        std::to_string(kMaxLanes) + ", not " +
                        std::to_string(options.lanes));
    }

    quasi_random_ = Resolved(options) == Sampler::kRqmc;
    if (quasi_random_ && options.estimator != Estimator::kShooting) {
        throw Error(ErrorCode::kInvalidArgument,
                    "the rqmc sampler is for shooting only: a gathering path's sequence "
                    "would have to be its start patch's own; use --sampler random");
    }
    if (options.light_sampling && options.estimator == Estimator::kShooting) {
        throw Error(ErrorCode::kInvalidArgument,
                    "light sampling is a variant of gathering: it cannot be used with "
                    "shooting (choose the gathering estimator, or drop light sampling)");
    }
    if (options.estimator == Estimator::kShooting ||
        (options.light_sampling && !scene.emitters().empty())) {
        // p_s = Phi_s / Phi_T with the channels' powers summed: one path carries all
        // three channels, and its start weight Phi_s / p_s makes every channel unbiased.
        double total = 0;
        for (uint32_t s : scene.emitters()) total += scene.power(s).Sum();
        std::vector<double> cdf;
        double acc = 0;
        for (uint32_t s : scene.emitters()) {
            double p = scene.power(s).Sum() / total;
            acc += p;
            cdf.push_back(acc);
            impl_->source_weight.push_back(RgbD(scene.power(s)) / p);
            impl_->source_triangle.push_back(scene.patch(s).first_triangle);
        }
        cdf.back() = 1.0;
        impl_->sources = CdfTable(std::move(cdf));
        if (options.light_sampling) {
            impl_->light_density.assign(n, 0.0f);
            for (uint32_t s : scene.emitters()) {
                impl_->light_density[s] =
                    float(scene.power(s).Sum() / total / scene.area(s));
            }
        }
    }
    if (options.estimator == Estimator::kGathering) {
        // Area starts: a patch of mean area gets 4 starts per sweep, others in proportion
        // to area, rounded, and at least 1 (so every patch gets an estimate).
        std::vector<char> starts(n, options.start_patches.empty() ? 1 : 0);
        for (uint32_t i : options.start_patches) {
            if (i >= n)
                throw Error(ErrorCode::kInvalidArgument, "start patch out of range");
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

void Walker::SetElements(const ElementMesh* elements) {
    if (elements && (options_.estimator != Estimator::kShooting ||
                     options_.transition != Transition::kContinuous)) {
        throw Error(ErrorCode::kInvalidArgument,
                    "adaptive elements need shooting with continuous transitions");
    }
    elements_ = elements;
}

uint64_t Walker::starts_per_sweep(size_t patch) const {
    return sweep_offsets_.empty() ? 0 : sweep_offsets_[patch + 1] - sweep_offsets_[patch];
}

uint32_t Walker::start_patch(uint64_t path) const {
    uint64_t o = path % sweep_paths();
    auto it = std::upper_bound(sweep_offsets_.begin(), sweep_offsets_.end(), o);
    return uint32_t(it - sweep_offsets_.begin() - 1);
}

namespace {

// What a chunk's paths read, gathered once per run.
struct WalkContext {
    const Scene& scene;
    const RayCaster& caster;
    const WalkTriangle* records;
    const uint32_t* triangle_patch;
    const Triangle* triangles;
    const CdfTable& sources;
    const std::vector<RgbD>& source_weight;
    const std::vector<uint32_t>& source_triangle;
    const float* light_density;  // light sampling: p_s / A_s per patch
    uint64_t seed;
    uint32_t max_length;
    float offset;
    const SobolMatrix& sobol;
    // Adaptive elements (shooting): hits score to the leaf and quadrant they land in.
    const ElementMesh* elements;
    size_t score_slots;  // patches, or the elements' slots
    PathShare* share;    // a run shared with other processes: polled between paths
};


// One path in flight: the ray it cast last and what that ray hit.
struct Lane {
    Pcg32 rng{0, 0};
    std::array<uint32_t, kSobolDims> point;  // quasi-random, several lanes: its point
    int dim = 0;                             // its next unused dimension
    uint64_t path = 0;                       // quasi-random: the path's index, and
    bool rng_ready = false;                  // whether `rng` is seeded for it yet
    double carry = 0;  // quasi-random: the first ray's number left by the source choice
    Ray ray;
    Hit hit;
    const Triangle* tri = nullptr;    // the triangle the ray left from
    const Triangle* start = nullptr;  // a ray to launch: its patch's first triangle
    RgbD w;                           // the path's weight, carried by the ray
    RgbD total;                       // gathering: the path's score so far
    uint32_t length = 0;              // rays cast
    uint32_t slot = 0;                // path index within the chunk
};

// Plays the paths [c0, c1) of one chunk (the walks of walk.h), kLanes at a time, and adds
// what each path scored to `out` in path order. Each path has its own random stream and
// the interleaving only decides when its steps run, so what a path does, and the sums,
// are those of playing the paths one after another.
template <bool kShooting, Transition kTransition, int kLanes, bool kQmc = false,
          bool kLight = false>
class ChunkPlayer {
    static_assert(kLanes >= 1 && kLanes <= kMaxLanes);
    static_assert(kShooting || !kQmc, "quasi-random paths are for shooting only");
    static_assert(!(kShooting && kLight), "light sampling is for gathering only");

  public:
    ChunkPlayer(const WalkContext& ctx, const Walker& walker, ChunkScratch& scratch,
                ChunkResult* out, const Accumulator* init, const std::stop_token& stop)
        : ctx_(ctx),
          walker_(walker),
          scratch_(scratch),
          out_(out),
          init_(init),
          stop_(stop) {}

    // Returns the end of the paths played: c1, or less if a stop was seen.
    uint64_t Play(uint64_t c0, uint64_t c1) {
        c0_ = c0;
        next_ = c0;
        end_ = c1;
        if constexpr (kQmc) {
            const uint64_t block = c0 / kBlockPaths;
            const uint64_t r = block % kRqmcReplicates;
            // Points are taken in Gray-code order, g(k) = k ^ (k >> 1): the same set for
            // every aligned power-of-two run of k, one XOR apart from one to the next
            // (the shift, XORed into the first, carries over).
            const uint64_t index =
                (block / kRqmcReplicates) * kBlockPaths + c0 % kBlockPaths;
            index_ = uint32_t(index);
            SobolPoint(ctx_.sobol, index_ ^ (index_ >> 1), point_);
            for (int d = 0; d < kSobolDims; ++d) {
                point_[d] ^= DigitalShift(ctx_.seed, r, d, index >> 32);
            }
            out_->replicate = int(r);
        }
        scratch_.slots.Begin(ctx_.score_slots);
        if constexpr (kLanes > 1) {
            scratch_.scores.clear();
            scratch_.outcomes.resize(c1 - c0);
        }
        std::array<Lane, kLanes> lanes;
        std::array<bool, kLanes> live;
        for (int k = 0; k < kLanes; ++k) live[k] = StartNext(lanes[k], k);
        for (bool any = true; any;) {
            any = false;
            for (int k = 0; k < kLanes; ++k) {
                if (!live[k]) continue;
                if (!Step(lanes[k], k)) {
                    Finish(lanes[k], k);
                    live[k] = StartNext(lanes[k], k);
                }
                any |= live[k];
            }
        }
        if constexpr (kLanes > 1) {
            // In path order; in a large scene the patches' slots are fetched a few paths
            // ahead, so that their misses overlap.
            constexpr size_t kAhead = 4;
            const std::span<const PathOutcome> outcomes(scratch_.outcomes.data(),
                                                        end_ - c0);
            const std::span<const PathScore> scores(scratch_.scores);
            for (size_t i = 0; i < outcomes.size(); ++i) {
                if (kShooting && i + kAhead < outcomes.size()) {
                    const PathOutcome& o = outcomes[i + kAhead];
                    for (const PathScore& e :
                         scores.subspan(o.first_score, o.num_scores)) {
                        scratch_.slots.Prefetch(e.patch);
                    }
                }
                const PathOutcome& o = outcomes[i];
                AddPath(o, scores.subspan(o.first_score, o.num_scores));
            }
        }
        out_->stats = stats_;
        return end_;
    }

  private:
    // Starts the chunk's next path that casts a ray in `lane`; false when none is left.
    // With several lanes the start patch's triangles are only fetched here, and the path
    // is launched at the lane's next step.
    bool StartNext(Lane& lane, int k) {
        while (next_ < end_) {
            const uint64_t played = next_ - c0_;
            if (played != 0 && played % kStopPollPaths == 0) {
                if (stop_.stop_requested()) {
                    end_ = next_;  // the chunk is the paths started so far
                    return false;
                }
                if (ctx_.share) ctx_.share->Poll();
            }
            const uint64_t path = next_++;
            if constexpr (kQmc) {
                // Its stream is needed only past kSobolDims numbers: seeded then.
                lane.path = path;
                lane.rng_ready = false;
            } else {
                lane.rng = Pcg32::ForPath(ctx_.seed, path);
            }
            lane.slot = uint32_t(path - c0_);
            lane.length = 0;
            ++stats_.paths;
            Outcome(lane) = PathOutcome{};
            if constexpr (kQmc) {
                if (path != c0_) {
                    const auto& row = ctx_.sobol.rows[__builtin_ctz(++index_)];
                    for (int d = 0; d < kSobolDims; ++d) point_[d] ^= row[d];
                }
                if constexpr (kLanes > 1) lane.point = point_;
                lane.dim = 0;
            }
            if constexpr (kShooting) {
                size_t s;
                if constexpr (kQmc) {
                    s = ctx_.sources.SampleReusing(NextDouble(lane), &lane.carry);
                } else {
                    s = ctx_.sources.Sample(lane.rng.Uniform());
                }
                lane.start = ctx_.triangles + ctx_.source_triangle[s];
                lane.w = ctx_.source_weight[s];
                scratch_.lane_scores[k].Begin();
            } else {
                const uint32_t patch = walker_.start_patch(path);
                Outcome(lane).start = patch;
                const Rgb r = ctx_.scene.reflectance(patch);
                if (r.IsZero()) {
                    // b = 0 exactly: nothing to trace, but the path counts for its patch.
                    if constexpr (kLanes == 1) AddPath(Outcome(lane), {});
                    continue;
                }
                lane.start = ctx_.triangles + ctx_.scene.patch(patch).first_triangle;
                lane.w = RgbD(r);
                lane.total = RgbD();
            }
            if constexpr (kLanes == 1) {
                Launch(lane);
            } else {
                __builtin_prefetch(lane.start);
                __builtin_prefetch(lane.start + 1);
            }
            return true;
        }
        return false;
    }

    // Casts a ray from a uniform point of the patch whose first triangle is lane.start: a
    // new path's first ray, or a discrete walk's next one.
    void Launch(Lane& lane) {
        if constexpr (kLight) {
            // The shadow ray leaves a point of its own, so that the light sample is
            // independent of the ray that follows.
            const Triangle& t = PickTriangle(lane.start, lane.rng.Uniform());
            float a = lane.rng.Uniform(), b = lane.rng.Uniform();
            LightSample(lane, t, UniformPointOnTriangle(t, a, b));
        }
        if constexpr (kQmc) {
            // The first ray's triangle and first coordinate come from what the source
            // choice left of its number; a bounce's from a number of its own.
            float a;
            const double u = lane.length == 0 ? lane.carry : NextDouble(lane);
            lane.tri = &PickTriangleReusing(lane.start, u, &a);
            lane.start = nullptr;
            const float b = Next(lane);
            Cast(lane, UniformPointOnTriangle(*lane.tri, a, b));
        } else {
            lane.tri = &PickTriangle(lane.start, lane.rng.Uniform());
            lane.start = nullptr;
            float a = lane.rng.Uniform(), b = lane.rng.Uniform();
            Cast(lane, UniformPointOnTriangle(*lane.tri, a, b));
        }
    }

    // The lane's next random number: the next dimension of its quasi-random point, or
    // of its pseudo-random stream past them.
    [[gnu::always_inline]] double NextDouble(Lane& lane) {
        if constexpr (kQmc) {
            if (lane.dim < kSobolDims) {
                const int d = lane.dim++;
                return double(Point(lane)[d]) * 0x1p-32;
            }
        }
        return Rng(lane).Uniform();
    }
    // The same as a float in [0, 1) (24 bits: a double near 1 could round up to 1).
    [[gnu::always_inline]] float Next(Lane& lane) {
        if constexpr (kQmc) {
            if (lane.dim < kSobolDims) {
                const int d = lane.dim++;
                return float(Point(lane)[d] >> 8) * 0x1p-24f;
            }
        }
        return Rng(lane).Uniform();
    }
    // The quasi-random point of the lane's path. With one lane that is the player's own,
    // which the lane need not copy.
    [[gnu::always_inline]] const std::array<uint32_t, kSobolDims>& Point(
        const Lane& lane) {
        if constexpr (kLanes == 1) {
            return point_;
        } else {
            return lane.point;
        }
    }
    // The lane's pseudo-random stream, seeded on first use for a quasi-random path.
    [[gnu::always_inline]] Pcg32& Rng(Lane& lane) {
        if constexpr (kQmc) {
            if (!lane.rng_ready) [[unlikely]] {
                lane.rng = Pcg32::ForPath(ctx_.seed, lane.path);
                lane.rng_ready = true;
            }
        }
        return lane.rng;
    }
    // A cosine-distributed direction about lane.tri's normal: from two quasi-random
    // numbers by the concentric map, which keeps their spread; past them, by rejection.
    [[gnu::always_inline]] Vec3 Direction(Lane& lane) {
        if constexpr (kQmc) {
            if (lane.dim + 2 <= kSobolDims) {
                const float u1 = Next(lane), u2 = Next(lane);
                return CosineDirection(*lane.tri, u1, u2);
            }
            lane.dim = kSobolDims;
        }
        return CosineDirection(*lane.tri, Rng(lane));
    }

    // Casts the lane's next ray from `origin` on lane.tri, and starts fetching what the
    // step after it will read.
    void Cast(Lane& lane, const Vec3& origin) {
        lane.ray = Ray{origin + lane.tri->normal * ctx_.offset, Direction(lane)};
        lane.hit = ctx_.caster.Intersect(lane.ray);
        ++lane.length;
        ++stats_.rays;
        if (lane.hit.miss()) return;
        const uint32_t t = lane.hit.triangle;
        // In a large scene (several lanes) these lines are seldom read again before they
        // would leave the caches: fetch them non-temporally, so that they displace less
        // of the BVH, which the other rays need.
        constexpr int kLocality = kLanes > 1 ? 0 : 3;
        __builtin_prefetch(ctx_.records + t, 0, kLocality);
        __builtin_prefetch(ctx_.triangle_patch + t);
        // The next ray leaves from the hit patch's triangles, stored next to the hit one.
        // A discrete walk fetches the hit triangle's aligned pair, which is the whole
        // patch for a quad at an even index (every quad, in a scene of quads).
        if constexpr (kTransition == Transition::kDiscrete) {
            __builtin_prefetch(ctx_.triangles + (t & ~1u), 0, kLocality);
            __builtin_prefetch(ctx_.triangles + (t | 1u), 0, kLocality);
        } else {
            __builtin_prefetch(ctx_.triangles + t, 0, kLocality);
        }
    }

    // Scores the lane's hit, plays the survival test there and, if the path goes on,
    // casts its next ray. False when the path has ended.
    bool Step(Lane& lane, int k) {
        if constexpr (kLanes > 1) {
            if (lane.start != nullptr) {
                Launch(lane);
                return true;
            }
        }
        const Hit& hit = lane.hit;
        if (hit.miss()) {
            ++stats_.escaped;
            PathOutcome& o = Outcome(lane);
            o.escaped = true;
            o.escaped_weight = lane.w;
            return false;
        }
        if (Dot(lane.ray.direction, hit.ng) >= 0) {
            ++stats_.back_faces;
            return false;
        }
        const WalkTriangle& p = ctx_.records[hit.triangle];
        if constexpr (kShooting) {
            const uint32_t patch = ctx_.triangle_patch[hit.triangle];
            if (ctx_.elements != nullptr) {
                // The power the hit leaves, w R, to its leaf and the leaf's quadrant;
                // the elements divide by their areas (elements.h).
                const Vec3 x = lane.ray.origin + lane.ray.direction * hit.t;
                const ElementHit e = ctx_.elements->Locate(patch, x);
                const RgbD power = lane.w * RgbD(ctx_.scene.reflectance(patch));
                scratch_.lane_scores[k].Add(ElementMesh::OwnSlot(e.leaf), power);
                scratch_.lane_scores[k].Add(ElementMesh::QuadrantSlot(e.leaf, e.quadrant),
                                            power);
            } else {
                scratch_.lane_scores[k].Add(patch, lane.w * RgbD(p.score_factor));
            }
        } else if constexpr (kLight) {
            // On an emitter the ray's score shares the emission with the light samples:
            // its balance-heuristic weight (README.md, "Gathering with light sampling").
            if (!p.score_factor.IsZero()) {
                lane.total += lane.w * RgbD(p.score_factor) * BounceWeight(lane);
            }
        } else {
            lane.total += lane.w * RgbD(p.score_factor);
        }
        if (ctx_.max_length != 0 && lane.length >= ctx_.max_length) {
            ++stats_.truncated;
            return false;
        }
        // Survival test; on survival the weight is corrected by R / alpha.
        if (Next(lane) >= p.alpha) return false;
        lane.w *= RgbD(p.weight_factor);
        if constexpr (kTransition == Transition::kContinuous) {
            const Vec3 origin = lane.ray.origin + lane.ray.direction * hit.t;
            lane.tri = &ctx_.triangles[hit.triangle];
            // A continuous walk's vertex is the hit point: its light sample leaves there.
            if constexpr (kLight) LightSample(lane, *lane.tri, origin);
            Cast(lane, origin);
        } else {
            lane.start = ctx_.triangles + p.first_triangle;
            Launch(lane);
        }
        return true;
    }

    // The geometry term G(x, y) = cos_x cos_y / (pi r^2) between a point x of triangle
    // tx and a point y of ty: the density, in area measure, of a cosine ray from x first
    // hitting y when y is visible; 0 when either side faces away.
    static double Geometry(const Triangle& tx, const Vec3& x, const Triangle& ty,
                           const Vec3& y) {
        const Vec3 d = y - x;
        const float r2 = Dot(d, d);
        const float cx = Dot(tx.normal, d), cy = -Dot(ty.normal, d);
        if (!(cx > 0 && cy > 0 && r2 > 0)) return 0;
        return double(cx) * cy / (M_PI * double(r2) * r2);
    }

    // The light sample of the vertex x (on triangle tx) that the lane's next ray leaves
    // from: an emitter s with probability p_s, a uniform point y of it, and the score
    // w E_s G V / (p_s / A_s + G), the balance heuristic's share of the estimate
    // E_s G V / (p_s / A_s) of the emission reaching x (README.md, "Gathering with light
    // sampling").
    void LightSample(Lane& lane, const Triangle& tx, const Vec3& x) {
        if (ctx_.sources.size() == 0) return;  // nothing emits
        const size_t s = ctx_.sources.Sample(lane.rng.Uniform());
        const uint32_t patch = ctx_.scene.emitters()[s];
        const Triangle& ty =
            PickTriangle(ctx_.triangles + ctx_.source_triangle[s], lane.rng.Uniform());
        float a = lane.rng.Uniform(), b = lane.rng.Uniform();
        const Vec3 y = UniformPointOnTriangle(ty, a, b);
        const double g = Geometry(tx, x, ty, y);
        if (g == 0) return;  // emitters are one-sided
        // Visible when the first thing the segment from x (offset as the walk's rays
        // are) meets is s, at y: t = 1 in the units of the unnormalised direction.
        const Vec3 origin = x + tx.normal * ctx_.offset;
        const Hit h = ctx_.caster.Intersect(Ray{origin, y - origin});
        ++stats_.shadow_rays;
        if (h.miss() || ctx_.triangle_patch[h.triangle] != patch || h.t < 0.999f) return;
        const double p_light = ctx_.light_density[patch];
        lane.total += lane.w * RgbD(ctx_.scene.emission(patch)) * (g / (p_light + g));
    }

    // The balance-heuristic weight G / (p_s / A_s + G) of the lane's ray that has just
    // hit an emitter, G taken between the ray's vertex and the hit point.
    double BounceWeight(const Lane& lane) const {
        const Hit& hit = lane.hit;
        const double p_light = ctx_.light_density[ctx_.triangle_patch[hit.triangle]];
        if (p_light == 0) return 1;
        const Vec3 x = lane.ray.origin - lane.tri->normal * ctx_.offset;
        const Vec3 y = lane.ray.origin + lane.ray.direction * hit.t;
        const double g = Geometry(*lane.tri, x, ctx_.triangles[hit.triangle], y);
        return g / (p_light + g);
    }

    // Where the path of `lane` keeps how it ended.
    PathOutcome& Outcome(const Lane& lane) {
        if constexpr (kLanes == 1) {
            return single_;
        } else {
            return scratch_.outcomes[lane.slot];
        }
    }

    // The path of `lane` has ended. With one lane, paths end in index order and are
    // summed at once; otherwise what they scored is kept until the chunk is summed.
    void Finish(const Lane& lane, int k) {
        PathOutcome& o = Outcome(lane);
        if constexpr (!kShooting) o.total = lane.total;
        if constexpr (kLanes == 1) {
            AddPath(o, scratch_.lane_scores[k].list());
        } else if constexpr (kShooting) {
            const std::span<const PathScore> s = scratch_.lane_scores[k].list();
            o.first_score = uint32_t(scratch_.scores.size());
            o.num_scores = uint32_t(s.size());
            scratch_.scores.insert(scratch_.scores.end(), s.begin(), s.end());
        }
    }

    // Adds an ended path's scores to the chunk's sums; paths come in index order.
    void AddPath(const PathOutcome& o, std::span<const PathScore> scores) {
        ChunkSlots& slots = scratch_.slots;
        if (o.escaped) stats_.escaped_power += o.escaped_weight;
        if constexpr (kShooting) {
            for (const PathScore& e : scores) slots.Add(e.patch, 0, e.score, out_, init_);
        } else {
            // Every gathering path counts for its start patch, zero score or not.
            slots.Add(o.start, 1, o.total, out_, init_);
        }
    }

    const WalkContext& ctx_;
    const Walker& walker_;
    ChunkScratch& scratch_;
    ChunkResult* out_;
    const Accumulator* init_;
    // Run's token, by reference: a copy per chunk would bump its shared reference count.
    const std::stop_token& stop_;
    uint64_t c0_ = 0, next_ = 0, end_ = 0;
    // Quasi-random: the sequence index and shifted Sobol' point of the path started
    // last.
    uint32_t index_ = 0;
    std::array<uint32_t, kSobolDims> point_{};
    PathOutcome single_;  // one lane: the path in flight
    WalkStats stats_;     // counted here, on the playing thread's stack
};

}  // namespace

uint64_t Walker::Run(uint64_t first, uint64_t count, Accumulator* acc, WalkStats* stats,
                     std::stop_token stop,
                     const std::function<void(uint64_t)>& on_chunk, PathShare* share) {
    const size_t score_slots = elements_ ? elements_->num_slots() : scene_.num_patches();
    if (acc->size() != score_slots) {
        throw Error(ErrorCode::kInternal,
                    "walker: the accumulator does not fit the scene");
    }
    const uint64_t end = first + count;
    uint64_t next = first;
    uint64_t done = 0;
    const bool shooting = options_.estimator == Estimator::kShooting;
    const bool continuous = options_.transition == Transition::kContinuous;
    Impl& impl = *impl_;
    const WalkContext ctx{scene_,
                          caster_,
                          impl.records.data(),
                          scene_.triangle_patches().data(),
                          scene_.triangles().data(),
                          impl.sources,
                          impl.source_weight,
                          impl.source_triangle,
                          impl.light_density.data(),
                          options_.seed,
                          max_length_,
                          scene_.ray_offset(),
                          Sobol(),
                          elements_,
                          score_slots,
                          share};

    auto play_chunk = [&](uint64_t c0, uint64_t c1, uint64_t index) {
        FlushDenormals ftz;
        std::unique_ptr<ChunkResult> result;
        {
            std::lock_guard lock(impl.spare_mutex);
            if (!impl.spare.empty()) {
                result = std::move(impl.spare.back());
                impl.spare.pop_back();
            }
        }
        if (!result) result = std::make_unique<ChunkResult>();
        result->entries.clear();
        result->chunk = index;
        // Only a batch's first chunk can continue a block; the accumulator's open sums
        // are not touched until that chunk is merged, so reading them here is safe.
        const Accumulator* init = c0 % kChunkPaths != 0 ? acc : nullptr;
        ChunkScratch& scratch = impl.scratch.local();
        for (PathScores& s : scratch.lane_scores) s.Resize(score_slots);
        result->replicate = -1;
        auto play = [&]<bool kShooting, Transition kTransition, bool kQmc = false,
                        bool kLight = false>() {
            if (lanes_ > 1) {
                return ChunkPlayer<kShooting, kTransition, kMaxLanes, kQmc, kLight>(
                           ctx, *this, scratch, result.get(), init, stop)
                    .Play(c0, c1);
            } else {
                return ChunkPlayer<kShooting, kTransition, 1, kQmc, kLight>(
                           ctx, *this, scratch, result.get(), init, stop)
                    .Play(c0, c1);
            }
        };
        uint64_t played_end;
        if (options_.light_sampling) {
            played_end = continuous
                             ? play.template
                               operator()<false, Transition::kContinuous, false, true>()
                             : play.template
                               operator()<false, Transition::kDiscrete, false, true>();
        } else if (shooting && quasi_random_) {
            played_end =
                continuous
                    ? play.template operator()<true, Transition::kContinuous, true>()
                    : play.template operator()<true, Transition::kDiscrete, true>();
        } else if (shooting) {
            played_end = continuous
                             ? play.template operator()<true, Transition::kContinuous>()
                             : play.template operator()<true, Transition::kDiscrete>();
        } else {
            played_end = continuous
                             ? play.template operator()<false, Transition::kContinuous>()
                             : play.template operator()<false, Transition::kDiscrete>();
        }
        // A chunk cut by a stop leaves its block open, as the end of a batch would.
        result->cut = played_end != c1;
        result->closes_block = !result->cut && c1 % kChunkPaths == 0;
        return result;
    };

    // The paths played are a prefix of the range: after the first chunk that a stop cut
    // short, the chunks that follow it are dropped, whatever they played.
    bool cut = false;
    auto merge_chunk = [&](std::unique_ptr<ChunkResult> r) {
        if (share) {
            // Merged with the others' parts once all are played.
            share->Keep({r->entries, r->closes_block, r->replicate, r->chunk, r->stats});
        } else if (!cut) {
            acc->AddBlockPart(r->entries, r->closes_block, r->replicate);
            if (shooting) acc->CountPaths(r->stats.paths, r->replicate);
            stats->Merge(r->stats);
            done += r->stats.paths;
            cut = r->cut;
            if (on_chunk) on_chunk(done);
        }
        std::lock_guard lock(impl.spare_mutex);
        impl.spare.push_back(std::move(r));
    };

    struct Range {
        uint64_t begin = 0, end = 0;
        uint64_t index = 0;  // the chunk's in the run
    };
    // Every process of a shared run must play the whole range it agreed on.
    if (share) {
        stop = {};
        // The first chunk ends at a block boundary (or the range's end), the rest are
        // whole blocks but for the last.
        const uint64_t first_end = std::min(end, (first / kChunkPaths + 1) * kChunkPaths);
        // A run that continues a block: whoever plays its first chunk needs the open
        // sums, which a partitioned share holds on their owners only. Every process sees
        // the same `first`, so all take part.
        if (share->partitioned()) {
            share->Rebalance(*acc);
            if (first < end && first % kChunkPaths != 0) share->ShareOpenBlock(*acc);
        }
        share->BeginRun(
            first >= end ? 0 : 1 + (end - first_end + kChunkPaths - 1) / kChunkPaths,
            score_slots);
    }
    uint64_t chunk = 0;  // the run's chunks handed out or, shared, passed over
    const size_t tokens = size_t(4 * tbb::this_task_arena::max_concurrency());
    tbb::parallel_pipeline(
        tokens,
        tbb::make_filter<void, Range>(
            tbb::filter_mode::serial_in_order,
            [&](tbb::flow_control& fc) -> Range {
                for (;;) {
                    if (next >= end || stop.stop_requested()) {
                        fc.stop();
                        return {};
                    }
                    // A chunk never crosses a block boundary.
                    uint64_t c1 = std::min(end, (next / kChunkPaths + 1) * kChunkPaths);
                    Range r{next, c1, chunk++};
                    next = c1;
                    if (!share || share->Plays(r.index)) return r;
                }
            }) &
            tbb::make_filter<Range, std::unique_ptr<ChunkResult>>(
                tbb::filter_mode::parallel,
                [&](Range r) { return play_chunk(r.begin, r.end, r.index); }) &
            tbb::make_filter<std::unique_ptr<ChunkResult>, void>(
                tbb::filter_mode::serial_in_order,
                [&](std::unique_ptr<ChunkResult> r) { merge_chunk(std::move(r)); }));
    if (share) {
        // Every process's parts (of its own indices, partitioned), merged in chunk order
        // as one process would have, each range of indices by a task of its own.
        const std::vector<ChunkPart> parts = share->Exchange(chunk);
        std::vector<BlockPart> blocks;
        blocks.reserve(parts.size());
        for (const ChunkPart& p : parts) {
            blocks.push_back({p.entries, p.closes_block, p.replicate});
        }
        const IndexRange own = share->Owned(acc->size());
        acc->AddBlockParts(blocks, own.begin, own.end,
                           tbb::this_task_arena::max_concurrency());
        for (const ChunkPart& p : parts) {
            if (shooting) acc->CountPaths(p.stats.paths, p.replicate);
            stats->Merge(p.stats);
            done += p.stats.paths;
            if (on_chunk) on_chunk(done);
        }
    }
    return done;
}

}  // namespace rad
