#include "cluster/cluster.h"

#include <mpi.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <limits>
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

// Parts travel as raw bytes: every rank is the same program on the same architecture
// (an MPI job of one binary), so the doubles arrive exactly as they left.
static_assert(std::is_trivially_copyable_v<BlockEntry>);
static_assert(std::is_trivially_copyable_v<WalkStats>);

struct PartHeader {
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

void Append(std::vector<char>& out, const void* p, size_t n) {
    const char* c = static_cast<const char*>(p);
    out.insert(out.end(), c, c + n);
}

}  // namespace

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
    // In pieces: one call carries at most 2^31 - 1 bytes.
    constexpr uint64_t kPiece = uint64_t(1) << 30;
    for (uint64_t at = 0; at < length; at += kPiece) {
        const int n = int(std::min(kPiece, length - at));
        Check(MPI_Bcast(bytes.data() + at, n, MPI_CHAR, 0, MPI_COMM_WORLD), "MPI_Bcast");
    }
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

bool MpiPathShare::Plays(uint64_t chunk) const {
    if (!started_) {
        started_ = true;
        run_start_ = Clock::now();
        if (exchanges_ > 0) {
            boundary_seconds_ +=
                std::chrono::duration<double>(run_start_ - exchange_end_).count();
        }
        owners_.clear();
        credit_.assign(rates_.size(), 0.0);
    }
    double total = 0;
    for (double r : rates_) total += r;
    while (owners_.size() <= chunk) {
        // Every rank gains its rate; the richest (the lowest rank of equals) plays the
        // chunk and pays the sum. Over n chunks rank r plays n rate_r / total of them,
        // spread evenly through the run.
        size_t best = 0;
        for (size_t r = 0; r < rates_.size(); ++r) {
            credit_[r] += rates_[r];
            if (credit_[r] > credit_[best]) best = r;
        }
        credit_[best] -= total;
        owners_.push_back(int(best));
    }
    return owners_[chunk] == cluster_.rank();
}

void MpiPathShare::Keep(const ChunkPart& part) {
    if (kept_ == 0) {
        send_.clear();
        kept_paths_ = 0;
    }
    PartHeader h{};
    h.entries = part.entries.size();
    h.stats = part.stats;
    h.replicate = part.replicate;
    h.closes_block = part.closes_block ? 1 : 0;
    Append(send_, &h, sizeof h);
    Append(send_, part.entries.data(), part.entries.size() * sizeof(BlockEntry));
    ++kept_;
    kept_paths_ += part.stats.paths;
}

std::vector<ChunkPart> MpiPathShare::Exchange(uint64_t chunks) {
    const auto t0 = Clock::now();
    // This rank's rate in the run, for the next one's deal.
    const uint64_t paths = kept_paths_;
    const double seconds =
        started_ ? std::chrono::duration<double>(t0 - run_start_).count() : 0;
    if (chunks > 0) Plays(chunks - 1);  // every chunk's rank, for the unpacking below
    started_ = false;
    if (kept_ == 0) send_.clear();  // a run in which this rank played nothing
    kept_ = 0;
    const int size = cluster_.size();
    const size_t ranks = size_t(size);
    struct Sizes {
        int64_t bytes;
        double rate;  // paths per second, 0 when not measured
    };
    const Sizes own{CountOf(send_.size(), "one rank's parts of a batch"),
                    paths > 0 && seconds > 0 ? double(paths) / seconds : 0.0};
    const int count = int(own.bytes);
    std::vector<Sizes> sizes(ranks);
    Check(MPI_Allgather(&own, int(sizeof own), MPI_BYTE, sizes.data(), int(sizeof own),
                        MPI_BYTE, MPI_COMM_WORLD),
          "MPI_Allgather");
    std::vector<int> counts(ranks), offsets(ranks);
    bool measured = true;
    for (size_t r = 0; r < ranks; ++r) {
        counts[r] = int(sizes[r].bytes);
        measured = measured && sizes[r].rate > 0;
    }
    // Every rank sees the same rates, so every rank deals the next run alike.
    if (measured) {
        for (size_t r = 0; r < ranks; ++r) rates_[r] = sizes[r].rate;
    }
    size_t total = 0;
    for (int r = 0; r < size; ++r) {
        offsets[size_t(r)] = CountOf(total, "a batch's parts");
        total += size_t(counts[size_t(r)]);
    }
    CountOf(total, "a batch's parts");
    // Never shrunk: a buffer as large as the last batch's is reused without being
    // zeroed again or its pages faulted in again.
    if (receive_.size() < total) receive_.resize(total);
    MPI_Barrier(MPI_COMM_WORLD);
    const auto t1 = Clock::now();
    Check(MPI_Allgatherv(send_.data(), count, MPI_BYTE, receive_.data(), counts.data(),
                         offsets.data(), MPI_BYTE, MPI_COMM_WORLD),
          "MPI_Allgatherv");
    const double transfer = SecondsSince(t1);
    transfer_seconds_ += transfer;
    if (transfer > 0 && total > send_.size()) {
        transfer_rates_.push_back(double(total - send_.size()) / transfer);
    }

    // Each rank's parts are its chunks in order: dealt back into chunk order.
    std::vector<size_t> at(ranks);
    for (int r = 0; r < size; ++r) at[size_t(r)] = size_t(offsets[size_t(r)]);
    std::vector<ChunkPart> all(chunks);
    for (uint64_t k = 0; k < chunks; ++k) {
        const size_t r = size_t(owners_[k]);
        const size_t end = size_t(offsets[r]) + size_t(counts[r]);
        if (at[r] + sizeof(PartHeader) > end) {
            throw Error(ErrorCode::kInternal,
                        "MPI: rank " + std::to_string(r) + " sent fewer parts than chunk " +
                            std::to_string(k) + " of the batch needs");
        }
        PartHeader h;
        std::memcpy(&h, receive_.data() + at[r], sizeof h);
        at[r] += sizeof h;
        if (h.entries > (end - at[r]) / sizeof(BlockEntry)) {
            throw Error(ErrorCode::kInternal, "MPI: rank " + std::to_string(r) +
                                                  "'s part of chunk " + std::to_string(k) +
                                                  " is cut short");
        }
        ChunkPart& p = all[k];
        // Read in place: the entries start at a multiple of 8 bytes of the buffer.
        const auto* first = reinterpret_cast<const BlockEntry*>(receive_.data() + at[r]);
        p.entries = {first, size_t(h.entries)};
        at[r] += h.entries * sizeof(BlockEntry);
        p.stats = h.stats;
        p.replicate = h.replicate;
        p.closes_block = h.closes_block != 0;
    }
    ++exchanges_;
    bytes_ += total;
    exchange_end_ = Clock::now();
    seconds_ += std::chrono::duration<double>(exchange_end_ - t0).count();
    return all;
}

double MpiPathShare::median_transfer_rate() const {
    if (transfer_rates_.empty()) return 0;
    std::vector<double> rates = transfer_rates_;
    const auto middle = rates.begin() + std::ptrdiff_t(rates.size() / 2);
    std::nth_element(rates.begin(), middle, rates.end());
    return *middle;
}

}  // namespace rad::cluster
