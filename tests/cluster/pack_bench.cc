// File: tests/cluster/pack_bench.cc
// The communication model's packing cost (README.md, "What scales and what does not"):
// the thread-seconds per entry that a rank spends packing its chunks' parts for their
// owners as the chunks end (MpiPathShare::Keep by owner, that is OwnerPacker::Pack), on
// its pipeline's serial stage while its other threads walk. Each case is one batch of a
// rank's parts: P parts of E entries each, at patches drawn uniformly from the scene (at
// 10^6 patches almost every hit is a patch of its own), packed for K owners of equal
// ranges into buffers that are cleared between batches and keep their capacity, as the
// exchange's are. The cases:
//   64 ranks at 10^6 patches: a chunk's 2,000 entries split 64 ways, the owner found in
//     6 halving steps (the model's case, not measurable on this machine's 2 cores);
//   2 ranks at 94,224 patches: parts of 1,800 entries, 2 owners (the machine's own MPI
//     runs, where the solve's report times the packing too).
// The last batch's buffers are checked against the parts: each owner got a header per
// part and exactly the entries of its range, in the parts' order. Not a test of speed:
// the figures depend on the machine.
//
//   pack_bench [--quick]
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "bench_util.h"
#include "cluster/cluster.h"

namespace {

struct Case {
    const char* name;
    size_t patches;
    size_t owners;
    size_t per_part;  // entries
};

// Exits with a message unless to[r] holds, for each part in order, a header of
// `header` bytes and the part's entries of owner r's indices.
void Check(const std::vector<rad::ChunkPart>& parts, const std::vector<size_t>& bounds,
           const std::vector<rad::cluster::Bytes>& to, size_t header) {
    for (size_t r = 0; r + 1 < bounds.size(); ++r) {
        size_t at = 0;
        for (const rad::ChunkPart& p : parts) {
            at += header;
            for (const rad::BlockEntry& e : p.entries) {
                if (e.patch < bounds[r] || e.patch >= bounds[r + 1]) continue;
                rad::BlockEntry got;
                if (at + sizeof got > to[r].size()) {
                    std::fprintf(stderr, "pack_bench: owner %zu's buffer ends early\n",
                                 r);
                    std::exit(1);
                }
                std::memcpy(&got, to[r].data() + at, sizeof got);
                if (got.patch != e.patch || got.sum[0] != e.sum[0]) {
                    std::fprintf(stderr, "pack_bench: owner %zu got index %u for %u\n", r,
                                 got.patch, e.patch);
                    std::exit(1);
                }
                at += sizeof got;
            }
        }
        if (at != to[r].size()) {
            std::fprintf(stderr, "pack_bench: owner %zu got %zu bytes, not %zu\n", r,
                         to[r].size(), at);
            std::exit(1);
        }
    }
}

// Thread-nanoseconds per entry of packing `parts` parts of c.per_part entries, the
// median of `repeats` batches (after one that touches the buffers' pages first).
double NsPerEntry(const Case& c, size_t parts, int repeats) {
    const std::vector<rad::BlockEntry> entries =
        rad::testing::RandomEntries(parts * c.per_part, c.patches);
    std::vector<rad::ChunkPart> chunk_parts(parts);
    for (size_t p = 0; p < parts; ++p) {
        chunk_parts[p].entries = {entries.data() + p * c.per_part, c.per_part};
        chunk_parts[p].chunk = p;
        chunk_parts[p].closes_block = true;
    }
    std::vector<size_t> bounds(c.owners + 1);
    for (size_t r = 0; r <= c.owners; ++r) bounds[r] = r * c.patches / c.owners;
    rad::cluster::OwnerPacker packer;
    std::vector<rad::cluster::Bytes> to(c.owners);
    // A header's size: what an empty part packs to.
    packer.Pack({}, bounds, c.patches, to);
    const size_t header = to[0].size();
    const double ns = rad::testing::MedianNsPerEntry(repeats, entries.size(), [&] {
        for (rad::cluster::Bytes& b : to) b.clear();
        for (const rad::ChunkPart& p : chunk_parts) packer.Pack(p, bounds, c.patches, to);
    });
    Check(chunk_parts, bounds, to, header);
    return ns;
}

}  // namespace

int main(int argc, char** argv) {
    const bool quick = argc > 1 && std::strcmp(argv[1], "--quick") == 0;
    const Case cases[] = {
        {"64 ranks, 10^6 patches", 1000000, 64, 2000},
        {"2 ranks, 94,224 patches", 94224, 2, 1800},
    };
    // About 2.4 million entries a batch (a 0.2 s batch of 16 threads brings a rank 2.3
    // million at 10^6 patches), 1,000 times fewer with --quick.
    const size_t entries = quick ? 2400 : 2400000;
    const int repeats = quick ? 1 : 5;
    for (const Case& c : cases) {
        const size_t parts = std::max<size_t>(1, entries / c.per_part);
        std::printf(
            "pack_bench: %s, %zu parts of %zu entries for %zu owners: %.3g ns an "
            "entry\n",
            c.name, parts, c.per_part, c.owners, NsPerEntry(c, parts, repeats));
    }
    return 0;
}
