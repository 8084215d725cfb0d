// The communication model's two parameters on this machine (README.md, "Running on many
// processes (MPI)"), for each of the two exchanges the MPI solve reduces its parts with,
// for per-rank sizes from 8 bytes to 16 MB, after a barrier so that no rank's lateness
// counts:
//   all-gathered  MPI_Allgatherv: every rank receives every rank's bytes, its own too;
//   by owner      point-to-point: every rank sends the same bytes to each other rank
//                 (MPI_Isend, MPI_Irecv, MPI_Waitall), and keeps its own where they are.
// From the smallest size, the latency alpha; from the largest, the bandwidth B at which a
// rank receives the others' bytes: t(S) = alpha + S (K - 1) / B for S bytes from each of
// the K - 1 others. Rank 0 prints one line per exchange and size, and the fitted alpha
// and B of each.
//
// A solve's reduction finds its buffers cold, after a batch of walks and packing, where
// back-to-back repeats find theirs warm: before each timed exchange every rank here reads
// and writes words at random over 256 MiB (Disturb). On the AMD EPYC VM of 2026-12-17,
// 8 MB per rank by owner then took 1.26-1.37 ms instead of 0.96, as a solve's reductions
// of 6.5-6.9 MB took 1.2-1.8 ms (the same messages sent again at once 1.0-1.3). Later
// that day the disturbed exchange took 0.91-0.99 ms again while the solves' stayed slow;
// README.md, "Running on many processes (MPI)", says what was ruled out.
//
//   mpirun -n 2 build/bin/mpi_exchange_bench [REPEATS]
#include <mpi.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <vector>

namespace {

// Reads and writes 250,000 words at random over 256 MiB (about 25 ms), so that what the
// exchange touches next is out of the caches and the TLB as after a batch of walks.
// Returns what it read, for the caller to keep so that no read is dropped.
uint64_t Disturb() {
    static std::vector<uint64_t> words(size_t(32) << 20);
    static uint64_t x = 0x9e3779b97f4a7c15ull;  // xorshift64's state
    uint64_t read = 0;
    for (int i = 0; i < 250000; ++i) {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        uint64_t& w = words[x % words.size()];
        read += w;
        w = x;
    }
    return read;
}

// The median over `repeats` calls of the slowest rank's time of one call of `exchange`,
// each after Disturb().
double MedianTime(int repeats, const std::function<void()>& exchange) {
    static volatile uint64_t kept = 0;
    std::vector<double> times;
    for (int k = 0; k < repeats; ++k) {
        kept = kept + Disturb();
        MPI_Barrier(MPI_COMM_WORLD);
        const double t0 = MPI_Wtime();
        exchange();
        times.push_back(MPI_Wtime() - t0);
    }
    std::vector<double> slowest(times.size());
    MPI_Allreduce(times.data(), slowest.data(), int(times.size()), MPI_DOUBLE, MPI_MAX,
                  MPI_COMM_WORLD);
    std::sort(slowest.begin(), slowest.end());
    return slowest[slowest.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
    MPI_Init(&argc, &argv);
    int rank = 0, size = 1;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    MPI_Comm_size(MPI_COMM_WORLD, &size);
    const size_t ranks = size_t(size);
    const int repeats = argc > 1 ? std::max(3, std::atoi(argv[1])) : 15;
    const std::vector<int> sizes = {8,       1 << 12, 1 << 16, 1 << 20,
                                    1 << 21, 1 << 22, 1 << 23, 1 << 24};
    struct Fit {
        const char* name;
        double alpha = 0, bandwidth = 0;
    };
    Fit fits[2] = {{"allgatherv"}, {"point-to-point"}};
    for (int bytes : sizes) {
        const size_t n = size_t(bytes);
        std::vector<char> send(n, char(rank)), receive(n * ranks);
        std::vector<int> counts(ranks, bytes), offsets(ranks);
        for (int r = 0; r < size; ++r) offsets[size_t(r)] = r * bytes;
        std::vector<MPI_Request> requests;
        const double t[2] = {
            MedianTime(repeats,
                       [&] {
                           MPI_Allgatherv(send.data(), bytes, MPI_BYTE, receive.data(),
                                          counts.data(), offsets.data(), MPI_BYTE,
                                          MPI_COMM_WORLD);
                       }),
            MedianTime(repeats, [&] {
                requests.assign(2 * (ranks - 1), MPI_REQUEST_NULL);
                size_t k = 0;
                for (int r = 0; r < size; ++r) {
                    if (r == rank) continue;
                    MPI_Irecv(receive.data() + offsets[size_t(r)], bytes, MPI_BYTE, r, 0,
                              MPI_COMM_WORLD, &requests[k++]);
                }
                for (int r = 0; r < size; ++r) {
                    if (r == rank) continue;
                    MPI_Isend(send.data(), bytes, MPI_BYTE, r, 0, MPI_COMM_WORLD,
                              &requests[k++]);
                }
                MPI_Waitall(int(k), requests.data(), MPI_STATUSES_IGNORE);
            })};
        for (int e = 0; e < 2; ++e) {
            Fit& f = fits[e];
            if (bytes == sizes.front()) f.alpha = t[e];
            if (bytes == sizes.back()) {
                f.bandwidth = double(bytes) * (size - 1) / (t[e] - f.alpha);
            }
            if (rank == 0) {
                std::printf("%s: %d ranks, %d bytes per rank: %.4g ms (median of %d)\n",
                            f.name, size, bytes, t[e] * 1e3, repeats);
            }
        }
    }
    if (rank == 0) {
        for (const Fit& f : fits) {
            std::printf("model (%s): alpha %.4g ms, B %.4g GB/s received per rank\n",
                        f.name, f.alpha * 1e3, f.bandwidth / 1e9);
        }
    }
    MPI_Finalize();
    return 0;
}
