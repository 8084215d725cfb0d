// File: rng.h
// Random numbers whose streams depend only on what is being computed. Every path gets its
// own PCG32 stream, seeded from a hash of (solve seed, path index); no generator is
// shared between paths or threads, so results do not depend on scheduling or thread
// count.
#pragma once

#include <cstdint>

namespace rad {

// SplitMix64 finaliser: a cheap, well-mixing 64-bit hash.
constexpr uint64_t Mix64(uint64_t x) {
    x += 0x9e3779b97f4a7c15ULL;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
    return x ^ (x >> 31);
}

// PCG32 (O'Neill's XSH-RR output on a 64-bit LCG), as in pbrt-v4's RNG.
class Pcg32 {
  public:
    Pcg32(uint64_t seed, uint64_t stream) {
        inc_ = (stream << 1u) | 1u;
        state_ = 0;
        Next();
        state_ += seed;
        Next();
    }
    // A stream for one unit of work (a path) of one computation (a solve seed).
    static Pcg32 ForPath(uint64_t seed, uint64_t path) {
        return Pcg32(Mix64(seed ^ Mix64(path)),
                     Mix64(path + 0x632be59bd9b4e019ULL * seed));
    }

    uint32_t Next() {
        uint64_t old = state_;
        state_ = old * 6364136223846793005ULL + inc_;
        uint32_t xorshifted = uint32_t(((old >> 18u) ^ old) >> 27u);
        uint32_t rot = uint32_t(old >> 59u);
        return (xorshifted >> rot) | (xorshifted << ((~rot + 1u) & 31));
    }
    // Uniform in [0, 1): 24 random bits, exact in float.
    float Uniform() { return float(Next() >> 8) * 0x1p-24f; }

  private:
    uint64_t state_, inc_;
};

}  // namespace rad
