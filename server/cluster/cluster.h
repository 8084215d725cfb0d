// File: cluster.h
// One solve spread over the processes of an MPI job (README.md, "Running on many
// processes (MPI)"). The engine knows nothing of MPI: it plays a share of each run's
// chunks and merges everyone's through rad::PathShare (walk.h), which MpiPathShare
// implements here with collective calls on MPI_COMM_WORLD. This library is the project's
// only MPI code; the command line links it when RADIOSITY_MPI is on.
//
// The chunks of a run are dealt as the ranks ask for them: rank 0 keeps the count of
// chunks not yet dealt, takes the next one for itself whenever one of its threads is
// free, and answers the others' requests (between its chunks, and every 64 paths of those
// it plays: PathShare::Poll) with runs of consecutive chunks, shorter as fewer are left
// (guided self-scheduling), each rank asking for its next run as soon as it is given one.
// So a rank slowed by other work on its cores (rank 0's variance check, a shared machine)
// plays fewer chunks and the others hardly wait for it at the reduction; which rank plays
// a chunk changes no sum. A rank packs each of its parts (per chunk the sparse block
// entries and the walk statistics) as soon as the chunk is played. All-gathered, they go
// into one buffer, which after the run every rank sends to every other (MPI_Allgatherv);
// every rank merges all the parts, read in place from what it received, in chunk order,
// and so holds the estimate one process would hold, bit for bit. Partitioned (by owner),
// each part's entries go into the buffer of the rank that owns their patches, with the
// part's header in every rank's, and each rank sends every other its buffer
// (point-to-point): each rank merges only its own patches' sums, which are one process's,
// bit for bit (walk.h, PathShare). Either way every rank takes the same decisions at
// every batch boundary (policy changes, refinement, the target error); the decisions made
// by the clock (a batch's length, a time budget) are rank 0's, broadcast.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "engine/error.h"
#include "engine/walk.h"

namespace rad::cluster {

// Whether this process was started by an MPI launcher (mpirun, mpiexec, srun) as one of
// an MPI job, judged from the environment the launchers set, so that a plain run never
// initialises MPI.
bool LaunchedByMpiLauncher();

// MPI for the life of the object: MPI_Init_thread on construction (the MPI calls come
// from one thread at a time), MPI_Finalize on destruction. One per process.
class Cluster {
  public:
    Cluster();
    ~Cluster();
    Cluster(const Cluster&) = delete;
    Cluster& operator=(const Cluster&) = delete;

    int rank() const { return rank_; }
    int size() const { return size_; }
    // The name of this rank's host (MPI_Get_processor_name).
    const std::string& host() const { return host_; }

    // Compares every rank's (name, value) pairs with rank 0's. Throws LaunchRefused on
    // every rank when any differs, with a message naming, for each rank that differs,
    // the first field and both values. Collective.
    void CheckSameLaunch(const std::vector<std::pair<std::string, std::string>>& fields);
    // Rank 0's value, on every rank. Collective.
    uint64_t Broadcast(uint64_t value);
    // Rank 0's bytes, on every rank (others pass anything). Collective.
    std::string BroadcastBytes(std::string bytes);
    // Commands from rank 0 to every other rank, point to point and in order (the
    // service under mpirun, service_cluster.h): rank 0 sends `bytes` to each other rank;
    // another rank waits for the next one, polling MPI and sleeping between polls (up to
    // 5 ms), so that a rank with nothing to do leaves its cores idle rather than spin.
    void SendToOthers(std::string_view bytes);
    std::string ReceiveFromRankZero();
    // Ends every rank of the job with `status` (MPI_Abort): for a failure on one rank,
    // which the others, waiting in a collective, would otherwise wait for forever.
    [[noreturn]] void Abort(int status);

  private:
    int rank_ = 0, size_ = 1;
    std::string host_;
};

// Thrown on every rank by CheckSameLaunch: the ranks end together, without an abort.
class LaunchRefused : public Error {
  public:
    explicit LaunchRefused(const std::string& message)
        : Error(ErrorCode::kInvalidArgument, message) {}
};

// The memory of a buffer of 2 MiB or more, 2 MiB-aligned and advised to be backed by
// 2 MiB pages (MADV_HUGEPAGE, where the kernel has transparent huge pages for those that
// ask), and its release. A 4 KiB page touched for the first time cost about 11 us on the
// VM this was measured on (64 MiB: 210 ms), a 2 MiB one about 0.13 ms (64 MiB: 4 ms);
// the exchange buffers below grow to a batch's parts and the gathers' to the whole
// estimate.
void* AllocateLarge(size_t bytes);
void FreeLarge(void* p);
inline constexpr size_t kLargeBytes = size_t(2) << 20;

// An allocator for those buffers: large ones as above, and growing without zeroing what
// it adds (each use writes every byte it adds, and would otherwise write each twice).
template <typename T>
struct BufferAllocator {
    using value_type = T;
    BufferAllocator() = default;
    template <typename U>
    BufferAllocator(const BufferAllocator<U>&) {}
    T* allocate(size_t n) {
        if (n * sizeof(T) < kLargeBytes) return std::allocator<T>().allocate(n);
        return static_cast<T*>(AllocateLarge(n * sizeof(T)));
    }
    void deallocate(T* p, size_t n) {
        if (n * sizeof(T) < kLargeBytes) {
            std::allocator<T>().deallocate(p, n);
        } else {
            FreeLarge(p);
        }
    }
    template <typename U>
    void construct(U* p) noexcept {
        ::new (static_cast<void*>(p)) U;
    }
    friend bool operator==(const BufferAllocator&, const BufferAllocator&) {
        return true;
    }
};
using Bytes = std::vector<char, BufferAllocator<char>>;

// The owner of index i when owner r holds the indices [bounds[r], bounds[r + 1]) (K + 1
// bounds, the first 0, the last past i): the last r with bounds[r] <= i, so that empty
// ranges are skipped.
int OwnerOfIndex(std::span<const size_t> bounds, uint32_t i);

// A part packed for its owners (MpiPathShare::Keep, by owner): the part's header, then
// the entries of owner r's indices in the part's order, appended to to[r] for every
// owner r of `bounds`, and the indices checked to be below `slots`. Its scratch is kept
// between parts. No MPI in it, so that its cost at many owners is measured in one process
// (pack_bench).
class OwnerPacker {
  public:
    void Pack(const ChunkPart& part, std::span<const size_t> bounds, size_t slots,
              std::vector<Bytes>& to);

  private:
    // Where the part's header and its next entry go in each owner's buffer.
    std::vector<size_t> header_at_, cursor_;
};

// PathShare over a Cluster: chunks dealt on request by rank 0, parts all-gathered or,
// partitioned, each rank's entries sent to their owners (README.md, "What scales and
// what does not"): rank r owns a contiguous range of an accumulator's S indices, at first
// [r S / K, (r + 1) S / K) and, after the first reductions, a range cut so that each
// owner merges about as many entries (Rebalance); one MPI_Alltoallv per batch brings it
// the entries of its indices from every part (every part's header goes to every rank: its
// statistics and block close are everyone's). The error's sums then pass from owner to
// owner in index order, and the whole estimate is gathered only when asked: to every
// rank (MPI_Allgatherv of the owners' ranges) or to rank 0 alone (MPI_Gatherv). The
// ranges are cut by load again after each change of the walks.
class MpiPathShare : public PathShare {
  public:
    explicit MpiPathShare(Cluster& cluster);
    ~MpiPathShare() override;

    // Partitioned (by owner) or all-gathered (the default); set between runs, before
    // the solve's first.
    void SetPartitioned(bool partitioned) { partitioned_ = partitioned; }
    bool partitioned() const override { return partitioned_; }
    IndexRange Owned(size_t slots) const override;
    void SumInIndexOrder(std::span<double> running,
                         const std::function<void(std::span<double>)>& add_own) override;
    void GatherEstimate(Accumulator& acc, GatherTo to) override;
    void ShareOpenBlock(Accumulator& acc) override;
    // After the first reductions by owner, and again after those that follow each
    // change of the walks: the owners' ranges cut anew so that each merged about as many
    // of those reductions' entries, the state moved with a gather.
    void Rebalance(Accumulator& acc) override;
    // The entries are counted again from the next reduction, the ranges kept till then.
    void WalksChanged() override;
    // How many times it did, the largest owner's share of the last counted entries with
    // the ranges before and after that cut (1 / K is an even split), the seconds all
    // the cuts took and the bytes of the estimate they brought this rank.
    int cuts() const { return cuts_; }
    uint64_t moved_bytes() const { return moved_bytes_; }
    double largest_share_before() const { return share_before_; }
    double largest_share_after() const { return share_after_; }
    double rebalance_seconds() const { return rebalance_seconds_; }
    // The seconds spent in the two calls above and their bytes received, for the
    // benchmark.
    double gather_seconds() const { return gather_seconds_; }
    uint64_t gather_bytes() const { return gather_bytes_; }

    void BeginRun(uint64_t chunks, size_t slots) override;
    // Rank 0 answers the requests that came in, then takes the chunk if no other rank
    // has it; another rank waits for rank 0's answer when the chunk is past those it
    // was given.
    bool Plays(uint64_t chunk) override;
    // Packs the part into this rank's send buffer for the run's exchange.
    void Keep(const ChunkPart& part) override;
    // Rank 0 answers the requests that have come in, unless another thread is at it.
    void Poll() override;
    std::vector<ChunkPart> Exchange(uint64_t chunks) override;
    uint64_t Agree(uint64_t value) override { return cluster_.Broadcast(value); }

    // What the exchanges cost so far, for the benchmark: their number, the bytes this
    // rank received (every rank's parts, its own included) and the seconds spent in them
    // (the collective calls, which include waiting for the slowest rank, and unpacking;
    // the parts were packed as they were played, in the walk's time).
    uint64_t exchanges() const { return exchanges_; }
    uint64_t bytes_received() const { return bytes_; }
    double exchange_seconds() const { return seconds_; }
    // Of exchange_seconds(): the time in MPI_Allgatherv alone, after every rank got there
    // (a barrier before it takes the wait for the slowest rank out), i.e. the transfer.
    double transfer_seconds() const { return transfer_seconds_; }
    // The median over the exchanges (the last 1,024) of the rate at which this rank
    // received the other ranks' bytes in the transfer (bytes per second; 0 before any):
    // what the communication model's bandwidth B predicts.
    double median_transfer_rate() const;
    // The communication model's two inputs measured inside the solve's own processes
    // (README.md, "The model measured inside the solve"); off by default, and on one
    // rank. After every kProbeEvery-th exchange the ranks time one plain exchange in the
    // same pattern (all-gathered: MPI_Allgatherv; by owner: a message to and from each
    // other rank), small and large in turn: each rank receives kProbeSmallBytes from
    // each other rank, or kProbeLargeBytes from all of them together. The buffers are
    // their own, written once, which the walks in between leave as far out of the caches
    // as a reduction finds its own. Collective: every rank sets the same, before the
    // first run.
    static constexpr uint64_t kProbeEvery = 4;
    static constexpr size_t kProbeSmallBytes = 8, kProbeLargeBytes = size_t(8) << 20;
    void SetProbing(bool on);
    bool probing() const { return probing_; }
    struct LinkProbe {
        int small = 0, large = 0;  // probes timed of each size (the last 1,024 each)
        double alpha = 0;          // seconds: the small probes' median
        // Bytes per second received from the other ranks: kProbeLargeBytes (to the
        // word) over the large probes' median less alpha.
        double bandwidth = 0;
        double seconds = 0;  // all the probes took, their barriers included
        // Every exchange's transfer (the last 1,024) of S bytes from the other ranks
        // against the model's alpha + S / bandwidth: the median of measured / predicted
        // and how many of them are within 25%.
        double median_ratio = 0;
        size_t within = 0, compared = 0;
    };
    // On this rank, from its own probes and transfers; all zero before a large probe.
    LinkProbe link_probe() const;
    // From the end of each exchange to the start of the next run: merging every rank's
    // parts and the rest of the batch boundary, which no rank walks during.
    double boundary_seconds() const { return boundary_seconds_; }

    // What being one of several cost this rank, in seconds over the solve (work one
    // process does not do): packing its parts as its chunks end (Keep), waiting for rank
    // 0's answers while it plays (0 on rank 0), the exchanges (exchange_seconds()) and of
    // them the waits for the runs' last chunks to be played by all; and the seconds from
    // the first run's start to the last exchange's end, of which those are shares.
    struct RankTimes {
        double packing = 0, answer_waits = 0, end_waits = 0, exchange = 0, solve = 0;
    };
    RankTimes times() const;
    // Every rank's times(), on rank 0 (empty on the others). Collective.
    std::vector<RankTimes> GatherTimes();

  private:
    using Clock = std::chrono::steady_clock;
    struct Dealing;  // the run's deal, as this rank sees it (cluster.cc)
    Cluster& cluster_;
    std::unique_ptr<Dealing> deal_;
    Clock::time_point run_start_;
    // The rank that owns index i < slots_ (Owned's inverse).
    int OwnerOf(uint32_t i) const { return OwnerOfIndex(bounds_, i); }
    // Rank r's range of an accumulator of `slots`.
    IndexRange RangeOf(int rank, size_t slots) const;
    // After a cut: each rank's state of the indices it owns now and did not own by
    // `before` (bounds_' old value) brought to it from their old owners.
    void MoveRanges(Accumulator& acc, const std::vector<size_t>& before);
    // Puts the parts of every rank (rank r's the bytes from[r]) into chunk order,
    // checking that each of the run's chunks came once.
    static std::vector<ChunkPart> ReadParts(uint64_t chunks,
                                            const std::vector<std::span<const char>>& from);
    bool partitioned_ = false;
    size_t slots_ = 0;
    // All-gathered: this rank's parts, as they were kept, and every rank's, as received.
    // Partitioned: receive_ holds the other ranks' parts of this rank's indices.
    Bytes send_, receive_;
    // Partitioned: this rank's parts for each rank, as they were kept (its own are read
    // where they are, the others sent from here).
    std::vector<Bytes> send_to_;
    // Partitioned: where each rank's indices begin (K + 1 bounds, the last S), for an
    // accumulator of bounds_slots_; the entries merged per index over the reductions
    // being counted (this rank's range only; empty when none are), and how many were.
    std::vector<size_t> bounds_;
    size_t bounds_slots_ = 0;
    std::vector<uint64_t> load_;
    uint64_t counted_ = 0;
    bool balanced_ = false;  // since the walks last changed
    int cuts_ = 0;
    double share_before_ = 0, share_after_ = 0, rebalance_seconds_ = 0;
    uint64_t moved_bytes_ = 0;
    OwnerPacker packer_;  // Keep's, by owner
    double gather_seconds_ = 0;
    uint64_t gather_bytes_ = 0;
    uint64_t exchanges_ = 0, bytes_ = 0;
    double seconds_ = 0, transfer_seconds_ = 0;
    // Per exchange, the last 1,024: the bytes received from the other ranks and the
    // transfer's seconds.
    struct Transfer {
        double bytes = 0, seconds = 0;
    };
    std::vector<Transfer> transfers_;
    // The link probes (SetProbing): their buffers, the last 1,024 times of each size, and
    // the seconds all of them took.
    void ProbeLink();
    bool probing_ = false;
    Bytes probe_send_, probe_receive_;
    std::vector<double> probe_small_, probe_large_;
    double probe_seconds_ = 0;
    double boundary_seconds_ = 0;
    Clock::time_point exchange_end_;
    double keep_seconds_ = 0, answer_wait_seconds_ = 0, end_wait_seconds_ = 0;
    Clock::time_point first_run_start_;
};

}  // namespace rad::cluster
