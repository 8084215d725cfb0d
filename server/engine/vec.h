// File: vec.h
// Small fixed-size vector types for the engine: Vec3 (geometry, float) and Rgb (colour
// quantities: reflectance, emission, weights, scores). Geometry is single precision, as
// Embree stores it; estimates are accumulated in double elsewhere.
#pragma once

#include <algorithm>
#include <cmath>

namespace rad {

struct Vec3 {
    float x = 0, y = 0, z = 0;

    constexpr Vec3() = default;
    constexpr Vec3(float x_, float y_, float z_) : x(x_), y(y_), z(z_) {}

    constexpr float operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
    constexpr Vec3 operator+(const Vec3& o) const { return {x + o.x, y + o.y, z + o.z}; }
    constexpr Vec3 operator-(const Vec3& o) const { return {x - o.x, y - o.y, z - o.z}; }
    constexpr Vec3 operator-() const { return {-x, -y, -z}; }
    constexpr Vec3 operator*(float s) const { return {x * s, y * s, z * s}; }
    constexpr Vec3 operator/(float s) const { return {x / s, y / s, z / s}; }
    Vec3& operator+=(const Vec3& o) {
        x += o.x, y += o.y, z += o.z;
        return *this;
    }
};

constexpr Vec3 operator*(float s, const Vec3& v) { return v * s; }
constexpr float Dot(const Vec3& a, const Vec3& b) {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}
constexpr Vec3 Cross(const Vec3& a, const Vec3& b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline float Length(const Vec3& v) { return std::sqrt(Dot(v, v)); }
inline Vec3 Normalize(const Vec3& v) { return v / Length(v); }
inline Vec3 Min(const Vec3& a, const Vec3& b) {
    return {std::min(a.x, b.x), std::min(a.y, b.y), std::min(a.z, b.z)};
}
inline Vec3 Max(const Vec3& a, const Vec3& b) {
    return {std::max(a.x, b.x), std::max(a.y, b.y), std::max(a.z, b.z)};
}
inline bool IsFinite(const Vec3& v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

// An RGB triple of a colour quantity. Channels are independent everywhere in the method:
// the radiosity system is solved per channel with a shared set of form factors.
template <typename T>
struct RgbT {
    T c[3] = {0, 0, 0};

    constexpr RgbT() = default;
    constexpr RgbT(T r, T g, T b) : c{r, g, b} {}
    constexpr explicit RgbT(T v) : c{v, v, v} {}
    template <typename U>
    constexpr explicit RgbT(const RgbT<U>& o) : c{T(o.c[0]), T(o.c[1]), T(o.c[2])} {}

    constexpr T& operator[](int i) { return c[i]; }
    constexpr T operator[](int i) const { return c[i]; }
    constexpr RgbT operator+(const RgbT& o) const {
        return {c[0] + o.c[0], c[1] + o.c[1], c[2] + o.c[2]};
    }
    constexpr RgbT operator-(const RgbT& o) const {
        return {c[0] - o.c[0], c[1] - o.c[1], c[2] - o.c[2]};
    }
    constexpr RgbT operator*(const RgbT& o) const {
        return {c[0] * o.c[0], c[1] * o.c[1], c[2] * o.c[2]};
    }
    constexpr RgbT operator*(T s) const { return {c[0] * s, c[1] * s, c[2] * s}; }
    constexpr RgbT operator/(T s) const { return {c[0] / s, c[1] / s, c[2] / s}; }
    RgbT& operator+=(const RgbT& o) {
        c[0] += o.c[0], c[1] += o.c[1], c[2] += o.c[2];
        return *this;
    }
    RgbT& operator*=(const RgbT& o) {
        c[0] *= o.c[0], c[1] *= o.c[1], c[2] *= o.c[2];
        return *this;
    }
    constexpr T MaxComponent() const { return std::max(c[0], std::max(c[1], c[2])); }
    constexpr T Sum() const { return c[0] + c[1] + c[2]; }
    constexpr bool IsZero() const { return c[0] == 0 && c[1] == 0 && c[2] == 0; }
};

using Rgb = RgbT<float>;
using RgbD = RgbT<double>;

}  // namespace rad
