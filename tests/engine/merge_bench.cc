// File: tests/engine/merge_bench.cc
// The communication model's merging cost m (README.md, "What scales and what does not"):
// the thread-seconds per entry that an owner spends adding a batch's parts to its range
// of patches (Accumulator::AddBlockParts), splitting the entries among its tasks
// included. Each case is one batch's parts for one owner: P parts (a block's entries for
// the owner's range, one part per block, each closing its block, randomizations in turn
// as quasi-random blocks are) of E entries each, at patches drawn uniformly from the
// range (at 10^6 patches almost every hit is a patch of its own), added by T tasks. The
// tasks run on one thread, one after another, so the time over the entries is what they
// cost a rank's threads together; on T threads each takes 1/T of it. The cases:
//   64 ranks of 16 threads at 10^6 patches: each owner 10^6 / 64 patches, a block's
//     2,000 entries split 64 ways (and the same on 1 task: the adding alone);
//   one process at 10^6 patches, which adds each chunk's part as it ends (AddBlockPart),
//     on its pipeline's serial stage, while its other threads walk: the baseline;
//   2 ranks of 1 thread at 94,224 patches (the machine's own MPI runs), and one process.
// Not a test: the figures depend on the machine.
//
//   merge_bench [--quick]
#include <tbb/task_arena.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "bench_util.h"
#include "engine/accumulator.h"

namespace {

struct Case {
    const char* name;
    size_t patches;   // the accumulator's
    size_t range;     // the owner's, from index 0
    size_t per_part;  // entries
    int tasks;        // 0: part by part (AddBlockPart), as one process merges each chunk
};

// Thread-seconds per entry of adding `parts` parts of c.per_part entries, the median of
// `repeats` batches, each added again to the same accumulator (after one that touches
// its pages first).
double NsPerEntry(const Case& c, size_t parts, int repeats) {
    const std::vector<rad::BlockEntry> entries =
        rad::testing::RandomEntries(parts * c.per_part, c.range);
    std::vector<rad::BlockPart> blocks(parts);
    for (size_t p = 0; p < parts; ++p) {
        blocks[p] = {{entries.data() + p * c.per_part, c.per_part},
                     true,
                     int(p % rad::kRqmcReplicates)};
    }
    rad::Accumulator acc(c.patches);
    tbb::task_arena one(1);
    return rad::testing::MedianNsPerEntry(repeats, entries.size(), [&] {
        one.execute([&] {
            if (c.tasks > 0) {
                acc.AddBlockParts(blocks, 0, c.range, c.tasks);
            } else {
                for (const rad::BlockPart& b : blocks) {
                    acc.AddBlockPart(b.entries, b.closes_block, b.replicate);
                }
            }
        });
    });
}

}  // namespace

int main(int argc, char** argv) {
    const bool quick = argc > 1 && std::strcmp(argv[1], "--quick") == 0;
    const Case cases[] = {
        {"64 ranks x 16 threads, 10^6 patches: an owner's 15,625", 1000000, 15625, 31,
         16},
        {"64 ranks x 16 threads, 10^6 patches: an owner's 15,625", 1000000, 15625, 31, 1},
        {"one process, 10^6 patches: all of them", 1000000, 1000000, 2000, 0},
        {"2 ranks x 1 thread, 94,224 patches: an owner's 47,112", 94224, 47112, 900, 1},
        {"one process, 94,224 patches: all of them", 94224, 94224, 1800, 0},
    };
    // About 2.4 million entries a batch (a 0.2 s batch of 64 x 16 threads brings an owner
    // 2.2 million), 1,000 times fewer with --quick.
    const size_t entries = quick ? 2400 : 2400000;
    const int repeats = quick ? 1 : 5;
    for (const Case& c : cases) {
        const size_t parts = std::max<size_t>(1, entries / c.per_part);
        std::printf("merge_bench: %s, %zu parts of %zu entries, %s: %.3g ns an entry\n",
                    c.name, parts, c.per_part,
                    c.tasks == 0   ? "part by part"
                    : c.tasks == 1 ? "1 task"
                                   : (std::to_string(c.tasks) + " tasks").c_str(),
                    NsPerEntry(c, parts, repeats));
    }
    return 0;
}
