// File: walk.h
// The random walks of the paper (README.md, "The method") and the parallel batch runner
// that plays them.
//
// Shooting (collision estimator): a path leaves a source s drawn with probability p_s
// proportional to its power (summed over the channels) with weight w = Phi_s / p_s, and
// at every hit of patch i scores w R_i / A_i to b_i before the survival test at i.
// Gathering: a path for patch i leaves i with weight w = R_i, scores w E_j at every hit
// of patch j, then plays the survival test at j; its total is an estimate of b_i.
// Gathering with light sampling (README.md, "Gathering with light sampling") also casts
// one shadow ray from every vertex a ray leaves, to an emitter chosen by power, and
// weighs that estimate of the emission reaching the vertex and the ray's own by the
// balance heuristic.
//
// Paths run in chunks: the accumulator's blocks of kChunkPaths consecutive path indices
// (or the part of one that a batch covers, or that a stop cut short). A chunk is played
// by one thread with its own scratch, one path at a time or, in a large scene, kMaxLanes
// paths interleaved so that one path's cache misses overlap the others' ray casts; either
// way it sums, path by path in index order, what its paths add to each patch. Chunks are
// merged into the accumulator strictly in index order, one entry per patch touched. With
// each path's random stream a function of (seed, path index) only, the sums are those of
// one thread playing every path in order: the same, bit for bit, for any thread count and
// any split into batches.
//
// Quasi-random paths (Sampler::kRqmc, shooting only). A path's first kSobolDims random
// numbers come from a shifted Sobol' point (sobol.h), the rest from its pseudo-random
// stream, seeded only if the path gets that far. Path p lies in block b = p / kBlockPaths,
// which belongs to randomization r = b mod kRqmcReplicates; within it the path takes point
// g(k) of r's sequence, k = (b / kRqmcReplicates) kBlockPaths + p mod kBlockPaths and g the
// Gray code, so each randomization plays a prefix of its own sequence, in runs of one
// block, and every block is a net. Each randomization shifts every dimension digitally by
// its own random number, drawn from (seed, r, dimension): the randomizations are
// independent, and the accumulator estimates the variance from their spread. The
// dimensions are spent in a fixed order: the first ray's source and point on it (one
// number, then one more), its direction (two); then per bounce the survival test (one),
// the discrete walk's new point (two) and the direction (two).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <stop_token>
#include <vector>

#include "engine/accumulator.h"
#include "engine/ray_caster.h"
#include "engine/scene.h"
#include "engine/survival.h"
#include "engine/walk_options.h"

namespace rad {

class ElementMesh;

struct WalkStats {
    uint64_t paths = 0;
    uint64_t rays = 0;         // rays of the walk (one per step)
    uint64_t shadow_rays = 0;  // light sampling: shadow rays towards an emitter
    uint64_t escaped = 0;      // rays that left the scene (open scenes)
    uint64_t back_faces = 0;   // rays that reached a patch from behind (absorbed there)
    uint64_t truncated = 0;    // paths cut by a length cap
    RgbD escaped_power;  // shooting: mean over paths of the weight carried out, in W
                         // (as a sum over paths; divide by paths)
    void Merge(const WalkStats& o);
    double mean_path_length() const { return paths ? double(rays) / paths : 0; }
};

inline constexpr uint64_t kChunkPaths = kBlockPaths;
// A chunk polls the stop token, and a shared run's PathShare, after every
// kStopPollPaths of its paths (the pipeline polls the token before handing the chunk
// out), so a stop that comes while a chunk is played ends the batch inside that chunk's
// block.
inline constexpr uint64_t kStopPollPaths = 64;
inline constexpr int kMaxLanes = 4;

// What one chunk of paths adds: its block part (accumulator.h) and its statistics, as a
// view of entries held elsewhere. The unit several processes playing one solve hand each
// other (PathShare).
struct ChunkPart {
    std::span<const BlockEntry> entries;
    bool closes_block = false;
    int replicate = -1;
    uint64_t chunk = 0;  // its index in the run (0 = the run's first chunk)
    WalkStats stats;
};

// The indices [begin, end) of an accumulator that one process owns.
struct IndexRange {
    size_t begin = 0, end = 0;
    bool contains(size_t i) const { return i >= begin && i < end; }
};

// One solve played by several processes (server/cluster does it over MPI; the engine
// knows nothing of the transport). In a run each process plays only its share of the
// run's chunks, and the parts of all of them are then merged in chunk order, so that the
// sums are those of one process playing every chunk, bit for bit. Two ways:
//   all-gathered  every process merges every part, and holds the whole estimate one
//                 process would hold;
//   partitioned   (owner-partitioned reduction) process r owns a contiguous range of the
//                 accumulator's indices (Owned) and receives, of each part, only the
//                 entries of its range, which it merges in chunk order: each index's sums
//                 are still one process's, bit for bit, but on its owner only. The rest
//                 of a process's accumulator is stale until GatherEstimate, which
//                 whatever reads the whole estimate (a policy from it, the outputs, a
//                 checkpoint) calls first, on every process together: to every
//                 process for what every process needs (a policy), to the first alone
//                 for what it alone writes (the outputs, a checkpoint).
// A chunk that continues an open block starts from the open sums: all-gathered, every
// process has them; partitioned, the walker first calls ShareOpenBlock.
enum class GatherTo {
    kEveryProcess,
    kFirstProcess,  // the process that writes the outputs (MPI rank 0)
};

class PathShare {
  public:
    virtual ~PathShare() = default;
    // A run of `chunks` chunks begins, for an accumulator of `slots` indices; Plays is
    // then asked about each chunk, in order.
    virtual void BeginRun(uint64_t chunks, size_t slots) = 0;
    // Whether this process plays chunk k (0 = the run's first chunk). Asked from one
    // thread at a time; it may wait for the others to say.
    virtual bool Plays(uint64_t chunk) = 0;
    // This process's part of one of its chunks, handed over as soon as it is played, in
    // chunk order and from one thread at a time, but possibly while another thread asks
    // Plays about a later chunk; the share copies what it needs (the view is reused
    // after the call).
    virtual void Keep(const ChunkPart& part) = 0;
    // Called by each thread that plays a chunk after every kStopPollPaths of its paths,
    // from several threads at once and while another asks Plays: a chance to answer the
    // other processes between chunks' ends.
    virtual void Poll() {}
    // Ends a run of `chunks` chunks: every chunk's part (this process's from Keep, the
    // others' from them), in chunk order. The views stay valid until the next run
    // begins. Throws rad::Error when another process is gone or disagrees.
    virtual std::vector<ChunkPart> Exchange(uint64_t chunks) = 0;
    // Rank 0's value of something decided by time (a batch's length, whether to stop),
    // the same in every process.
    virtual uint64_t Agree(uint64_t value) = 0;

    // Partitioned only (the defaults are those of an all-gathered share):
    virtual bool partitioned() const { return false; }
    // This process's range of an accumulator of `slots` indices.
    virtual IndexRange Owned(size_t slots) const { return {0, slots}; }
    // Sums over every index in index order, as one process would add them: the running
    // sums come from the owner of the indices before this process's, `add_own` adds
    // this process's indices to them, and they go on to the next owner. Leaves the
    // totals in `running` on every process. Collective.
    virtual void SumInIndexOrder(std::span<double> running,
                                 const std::function<void(std::span<double>)>& add_own) {
        add_own(running);
    }
    // Every index's state from its owner into `acc`: the whole estimate on every
    // process, or on the first alone (the others' stay as they were). Collective.
    virtual void GatherEstimate(Accumulator& /*acc*/, GatherTo /*to*/) {}
    // The open block's sums of every index from its owner into `acc`, so that whichever
    // process plays the chunk continuing the block starts from them. Collective.
    virtual void ShareOpenBlock(Accumulator& /*acc*/) {}
    // Before each run: the share may move its owners' boundaries (Owned), bringing each
    // owner its new indices' state in `acc`. Collective.
    virtual void Rebalance(Accumulator& /*acc*/) {}
    // The walks changed at this boundary (a policy, a walk, a region), on every process
    // alike: where their entries fall may change, so a share that cut its owners'
    // ranges by load may cut them again.
    virtual void WalksChanged() {}
};

class Walker {
  public:
    Walker(const Scene& scene, const RayCaster& caster, const WalkOptions& options);
    ~Walker();
    Walker(const Walker&) = delete;
    Walker& operator=(const Walker&) = delete;

    const WalkOptions& options() const { return options_; }
    // Whether paths are quasi-random (the options' sampler, resolved).
    bool quasi_random() const { return quasi_random_; }
    // Gathering plays sweeps: one sweep starts sweep_paths() paths, patch i getting
    // starts_per_sweep(i) of them (1 each for uniform starts; for area starts about
    // proportional to area, 4 for a patch of mean area, at least 1). Path p starts at
    // start_patch(p % sweep_paths()).
    // Paths each thread keeps in flight (WalkOptions::lanes, resolved).
    int lanes() const { return lanes_; }
    uint64_t sweep_paths() const {
        return sweep_offsets_.empty() ? 1 : sweep_offsets_.back();
    }
    uint64_t starts_per_sweep(size_t patch) const;
    uint32_t start_patch(uint64_t path) const;

    // Sets the survival policy for the following runs (it must fit the scene).
    void SetPolicy(const SurvivalPolicy& policy);
    // Shooting on adaptive elements (elements.h): hits score to `elements`' slots, which
    // the accumulator must then have, instead of to the patches; null = patches. The mesh
    // may be refined between runs, never during one.
    void SetElements(const ElementMesh* elements);

    // Plays paths [first, first + count), adding to `acc` and `stats`. Returns the number
    // of paths played, always a prefix of the range: all of them, unless `stop` was
    // requested, in which case no chunk is handed out any more, each one in flight ends
    // at its next poll (a multiple of kStopPollPaths paths) and the batch at the first
    // chunk so cut (later ones are dropped, to be replayed by the next run, bit for bit).
    // `on_chunk(paths_done)` is called after each chunk is merged (from one thread at a
    // time). With `share`, this process plays only its chunks and merges everyone's
    // (PathShare); `stop` is then not polled, as the processes must play the same range.
    uint64_t Run(uint64_t first, uint64_t count, Accumulator* acc, WalkStats* stats,
                 std::stop_token stop = {},
                 const std::function<void(uint64_t)>& on_chunk = {},
                 PathShare* share = nullptr);

  private:
    struct Impl;
    const Scene& scene_;
    const RayCaster& caster_;
    WalkOptions options_;
    uint32_t max_length_ = 0;
    int lanes_ = 1;                        // paths in flight per thread
    bool quasi_random_ = false;
    std::vector<uint64_t> sweep_offsets_;  // gathering: prefix sums of starts per sweep
    const ElementMesh* elements_ = nullptr;
    std::unique_ptr<Impl> impl_;
};

}  // namespace rad
