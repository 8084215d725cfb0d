// File: sampling.h
// Where a ray leaves a patch and in which direction. A uniform point on the patch and a
// cosine-distributed direction about its normal make the probability that the ray first
// hits patch j exactly the form factor F_ij (README.md, "The method").
#pragma once

#include <cmath>

#include "engine/rng.h"
#include "engine/scene.h"

namespace rad {

// Picks a triangle of `patch` with probability proportional to area.
inline const Triangle& PickTriangle(const Scene& scene, const Patch& patch, float u) {
    const Triangle* t = scene.triangles().data() + patch.first_triangle;
    uint32_t k = 0;
    while (k + 1 < patch.triangle_count && u >= t[k].cdf) ++k;
    return t[k];
}

// A uniform point on a triangle (the square-root parameterisation).
inline Vec3 UniformPointOnTriangle(const Triangle& t, float u1, float u2) {
    float s = std::sqrt(u1);
    float b = u2 * s;
    return t.p0 + t.e1 * (s - b) + t.e2 * b;
}

// A direction about the triangle's normal with density cos(theta)/pi (Malley's method).
inline Vec3 CosineDirection(const Triangle& t, float u1, float u2) {
    float r = std::sqrt(u1);
    float phi = 2 * float(M_PI) * u2;
    float z = std::sqrt(std::max(0.0f, 1 - u1));
    return t.tangent * (r * std::cos(phi)) + t.bitangent * (r * std::sin(phi)) + t.normal * z;
}

}  // namespace rad
