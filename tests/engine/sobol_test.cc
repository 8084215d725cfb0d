// The quasi-random points of the walks (engine/sobol.h): the Sobol' sequence's nets, and
// the digital shift's promises, that it keeps every net a net while making each point
// uniform and independent randomizations independent.
#include "engine/sobol.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/rng.h"
#include "engine/sampling.h"

namespace rad {
namespace {

using Point = std::array<uint32_t, kSobolDims>;

std::vector<Point> Points(uint32_t first, uint32_t n) {
    std::vector<Point> p(n);
    for (uint32_t k = 0; k < n; ++k) SobolPoint(Sobol(), first + k, p[k]);
    return p;
}

// The t of the 2D projection (d1, d2) of 2^m points: the smallest t such that every
// elementary box of area 2^(t-m) (2^a by 2^b cells, a + b = m - t) holds 2^t of them.
int TValue(const std::vector<Point>& points, int d1, int d2, int m) {
    for (int t = 0; t <= m; ++t) {
        const int q = m - t;
        bool net = true;
        for (int a = 0; a <= q && net; ++a) {
            const int b = q - a;
            std::vector<int> count(size_t(1) << q, 0);
            for (const Point& p : points) {
                const uint32_t x = a ? p[d1] >> (32 - a) : 0;
                const uint32_t y = b ? p[d2] >> (32 - b) : 0;
                ++count[(x << b) | y];
            }
            for (int c : count) net &= c == (1 << t);
        }
        if (net) return t;
    }
    return m;
}

TEST(Sobol, EveryDimensionStratifiesEveryBlockOfPowerOfTwoPoints) {
    // 2^m points from a multiple of 2^m: one in each interval of width 2^-m.
    for (int m : {1, 4, 10, 14}) {
        const uint32_t n = 1u << m;
        const std::vector<Point> points = Points(3 * n, n);
        for (int d = 0; d < kSobolDims; ++d) {
            std::vector<int> count(n, 0);
            for (const Point& p : points) ++count[p[d] >> (32 - m)];
            for (uint32_t c = 0; c < n; ++c) {
                ASSERT_EQ(count[c], 1) << "dimension " << d << ", m = " << m;
            }
        }
    }
}

TEST(Sobol, TwoDimensionalProjectionsAreGoodNets) {
    // The first two dimensions are a (0, 2)-sequence; every pair of the table makes a
    // (t, 12, 2)-net with t <= 5, and t averages below 2.5 (2.38 for this table; random
    // initial direction numbers give pairs with t of 8 or more).
    const int m = 12;
    const std::vector<Point> points = Points(0, 1u << m);
    EXPECT_EQ(TValue(points, 0, 1, m), 0);
    int worst = 0, sum = 0, pairs = 0;
    for (int i = 0; i < kSobolDims; ++i) {
        for (int j = i + 1; j < kSobolDims; ++j) {
            const int t = TValue(points, i, j, m);
            worst = std::max(worst, t);
            sum += t;
            ++pairs;
        }
    }
    EXPECT_LE(worst, 5);
    EXPECT_LT(double(sum) / pairs, 2.5);
}

TEST(Sobol, ShiftKeepsNetsAndStrata) {
    // A digital shift maps elementary intervals onto elementary intervals, so a
    // projection's t is unchanged and 1D strata stay one point each.
    const int m = 10;
    const std::vector<Point> points = Points(1u << m, 1u << m);
    for (uint64_t seed : {1ULL, 0xdeadbeefcafeULL, 77777ULL}) {
        std::vector<Point> scrambled = points;
        for (Point& p : scrambled) {
            for (int d = 0; d < kSobolDims; ++d) p[d] ^= DigitalShift(seed, 2, d, 0);
        }
        for (auto [i, j] : {std::pair{0, 1}, {2, 3}, {5, 9}, {1, 23}}) {
            EXPECT_EQ(TValue(scrambled, i, j, m), TValue(points, i, j, m))
                << "dimensions " << i << ", " << j << ", seed " << seed;
        }
        for (int d = 0; d < kSobolDims; ++d) {
            std::vector<int> count(1u << m, 0);
            for (const Point& p : scrambled) ++count[p[d] >> (32 - m)];
            for (int c : count) ASSERT_EQ(c, 1) << "dimension " << d;
        }
    }
}

// Pearson's chi-square over `bins` equally likely cells of `counts`.
double ChiSquare(const std::vector<int>& counts, double expected) {
    double x2 = 0;
    for (int c : counts) x2 += (c - expected) * (c - expected) / expected;
    return x2;
}

TEST(Sobol, ShiftedPointIsUniformOverSeeds) {
    // One point, many seeds: each coordinate must be uniform on [0, 1) (64 cells). With
    // 63 degrees of freedom the chi-square's 1e-6 upper quantile is about 128; the test
    // asserts 130 for each of 24 dimensions x 3 points (false failure odds < 1e-4).
    const int kKeys = 1 << 16, kBins = 64;
    for (uint32_t index : {0u, 1u, 12345u}) {
        Point p;
        SobolPoint(Sobol(), index, p);
        for (int d = 0; d < kSobolDims; ++d) {
            std::vector<int> count(kBins, 0);
            for (int k = 0; k < kKeys; ++k) {
                ++count[(p[d] ^ DigitalShift(uint64_t(k), 0, d, 0)) >> 26];
            }
            EXPECT_LT(ChiSquare(count, double(kKeys) / kBins), 130)
                << "point " << index << ", dimension " << d;
        }
    }
}

TEST(Sobol, IndependentRandomizationsGiveIndependentCoordinates) {
    // The same coordinate under the shifts of two randomizations (of one seed, for many
    // seeds): the pair must be uniform on the unit square (8 x 8 cells, 63 degrees of
    // freedom, threshold 130 as above), and so must a point's two dimensions under one
    // randomization.
    const int kKeys = 1 << 16;
    Point p;
    SobolPoint(Sobol(), 777, p);
    for (int d : {0, 1, 7, 23}) {
        std::vector<int> across(64, 0), within(64, 0);
        for (int k = 0; k < kKeys; ++k) {
            const uint64_t seed = uint64_t(k);
            const uint32_t x = p[d] ^ DigitalShift(seed, 3, d, 0);
            const uint32_t y = p[d] ^ DigitalShift(seed, 4, d, 0);
            ++across[(x >> 29) * 8 + (y >> 29)];
            const int e = (d + 1) % kSobolDims;
            const uint32_t z = p[e] ^ DigitalShift(seed, 3, e, 0);
            ++within[(x >> 29) * 8 + (z >> 29)];
        }
        EXPECT_LT(ChiSquare(across, kKeys / 64.0), 130) << "dimension " << d;
        EXPECT_LT(ChiSquare(within, kKeys / 64.0), 130) << "dimension " << d;
    }
}

TEST(Sobol, ReusedDigitsChooseLikeAPlainSearchAndStayUniform) {
    // CdfTable::SampleReusing picks the index a plain draw would, and what it leaves of
    // u is uniform within the slice: u = lo + rescaled (hi - lo).
    const std::vector<double> cdf = {0.25, 0.25, 0.7, 1.0};
    CdfTable table(cdf);
    Pcg32 rng(5, 9);
    for (int k = 0; k < 10000; ++k) {
        const double u = double(rng.Next()) * 0x1p-32;
        double rescaled;
        const size_t i = table.SampleReusing(u, &rescaled);
        const size_t want =
            size_t(std::upper_bound(cdf.begin(), cdf.end(), u) - cdf.begin());
        ASSERT_EQ(i, want);
        ASSERT_NE(i, 1u);  // an empty slice is never chosen
        const double lo = i == 0 ? 0 : cdf[i - 1], hi = cdf[i];
        EXPECT_GE(u, lo);
        EXPECT_LT(u, hi);
        EXPECT_NEAR(lo + rescaled * (hi - lo), u, 1e-12);
        EXPECT_GE(rescaled, 0.0);
        EXPECT_LT(rescaled, 1.0);
    }
}

}  // namespace
}  // namespace rad
