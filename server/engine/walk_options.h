// File: walk_options.h
// How a solve walks: the estimator, where gathering paths start, the transition between
// rays, whether gathering also samples the light, the seed and the region to start from.
// Apart from walk.h so that what only names these choices (predictions, reports, the
// service's settings) does not pull in the walker, its accumulator and its thread
// machinery.
#pragma once

#include <cstdint>
#include <vector>

namespace rad {

enum class Estimator { kShooting, kGathering };
enum class Starts { kUniform, kArea };
enum class Transition { kDiscrete, kContinuous };
// Where a path's random numbers come from: independent pseudo-random streams, or
// randomized quasi-Monte Carlo points (sobol.h; shooting only) for its first dimensions.
// kAuto is kRqmc for shooting and kRandom for gathering.
enum class Sampler { kAuto, kRandom, kRqmc };

// The names the command line and the reports use: "shooting", "gathering"; "uniform",
// "area"; "discrete", "continuous".
inline const char* Name(Estimator e) {
    return e == Estimator::kGathering ? "gathering" : "shooting";
}
inline const char* Name(Starts s) { return s == Starts::kArea ? "area" : "uniform"; }
inline const char* Name(Transition t) {
    return t == Transition::kContinuous ? "continuous" : "discrete";
}
// "auto", "random", "rqmc".
inline const char* Name(Sampler s) {
    return s == Sampler::kRqmc ? "rqmc" : s == Sampler::kRandom ? "random" : "auto";
}
// "light sampling" when set, "" otherwise (a walk without it needs no word).
inline const char* LightSamplingName(bool light_sampling) {
    return light_sampling ? "light sampling" : "";
}

struct WalkOptions {
    Estimator estimator = Estimator::kShooting;
    Starts starts = Starts::kUniform;  // gathering only
    Transition transition = Transition::kDiscrete;
    Sampler sampler = Sampler::kAuto;
    // Gathering only (README.md, "Gathering with light sampling"): every vertex a ray
    // leaves from also casts one shadow ray to a point of an emitter chosen by power, and
    // the two estimates of the emission reaching it are combined by multiple importance
    // sampling. A walker refuses it with shooting.
    bool light_sampling = false;
    uint64_t seed = 1;
    // Gathering: start paths only from these patches (a region of interest); empty = all.
    // The others get no estimate of their own.
    std::vector<uint32_t> start_patches;
    // Paths each thread keeps in flight: 1, kMaxLanes (walk.h), or 0 to choose by the
    // scene's size (see walk.cc). It changes the speed only, never a result.
    int lanes = 0;
};

// The sampler a walk uses: kAuto resolved by the estimator.
inline Sampler Resolved(const WalkOptions& o) {
    if (o.sampler != Sampler::kAuto) return o.sampler;
    return o.estimator == Estimator::kShooting ? Sampler::kRqmc : Sampler::kRandom;
}

}  // namespace rad
