// File: sampling.h
// Where a ray leaves a patch and in which direction. A uniform point on the patch and a
// cosine-distributed direction about its normal make the probability that the ray first
// hits patch j exactly the form factor F_ij (README.md, "The method").
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "engine/rng.h"
#include "engine/scene.h"

namespace rad {

// Picks a triangle of a patch with probability proportional to area, given the patch's
// first triangle. The last triangle's cdf is exactly 1, so the scan stops there even for
// a u that rounded up to 1. The first step is taken without a branch: for the common
// two-triangle patch (a quad) the choice is a coin flip that no predictor could guess.
inline const Triangle& PickTriangle(const Triangle* first, float u) {
    const Triangle* t = first;
    t += int(u >= t->cdf) & int(t->cdf < 1.0f);
    while (u >= t->cdf && t->cdf < 1.0f) ++t;
    return *t;
}
inline const Triangle& PickTriangle(const Scene& scene, const Patch& patch, float u) {
    return PickTriangle(scene.triangles().data() + patch.first_triangle, u);
}
// The same pick for a quasi-random u, whose digits are too precious to spend on the
// choice alone: `rescaled` gets u's position within the chosen triangle's slice of [0,
// 1), to place the point on it. The choice compares u in double; the rescaling, by the
// slice's stored bounds (no division in the walk's chain of dependent work), is clamped
// into [0, 1), as float rounding could take it just outside.
[[gnu::always_inline]] inline const Triangle& PickTriangleReusing(const Triangle* first,
                                                                  double u,
                                                                  float* rescaled) {
    const Triangle* t = first;
    t += int(u >= double(t->cdf)) & int(t->cdf < 1.0f);  // no branch, as PickTriangle
    while (u >= double(t->cdf) && t->cdf < 1.0f) ++t;
    *rescaled = std::clamp((float(u) - t->cdf_below) * t->inv_width, 0.0f, 0.99999994f);
    return *t;
}

// Draws an index from a discrete distribution given as its cumulative sums (the last one
// 1): the first index whose cumulative sum exceeds u, as std::upper_bound would find it,
// but in expected constant time. A guide table holds, for each of 2^k equal slices of
// [0, 1), where that search would start; the slices' edges are multiples of 2^-k and so
// exact in float and double, and the answer is bit for bit the binary search's.
class CdfTable {
  public:
    CdfTable() = default;
    explicit CdfTable(std::vector<double> cdf) : cdf_(std::move(cdf)) {
        while (bits_ < 16 && (size_t(1) << bits_) < 2 * cdf_.size()) ++bits_;
        guide_.resize((size_t(1) << bits_) + 1);
        inverse_width_.resize(cdf_.size());
        for (size_t i = 0; i < cdf_.size(); ++i) {
            const double w = cdf_[i] - (i == 0 ? 0.0 : cdf_[i - 1]);
            inverse_width_[i] = w > 0 ? 1 / w : 0;  // an empty slice is never chosen
        }
        for (size_t b = 0; b < guide_.size(); ++b) {
            const double edge = std::ldexp(double(b), -bits_);
            guide_[b] =
                uint32_t(std::upper_bound(cdf_.begin(), cdf_.end(), edge) - cdf_.begin());
        }
    }
    size_t size() const { return cdf_.size(); }
    // u in [0, 1]; a u at or past the last sum gives the last index.
    size_t Sample(float u) const {
        const double x = u;
        size_t i = guide_[size_t(std::min(x, 1.0) * double(size_t(1) << bits_))];
        while (i < cdf_.size() && cdf_[i] <= x) ++i;
        return std::min(i, cdf_.size() - 1);
    }

    // The same draw for a quasi-random u in [0, 1), whose position within the chosen
    // index's slice of [0, 1) is returned in `rescaled`, to be spent on what follows.
    [[gnu::always_inline]] size_t SampleReusing(double u, double* rescaled) const {
        size_t i = guide_[size_t(std::min(u, 1.0) * double(size_t(1) << bits_))];
        while (i < cdf_.size() && cdf_[i] <= u) ++i;
        i = std::min(i, cdf_.size() - 1);
        const double lo = i == 0 ? 0.0 : cdf_[i - 1];
        *rescaled = std::clamp((u - lo) * inverse_width_[i], 0.0, 0x1.fffffffffffffp-1);
        return i;
    }

  private:
    std::vector<double> cdf_;
    std::vector<uint32_t> guide_;
    std::vector<double> inverse_width_;  // 1 / (cdf_[i] - cdf_[i - 1])
    int bits_ = 0;
};

// A uniform point on a triangle (the square-root parameterisation).
inline Vec3 UniformPointOnTriangle(const Triangle& t, float u1, float u2) {
    float s = std::sqrt(u1);
    float b = u2 * s;
    return t.p0 + t.e1 * (s - b) + t.e2 * b;
}

// The direction (x, y, z) in the frame of triangle t (x along its tangent, y along
// normal x tangent, z along its normal), in the scene's frame.
[[gnu::always_inline]] inline Vec3 FromTriangleFrame(const Triangle& t, float x, float y,
                                                     float z) {
    const Vec3 tangent = t.tangent();
    return tangent * x + Cross(t.normal, tangent) * y + t.normal * z;
}

// A direction about the triangle's normal with density cos(theta)/pi: a uniform point of
// the unit disk, by rejection from its square (no trigonometry; 4/pi tries on average),
// lifted onto the hemisphere (Malley's method). Always inlined: it is in the walk's
// innermost loop.
[[gnu::always_inline]] inline Vec3 CosineDirection(const Triangle& t, Pcg32& rng) {
    float x, y, r2;
    do {
        x = 2 * rng.Uniform() - 1;
        y = 2 * rng.Uniform() - 1;
        r2 = x * x + y * y;
    } while (r2 >= 1);
    return FromTriangleFrame(t, x, y, std::sqrt(1 - r2));
}

// The same density from two numbers without rejection (Shirley and Chiu's concentric map
// of the square onto the disk, then lifted): for stratified or quasi-random samples,
// whose structure rejection would scramble.
[[gnu::always_inline]] inline Vec3 CosineDirection(const Triangle& t, float u1, float u2) {
    float a = 2 * u1 - 1, b = 2 * u2 - 1;
    float x = 0, y = 0;
    if (a != 0 || b != 0) {
        // r (cos phi, sin phi) with phi = (pi/4)(b/a) when |a| > |b|; otherwise phi =
        // pi/2 - (pi/4)(a/b), that is r (sin theta, cos theta) for theta = (pi/4)(a/b).
        // Both angles lie in [-pi/4, pi/4], where short polynomials are exact in float.
        const bool wide = std::abs(a) > std::abs(b);
        const float r = wide ? a : b;
        const float theta = float(M_PI / 4) * (wide ? b / a : a / b);
        const float t2 = theta * theta;
        const float s =
            theta *
            (1 + t2 * (-1.0f / 6 + t2 * (1.0f / 120 + t2 * (-1.0f / 5040 + t2 / 362880))));
        const float c =
            1 + t2 * (-0.5f + t2 * (1.0f / 24 + t2 * (-1.0f / 720 + t2 * (1.0f / 40320))));
        x = r * (wide ? c : s);
        y = r * (wide ? s : c);
    }
    return FromTriangleFrame(t, x, y, std::sqrt(std::max(0.0f, 1 - x * x - y * y)));
}

}  // namespace rad
