// The exchange buffers (cluster.h). Their allocator, BufferAllocator: buffers of 2 MiB or
// more come 2 MiB-aligned, so that the kernel can back them with 2 MiB pages, and a
// buffer growing across that size keeps every byte it held, whichever allocation it moves
// between. What fills them by owner, OwnerPacker: each owner gets every part's header and
// exactly the entries of its indices, in order, and an owner of an empty range only the
// headers.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <vector>

#include "cluster/cluster.h"

namespace rad::cluster {
namespace {

TEST(BufferAllocator, LargeBuffersAreAlignedTo2MiB) {
    Bytes large(kLargeBytes);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(large.data()) % kLargeBytes, 0u);
    Bytes odd(3 * kLargeBytes + 17);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(odd.data()) % kLargeBytes, 0u);
}

TEST(BufferAllocator, GrowingAcross2MiBKeepsTheBytes) {
    Bytes b;
    // From a small allocation to large ones, as Keep grows a buffer part by part.
    for (size_t n = 1000; n < 5 * kLargeBytes; n = n * 3 / 2) {
        const size_t had = b.size();
        b.resize(n);
        for (size_t i = had; i < n; ++i) b[i] = char(i * 7 % 251);
    }
    ASSERT_GT(b.size(), kLargeBytes);
    for (size_t i = 0; i < b.size(); ++i) {
        ASSERT_EQ(b[i], char(i * 7 % 251)) << "byte " << i;
    }
    b.resize(10);  // cut back: the capacity stays
    EXPECT_GE(b.capacity(), kLargeBytes);
    EXPECT_EQ(b[9], char(63));
}

// The entries of owner r's buffer, a header of `header` bytes before each part's.
std::vector<uint32_t> PackedIndices(const Bytes& b, size_t header,
                                    const std::vector<size_t>& entries_per_part) {
    std::vector<uint32_t> got;
    size_t at = 0;
    for (size_t n : entries_per_part) {
        at += header;
        for (size_t k = 0; k < n; ++k, at += sizeof(BlockEntry)) {
            BlockEntry e;
            std::memcpy(&e, b.data() + at, sizeof e);
            got.push_back(e.patch);
        }
    }
    EXPECT_EQ(at, b.size());
    return got;
}

TEST(OwnerPacker, EachOwnerGetsAHeaderPerPartAndItsEntriesInOrder) {
    // Three owners of 10 indices, the middle one's range empty (as a cut by load can
    // leave it).
    const std::vector<size_t> bounds = {0, 5, 5, 10};
    EXPECT_EQ(OwnerOfIndex(bounds, 0), 0);
    EXPECT_EQ(OwnerOfIndex(bounds, 4), 0);
    EXPECT_EQ(OwnerOfIndex(bounds, 5), 2);
    EXPECT_EQ(OwnerOfIndex(bounds, 9), 2);
    OwnerPacker packer;
    std::vector<Bytes> to(3);
    packer.Pack({}, bounds, 10, to);
    const size_t header = to[0].size();
    ASSERT_GT(header, 0u);
    for (Bytes& b : to) b.clear();
    const std::vector<BlockEntry> first = {
        {7, 0, {}, {}}, {1, 0, {}, {}}, {9, 0, {}, {}}, {4, 0, {}, {}}, {5, 0, {}, {}}};
    const std::vector<BlockEntry> second = {{3, 0, {}, {}}, {0, 0, {}, {}}};
    packer.Pack({first, true, -1, 0, {}}, bounds, 10, to);
    packer.Pack({second, false, -1, 1, {}}, bounds, 10, to);
    EXPECT_EQ(PackedIndices(to[0], header, {2, 2}), (std::vector<uint32_t>{1, 4, 3, 0}));
    EXPECT_EQ(PackedIndices(to[1], header, {0, 0}), (std::vector<uint32_t>{}));
    EXPECT_EQ(PackedIndices(to[2], header, {3, 0}), (std::vector<uint32_t>{7, 9, 5}));
    // An index past the accumulator's is an internal error, named.
    const std::vector<BlockEntry> bad = {{10, 0, {}, {}}};
    EXPECT_THROW(packer.Pack({bad, false, -1, 2, {}}, bounds, 10, to), Error);
}

}  // namespace
}  // namespace rad::cluster
