#include "engine/accumulator.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cstring>
#include <string>

#include "engine/checkpoint.h"
#include "engine/error.h"

namespace rad {

void Accumulator::CountPaths(uint64_t n, int replicate) {
    paths_ += n;
    if (replicate >= 0) {
        replicate_paths_[size_t(replicate)] += n;
        rqmc_paths_ += n;
    }
}

RgbD Accumulator::sum(size_t i) const {
    RgbD s = closed_[i].sum + open_[i].sum;
    if (!replicate_sum_.empty()) {
        for (int r = 0; r < kRqmcReplicates; ++r) s += replicate_sum_[i * kRqmcReplicates + r];
    }
    return s;
}

RgbD Accumulator::sum_sq(size_t i) const {
    RgbD s = closed_[i].sum_sq + open_[i].sum_sq;
    if (!rqmc_sum_sq_.empty()) s += rqmc_sum_sq_[i];
    return s;
}

void Accumulator::CloseInto(uint32_t patch, const RgbD& sum, const RgbD& sum_sq,
                            int replicate) {
    replicate_sum_[size_t(patch) * kRqmcReplicates + size_t(replicate)] += sum;
    rqmc_sum_sq_[patch] += sum_sq;
}

void Accumulator::CloseOpenBlock() {
    CloseOpen(open_patches_, open_replicate_);
    open_replicate_ = -1;
}

void Accumulator::CloseOpen(std::vector<uint32_t>& open, int replicate) {
    for (uint32_t p : open) {
        Sums& o = open_[p];
        if (replicate >= 0) {
            CloseInto(p, o.sum, o.sum_sq, replicate);
        } else {
            closed_[p].sum += o.sum;
            closed_[p].sum_sq += o.sum_sq;
        }
        o = Sums{};
        open_mark_[p] = 0;
    }
    open.clear();
}

void Accumulator::ReserveReplicates(int replicate) {
    if (replicate >= 0 && replicate_sum_.empty()) {
        replicate_sum_.resize(size() * kRqmcReplicates);
        rqmc_sum_sq_.resize(size());
    }
}

void Accumulator::AddBlockPart(std::span<const BlockEntry> entries, bool closes_block,
                               int replicate) {
    ReserveReplicates(replicate);
    AddPartIn(entries, closes_block, replicate, 0, size(), open_patches_);
    open_replicate_ = closes_block ? -1 : replicate;
}

void Accumulator::AddBlockParts(std::span<const BlockPart> parts, size_t begin,
                                size_t end, int tasks) {
    if (parts.empty()) return;
    size_t entries = 0;
    bool closes = false;
    for (const BlockPart& p : parts) {
        ReserveReplicates(p.replicate);
        entries += p.entries.size();
        closes |= p.closes_block;
    }
    // Each index's sums take the parts in order whichever task adds them, so the split
    // changes no bit; small merges stay on one task.
    constexpr size_t kEntriesPerTask = 16384;
    const size_t span = end - begin;
    const size_t n = std::max<size_t>(
        1, std::min({size_t(std::max(tasks, 1)), entries / kEntriesPerTask, span}));
    auto task_of = [&](uint32_t p) { return size_t((uint64_t(p) - begin) * n / span); };
    std::vector<std::vector<uint32_t>> open(n);
    std::vector<uint32_t> outside;  // open indices of other owners (ShareOpenBlock's)
    for (uint32_t p : open_patches_) {
        if (p >= begin && p < end) {
            open[task_of(p)].push_back(p);
        } else {
            outside.push_back(p);
        }
    }
    if (n == 1) {
        for (const BlockPart& p : parts) {
            AddPartIn(p.entries, p.closes_block, p.replicate, begin, end, open[0]);
        }
    } else {
        // Each task's entries are split out of the parts first, by n scanners of runs of
        // consecutive parts, so that no task reads past the others' entries. For an
        // owner's 15,625 patches of 10^6 from 64 ranks (merge_bench, thread-seconds an
        // entry), 16 tasks that each read every part took 98 ns, one task alone 6.9,
        // and 16 tasks split first 24.
        // Scanner s reads parts [run[s], run[s + 1]), about as many entries as each
        // other.
        std::vector<size_t> run(n + 1, parts.size());
        run[0] = 0;
        size_t seen = 0, k = 0;
        for (size_t s = 1; s < n; ++s) {
            while (k < parts.size() && seen < entries * s / n)
                seen += parts[k++].entries.size();
            run[s] = k;
        }
        split_.resize(std::max(split_.size(), n * n));
        tbb::parallel_for(size_t(0), n, [&](size_t s) {
            Split* mine = split_.data() + s * n;
            size_t count = 0;
            for (size_t q = run[s]; q < run[s + 1]; ++q) count += parts[q].entries.size();
            for (size_t u = 0; u < n; ++u) {
                mine[u].entries.clear();
                mine[u].entries.reserve(count / n + count / (4 * n) + 16);
                mine[u].ends.clear();
            }
            for (size_t q = run[s]; q < run[s + 1]; ++q) {
                for (const BlockEntry& e : parts[q].entries) {
                    if (e.patch < begin || e.patch >= end) continue;
                    mine[task_of(e.patch)].entries.push_back(e);
                }
                for (size_t u = 0; u < n; ++u)
                    mine[u].ends.push_back(mine[u].entries.size());
            }
        });
        tbb::parallel_for(size_t(0), n, [&](size_t u) {
            const size_t lo = begin + u * span / n, hi = begin + (u + 1) * span / n;
            for (size_t s = 0; s < n; ++s) {
                const Split& from = split_[s * n + u];
                size_t at = 0;
                for (size_t q = run[s]; q < run[s + 1]; ++q) {
                    const size_t to = from.ends[q - run[s]];
                    const BlockPart& p = parts[q];
                    // A part with none of u's entries changes nothing of u's but by
                    // closing u's open sums.
                    if (to > at || (p.closes_block && !open[u].empty())) {
                        AddPartIn({from.entries.data() + at, to - at}, p.closes_block,
                                  p.replicate, lo, hi, open[u]);
                    }
                    at = to;
                }
            }
        });
    }
    // Another owner's open sums were set here only for the chunk that continued their
    // block; once the block closes they are that owner's alone.
    if (closes) {
        for (uint32_t p : outside) {
            open_[p] = Sums{};
            open_mark_[p] = 0;
        }
        outside.clear();
    }
    open_patches_ = std::move(outside);
    for (const std::vector<uint32_t>& o : open) {
        open_patches_.insert(open_patches_.end(), o.begin(), o.end());
    }
    open_replicate_ = parts.back().closes_block ? -1 : parts.back().replicate;
}

void Accumulator::AddPartIn(std::span<const BlockEntry> entries, bool closes_block,
                            int replicate, size_t lo, size_t hi,
                            std::vector<uint32_t>& open) {
    auto mine = [lo, hi](uint32_t p) { return p >= lo && p < hi; };
    if (replicate >= 0) {
        if (closes_block && open.empty()) {
            // A whole block: its sums close at once (what the open sums would hold),
            // fetched ahead as below.
            constexpr size_t kAhead = 16;
            for (size_t k = 0; k < entries.size(); ++k) {
                if (k + kAhead < entries.size()) {
                    const size_t q = entries[k + kAhead].patch;
                    if (q < size()) {
                        const char* r = reinterpret_cast<const char*>(
                            &replicate_sum_[q * kRqmcReplicates + size_t(replicate)]);
                        __builtin_prefetch(r, 1);
                        __builtin_prefetch(r + sizeof(RgbD) - 1, 1);
                        const char* sq = reinterpret_cast<const char*>(&rqmc_sum_sq_[q]);
                        __builtin_prefetch(sq, 1);
                        __builtin_prefetch(sq + sizeof(RgbD) - 1, 1);
                    }
                }
                const BlockEntry& e = entries[k];
                if (!mine(e.patch)) continue;
                if (e.paths != 0) count_[e.patch] += e.paths;
                CloseInto(e.patch, e.sum, e.sum_sq, replicate);
            }
            return;
        }
        // A part of a quasi-random block goes into the open sums; at the block's end they
        // close into its randomization's.
        AddToOpen(entries, lo, hi, open);
        if (closes_block) CloseOpen(open, replicate);
        return;
    }
    if (closes_block) {
        // Entries already hold the open sums of their patches; the open patches they do
        // not mention close with their open sums as they are. In a large scene the
        // patches' sums are far from cache, and with several threads they were last
        // written by another core: fetch well ahead so that the misses overlap.
        constexpr size_t kAhead = 16;
        const bool any_open = !open.empty();
        for (size_t k = 0; k < entries.size(); ++k) {
            if (k + kAhead < entries.size()) {
                const uint32_t q = entries[k + kAhead].patch;
                if (q < size()) {
                    const char* c = reinterpret_cast<const char*>(&closed_[q]);
                    __builtin_prefetch(c, 1);
                    __builtin_prefetch(c + sizeof(Sums) - 1, 1);
                    if (any_open) __builtin_prefetch(&open_mark_[q]);
                }
            }
            const BlockEntry& e = entries[k];
            if (!mine(e.patch)) continue;
            if (e.paths != 0) count_[e.patch] += e.paths;
            Sums& c = closed_[e.patch];
            c.sum += e.sum;
            c.sum_sq += e.sum_sq;
            if (any_open && open_mark_[e.patch]) open_[e.patch] = Sums{};
        }
        for (uint32_t p : open) {
            Sums& o = open_[p];
            if (!o.sum.IsZero() || !o.sum_sq.IsZero()) {
                closed_[p].sum += o.sum;
                closed_[p].sum_sq += o.sum_sq;
            }
            o = Sums{};
            open_mark_[p] = 0;
        }
        open.clear();
        return;
    }
    AddToOpen(entries, lo, hi, open);
}

void Accumulator::AddToOpen(std::span<const BlockEntry> entries, size_t lo, size_t hi,
                            std::vector<uint32_t>& open) {
    for (const BlockEntry& e : entries) {
        if (e.patch < lo || e.patch >= hi) continue;
        if (e.paths != 0) count_[e.patch] += e.paths;
        open_[e.patch] = Sums{e.sum, e.sum_sq};
        if (!open_mark_[e.patch]) {
            open_mark_[e.patch] = 1;
            open.push_back(e.patch);
        }
    }
}

void Accumulator::Grow(size_t n) {
    if (has_open_block()) throw Error(ErrorCode::kInternal, "accumulator: grown with a block open");
    if (n <= size()) return;
    closed_.resize(n);
    open_.resize(n);
    open_mark_.resize(n, 0);
    count_.resize(n, 0);
    if (!replicate_sum_.empty()) {
        replicate_sum_.resize(n * kRqmcReplicates);
        rqmc_sum_sq_.resize(n);
    }
}

void Accumulator::CopySums(size_t from, size_t to) {
    if (has_open_block()) throw Error(ErrorCode::kInternal, "accumulator: copied with a block open");
    closed_[to].sum += closed_[from].sum;
    closed_[to].sum_sq += closed_[from].sum_sq;
    count_[to] += count_[from];
    if (!replicate_sum_.empty()) {
        for (int r = 0; r < kRqmcReplicates; ++r) {
            replicate_sum_[to * kRqmcReplicates + r] += replicate_sum_[from * kRqmcReplicates + r];
        }
        rqmc_sum_sq_[to] += rqmc_sum_sq_[from];
    }
}

PatchEstimate Accumulator::Estimate(size_t i, const PathMark& since) const {
    PatchEstimate e;
    e.paths = paths(i) - since.paths;
    if (e.paths == 0) return e;
    if (rqmc_paths_ != since.rqmc_paths) return PooledEstimate(i, since);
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

// The variance of the pooled mean over n paths, n_q of them quasi-random and n_o = n -
// n_q independent: (n_o^2 V_o + n_q^2 V_q) / n^2, with V_o the independent paths' sample
// variance over n_o, and V_q that of the quasi-random paths' mean. With K >= 2
// randomizations holding paths, V_q comes from their means m_r over n_r paths each:
// n_q V_q = sum_r n_r (m_r - m_q)^2 / (K - 1), which for equal n_r is the textbook
// sum_r (m_r - m_q)^2 / (K (K - 1)) times n_q. With fewer it falls back to the paths'
// own sample variance, as if they were independent (an overestimate for well-spread
// points).
PatchEstimate Accumulator::PooledEstimate(size_t i, const PathMark& since) const {
    PatchEstimate e;
    e.paths = paths(i) - since.paths;
    const double n = double(e.paths);
    const uint64_t nq_paths = rqmc_paths_ - since.rqmc_paths;
    const uint64_t no_paths = e.paths - nq_paths;
    const double nq = double(nq_paths), no = double(no_paths);
    // The randomizations' sums, with the open block in its own.
    std::array<RgbD, kRqmcReplicates> rs;
    for (int r = 0; r < kRqmcReplicates; ++r) rs[r] = replicate_sum_[i * kRqmcReplicates + r];
    RgbD so = closed_[i].sum, s2o = closed_[i].sum_sq, s2q = rqmc_sum_sq_[i];
    if (open_replicate_ >= 0) {
        rs[size_t(open_replicate_)] += open_[i].sum;
        s2q += open_[i].sum_sq;
    } else {
        so += open_[i].sum;
        s2o += open_[i].sum_sq;
    }
    std::array<uint64_t, kRqmcReplicates> rp;
    for (int r = 0; r < kRqmcReplicates; ++r) {
        rp[r] = replicate_paths_[r] - since.replicate_paths[r];
    }
    int k = 0;
    for (uint64_t c : rp) k += c != 0;
    for (int c = 0; c < 3; ++c) {
        double sq = 0;
        for (const RgbD& r : rs) sq += r[c];
        e.mean[c] = (so[c] + sq) / n;
        double var_q = 0;  // n_q^2 V_q
        const double mq = sq / nq;
        if (k >= 2) {
            double spread = 0;
            for (int r = 0; r < kRqmcReplicates; ++r) {
                const double nr = double(rp[r]);
                if (nr == 0) continue;
                const double d = rs[r][c] / nr - mq;
                spread += nr * d * d;
            }
            var_q = nq * spread / (k - 1);
        } else if (nq_paths > 1) {
            var_q = nq * std::max(0.0, s2q[c] - sq * mq) / (nq - 1);
        }
        double var_o = 0;  // n_o^2 V_o
        if (no_paths > 1) {
            const double mo = so[c] / no;
            var_o = no * std::max(0.0, s2o[c] - so[c] * mo) / (no - 1);
        }
        e.variance[c] = (var_q + var_o) / (n * n);
    }
    return e;
}

namespace {

template <typename T>
void PutBytes(std::vector<char>& out, const T& value) {
    const char* c = reinterpret_cast<const char*>(&value);
    out.insert(out.end(), c, c + sizeof(T));
}

template <typename T>
void TakeBytes(std::span<const char>& in, T& value) {
    std::memcpy(&value, in.data(), sizeof(T));
    in = in.subspan(sizeof(T));
}

}  // namespace

// One index's state: its closed and open sums, whether it is open, its own path count
// and, with quasi-random sums, those of each randomization and of the squares.
size_t Accumulator::PackedIndexBytes() const {
    size_t n = 2 * sizeof(Sums) + sizeof(uint64_t) + 1;
    if (!replicate_sum_.empty()) n += (kRqmcReplicates + 1) * sizeof(RgbD);
    return n;
}

void Accumulator::PackRange(size_t begin, size_t end, std::vector<char>& out) const {
    out.reserve(out.size() + (end - begin) * PackedIndexBytes());
    for (size_t i = begin; i < end; ++i) {
        PutBytes(out, closed_[i]);
        PutBytes(out, open_[i]);
        PutBytes(out, count_[i]);
        out.push_back(open_mark_[i]);
        if (replicate_sum_.empty()) continue;
        for (int r = 0; r < kRqmcReplicates; ++r) {
            PutBytes(out, replicate_sum_[i * kRqmcReplicates + size_t(r)]);
        }
        PutBytes(out, rqmc_sum_sq_[i]);
    }
}

void Accumulator::UnpackRange(size_t begin, size_t end, std::span<const char> bytes) {
    if (end < begin || end > size() ||
        bytes.size() != (end - begin) * PackedIndexBytes()) {
        throw Error(ErrorCode::kInternal, "accumulator: " + std::to_string(bytes.size()) +
                                              " bytes do not hold the state of indices " +
                                              std::to_string(begin) + " to " +
                                              std::to_string(end));
    }
    for (size_t i = begin; i < end; ++i) {
        TakeBytes(bytes, closed_[i]);
        TakeBytes(bytes, open_[i]);
        TakeBytes(bytes, count_[i]);
        TakeBytes(bytes, open_mark_[i]);
        if (replicate_sum_.empty()) continue;
        for (int r = 0; r < kRqmcReplicates; ++r) {
            TakeBytes(bytes, replicate_sum_[i * kRqmcReplicates + size_t(r)]);
        }
        TakeBytes(bytes, rqmc_sum_sq_[i]);
    }
}

void Accumulator::RebuildOpenList() {
    open_patches_.clear();
    for (size_t i = 0; i < open_mark_.size(); ++i) {
        if (open_mark_[i]) open_patches_.push_back(uint32_t(i));
    }
}

std::vector<BlockEntry> Accumulator::OpenEntries(size_t begin, size_t end) const {
    std::vector<BlockEntry> out;
    for (uint32_t p : open_patches_) {
        if (p < begin || p >= end) continue;
        out.push_back({p, 0, open_[p].sum, open_[p].sum_sq});
    }
    return out;
}

void Accumulator::SetOpen(std::span<const BlockEntry> entries) {
    for (const BlockEntry& e : entries) {
        if (e.patch >= size()) {
            throw Error(ErrorCode::kInternal, "accumulator: an open sum for index " +
                                                  std::to_string(e.patch) + " of " +
                                                  std::to_string(size()));
        }
        open_[e.patch] = Sums{e.sum, e.sum_sq};
        if (!open_mark_[e.patch]) {
            open_mark_[e.patch] = 1;
            open_patches_.push_back(e.patch);
        }
    }
}

void Accumulator::Save(CheckpointWriter& out) const {
    out.U64(size());
    out.Vector(closed_);
    out.Vector(open_);
    out.U32(uint32_t(open_replicate_));
    out.Vector(replicate_sum_);
    out.Vector(rqmc_sum_sq_);
    out.Pod(replicate_paths_);
    out.U64(rqmc_paths_);
    // In index order: the list's order changes no sum, and merges split by range or a
    // gathered estimate list the same indices in another order (the file stays one
    // process's, byte for byte).
    std::vector<uint32_t> open = open_patches_;
    std::sort(open.begin(), open.end());
    out.Vector(open);
    out.Vector(count_);
    out.U64(paths_);
}

void Accumulator::Restore(CheckpointReader& in) {
    const uint64_t n = in.U64();
    if (n != size()) {
        in.Fail("its sums are for " + std::to_string(n) + " patches, the scene has " +
                std::to_string(size()));
    }
    closed_ = in.Vector<Sums>(n, "the closed sums");
    open_ = in.Vector<Sums>(n, "the open block's sums");
    open_replicate_ = int(int32_t(in.U32()));
    if (open_replicate_ < -1 || open_replicate_ >= kRqmcReplicates) {
        in.Fail("the open block's randomization is " + std::to_string(open_replicate_));
    }
    replicate_sum_ = in.Vector<RgbD>();
    rqmc_sum_sq_ = in.Vector<RgbD>();
    if (!(replicate_sum_.empty() && rqmc_sum_sq_.empty()) &&
        (replicate_sum_.size() != n * kRqmcReplicates || rqmc_sum_sq_.size() != n)) {
        in.Fail("the quasi-random sums do not fit the scene");
    }
    replicate_paths_ = in.Pod<std::array<uint64_t, kRqmcReplicates>>();
    rqmc_paths_ = in.U64();
    open_patches_ = in.Vector<uint32_t>();
    std::fill(open_mark_.begin(), open_mark_.end(), 0);
    for (uint32_t p : open_patches_) {
        if (p >= n || open_mark_[p]) in.Fail("the open block's patches are inconsistent");
        open_mark_[p] = 1;
    }
    count_ = in.Vector<uint64_t>(n, "the per-patch path counts");
    paths_ = in.U64();
    // Estimate() and the block close index the quasi-random sums whenever quasi-random
    // paths were counted or a quasi-random block is open, so a file must not claim
    // either without them (a damaged file that still seals would read out of bounds).
    uint64_t replicate_total = 0;
    for (uint64_t p : replicate_paths_) replicate_total += p;
    if (replicate_total != rqmc_paths_ || rqmc_paths_ > paths_) {
        in.Fail("the quasi-random path counts do not add up");
    }
    if (replicate_sum_.empty() && (rqmc_paths_ > 0 || open_replicate_ >= 0)) {
        in.Fail("it counts quasi-random paths but holds no quasi-random sums");
    }
}

}  // namespace rad
