#include "engine/sobol.h"

namespace rad {
namespace {

// Dimensions 1 .. kSobolDims - 1: the primitive polynomial x^s + a_1 x^(s-1) + ... +
// a_(s-1) x + 1 as its degree s and the bits a_1 .. a_(s-1) (a_1 the highest), and the
// initial direction numbers m_1 .. m_s (m_k odd, below 2^k).
struct Polynomial {
    int degree;
    uint32_t a;
    uint32_t m[8];
};
constexpr Polynomial kPolynomials[kSobolDims - 1] = {
    {1, 0, {1}},
    {2, 1, {1, 3}},
    {3, 1, {1, 3, 1}},
    {3, 2, {1, 1, 1}},
    {4, 1, {1, 1, 3, 3}},
    {4, 4, {1, 3, 5, 13}},
    {5, 2, {1, 1, 5, 5, 17}},
    {5, 4, {1, 1, 5, 5, 5}},
    {5, 7, {1, 1, 7, 11, 19}},
    {5, 11, {1, 1, 5, 1, 1}},
    {5, 13, {1, 1, 1, 3, 11}},
    {5, 14, {1, 3, 5, 5, 31}},
    {6, 1, {1, 3, 3, 9, 7, 49}},
    {6, 13, {1, 1, 1, 15, 21, 21}},
    {6, 16, {1, 3, 1, 13, 27, 49}},
    {6, 19, {1, 1, 1, 15, 7, 5}},
    {6, 22, {1, 3, 1, 15, 13, 25}},
    {6, 25, {1, 1, 5, 5, 19, 61}},
    {7, 1, {1, 3, 7, 11, 23, 15, 103}},
    {7, 4, {1, 3, 7, 13, 13, 15, 69}},
    {7, 7, {1, 1, 3, 13, 7, 35, 63}},
    {7, 8, {1, 3, 5, 9, 1, 25, 53}},
    {7, 14, {1, 3, 1, 13, 9, 35, 107}},
};

SobolMatrix Build() {
    SobolMatrix out;
    for (int b = 0; b < 32; ++b) out.rows[b][0] = 1u << (31 - b);
    for (int d = 1; d < kSobolDims; ++d) {
        const Polynomial& p = kPolynomials[d - 1];
        const int s = p.degree;
        // m_k for k = 1 .. 32 by the recurrence m_k = 2 a_1 m_(k-1) ^ 4 a_2 m_(k-2) ^
        // ... ^ 2^s m_(k-s) ^ m_(k-s); the direction number v_k = m_k / 2^k.
        uint64_t m[33] = {};
        for (int k = 1; k <= s; ++k) m[k] = p.m[k - 1];
        for (int k = s + 1; k <= 32; ++k) {
            uint64_t v = m[k - s] ^ (m[k - s] << s);
            for (int j = 1; j < s; ++j) {
                if ((p.a >> (s - 1 - j)) & 1) v ^= m[k - j] << j;
            }
            m[k] = v;
        }
        for (int k = 1; k <= 32; ++k) out.rows[k - 1][d] = uint32_t(m[k] << (32 - k));
    }
    return out;
}

}  // namespace

const SobolMatrix& Sobol() {
    static const SobolMatrix matrix = Build();
    return matrix;
}

}  // namespace rad
