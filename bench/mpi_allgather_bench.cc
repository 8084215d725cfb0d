// The communication model's two parameters on this machine (README.md, "Running on many
// processes (MPI)"): the time of MPI_Allgatherv, as the MPI solve reduces its parts, for
// per-rank sizes from 8 bytes to 16 MB, after a barrier so that no rank's lateness
// counts. From the smallest size, the latency alpha; from the largest, the bandwidth B at
// which a rank receives the others' bytes: t(S) = alpha + S (K - 1) / B for S bytes sent
// by each of K ranks. Rank 0 prints one line per size and the fitted alpha and B.
//
//   mpirun -n 2 build/bin/mpi_allgather_bench [REPEATS]
#include <mpi.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <vector>

int main(int argc, char** argv) {
    MPI_Init(&argc, &argv);
    int rank = 0, size = 1;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    MPI_Comm_size(MPI_COMM_WORLD, &size);
    const size_t ranks = size_t(size);
    const int repeats = argc > 1 ? std::max(3, std::atoi(argv[1])) : 15;
    const std::vector<int> sizes = {8, 1 << 12, 1 << 16, 1 << 20, 1 << 22, 1 << 24};
    double alpha = 0, bandwidth = 0;
    for (int bytes : sizes) {
        const size_t n = size_t(bytes);
        std::vector<char> send(n, char(rank)), receive(n * ranks);
        std::vector<int> counts(ranks, bytes), offsets(ranks);
        for (int r = 0; r < size; ++r) offsets[size_t(r)] = r * bytes;
        std::vector<double> times;
        for (int k = 0; k < repeats; ++k) {
            MPI_Barrier(MPI_COMM_WORLD);
            const double t0 = MPI_Wtime();
            MPI_Allgatherv(send.data(), bytes, MPI_BYTE, receive.data(), counts.data(),
                           offsets.data(), MPI_BYTE, MPI_COMM_WORLD);
            times.push_back(MPI_Wtime() - t0);
        }
        // The slowest rank's time of each call, then the median over the calls.
        std::vector<double> slowest(times.size());
        MPI_Allreduce(times.data(), slowest.data(), int(times.size()), MPI_DOUBLE, MPI_MAX,
                      MPI_COMM_WORLD);
        std::sort(slowest.begin(), slowest.end());
        const double t = slowest[slowest.size() / 2];
        if (bytes == sizes.front()) alpha = t;
        if (bytes == sizes.back()) bandwidth = double(bytes) * (size - 1) / (t - alpha);
        if (rank == 0) {
            std::printf("allgatherv: %d ranks, %d bytes per rank: %.4g ms (median of %d)\n",
                        size, bytes, t * 1e3, repeats);
        }
    }
    if (rank == 0) {
        std::printf("model: alpha %.4g ms, B %.4g GB/s received per rank\n", alpha * 1e3,
                    bandwidth / 1e9);
    }
    MPI_Finalize();
    return 0;
}
