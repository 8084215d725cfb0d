// The exchange buffers' allocator (cluster.h, BufferAllocator): buffers of 2 MiB or more
// come 2 MiB-aligned, so that the kernel can back them with 2 MiB pages, and a buffer
// growing across that size keeps every byte it held, whichever allocation it moves
// between.
#include <gtest/gtest.h>

#include <cstdint>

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

}  // namespace
}  // namespace rad::cluster
