#include "cluster/cluster.h"

#include <mpi.h>
#include <sys/mman.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <limits>
#include <mutex>
#include <thread>
#include <type_traits>

namespace rad::cluster {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

// An MPI call that failed. MPI_COMM_WORLD's default handler aborts the job first, so this
// is for a library set up otherwise.
void Check(int rc, const char* what) {
    if (rc == MPI_SUCCESS) return;
    char text[MPI_MAX_ERROR_STRING];
    int length = 0;
    MPI_Error_string(rc, text, &length);
    throw Error(ErrorCode::kInternal,
                std::string("MPI: ") + what + " failed: " + std::string(text, length));
}

int CountOf(size_t bytes, const char* what) {
    if (bytes > size_t(std::numeric_limits<int>::max())) {
        throw Error(ErrorCode::kResourceExhausted,
                    std::string("MPI: ") + what + " of " + std::to_string(bytes) +
                        " bytes is past MPI's 2 GiB per call; use smaller batches "
                        "(--batch-paths)");
    }
    return int(bytes);
}

// Each rank's offset in a buffer of the ranks' `counts` bytes, one after another; returns
// the total. Throws when an offset or the total is past MPI's int counts.
size_t SetOffsets(const std::vector<int>& counts, std::vector<int>* offsets,
                  const char* what) {
    offsets->assign(counts.size(), 0);
    size_t total = 0;
    for (size_t r = 0; r < counts.size(); ++r) {
        (*offsets)[r] = CountOf(total, what);
        total += size_t(counts[r]);
    }
    CountOf(total, what);
    return total;
}

// Parts travel as raw bytes: every rank is the same program on the same architecture
// (an MPI job of one binary), so the doubles arrive exactly as they left.
static_assert(std::is_trivially_copyable_v<BlockEntry>);
static_assert(std::is_trivially_copyable_v<WalkStats>);

struct PartHeader {
    uint64_t chunk;  // in the run
    uint64_t entries;
    WalkStats stats;
    int32_t replicate;
    uint8_t closes_block;
};
static_assert(std::is_trivially_copyable_v<PartHeader>);
// Every part starts at a multiple of 8 bytes of the buffer, so its entries can be read in
// place.
static_assert(sizeof(PartHeader) % 8 == 0 && sizeof(BlockEntry) % 8 == 0 &&
              alignof(BlockEntry) <= 8 && alignof(PartHeader) <= 8);

PartHeader HeaderOf(const ChunkPart& part) {
    PartHeader h{};
    h.chunk = part.chunk;
    h.entries = part.entries.size();
    h.stats = part.stats;
    h.replicate = part.replicate;
    h.closes_block = part.closes_block ? 1 : 0;
    return h;
}

// Calls `send` with (offset, count) for each piece of `length` bytes: one MPI call
// carries at most 2^31 - 1 of them, so large buffers go in pieces of 1 GiB.
template <typename Fn>
void InPieces(uint64_t length, Fn send) {
    constexpr uint64_t kPiece = uint64_t(1) << 30;
    for (uint64_t at = 0; at < length; at += kPiece) {
        send(at, int(std::min(kPiece, length - at)));
    }
}

// Rank 0's commands to the others (SendToOthers): their length, then their bytes in
// pieces (InPieces), all under one tag, which MPI delivers in the order sent.
constexpr int kTagCommand = 3;
// The error's running sums, from owner to owner (SumInIndexOrder).
constexpr int kTagSum = 4;
// A batch's parts, from each rank to each owner (partitioned), once the deal is over.
constexpr int kTagParts = 5;
// Rebalance: a range of the estimate moving to its new owner.
constexpr int kTagMove = 6;
// The link probes' messages (MpiPathShare::ProbeLink).
constexpr int kTagProbe = 7;
// The reductions whose entries Rebalance counts before it cuts the owners' ranges anew.
constexpr uint64_t kBalanceAfter = 4;

void Append(Bytes& out, const void* p, size_t n) {
    const char* c = static_cast<const char*>(p);
    out.insert(out.end(), c, c + n);
}

}  // namespace

void* AllocateLarge(size_t bytes) {
    const size_t rounded = (bytes + kLargeBytes - 1) / kLargeBytes * kLargeBytes;
    void* p = std::aligned_alloc(kLargeBytes, rounded);
    if (p == nullptr) throw std::bad_alloc();
#ifdef MADV_HUGEPAGE
    // Advice only: without transparent huge pages the buffer is one of 4 KiB pages.
    madvise(p, rounded, MADV_HUGEPAGE);
#endif
    return p;
}

void FreeLarge(void* p) { std::free(p); }

bool LaunchedByMpiLauncher() {
    // Open MPI's mpirun, PMIx launchers (Open MPI 4/5, Slurm's srun --mpi=pmix), and
    // PMI-1/2 ones (MPICH's Hydra, srun --mpi=pmi2).
    for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"}) {
        if (std::getenv(name) != nullptr) return true;
    }
    return false;
}

Cluster::Cluster() {
    int provided = 0;
    Check(MPI_Init_thread(nullptr, nullptr, MPI_THREAD_SERIALIZED, &provided),
          "MPI_Init_thread");
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
    char name[MPI_MAX_PROCESSOR_NAME];
    int length = 0;
    MPI_Get_processor_name(name, &length);
    host_.assign(name, size_t(length));
}

Cluster::~Cluster() { MPI_Finalize(); }

void Cluster::Abort(int status) {
    MPI_Abort(MPI_COMM_WORLD, status);
    std::_Exit(status);  // MPI_Abort does not return; this is for the compiler
}

uint64_t Cluster::Broadcast(uint64_t value) {
    Check(MPI_Bcast(&value, 1, MPI_UINT64_T, 0, MPI_COMM_WORLD), "MPI_Bcast");
    return value;
}

std::string Cluster::BroadcastBytes(std::string bytes) {
    const uint64_t length = Broadcast(bytes.size());
    if (rank_ != 0) bytes.assign(length, '\0');
    InPieces(length, [&](uint64_t at, int n) {
        Check(MPI_Bcast(bytes.data() + at, n, MPI_CHAR, 0, MPI_COMM_WORLD), "MPI_Bcast");
    });
    return bytes;
}

void Cluster::SendToOthers(std::string_view bytes) {
    const uint64_t length = bytes.size();
    for (int r = 1; r < size_; ++r) {
        Check(MPI_Send(&length, 1, MPI_UINT64_T, r, kTagCommand, MPI_COMM_WORLD),
              "MPI_Send");
        InPieces(length, [&](uint64_t at, int n) {
            Check(
                MPI_Send(bytes.data() + at, n, MPI_CHAR, r, kTagCommand, MPI_COMM_WORLD),
                "MPI_Send");
        });
    }
}

std::string Cluster::ReceiveFromRankZero() {
    // Commands come back to back while solves run (one per batch at least): spin for 2
    // ms, then sleep between polls, longer and longer up to 5 ms.
    const auto spin_until = Clock::now() + std::chrono::milliseconds(2);
    auto pause = std::chrono::microseconds(20);
    for (;;) {
        int flag = 0;
        Check(MPI_Iprobe(0, kTagCommand, MPI_COMM_WORLD, &flag, MPI_STATUS_IGNORE),
              "MPI_Iprobe");
        if (flag) break;
        if (Clock::now() < spin_until) continue;
        std::this_thread::sleep_for(pause);
        pause = std::min(pause * 2, std::chrono::microseconds(5000));
    }
    uint64_t length = 0;
    Check(MPI_Recv(&length, 1, MPI_UINT64_T, 0, kTagCommand, MPI_COMM_WORLD,
                   MPI_STATUS_IGNORE),
          "MPI_Recv");
    std::string bytes(length, '\0');
    InPieces(length, [&](uint64_t at, int n) {
        Check(MPI_Recv(bytes.data() + at, n, MPI_CHAR, 0, kTagCommand, MPI_COMM_WORLD,
                       MPI_STATUS_IGNORE),
              "MPI_Recv");
    });
    return bytes;
}

void Cluster::CheckSameLaunch(
    const std::vector<std::pair<std::string, std::string>>& fields) {
    // Rank 0's fields, as name NUL value NUL ..., to every rank.
    std::string packed;
    for (const auto& f : fields) {
        packed += f.first;
        packed += '\0';
        packed += f.second;
        packed += '\0';
    }
    uint64_t length = Broadcast(packed.size());
    std::string theirs = rank_ == 0 ? packed : std::string(length, '\0');
    Check(MPI_Bcast(theirs.data(), CountOf(length, "a launch check"), MPI_CHAR, 0,
                    MPI_COMM_WORLD),
          "MPI_Bcast");
    std::vector<std::pair<std::string, std::string>> rank0;
    for (size_t at = 0; at < theirs.size();) {
        const size_t name_end = theirs.find('\0', at);
        const size_t value_end = theirs.find('\0', name_end + 1);
        rank0.emplace_back(theirs.substr(at, name_end - at),
                           theirs.substr(name_end + 1, value_end - name_end - 1));
        at = value_end + 1;
    }
    // This rank's first difference, if any.
    std::string differs;
    for (size_t k = 0; k < std::max(fields.size(), rank0.size()) && differs.empty(); ++k) {
        if (k >= fields.size() || k >= rank0.size() || fields[k].first != rank0[k].first) {
            differs = "its options are not those of rank 0's build";
        } else if (fields[k].second != rank0[k].second) {
            differs = fields[k].first + " is " + fields[k].second + " on rank " +
                      std::to_string(rank_) + " (" + host_ + "), " + rank0[k].second +
                      " on rank 0";
        }
    }
    // Every rank's verdict to every rank, so that all end together.
    uint64_t mine = differs.size(), longest = 0;
    Check(MPI_Allreduce(&mine, &longest, 1, MPI_UINT64_T, MPI_MAX, MPI_COMM_WORLD),
          "MPI_Allreduce");
    if (longest == 0) return;
    differs.resize(longest, '\0');
    std::vector<char> all(longest * size_t(size_));
    Check(MPI_Allgather(differs.data(), CountOf(longest, "a launch check"), MPI_CHAR,
                        all.data(), int(longest), MPI_CHAR, MPI_COMM_WORLD),
          "MPI_Allgather");
    std::string message = "the ranks of this MPI job were not started alike, refused: ";
    bool first = true;
    for (int r = 0; r < size_; ++r) {
        std::string text(all.data() + size_t(r) * longest, longest);
        text.resize(std::strlen(text.c_str()));
        if (text.empty()) continue;
        message += (first ? "" : "; ") + text;
        first = false;
    }
    throw LaunchRefused(message + " (every rank must get the same scene and options)");
}

// The deal's messages: a request for chunks (one number, unused), and rank 0's answer, a
// run of chunks [begin, end) of the batch, empty when none are left. Point-to-point
// messages never match the collective calls', so MPI_COMM_WORLD carries both.
constexpr int kTagAsk = 1, kTagGrant = 2;
// A run given at once: the chunks left divided by 8 times the ranks, but at least 2 (of
// those left) and at most 256. Small runs near the end keep the ranks level; 2 chunks
// (about 2 ms at 1,093 patches) outlast the answer to the next request, which rank 0
// gives between two of its own chunks. Each rank's first run of a batch, the same
// length for all and at most 256, is known to every rank without a message, so that no
// rank waits for rank 0 to begin.
constexpr uint64_t kMinGrant = 2, kMaxGrant = 256;
// The exchanges whose transfers median_transfer_rate() and link_probe() read, and the
// probes of each size link_probe() reads: the last kKept only, as a service's solve may
// reduce for days.
constexpr size_t kKept = 1024;
template <typename T>
void KeepLast(std::vector<T>& kept, T value) {
    if (kept.size() == kKept) kept.erase(kept.begin());
    kept.push_back(value);
}
// The messages of one all-to-all, point to point and all at once (the reduction by
// owner's transfer and its probe): counts[r] bytes from rank r into receive + offsets[r],
// and to[r] to rank r; empty ones are not posted (a rank's own are empty).
void SendAndReceiveAll(std::span<const std::span<const char>> to, char* receive,
                       std::span<const int> counts, std::span<const int> offsets,
                       int tag) {
    std::vector<MPI_Request> requests;
    requests.reserve(counts.size() + to.size());
    for (size_t r = 0; r < counts.size(); ++r) {
        if (counts[r] > 0) {
            requests.emplace_back();
            Check(MPI_Irecv(receive + offsets[r], counts[r], MPI_BYTE, int(r), tag,
                            MPI_COMM_WORLD, &requests.back()),
                  "MPI_Irecv");
        }
    }
    for (size_t r = 0; r < to.size(); ++r) {
        if (!to[r].empty()) {
            requests.emplace_back();
            Check(MPI_Isend(to[r].data(), CountOf(to[r].size(), "one message"), MPI_BYTE,
                            int(r), tag, MPI_COMM_WORLD, &requests.back()),
                  "MPI_Isend");
        }
    }
    Check(MPI_Waitall(int(requests.size()), requests.data(), MPI_STATUSES_IGNORE),
          "MPI_Waitall");
}
// A large probe's message to (by owner) or from (all-gathered) each other rank:
// kProbeLargeBytes from all of them together, as a reduction's entries are split among
// the owners, in whole words.
size_t LargeProbeMessage(size_t ranks) {
    return MpiPathShare::kProbeLargeBytes / (ranks - 1) / 8 * 8;
}
// The upper median (the middle one of an odd count).
double Median(std::vector<double> values) {
    const auto middle = values.begin() + std::ptrdiff_t(values.size() / 2);
    std::nth_element(values.begin(), middle, values.end());
    return *middle;
}

struct MpiPathShare::Dealing {
    struct Grant {
        uint64_t begin = 0, end = 0;
    };
    uint64_t chunks = 0;  // the run's
    // Rank r's first run: chunks [r first, (r + 1) first).
    uint64_t first = 0;
    // Rank 0: the next chunk not dealt, how many ranks were told that none are left, and
    // the length of the last run each rank was given.
    uint64_t next = 0;
    int told_none = 0;
    std::vector<uint64_t> last_given;
    // Another rank: the runs it was given and has not passed, whether none are left, and
    // its request in flight (at most one: it asks again as soon as it is answered; null
    // when none is).
    std::deque<Grant> given;
    bool none_left = false;
    Grant answer;
    MPI_Request answer_request = MPI_REQUEST_NULL;
    // Rank 0: held for its calls of the deal during a run, made both from the walker's
    // input (Plays) and from the threads playing chunks (Poll): MPI_THREAD_SERIALIZED
    // allows one call at a time.
    std::mutex mpi;

    // Every rank: a run of `n` chunks begins.
    void Begin(uint64_t n, int rank, int ranks) {
        chunks = n;
        first = std::min(n / (4 * uint64_t(ranks)), kMaxGrant);
        next = first * uint64_t(ranks);
        told_none = 0;
        last_given.assign(size_t(ranks), first);
        given.clear();
        none_left = false;
        if (rank == 0) return;
        if (first > 0) given.push_back({uint64_t(rank) * first, uint64_t(rank + 1) * first});
        Ask();
    }
    // Rank 0: answers the rank that asked. A rank asks as soon as it is given a run, so
    // it still holds about that run: when no more are left than that, rank 0 keeps them
    // and plays them while the others finish theirs.
    void Answer(int rank, int ranks) {
        uint64_t ask = 0;
        Check(MPI_Recv(&ask, 1, MPI_UINT64_T, rank, kTagAsk, MPI_COMM_WORLD,
                       MPI_STATUS_IGNORE),
              "MPI_Recv");
        const uint64_t left = chunks - next;
        Grant g{next, next + std::min(left, std::clamp<uint64_t>(left / (8 * uint64_t(ranks)),
                                                                 kMinGrant, kMaxGrant))};
        if (left == 0 || left <= last_given[size_t(rank)]) {
            g.end = g.begin;
            ++told_none;
        }
        next = g.end;
        last_given[size_t(rank)] = g.end - g.begin;
        Check(MPI_Send(&g, 2, MPI_UINT64_T, rank, kTagGrant, MPI_COMM_WORLD), "MPI_Send");
    }
    // Rank 0: answers every request that has come in.
    void AnswerWaiting(int ranks) {
        for (;;) {
            int flag = 0;
            MPI_Status status;
            Check(MPI_Iprobe(MPI_ANY_SOURCE, kTagAsk, MPI_COMM_WORLD, &flag, &status),
                  "MPI_Iprobe");
            if (!flag) return;
            Answer(status.MPI_SOURCE, ranks);
        }
    }
    // Rank 0: whether it plays chunk k, asked in order: its own first run, none of the
    // others' first runs, and then every chunk not dealt when it comes to it.
    bool Takes(uint64_t k) {
        if (k < first * uint64_t(last_given.size())) return k < first;
        if (k != next) return false;
        ++next;
        return true;
    }
    // Another rank: asks for the next run.
    void Ask() {
        Check(MPI_Irecv(&answer, 2, MPI_UINT64_T, 0, kTagGrant, MPI_COMM_WORLD,
                        &answer_request),
              "MPI_Irecv");
        const uint64_t ask = 0;
        Check(MPI_Send(&ask, 1, MPI_UINT64_T, 0, kTagAsk, MPI_COMM_WORLD), "MPI_Send");
    }
    // Another rank: waits for the answer to its request, and asks again if given chunks.
    void Await() {
        Check(MPI_Wait(&answer_request, MPI_STATUS_IGNORE), "MPI_Wait");
        if (answer.begin == answer.end) {
            none_left = true;
            return;
        }
        if (answer.end > chunks || (!given.empty() && answer.begin < given.back().end)) {
            throw Error(ErrorCode::kInternal, "MPI: rank 0 dealt chunks " +
                                                  std::to_string(answer.begin) + " to " +
                                                  std::to_string(answer.end) +
                                                  " out of order");
        }
        given.push_back(answer);
        Ask();
    }
};

MpiPathShare::MpiPathShare(Cluster& cluster)
    : cluster_(cluster), deal_(std::make_unique<Dealing>()) {}

MpiPathShare::~MpiPathShare() = default;

IndexRange MpiPathShare::RangeOf(int rank, size_t slots) const {
    if (bounds_slots_ == slots && !bounds_.empty()) {
        return {bounds_[size_t(rank)], bounds_[size_t(rank) + 1]};
    }
    const uint64_t r = uint64_t(rank), k = uint64_t(cluster_.size());
    return {size_t(r * slots / k), size_t((r + 1) * slots / k)};
}

IndexRange MpiPathShare::Owned(size_t slots) const {
    if (!partitioned_) return {0, slots};
    return RangeOf(cluster_.rank(), slots);
}

int OwnerOfIndex(std::span<const size_t> bounds, uint32_t i) {
    // A halving search whose steps are conditional moves, not branches: an entry's index
    // is random, and a branch on it is mispredicted half the time.
    const size_t* b = bounds.data();
    for (size_t n = bounds.size(); n > 1;) {
        const size_t half = n / 2;
        b = b[half] <= size_t(i) ? b + half : b;
        n -= half;
    }
    return int(b - bounds.data());
}

void MpiPathShare::SumInIndexOrder(
    std::span<double> running, const std::function<void(std::span<double>)>& add_own) {
    if (!partitioned_) {
        add_own(running);
        return;
    }
    const int rank = cluster_.rank(), size = cluster_.size();
    const int n = int(running.size());
    if (rank > 0) {
        Check(MPI_Recv(running.data(), n, MPI_DOUBLE, rank - 1, kTagSum, MPI_COMM_WORLD,
                       MPI_STATUS_IGNORE),
              "MPI_Recv");
    }
    add_own(running);
    if (rank + 1 < size) {
        Check(MPI_Send(running.data(), n, MPI_DOUBLE, rank + 1, kTagSum, MPI_COMM_WORLD),
              "MPI_Send");
    }
    Check(MPI_Bcast(running.data(), n, MPI_DOUBLE, size - 1, MPI_COMM_WORLD),
          "MPI_Bcast");
}

namespace {

// Every rank's `mine` to every rank: the bytes, and where each rank's start and how many
// they are. Collective.
Bytes AllGatherBytes(const std::vector<char>& mine, int ranks, std::vector<int>* counts,
                     std::vector<int>* offsets, const char* what) {
    const int64_t own = CountOf(mine.size(), what);
    std::vector<int64_t> sizes(static_cast<size_t>(ranks));
    Check(
        MPI_Allgather(&own, 1, MPI_INT64_T, sizes.data(), 1, MPI_INT64_T, MPI_COMM_WORLD),
        "MPI_Allgather");
    counts->assign(sizes.begin(), sizes.end());
    Bytes all(SetOffsets(*counts, offsets, what));
    Check(MPI_Allgatherv(mine.data(), int(own), MPI_BYTE, all.data(), counts->data(),
                         offsets->data(), MPI_BYTE, MPI_COMM_WORLD),
          "MPI_Allgatherv");
    return all;
}

// Every rank's `mine` to rank 0, as AllGatherBytes gives it; nothing (no counts) on
// the others. Collective.
Bytes GatherBytesToRankZero(const std::vector<char>& mine, int rank, int ranks,
                            std::vector<int>* counts, std::vector<int>* offsets,
                            const char* what) {
    const int64_t own = CountOf(mine.size(), what);
    std::vector<int64_t> sizes(rank == 0 ? static_cast<size_t>(ranks) : 0);
    Check(
        MPI_Gather(&own, 1, MPI_INT64_T, sizes.data(), 1, MPI_INT64_T, 0, MPI_COMM_WORLD),
        "MPI_Gather");
    counts->assign(sizes.begin(), sizes.end());
    Bytes all;
    if (rank == 0) all.resize(SetOffsets(*counts, offsets, what));
    Check(MPI_Gatherv(mine.data(), int(own), MPI_BYTE, all.data(), counts->data(),
                      offsets->data(), MPI_BYTE, 0, MPI_COMM_WORLD),
          "MPI_Gatherv");
    return all;
}

}  // namespace

void MpiPathShare::GatherEstimate(Accumulator& acc, GatherTo to) {
    if (!partitioned_) return;
    const auto t0 = Clock::now();
    const int size = cluster_.size();
    const size_t slots = acc.size();
    std::vector<char> mine;
    const IndexRange own = Owned(slots);
    acc.PackRange(own.begin, own.end, mine);
    std::vector<int> counts, offsets;
    const bool everywhere = to == GatherTo::kEveryProcess;
    const Bytes all =
        everywhere ? AllGatherBytes(mine, size, &counts, &offsets, "the whole estimate")
                   : GatherBytesToRankZero(mine, cluster_.rank(), size, &counts, &offsets,
                                           "the whole estimate");
    if (everywhere || cluster_.rank() == 0) {
        for (int r = 0; r < size; ++r) {
            if (r == cluster_.rank()) continue;
            const IndexRange range = RangeOf(r, slots);
            acc.UnpackRange(range.begin, range.end,
                            {all.data() + offsets[size_t(r)], size_t(counts[size_t(r)])});
        }
        acc.RebuildOpenList();
    }
    gather_bytes_ += all.size();  // nothing on a rank that is not gathered to
    gather_seconds_ += SecondsSince(t0);
}

void MpiPathShare::ShareOpenBlock(Accumulator& acc) {
    if (!partitioned_) return;
    const auto t0 = Clock::now();
    const IndexRange own = Owned(acc.size());
    const std::vector<BlockEntry> open = acc.OpenEntries(own.begin, own.end);
    std::vector<char> mine(open.size() * sizeof(BlockEntry));
    if (!open.empty()) std::memcpy(mine.data(), open.data(), mine.size());
    std::vector<int> counts, offsets;
    const Bytes all =
        AllGatherBytes(mine, cluster_.size(), &counts, &offsets, "the open block's sums");
    std::vector<BlockEntry> entries(all.size() / sizeof(BlockEntry));
    if (!entries.empty()) std::memcpy(entries.data(), all.data(), all.size());
    acc.SetOpen(entries);
    gather_bytes_ += all.size();
    gather_seconds_ += SecondsSince(t0);
}

namespace {

// The owners' largest share of `load` with the ranges `bounds`.
double LargestShare(const std::vector<uint64_t>& load,
                    const std::vector<size_t>& bounds) {
    uint64_t total = 0, largest = 0;
    for (size_t r = 0; r + 1 < bounds.size(); ++r) {
        uint64_t sum = 0;
        for (size_t i = bounds[r]; i < bounds[r + 1]; ++i) sum += load[i];
        total += sum;
        largest = std::max(largest, sum);
    }
    return total > 0 ? double(largest) / double(total) : 0;
}

}  // namespace

void MpiPathShare::Rebalance(Accumulator& acc) {
    if (!partitioned_ || balanced_ || counted_ < kBalanceAfter ||
        bounds_slots_ != acc.size()) {
        return;
    }
    const auto t0 = Clock::now();
    const size_t slots = acc.size();
    const int size = cluster_.size();
    // Every owner's counts of the entries it merged, to every rank.
    const IndexRange own = Owned(slots);
    std::vector<char> mine((own.end - own.begin) * sizeof(uint64_t));
    if (!mine.empty()) std::memcpy(mine.data(), load_.data() + own.begin, mine.size());
    std::vector<int> counts, offsets;
    const Bytes all =
        AllGatherBytes(mine, size, &counts, &offsets, "the owners' entry counts");
    std::vector<uint64_t> load(slots, 0);
    for (int r = 0; r < size; ++r) {
        const IndexRange range = RangeOf(r, slots);
        if (size_t(counts[size_t(r)]) != (range.end - range.begin) * sizeof(uint64_t)) {
            throw Error(ErrorCode::kInternal, "MPI: rank " + std::to_string(r) +
                                                  " counted another range's entries");
        }
        if (counts[size_t(r)] > 0) {
            std::memcpy(load.data() + range.begin, all.data() + offsets[size_t(r)],
                        size_t(counts[size_t(r)]));
        }
    }
    const std::vector<size_t> before_cut = bounds_;
    uint64_t total = 0;
    for (uint64_t c : load) total += c;
    balanced_ = true;
    share_before_ = LargestShare(load, bounds_);
    if (total > 0) {
        // Owner r starts where the entries before it first reach r / K of them.
        std::vector<size_t> bounds(size_t(size) + 1, slots);
        bounds[0] = 0;
        uint64_t before = 0;
        size_t i = 0;
        for (int r = 1; r < size; ++r) {
            const long double target = (long double)total * r / size;
            while (i < slots && (long double)(before + load[i]) <= target)
                before += load[i++];
            bounds[size_t(r)] = i;
        }
        bounds_ = std::move(bounds);
    }
    share_after_ = LargestShare(load, bounds_);
    MoveRanges(acc, before_cut);
    ++cuts_;
    load_ = {};  // 8 bytes a patch, not needed till the walks change
    rebalance_seconds_ += SecondsSince(t0);
}

void MpiPathShare::MoveRanges(Accumulator& acc, const std::vector<size_t>& before) {
    // Each index whose owner changed goes from its old owner to its new one, point to
    // point: at 94,224 patches on 2 ranks, 3.6 MB of the estimate's 30. (Gathering the
    // whole estimate to every rank instead took 160 ms of a 15 s solve there, most of it
    // in touching new pages.)
    // The old owner keeps its copy of what it gave, as every rank kept a copy of every
    // index after that gather: what it holds of others' indices is never read, but for
    // their open sums, which are those of the cut until the block closes and drops
    // them (Accumulator::AddBlockParts); a chunk continuing the block reads the owners'
    // (ShareOpenBlock).
    const size_t ranks = size_t(cluster_.size()), self = size_t(cluster_.rank());
    const size_t per_index = acc.PackedIndexBytes();
    auto overlap = [&](const std::vector<size_t>& a, size_t ra,
                       const std::vector<size_t>& b, size_t rb) -> IndexRange {
        const size_t lo = std::max(a[ra], b[rb]), hi = std::min(a[ra + 1], b[rb + 1]);
        return {lo, std::max(lo, hi)};
    };
    std::vector<std::vector<char>> out(ranks);
    std::vector<Bytes> in(ranks);
    std::vector<IndexRange> gets(ranks);  // what comes from each rank
    std::vector<MPI_Request> requests;
    for (size_t r = 0; r < ranks; ++r) {
        if (r == self) continue;
        const IndexRange get = gets[r] = overlap(before, r, bounds_, self);
        if (get.end > get.begin) {
            in[r].resize((get.end - get.begin) * per_index);
            requests.emplace_back();
            Check(
                MPI_Irecv(in[r].data(), CountOf(in[r].size(), "a range of the estimate"),
                          MPI_BYTE, int(r), kTagMove, MPI_COMM_WORLD, &requests.back()),
                "MPI_Irecv");
        }
        const IndexRange give = overlap(before, self, bounds_, r);
        if (give.end > give.begin) {
            acc.PackRange(give.begin, give.end, out[r]);
            requests.emplace_back();
            Check(MPI_Isend(out[r].data(),
                            CountOf(out[r].size(), "a range of the estimate"), MPI_BYTE,
                            int(r), kTagMove, MPI_COMM_WORLD, &requests.back()),
                  "MPI_Isend");
        }
    }
    Check(MPI_Waitall(int(requests.size()), requests.data(), MPI_STATUSES_IGNORE),
          "MPI_Waitall");
    for (size_t r = 0; r < ranks; ++r) {
        if (gets[r].end > gets[r].begin)
            acc.UnpackRange(gets[r].begin, gets[r].end, in[r]);
        moved_bytes_ += in[r].size();
    }
    acc.RebuildOpenList();
}

void MpiPathShare::WalksChanged() {
    // Before the first run the ranges are not set yet, and BeginRun counts anyway.
    if (!partitioned_ || bounds_slots_ == 0) return;
    load_.assign(bounds_slots_, 0);
    counted_ = 0;
    balanced_ = false;
}

void MpiPathShare::BeginRun(uint64_t chunks, size_t slots) {
    run_start_ = Clock::now();
    if (exchanges_ == 0) first_run_start_ = run_start_;
    if (exchanges_ > 0) {
        boundary_seconds_ += std::chrono::duration<double>(run_start_ - exchange_end_).count();
    }
    slots_ = slots;
    if (bounds_slots_ != slots) {
        // Equal counts of indices until Rebalance knows the loads.
        const uint64_t k = uint64_t(cluster_.size());
        bounds_.resize(size_t(k) + 1);
        for (uint64_t r = 0; r <= k; ++r) bounds_[size_t(r)] = size_t(r * slots / k);
        bounds_slots_ = slots;
        load_.assign(partitioned_ ? slots : 0, 0);
        counted_ = 0;
        balanced_ = false;
    }
    send_.clear();  // keeps its capacity: the last run's pages are written again
    send_to_.resize(size_t(cluster_.size()));
    for (Bytes& s : send_to_) s.clear();
    deal_->Begin(chunks, cluster_.rank(), cluster_.size());
}

void MpiPathShare::Poll() {
    // Rank 0 answers between its chunks too, but a chunk takes milliseconds (3.5 ms on
    // one thread at 94,224 patches), and at a run's end the others are given runs of 2
    // chunks: answered only there, they waited 0.3-3 ms for most of those, 2-20 ms a
    // batch in all, against 0.3 ms polled here.
    if (cluster_.rank() != 0) return;
    Dealing& d = *deal_;
    std::unique_lock lock(d.mpi, std::try_to_lock);
    if (lock.owns_lock()) d.AnswerWaiting(cluster_.size());
}

bool MpiPathShare::Plays(uint64_t chunk) {
    Dealing& d = *deal_;
    if (cluster_.rank() == 0) {
        std::lock_guard lock(d.mpi);
        d.AnswerWaiting(cluster_.size());
        return d.Takes(chunk);
    }
    for (;;) {
        while (!d.given.empty() && d.given.front().end <= chunk) d.given.pop_front();
        if (!d.given.empty()) return chunk >= d.given.front().begin;
        if (d.none_left) return false;
        const auto t0 = Clock::now();
        d.Await();
        answer_wait_seconds_ += SecondsSince(t0);
    }
}

void MpiPathShare::Keep(const ChunkPart& part) {
    const auto t0 = Clock::now();
    struct Timed {
        double& seconds;
        Clock::time_point t0;
        ~Timed() { seconds += SecondsSince(t0); }
    } timed{keep_seconds_, t0};
    if (!partitioned_) {
        const PartHeader h = HeaderOf(part);
        Append(send_, &h, sizeof h);
        Append(send_, part.entries.data(), part.entries.size() * sizeof(BlockEntry));
        return;
    }
    packer_.Pack(part, bounds_, slots_, send_to_);
}

void OwnerPacker::Pack(const ChunkPart& part, std::span<const size_t> bounds,
                       size_t slots, std::vector<Bytes>& to) {
    PartHeader h = HeaderOf(part);
    // In one pass over the entries: every owner's buffer first grows by room for all of
    // them, left unwritten, and is cut back to what it got. (Two passes, one to count
    // each owner's entries and one to copy them into zeroed room, took 47 ns an entry at
    // 94,224 patches; this one 23.)
    const size_t ranks = bounds.size() - 1;
    const size_t n = part.entries.size();
    header_at_.resize(ranks);
    cursor_.resize(ranks);
    for (size_t r = 0; r < ranks; ++r) {
        header_at_[r] = to[r].size();
        cursor_[r] = header_at_[r] + sizeof h;
        to[r].resize(cursor_[r] + n * sizeof(BlockEntry));
    }
    for (const BlockEntry& e : part.entries) {
        if (e.patch >= slots) {
            throw Error(ErrorCode::kInternal, "MPI: a part names index " +
                                                  std::to_string(e.patch) + " of " +
                                                  std::to_string(slots));
        }
        const size_t r = size_t(OwnerOfIndex(bounds, e.patch));
        std::memcpy(to[r].data() + cursor_[r], &e, sizeof e);
        cursor_[r] += sizeof e;
    }
    for (size_t r = 0; r < ranks; ++r) {
        h.entries = (cursor_[r] - header_at_[r] - sizeof h) / sizeof(BlockEntry);
        std::memcpy(to[r].data() + header_at_[r], &h, sizeof h);
        to[r].resize(cursor_[r]);
    }
}

std::vector<ChunkPart> MpiPathShare::Exchange(uint64_t chunks) {
    const auto t0 = Clock::now();
    const int size = cluster_.size();
    const size_t ranks = size_t(size);
    Dealing& d = *deal_;
    if (chunks != d.chunks) {
        throw Error(ErrorCode::kInternal, "MPI: the walker played " + std::to_string(chunks) +
                                              " chunks of a run of " +
                                              std::to_string(d.chunks));
    }
    // Every request of the run answered: the last one of each rank with "none left".
    if (cluster_.rank() == 0) {
        while (d.told_none < size - 1) {
            MPI_Status status;
            Check(MPI_Probe(MPI_ANY_SOURCE, kTagAsk, MPI_COMM_WORLD, &status), "MPI_Probe");
            d.Answer(status.MPI_SOURCE, size);
        }
    } else {
        while (!d.none_left) {
            if (d.answer_request == MPI_REQUEST_NULL) {
                throw Error(ErrorCode::kInternal, "MPI: a run ended unasked");
            }
            const size_t given = d.given.size();
            d.Await();
            if (d.given.size() != given) {
                throw Error(ErrorCode::kInternal,
                            "MPI: rank 0 dealt chunks after the run was played");
            }
        }
    }
    end_wait_seconds_ += SecondsSince(t0);
    std::vector<int> counts(ranks), offsets(ranks);
    size_t total = 0;  // bytes received
    size_t own = 0;    // of them, this rank's own
    double transfer = 0;
    if (!partitioned_) {
        own = send_.size();
        const int64_t own_count = CountOf(own, "one rank's parts of a batch");
        std::vector<int64_t> sizes(ranks);
        Check(MPI_Allgather(&own_count, 1, MPI_INT64_T, sizes.data(), 1, MPI_INT64_T,
                            MPI_COMM_WORLD),
              "MPI_Allgather");
        counts.assign(sizes.begin(), sizes.end());
        total = SetOffsets(counts, &offsets, "a batch's parts");
        // Never shrunk: a buffer as large as the last batch's is reused without being
        // zeroed again or its pages faulted in again.
        if (receive_.size() < total) receive_.resize(total);
        MPI_Barrier(MPI_COMM_WORLD);
        const auto t1 = Clock::now();
        Check(MPI_Allgatherv(send_.data(), int(own), MPI_BYTE, receive_.data(),
                             counts.data(), offsets.data(), MPI_BYTE, MPI_COMM_WORLD),
              "MPI_Allgatherv");
        transfer = SecondsSince(t1);
    } else {
        // Each owner's bytes go to it straight from the buffer Keep filled for it, and a
        // rank's own stay where they are: no buffer joins them for MPI_Alltoallv, which
        // would copy all of them once more (about 3 ms of a 2-rank reduction's 11 at
        // 1,093 patches, where each rank keeps 7 MB a batch).
        const size_t self = size_t(cluster_.rank());
        std::vector<int> send_counts(ranks, 0);
        for (size_t r = 0; r < ranks; ++r) {
            if (r != self) {
                send_counts[r] =
                    CountOf(send_to_[r].size(), "one rank's parts for one owner");
            }
        }
        Check(MPI_Alltoall(send_counts.data(), 1, MPI_INT, counts.data(), 1, MPI_INT,
                           MPI_COMM_WORLD),
              "MPI_Alltoall");
        const size_t received = SetOffsets(counts, &offsets, "a batch's parts for one owner");
        own = send_to_[self].size();
        total = received + own;
        if (receive_.size() < received) receive_.resize(received);
        std::vector<std::span<const char>> to(ranks);
        for (size_t r = 0; r < ranks; ++r) {
            to[r] = {send_to_[r].data(), size_t(send_counts[r])};
        }
        MPI_Barrier(MPI_COMM_WORLD);
        const auto t1 = Clock::now();
        SendAndReceiveAll(to, receive_.data(), counts, offsets, kTagParts);
        transfer = SecondsSince(t1);
    }
    transfer_seconds_ += transfer;
    if (transfer > 0 && total > own) {
        KeepLast(transfers_, {double(total - own), transfer});
    }
    // Where each rank's parts are: this rank's own, partitioned, where Keep put them.
    std::vector<std::span<const char>> from(ranks);
    for (size_t r = 0; r < ranks; ++r) {
        from[r] = {receive_.data() + offsets[r], size_t(counts[r])};
    }
    if (partitioned_) from[size_t(cluster_.rank())] = send_to_[size_t(cluster_.rank())];
    std::vector<ChunkPart> all = ReadParts(chunks, from);
    if (partitioned_ && !balanced_ && counted_ < kBalanceAfter) {
        // The loads Rebalance cuts the owners' ranges by: entries merged per index.
        for (const ChunkPart& p : all) {
            for (const BlockEntry& e : p.entries) ++load_[e.patch];
        }
        ++counted_;
    }
    ++exchanges_;
    bytes_ += total;
    seconds_ += SecondsSince(t0);
    if (probing_ && exchanges_ % kProbeEvery == 0) ProbeLink();
    exchange_end_ = Clock::now();
    return all;
}

void MpiPathShare::SetProbing(bool on) {
    probing_ = on && cluster_.size() > 1;
    if (probing_ && probe_send_.empty()) {
        // Written once, every page with it, before the solve; each probe then finds them
        // as cold as the walks in between leave them.
        const size_t ranks = size_t(cluster_.size());
        probe_send_.assign(LargeProbeMessage(ranks), char(cluster_.rank()));
        probe_receive_.assign(LargeProbeMessage(ranks) * ranks, 0);
    }
}

void MpiPathShare::ProbeLink() {
    const auto t0 = Clock::now();
    const size_t ranks = size_t(cluster_.size()), self = size_t(cluster_.rank());
    // Small and large in turn, the small first.
    const bool large = exchanges_ % (2 * kProbeEvery) == 0;
    const size_t bytes = large ? LargeProbeMessage(ranks) : kProbeSmallBytes;
    const int count = int(bytes);
    std::vector<int> counts(ranks, count), offsets(ranks);
    for (size_t r = 0; r < ranks; ++r) offsets[r] = int(r * bytes);
    // By owner, a message to and from each other rank; a rank's own is neither.
    std::vector<std::span<const char>> to;
    if (partitioned_) {
        to.assign(ranks, {probe_send_.data(), bytes});
        to[self] = {};
        counts[self] = 0;
    }
    MPI_Barrier(MPI_COMM_WORLD);
    const auto t1 = Clock::now();
    if (!partitioned_) {
        Check(MPI_Allgatherv(probe_send_.data(), count, MPI_BYTE, probe_receive_.data(),
                             counts.data(), offsets.data(), MPI_BYTE, MPI_COMM_WORLD),
              "MPI_Allgatherv");
    } else {
        SendAndReceiveAll(to, probe_receive_.data(), counts, offsets, kTagProbe);
    }
    KeepLast(large ? probe_large_ : probe_small_, SecondsSince(t1));
    probe_seconds_ += SecondsSince(t0);
}

MpiPathShare::LinkProbe MpiPathShare::link_probe() const {
    LinkProbe p;
    p.small = int(probe_small_.size());
    p.large = int(probe_large_.size());
    p.seconds = probe_seconds_;
    if (probe_large_.empty()) return p;
    const size_t ranks = size_t(cluster_.size());
    p.alpha = Median(probe_small_);
    const double large = Median(probe_large_);
    if (large <= p.alpha) return p;
    p.bandwidth = double(LargeProbeMessage(ranks) * (ranks - 1)) / (large - p.alpha);
    std::vector<double> ratios;
    for (const Transfer& t : transfers_) {
        ratios.push_back(t.seconds / (p.alpha + t.bytes / p.bandwidth));
        if (ratios.back() >= 0.75 && ratios.back() <= 1.25) ++p.within;
    }
    p.compared = ratios.size();
    if (!ratios.empty()) p.median_ratio = Median(std::move(ratios));
    return p;
}

std::vector<ChunkPart> MpiPathShare::ReadParts(
    uint64_t chunks, const std::vector<std::span<const char>>& from) {
    // Each rank's parts name their chunks: put back into chunk order, every chunk once.
    const size_t ranks = from.size();
    std::vector<ChunkPart> all(chunks);
    std::vector<char> seen(chunks, 0);
    for (size_t r = 0; r < ranks; ++r) {
        const char* bytes = from[r].data();
        const size_t end = from[r].size();
        for (size_t at = 0; at < end;) {
            if (at + sizeof(PartHeader) > end) {
                throw Error(ErrorCode::kInternal,
                            "MPI: rank " + std::to_string(r) + "'s parts are cut short");
            }
            PartHeader h;
            std::memcpy(&h, bytes + at, sizeof h);
            at += sizeof h;
            if (h.chunk >= chunks || seen[h.chunk] ||
                h.entries > (end - at) / sizeof(BlockEntry)) {
                throw Error(ErrorCode::kInternal, "MPI: rank " + std::to_string(r) +
                                                      " sent a bad part for chunk " +
                                                      std::to_string(h.chunk));
            }
            seen[h.chunk] = 1;
            ChunkPart& p = all[h.chunk];
            // Read in place: the entries start at a multiple of 8 bytes of the buffer.
            const auto* first = reinterpret_cast<const BlockEntry*>(bytes + at);
            p.entries = {first, size_t(h.entries)};
            at += h.entries * sizeof(BlockEntry);
            p.stats = h.stats;
            p.replicate = h.replicate;
            p.closes_block = h.closes_block != 0;
        }
    }
    for (uint64_t k = 0; k < chunks; ++k) {
        if (!seen[k]) {
            throw Error(ErrorCode::kInternal,
                        "MPI: no rank sent chunk " + std::to_string(k) + " of the batch");
        }
    }
    return all;
}

MpiPathShare::RankTimes MpiPathShare::times() const {
    RankTimes t;
    t.packing = keep_seconds_;
    t.answer_waits = answer_wait_seconds_;
    t.end_waits = end_wait_seconds_;
    t.exchange = seconds_;
    if (exchanges_ > 0) {
        t.solve = std::chrono::duration<double>(exchange_end_ - first_run_start_).count();
    }
    return t;
}

std::vector<MpiPathShare::RankTimes> MpiPathShare::GatherTimes() {
    constexpr int kFields = 5;
    const RankTimes mine = times();
    const double send[kFields] = {mine.packing, mine.answer_waits, mine.end_waits,
                                  mine.exchange, mine.solve};
    const bool root = cluster_.rank() == 0;
    std::vector<double> all(root ? size_t(kFields) * size_t(cluster_.size()) : 0);
    Check(MPI_Gather(send, kFields, MPI_DOUBLE, all.data(), kFields, MPI_DOUBLE, 0,
                     MPI_COMM_WORLD),
          "MPI_Gather");
    std::vector<RankTimes> times;
    for (size_t at = 0; at < all.size(); at += kFields) {
        times.push_back({all[at], all[at + 1], all[at + 2], all[at + 3], all[at + 4]});
    }
    return times;
}

double MpiPathShare::median_transfer_rate() const {
    if (transfers_.empty()) return 0;
    std::vector<double> rates;
    for (const Transfer& t : transfers_) rates.push_back(t.bytes / t.seconds);
    return Median(std::move(rates));
}

}  // namespace rad::cluster
