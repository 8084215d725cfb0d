// File: tests/engine/test_util.h
// Shared set-up for the engine tests: load a scene, solve it with given options on a
// given number of threads, and compare estimates with exact values by z-score.
#pragma once

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "engine/obj_loader.h"
#include "engine/ray_caster.h"
#include "engine/solver.h"
#include "engine/survival.h"
#include "exact_box.h"

namespace rad::testing {

// A loaded scene with its ray caster, as a solve needs them.
struct Loaded {
    std::unique_ptr<Scene> scene;
    std::unique_ptr<RayCaster> caster;
};

inline Loaded LoadForTest(const std::string& spec, double max_edge = 0) {
    BuildOptions build;
    build.max_edge = max_edge;
    Loaded l;
    l.scene = std::make_unique<Scene>(LoadScene(spec, build));
    l.caster = MakeEmbreeRayCaster(*l.scene);
    return l;
}

// The same sums, bit for bit, and the same path counts on every patch.
inline bool SameSums(const Accumulator& a, const Accumulator& b) {
    if (a.size() != b.size()) return false;
    for (size_t i = 0; i < a.size(); ++i) {
        const RgbD sa = a.sum(i), sb = b.sum(i), qa = a.sum_sq(i), qb = b.sum_sq(i);
        if (std::memcmp(&sa, &sb, sizeof(RgbD)) != 0 ||
            std::memcmp(&qa, &qb, sizeof(RgbD)) != 0 || a.paths(i) != b.paths(i)) {
            return false;
        }
    }
    return true;
}

// The same radiosity and variance, bit for bit, on every patch.
inline bool SameResultBits(const std::vector<PatchResult>& a,
                           const std::vector<PatchResult>& b) {
    if (a.size() != b.size()) return false;
    auto same = [](double x, double y) { return std::memcmp(&x, &y, sizeof x) == 0; };
    for (size_t i = 0; i < a.size(); ++i) {
        for (int c = 0; c < 3; ++c) {
            if (!same(a[i].radiosity[c], b[i].radiosity[c]) ||
                !same(a[i].variance[c], b[i].variance[c])) {
                return false;
            }
        }
    }
    return true;
}

// Pseudo-random paths unless a test names its sampler: the z-tests' false-failure odds
// (estimator_test.cc) assume a variance estimated from many independent paths, and
// quasi-random paths are tested where their cases say so.
inline WalkOptions PseudoRandomWalk() {
    WalkOptions w;
    w.sampler = Sampler::kRandom;
    return w;
}

struct SolveSpec {
    WalkOptions walk = PseudoRandomWalk();
    std::string policy = "reflectance";
    bool clamp = true;
    uint64_t paths = 100000;
    int threads = 2;
};

// Solves and returns the solver (for results and statistics).
inline std::unique_ptr<Solver> SolveForTest(const Loaded& l, const SolveSpec& s) {
    auto solver = std::make_unique<Solver>(
        *l.scene, *l.caster, s.walk,
        MakeSurvivalPolicy(*l.scene, PolicySpec::Parse(s.policy), s.clamp));
    tbb::task_arena arena(s.threads);
    arena.execute([&] { solver->RunBatch(s.paths); });
    return solver;
}

// Largest |z| = |estimate - exact| / sqrt(reported variance) over patches and channels,
// and the largest relative standard error seen (so a test can also demand power).
struct ZStats {
    double max_abs_z = 0;
    double max_rel_se = 0;
};

inline ZStats CompareWithExact(const std::vector<PatchResult>& results,
                               const std::vector<std::vector<double>>& exact_by_channel) {
    ZStats z;
    for (size_t i = 0; i < results.size(); ++i) {
        const PatchResult& r = results[i];
        for (int c = 0; c < 3; ++c) {
            const double exact = exact_by_channel[c][i];
            const double se = std::sqrt(r.variance[c]);
            const double diff = r.radiosity[c] - exact;
            if (se == 0) {
                // Only an exactly known patch may have zero variance: demand exactness.
                EXPECT_NEAR(r.radiosity[c], exact, 1e-12 * std::max(1.0, exact))
                    << "patch " << i << " channel " << c;
                continue;
            }
            z.max_abs_z = std::max(z.max_abs_z, std::abs(diff) / se);
            z.max_rel_se = std::max(z.max_rel_se, se / std::abs(exact));
        }
    }
    return z;
}

inline ZStats CompareWithExact(const Solver& solver,
                               const std::vector<std::vector<double>>& exact_by_channel) {
    return CompareWithExact(solver.Results(), exact_by_channel);
}

// One channel of a scene's reflectance and emission, as the exact_box.h formulas take
// them.
struct Channel {
    std::vector<double> r, e;
};
inline Channel ChannelOf(const Scene& s, int c) {
    Channel ch;
    for (size_t i = 0; i < s.num_patches(); ++i) {
        ch.r.push_back(s.reflectance(i)[c]);
        ch.e.push_back(s.emission(i)[c]);
    }
    return ch;
}

// Patch areas, as the exact_box.h formulas take them.
inline std::vector<double> Areas(const Scene& s) {
    std::vector<double> a;
    for (size_t i = 0; i < s.num_patches(); ++i) a.push_back(s.area(i));
    return a;
}

// The exact B per channel of a builtin:box scene (one patch per face) of the given size,
// from its closed-form form factors.
inline std::vector<std::vector<double>> ExactBoxRadiosity(const Scene& s, double w,
                                                          double h, double d, bool open) {
    Matrix f = BoxFormFactors(w, h, d, open);
    std::vector<std::vector<double>> b(3);
    for (int c = 0; c < 3; ++c) {
        Channel ch = ChannelOf(s, c);
        b[c] = SolveRadiosity(f, ch.r, ch.e);
    }
    return b;
}

}  // namespace rad::testing
