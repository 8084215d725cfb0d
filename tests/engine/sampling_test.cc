// The discrete choices a walk makes from uniform numbers: which source (CdfTable) and
// which triangle of a patch (PickTriangle). Both must give exactly the index of a plain
// search, for every u, so that a faster lookup never changes a result.
#include "engine/sampling.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/rng.h"

namespace rad {
namespace {

// What the walk did before the table: the first sum above u, the last index for u past
// all.
size_t Search(const std::vector<double>& cdf, float u) {
    size_t i = size_t(std::upper_bound(cdf.begin(), cdf.end(), double(u)) - cdf.begin());
    return std::min(i, cdf.size() - 1);
}

// Cumulative sums of n random weights, some of them zero (repeated sums), the last set
// to 1.
std::vector<double> RandomCdf(size_t n, uint64_t seed) {
    Pcg32 rng(seed, 3);
    std::vector<double> w(n);
    for (double& x : w)
        x = rng.Uniform() < 0.1f ? 0.0 : std::pow(double(rng.Uniform()), 4);
    w[n - 1] += 1e-3;  // at least one positive weight
    double total = 0;
    for (double x : w) total += x;
    std::vector<double> cdf;
    double acc = 0;
    for (double x : w) cdf.push_back(acc += x / total);
    cdf.back() = 1.0;
    return cdf;
}

TEST(CdfTable, SameIndexAsBinarySearch) {
    for (size_t n : {1u, 2u, 3u, 17u, 1000u, 70000u}) {
        const std::vector<double> cdf = RandomCdf(n, n);
        const CdfTable table(cdf);
        ASSERT_EQ(table.size(), n);
        std::vector<float> us = {0.0f, 1.0f, std::nextafter(1.0f, 0.0f)};
        // The sums themselves and their float neighbours, where a search flips.
        for (double c : cdf) {
            const float f = float(c);
            us.insert(us.end(), {f, std::nextafter(f, 0.0f), std::nextafter(f, 2.0f)});
        }
        // Every slice edge of the guide table (at most 2^16 of them).
        for (int b = 0; b <= 1 << 16; ++b) us.push_back(std::ldexp(float(b), -16));
        Pcg32 rng(7, n);
        for (int k = 0; k < 200000; ++k) us.push_back(rng.Uniform());
        size_t wrong = 0;
        for (float u : us) {
            if (u > 1.0f) continue;
            if (table.Sample(u) != Search(cdf, u)) ++wrong;
        }
        EXPECT_EQ(wrong, 0u) << n << " entries, " << us.size() << " values of u";
    }
}

// Sums that floats hold exactly, one of them between the table's slice edges, and a
// repeated one (a zero weight): a u equal to a sum belongs to the next index, as for the
// search.
TEST(CdfTable, ExactSums) {
    const double between = 0.25 + std::ldexp(1.0, -10);
    const std::vector<double> cdf = {0.125, between, 0.5, 0.5, 1.0};
    const CdfTable table(cdf);
    for (float u : {0.0f, 0.125f, 0.2f, 0.25f, float(between), 0.5f, 0.75f, 1.0f}) {
        EXPECT_EQ(table.Sample(u), Search(cdf, u)) << "u = " << u;
    }
    EXPECT_EQ(table.Sample(float(between)), 2u);
    EXPECT_EQ(table.Sample(0.5f), 4u);  // skips the zero-weight entry
}

TEST(PickTriangle, FollowsTheAreaSums) {
    Triangle t[3];
    t[0].cdf = 0.25f;
    t[1].cdf = 0.75f;
    t[2].cdf = 1.0f;
    EXPECT_EQ(&PickTriangle(t, 0.0f), &t[0]);
    EXPECT_EQ(&PickTriangle(t, std::nextafter(0.25f, 0.0f)), &t[0]);
    EXPECT_EQ(&PickTriangle(t, 0.25f), &t[1]);
    EXPECT_EQ(&PickTriangle(t, 0.75f), &t[2]);
    EXPECT_EQ(&PickTriangle(t, 1.0f), &t[2]);  // a u rounded up to 1 stays in the patch
    // A quad, and a patch of one triangle.
    Triangle q[2];
    q[0].cdf = 0.5f;
    q[1].cdf = 1.0f;
    EXPECT_EQ(&PickTriangle(q, 0.49f), &q[0]);
    EXPECT_EQ(&PickTriangle(q, 0.5f), &q[1]);
    EXPECT_EQ(&PickTriangle(q, 1.0f), &q[1]);
    Triangle one[1];
    EXPECT_EQ(&PickTriangle(one, 1.0f), &one[0]);
    EXPECT_EQ(&PickTriangle(one, 0.0f), &one[0]);
}

// The quasi-random pick chooses by the same area sums and hands on u's position within
// the chosen triangle's slice, always in [0, 1), from the bounds SetAreaFractions stores.
TEST(PickTriangleReusing, RescalesUWithinTheChosenSlice) {
    Triangle t[3];
    const double areas[] = {1, 2, 1};
    SetAreaFractions(t, areas, 4);
    EXPECT_EQ(t[0].cdf, 0.25f);
    EXPECT_EQ(t[1].cdf, 0.75f);
    EXPECT_EQ(t[2].cdf, 1.0f);
    struct Case {
        double u;
        int triangle;
        float rescaled;
    };
    for (const Case& c : {Case{0.0, 0, 0.0f}, Case{0.125, 0, 0.5f}, Case{0.25, 1, 0.0f},
                          Case{0.5, 1, 0.5f}, Case{0.875, 2, 0.5f}}) {
        float a = -1;
        EXPECT_EQ(&PickTriangleReusing(t, c.u, &a), &t[c.triangle]) << "u = " << c.u;
        EXPECT_EQ(a, c.rescaled) << "u = " << c.u;
    }
    // The largest u a 32-bit number makes stays below 1 once rescaled.
    float a = -1;
    EXPECT_EQ(&PickTriangleReusing(t, 0xffffffffp-32, &a), &t[2]);
    EXPECT_LT(a, 1.0f);
    EXPECT_GT(a, 0.999f);
    // Over many u, each triangle's positions fill [0, 1) evenly: their mean is 1/2.
    Pcg32 rng(7, 1);
    double sum[3] = {}, count[3] = {};
    for (int i = 0; i < 100000; ++i) {
        const double u = rng.Uniform();
        const int k = int(&PickTriangleReusing(t, u, &a) - t);
        ASSERT_GE(a, 0.0f);
        ASSERT_LT(a, 1.0f);
        sum[k] += a;
        ++count[k];
    }
    for (int k = 0; k < 3; ++k) {
        // Each mean has a standard deviation below sqrt(1/12 / 25,000) = 0.0018; 0.01 is
        // over 5 of them (false-failure odds below 1e-7 per triangle).
        EXPECT_NEAR(sum[k] / count[k], 0.5, 0.01) << "triangle " << k;
    }
}

}  // namespace
}  // namespace rad
