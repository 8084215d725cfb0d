// File: tests/engine/exact_box_test.cc
//
// Tests of tests/engine/exact_box.h, the exact answers the statistical tests of the
// estimators rely on. The form factors are checked against closure, reciprocity,
// tabulated values and quadrature; the variance and cost formulas of README.md ("The
// method") against a brute-force simulation of the DISCRETE walk written here,
// independently of the project's engine.
//
// Statistical tolerances. Every comparison of a simulated quantity with its exact value
// is a z-test, |estimate - exact| < 5 standard errors, the standard error estimated from
// the same sample. For a sample variance s^2 of n scores SE(s^2) = sqrt((m4 - s^4) / n),
// m4 the fourth central moment; each case asserts that the fourth moment is finite,
// rho(diag(R^4/alpha^3) F) < 1, so that this estimate means something. Under the normal
// approximation a 5-sigma deviation has probability 5.7e-7; this file makes about 150
// such comparisons, so the odds that correct formulas fail for a given seed are below
// 1e-4. The seeds are fixed and the uniforms are built from raw std::mt19937_64 output
// (whose sequence the standard fixes), so the test is deterministic on every platform.
//
// Power. Each case asserts that the relative standard error of every sample variance is
// below 1% (measured 0.05-0.45%, so 5 sigma is at most ~2.3%). Each of these deliberate
// errors in exact_box.h was checked to make at least one case below fail: dropping the
// return term 2 R_i lambda_i of the shooting variance (7-20% of the second moment here),
// E_s + b_s instead of E_s + 2 b_s in gathering, R instead of R' = R^2/alpha in zeta,
// ignoring p_s in favour of Phi_s/Phi_T, and the transposed cost formula.

#include "exact_box.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <numbers>
#include <numeric>
#include <random>
#include <string>
#include <utility>
#include <vector>

namespace rad::testing {
namespace {

// ---------------------------------------------------------------------------------------
// Geometry and linear algebra.
// ---------------------------------------------------------------------------------------

constexpr double kW = 1.0;
constexpr double kH = 0.8;
constexpr double kD = 1.3;

TEST(ExactBox, ClosedBoxRowsSumToOne) {
    const Matrix f = BoxFormFactors(kW, kH, kD, /*open=*/false);
    ASSERT_EQ(f.size(), 6u);
    for (std::size_t i = 0; i < f.size(); ++i) {
        EXPECT_EQ(f[i][i], 0.0);
        EXPECT_NEAR(std::accumulate(f[i].begin(), f[i].end(), 0.0), 1.0, 1e-12)
            << "row " << i;
        for (std::size_t j = 0; j < f.size(); ++j) EXPECT_GE(f[i][j], 0.0);
    }
}

TEST(ExactBox, OpenBoxDeficitIsTheFormFactorToTheMissingFace) {
    const Matrix closed = BoxFormFactors(kW, kH, kD, /*open=*/false);
    const Matrix open = BoxFormFactors(kW, kH, kD, /*open=*/true);
    ASSERT_EQ(open.size(), 5u);
    for (BoxFace fi : {kFloor, kCeiling, kBack, kLeft, kRight}) {
        const int i = BoxPatchIndex(fi, true);
        const double sum = std::accumulate(open[i].begin(), open[i].end(), 0.0);
        EXPECT_LT(sum, 1.0);
        EXPECT_NEAR(1.0 - sum, closed[fi][kFront], 1e-12) << "face " << fi;
        for (BoxFace fj : {kFloor, kCeiling, kBack, kLeft, kRight}) {
            EXPECT_DOUBLE_EQ(open[i][BoxPatchIndex(fj, true)], closed[fi][fj]);
        }
    }
}

TEST(ExactBox, AreasFollowThePatchOrder) {
    const std::vector<double> a = BoxAreas(kW, kH, kD, false);
    EXPECT_EQ(
        a, (std::vector<double>{kW * kD, kW * kD, kW * kH, kW * kH, kD * kH, kD * kH}));
    const std::vector<double> ao = BoxAreas(kW, kH, kD, true);
    EXPECT_EQ(ao, (std::vector<double>{kW * kD, kW * kD, kW * kH, kD * kH, kD * kH}));
}

TEST(ExactBox, Reciprocity) {
    for (bool open : {false, true}) {
        const Matrix f = BoxFormFactors(kW, kH, kD, open);
        const std::vector<double> a = BoxAreas(kW, kH, kD, open);
        for (std::size_t i = 0; i < f.size(); ++i) {
            for (std::size_t j = 0; j < f.size(); ++j) {
                EXPECT_NEAR(a[i] * f[i][j], a[j] * f[j][i], 1e-14) << i << "," << j;
            }
        }
    }
}

TEST(ExactBox, UnitCubeTabulatedValues) {
    const Matrix f = BoxFormFactors(1.0, 1.0, 1.0, false);
    EXPECT_NEAR(f[kFloor][kCeiling], 0.19982, 1e-5);
    EXPECT_NEAR(f[kLeft][kRight], 0.19982, 1e-5);
    EXPECT_NEAR(f[kFloor][kBack], 0.20004, 1e-5);
    EXPECT_NEAR(f[kBack][kRight], 0.20004, 1e-5);
}

// Midpoint-rule integral of cos cos / (pi r^2) over two rectangles, from rectangle 1 to
// 2, in the box's own coordinates: an independent check of the closed forms and of which
// box extent goes into which argument.
double QuadratureFormFactor(BoxFace from, BoxFace to, int n) {
    const double extent[3] = {kW, kH, kD};
    auto face_point = [&](BoxFace face, double u, double v, double p[3],
                          double normal[3]) {
        const int axis = internal::NormalAxis(face);
        const bool at_max = face == kCeiling || face == kFront || face == kRight;
        p[axis] = at_max ? extent[axis] : 0.0;
        p[(axis + 1) % 3] = u * extent[(axis + 1) % 3];
        p[(axis + 2) % 3] = v * extent[(axis + 2) % 3];
        for (int k = 0; k < 3; ++k) normal[k] = 0.0;
        normal[axis] = at_max ? -1.0 : 1.0;
    };
    double sum = 0.0;
    for (int a = 0; a < n; ++a)
        for (int b = 0; b < n; ++b)
            for (int c = 0; c < n; ++c)
                for (int d = 0; d < n; ++d) {
                    double p[3], np[3], q[3], nq[3];
                    face_point(from, (a + 0.5) / n, (b + 0.5) / n, p, np);
                    face_point(to, (c + 0.5) / n, (d + 0.5) / n, q, nq);
                    double r[3], r2 = 0.0, cp = 0.0, cq = 0.0;
                    for (int k = 0; k < 3; ++k) {
                        r[k] = q[k] - p[k];
                        r2 += r[k] * r[k];
                    }
                    for (int k = 0; k < 3; ++k) {
                        cp += np[k] * r[k];
                        cq -= nq[k] * r[k];
                    }
                    sum += cp * cq / (r2 * r2);
                }
    // Average over points of `from` of the integral over `to`.
    const std::vector<double> areas = BoxAreas(kW, kH, kD, false);
    return sum / std::numbers::pi * areas[to] / (double(n) * n * n * n);
}

TEST(ExactBox, ClosedFormsMatchQuadrature) {
    const Matrix f = BoxFormFactors(kW, kH, kD, false);
    // Parallel faces: smooth integrand, the midpoint rule's error is O(1/n^2) (measured
    // 1e-4..2e-4 relative at n = 48).
    for (auto [i, j] : {std::pair{kFloor, kCeiling}, {kBack, kFront}, {kRight, kLeft}}) {
        EXPECT_NEAR(QuadratureFormFactor(i, j, 48), f[i][j], 5e-4 * f[i][j])
            << i << "->" << j;
    }
    // Faces sharing an edge: the kernel is singular along the edge and the midpoint rule
    // converges only as O(1/n) (1-2% high at n = 48), so extrapolate (Richardson, 2 Q(2n)
    // - Q(n); measured 2e-4..5e-4 relative). Each pair of extents in both directions: a
    // swap of two extents in the closed form would be off by more than 10%.
    for (auto [i, j] : {std::pair{kFloor, kBack},
                        {kBack, kFloor},
                        {kFloor, kLeft},
                        {kLeft, kFloor},
                        {kBack, kLeft},
                        {kLeft, kBack}}) {
        const double q =
            2.0 * QuadratureFormFactor(i, j, 48) - QuadratureFormFactor(i, j, 24);
        EXPECT_NEAR(q, f[i][j], 1.5e-3 * f[i][j]) << i << "->" << j;
    }
}

TEST(ExactBox, SolveLinearWithPivoting) {
    // A zero leading entry forces a row exchange.
    const Matrix a = {{0.0, 2.0, 1.0}, {1.0, 1.0, 0.0}, {3.0, 0.0, 1.0}};
    const std::vector<double> x = {1.0, -2.0, 0.5};
    const std::vector<double> got = SolveLinear(a, Multiply(a, x));
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(got[k], x[k], 1e-14);
    EXPECT_THROW(SolveLinear({{1.0, 2.0}, {2.0, 4.0}}, {1.0, 1.0}), std::domain_error);
}

// The scene of the statistical tests: unequal reflectances, two emitters of different
// emission and area (ceiling and left wall), so that p_s matters.
struct Scene {
    Matrix f;
    std::vector<double> a, r, e;
};

Scene ClosedScene() {
    return {BoxFormFactors(kW, kH, kD, false), BoxAreas(kW, kH, kD, false),
            /*r=*/{0.3, 0.6, 0.45, 0.7, 0.2, 0.55},
            /*e=*/{0.0, 5.0, 0.0, 0.0, 2.0, 0.0}};
}

// The same box with the front face missing (patches floor, ceiling, back, left, right).
Scene OpenScene() {
    return {BoxFormFactors(kW, kH, kD, true), BoxAreas(kW, kH, kD, true),
            /*r=*/{0.3, 0.6, 0.45, 0.2, 0.55},
            /*e=*/{0.0, 5.0, 0.0, 2.0, 0.0}};
}

TEST(ExactBox, SolvedRadiositySatisfiesTheEquation) {
    for (const Scene& s : {ClosedScene(), OpenScene()}) {
        const std::vector<double> b = SolveRadiosity(s.f, s.r, s.e);
        const std::vector<double> fb = Multiply(s.f, b);
        for (std::size_t i = 0; i < b.size(); ++i) {
            EXPECT_NEAR(b[i], s.e[i] + s.r[i] * fb[i], 1e-13);
        }
        const std::vector<double> refl = ReflectedRadiosity(s.f, s.r, s.e);
        for (std::size_t i = 0; i < b.size(); ++i)
            EXPECT_DOUBLE_EQ(refl[i], b[i] - s.e[i]);
    }
}

TEST(ExactBox, Furnace) {
    const Matrix f = BoxFormFactors(kW, kH, kD, false);
    const std::vector<double> b =
        SolveRadiosity(f, std::vector<double>(6, 0.5), std::vector<double>(6, 1.0));
    for (double v : b) EXPECT_NEAR(v, 2.0, 1e-13);
}

TEST(ExactBox, SpectralRadius) {
    const Scene s = ClosedScene();
    // Closed box, constant R'= R^2/alpha = c: F is stochastic, so rho = c.
    EXPECT_NEAR(VarianceSpectralRadius(s.f, std::vector<double>(6, 0.5),
                                       std::vector<double>(6, 0.25)),
                1.0, 1e-12);
    EXPECT_NEAR(VarianceSpectralRadius(s.f, std::vector<double>(6, 0.6),
                                       std::vector<double>(6, 0.9)),
                0.4, 1e-12);
    // Bounded by the smallest and largest R' (row sums of diag(R') F).
    const double rho = VarianceSpectralRadius(s.f, s.r, s.r);
    EXPECT_GT(rho, 0.2);
    EXPECT_LT(rho, 0.7);
}

TEST(ExactBox, ConstantSurvivalCostInClosedBox) {
    const Matrix f = BoxFormFactors(kW, kH, kD, false);
    for (double h : ExpectedCost(f, std::vector<double>(6, 0.7))) {
        EXPECT_NEAR(h, 1.0 / (1.0 - 0.7), 1e-12);
    }
}

TEST(ExactBox, PowerProportional) {
    const Scene s = ClosedScene();
    const std::vector<double> p = PowerProportional(s.e, s.a);
    const double phi_ceiling = 5.0 * kW * kD;
    const double phi_left = 2.0 * kD * kH;
    EXPECT_DOUBLE_EQ(p[kCeiling], phi_ceiling / (phi_ceiling + phi_left));
    EXPECT_DOUBLE_EQ(p[kLeft], phi_left / (phi_ceiling + phi_left));
    EXPECT_EQ(p[kFloor], 0.0);
}

// ---------------------------------------------------------------------------------------
// Brute-force simulation of the discrete walk.
// ---------------------------------------------------------------------------------------

// Uniform [0,1) from the raw 64-bit output: std::uniform_real_distribution is
// implementation-defined, the mt19937_64 sequence is not.
class Uniform {
  public:
    explicit Uniform(std::uint64_t seed) : gen_(seed) {}
    double operator()() { return double(gen_() >> 11) * 0x1.0p-53; }

  private:
    std::mt19937_64 gen_;
};

// Draws an index with the given probabilities; -1 with the remaining probability (a ray
// that leaves an open box).
class Discrete {
  public:
    explicit Discrete(const std::vector<double>& probabilities) {
        double sum = 0.0;
        for (double p : probabilities) cumulative_.push_back(sum += p);
    }
    int operator()(double u) const {
        for (std::size_t k = 0; k < cumulative_.size(); ++k) {
            if (u < cumulative_[k]) return int(k);
        }
        return -1;
    }

  private:
    std::vector<double> cumulative_;
};

// Moments of one path's score, accumulated in long double (raw power sums of a few
// million terms lose too much in double when the fourth central moment is formed).
class Moments {
  public:
    void Add(double x) {
        const long double y = x;
        ++n_;
        s1_ += y;
        s2_ += y * y;
        s3_ += y * y * y;
        s4_ += y * y * y * y;
    }
    double Mean() const { return double(s1_ / n_); }
    // Unbiased sample variance.
    double Variance() const {
        const long double m = s1_ / n_;
        return double((s2_ - n_ * m * m) / (n_ - 1));
    }
    double MeanStdError() const { return std::sqrt(Variance() / n_); }
    // Large-sample standard error of the sample variance, sqrt((m4 - sigma^4) / n).
    double VarianceStdError() const {
        const long double m = s1_ / n_;
        const long double e2 = s2_ / n_, e3 = s3_ / n_, e4 = s4_ / n_;
        const long double m2 = e2 - m * m;
        const long double m4 = e4 - 4 * m * e3 + 6 * m * m * e2 - 3 * m * m * m * m;
        return double(std::sqrt((m4 - m2 * m2) / n_));
    }

  private:
    long n_ = 0;
    long double s1_ = 0, s2_ = 0, s3_ = 0, s4_ = 0;
};

struct Simulation {
    std::vector<Moments> score;  // per patch (shooting) or one entry (gathering)
    Moments rays;                // rays cast per path
};

// Shooting (README.md, "The method"): source s with probability p_s, weight Phi_s / p_s,
// score w R_i / A_i at every hit of i with w the weight on arrival, then the survival
// test at i (survive with alpha_i, w *= R_i / alpha_i). All hits of one path on a patch
// add up to that path's single score for the patch.
Simulation SimulateShooting(const Scene& s, const std::vector<double>& alpha,
                            const std::vector<double>& p, long paths,
                            std::uint64_t seed) {
    const std::size_t n = s.f.size();
    std::vector<Discrete> next;
    for (const auto& row : s.f) next.emplace_back(row);
    const Discrete source(p);
    Uniform u(seed);
    Simulation sim{std::vector<Moments>(n), {}};
    std::vector<double> score(n);
    for (long path = 0; path < paths; ++path) {
        std::fill(score.begin(), score.end(), 0.0);
        int k = source(u());
        double w = s.e[k] * s.a[k] / p[k];
        long rays = 0;
        for (;;) {
            ++rays;
            const int l = next[k](u());
            if (l < 0) break;
            score[l] += w * s.r[l] / s.a[l];
            if (!(u() < alpha[l])) break;
            w *= s.r[l] / alpha[l];
            k = l;
        }
        for (std::size_t i = 0; i < n; ++i) sim.score[i].Add(score[i]);
        sim.rays.Add(double(rays));
    }
    return sim;
}

// Gathering for patch i: start at i with weight R_i and no survival test there, score
// w E_j at every hit of j, then the survival test at j.
Simulation SimulateGathering(const Scene& s, const std::vector<double>& alpha, int i,
                             long paths, std::uint64_t seed) {
    std::vector<Discrete> next;
    for (const auto& row : s.f) next.emplace_back(row);
    Uniform u(seed);
    Simulation sim{std::vector<Moments>(1), {}};
    for (long path = 0; path < paths; ++path) {
        int k = i;
        double w = s.r[i];
        double score = 0.0;
        long rays = 0;
        for (;;) {
            ++rays;
            const int l = next[k](u());
            if (l < 0) break;
            score += w * s.e[l];
            if (!(u() < alpha[l])) break;
            w *= s.r[l] / alpha[l];
            k = l;
        }
        sim.score[0].Add(score);
        sim.rays.Add(double(rays));
    }
    return sim;
}

constexpr double kSigmas = 5.0;
constexpr double kMaxRelativeVarianceError = 0.01;

// Asserts one simulated score against its exact mean and variance; prints the figures.
void ExpectScoreMatches(const std::string& what, const Moments& m, double mean,
                        double variance) {
    const double var_rel_se = m.VarianceStdError() / variance;
    std::printf(
        "  %-22s mean %10.6f exact %10.6f (z %+5.2f)  var %11.6f exact %11.6f "
        "rel.err %+7.4f%% rel.SE %.4f%% (z %+5.2f)\n",
        what.c_str(), m.Mean(), mean, (m.Mean() - mean) / m.MeanStdError(), m.Variance(),
        variance, 100 * (m.Variance() / variance - 1), 100 * var_rel_se,
        (m.Variance() - variance) / m.VarianceStdError());
    EXPECT_NEAR(m.Mean(), mean, kSigmas * m.MeanStdError()) << what;
    EXPECT_NEAR(m.Variance(), variance, kSigmas * m.VarianceStdError()) << what;
    EXPECT_LT(var_rel_se, kMaxRelativeVarianceError) << what << ": test too weak";
}

void ExpectRaysMatch(const std::string& what, const Moments& m, double cost) {
    std::printf("  %-22s rays %8.5f exact %8.5f (z %+5.2f)\n", what.c_str(), m.Mean(),
                cost, (m.Mean() - cost) / m.MeanStdError());
    EXPECT_NEAR(m.Mean(), cost, kSigmas * m.MeanStdError()) << what;
}

void CheckMomentsExist(const Scene& s, const std::vector<double>& alpha) {
    // The variance needs rho(R'F) < 1, the variance's standard error the fourth moment.
    EXPECT_LT(VarianceSpectralRadius(s.f, s.r, alpha), 1.0);
    ASSERT_LT(FourthMomentSpectralRadius(s.f, s.r, alpha), 0.9);
}

constexpr long kShootingPaths = 2'000'000;
constexpr long kGatheringPaths = 600'000;

void CheckShooting(const Scene& s, const std::vector<double>& alpha,
                   const std::vector<double>& p, std::uint64_t seed) {
    CheckMomentsExist(s, alpha);
    const Simulation sim = SimulateShooting(s, alpha, p, kShootingPaths, seed);
    const std::vector<double> b = ReflectedRadiosity(s.f, s.r, s.e);
    const std::vector<double> var = ShootingVariance(s.f, s.r, s.e, s.a, alpha, p);
    for (std::size_t i = 0; i < b.size(); ++i) {
        ExpectScoreMatches("shooting b[" + std::to_string(i) + "]", sim.score[i], b[i],
                           var[i]);
    }
    const std::vector<double> h = ExpectedCost(s.f, alpha);
    double cost = 0.0;
    for (std::size_t k = 0; k < h.size(); ++k) cost += p[k] * h[k];
    ExpectRaysMatch("shooting", sim.rays, cost);
}

void CheckGathering(const Scene& s, const std::vector<double>& alpha,
                    std::uint64_t seed) {
    CheckMomentsExist(s, alpha);
    const std::vector<double> b = ReflectedRadiosity(s.f, s.r, s.e);
    const std::vector<double> var = GatheringVariance(s.f, s.r, s.e, alpha);
    const std::vector<double> h = ExpectedCost(s.f, alpha);
    for (std::size_t i = 0; i < b.size(); ++i) {
        const Simulation sim =
            SimulateGathering(s, alpha, int(i), kGatheringPaths, seed + i);
        const std::string what = "gathering b[" + std::to_string(i) + "]";
        ExpectScoreMatches(what, sim.score[0], b[i], var[i]);
        ExpectRaysMatch(what, sim.rays, h[i]);
    }
}

// Survival probabilities differing from R patch by patch, some above and some below R
// (weights grow on the ceiling, back and right walls), all with alpha_i > R_i^2.
const std::vector<double> kPerPatchAlpha = {0.5, 0.5, 0.35, 0.9, 0.6, 0.45};

TEST(ExactBox, ShootingVarianceAlphaEqualsR) {
    const Scene s = ClosedScene();
    CheckShooting(s, s.r, PowerProportional(s.e, s.a), 101);
}

TEST(ExactBox, ShootingVarianceConstantAlpha) {
    const Scene s = ClosedScene();
    CheckShooting(s, std::vector<double>(6, 0.7), PowerProportional(s.e, s.a), 202);
}

TEST(ExactBox, ShootingVariancePerPatchAlpha) {
    const Scene s = ClosedScene();
    CheckShooting(s, kPerPatchAlpha, PowerProportional(s.e, s.a), 303);
}

// Source selection not proportional to power: the weaker emitter is picked more often.
TEST(ExactBox, ShootingVarianceNonProportionalSources) {
    const Scene s = ClosedScene();
    const std::vector<double> p = {0.0, 0.35, 0.0, 0.0, 0.65, 0.0};
    CheckShooting(s, kPerPatchAlpha, p, 404);
}

// alpha = 1 (infinite-path estimator) terminates only because rays escape the open box.
TEST(ExactBox, ShootingVarianceOpenBoxAlphaOne) {
    const Scene s = OpenScene();
    CheckShooting(s, std::vector<double>(5, 1.0), PowerProportional(s.e, s.a), 505);
}

TEST(ExactBox, GatheringVarianceAlphaEqualsR) {
    const Scene s = ClosedScene();
    CheckGathering(s, s.r, 1100);
}

TEST(ExactBox, GatheringVarianceConstantAlpha) {
    const Scene s = ClosedScene();
    CheckGathering(s, std::vector<double>(6, 0.7), 2200);
}

TEST(ExactBox, GatheringVariancePerPatchAlpha) {
    const Scene s = ClosedScene();
    CheckGathering(s, kPerPatchAlpha, 3300);
}

TEST(ExactBox, GatheringVarianceOpenBoxAlphaOne) {
    const Scene s = OpenScene();
    CheckGathering(s, std::vector<double>(5, 1.0), 5500);
}

// The orientation of the cost formula: h = (I - F diag(alpha))^-1 1 matches the simulated
// ray counts; the transposed reading (I - diag(alpha) F)^-1 1 does not (alpha not
// constant).
TEST(ExactBox, ExpectedCostOrientation) {
    const Scene s = ClosedScene();
    const std::vector<double> h = ExpectedCost(s.f, kPerPatchAlpha);
    Matrix a = ScaleRows(kPerPatchAlpha, s.f);
    for (std::size_t i = 0; i < a.size(); ++i) {
        for (auto& v : a[i]) v = -v;
        a[i][i] += 1.0;
    }
    const std::vector<double> wrong = SolveLinear(a, std::vector<double>(6, 1.0));
    double worst_wrong_z = 0.0;
    for (int i = 0; i < 6; ++i) {
        const Simulation sim = SimulateGathering(s, kPerPatchAlpha, i, 400'000, 7000 + i);
        const double se = sim.rays.MeanStdError();
        EXPECT_NEAR(sim.rays.Mean(), h[i], kSigmas * se) << i;
        worst_wrong_z =
            std::max(worst_wrong_z, std::abs(sim.rays.Mean() - wrong[i]) / se);
    }
    EXPECT_GT(worst_wrong_z, 20.0);
}

// p_i divides the second moment of the gathering score X / p_i.
TEST(ExactBox, GatheringVarianceStartProbability) {
    const Scene s = ClosedScene();
    const std::vector<double> var = GatheringVariance(s.f, s.r, s.e, kPerPatchAlpha);
    const std::vector<double> b = ReflectedRadiosity(s.f, s.r, s.e);
    const std::vector<double> p(6, 0.25);
    const std::vector<double> var_p = GatheringVariance(s.f, s.r, s.e, kPerPatchAlpha, p);
    for (int i = 0; i < 6; ++i) {
        EXPECT_NEAR(var_p[i] + b[i] * b[i], 4.0 * (var[i] + b[i] * b[i]), 1e-12);
    }
}

// An emitter that is never picked (p_s = 0) contributes nothing: the variance is that of
// the scene without it, about the mean m_i of the remaining sources.
TEST(ExactBox, ShootingVarianceIgnoresUnpickedSources) {
    const Scene s = ClosedScene();
    std::vector<double> ceiling_only = s.e;
    ceiling_only[kLeft] = 0.0;
    const std::vector<double> p = {0.0, 1.0, 0.0, 0.0, 0.0, 0.0};
    const std::vector<double> var =
        ShootingVariance(s.f, s.r, s.e, s.a, kPerPatchAlpha, p);
    const std::vector<double> want =
        ShootingVariance(s.f, s.r, ceiling_only, s.a, kPerPatchAlpha);
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(var[i], want[i], 1e-12 * want[i]);
}

}  // namespace
}  // namespace rad::testing

namespace rad::testing {
namespace {

// The quadrature behind the light-sampling variance: the faces' geometry and the rule's
// weights reproduce the closed-form form factor of two parallel faces (a smooth
// integrand, measured error 2e-14 at n = 24), and the light shares, whose integrand is
// bounded, have converged (measured change from n = 24 to n = 40 below 4e-5 relative,
// 1e-5 absolute) and lie strictly between 0 and the form factor.
TEST(ExactBox, LightSharesConverge) {
    const double w = 1.0, h = 0.8, d = 1.3;
    const Matrix f = BoxFormFactors(w, h, d, false);
    const std::vector<BoxRect> rects = BoxRects(w, h, d, false);
    const std::vector<double> areas = BoxAreas(w, h, d, false);
    for (size_t k = 0; k < rects.size(); ++k) EXPECT_NEAR(rects[k].area, areas[k], 1e-12);
    for (auto [i, j] : {std::pair{kFloor, kCeiling}, {kBack, kFront}, {kRight, kLeft}}) {
        const double q =
            BoxPairIntegral(rects[i], rects[j], 24, [](double g) { return g; });
        EXPECT_NEAR(q, f[i][j], 1e-10) << i << "->" << j;
    }
    std::vector<double> p(6, 0.0);
    p[kCeiling] = 1.0;
    const Matrix l24 = BoxLightShares(w, h, d, false, p, 24);
    const Matrix l40 = BoxLightShares(w, h, d, false, p, 40);
    for (size_t k = 0; k < 6; ++k) {
        for (size_t s = 0; s < 6; ++s) {
            if (s != kCeiling || k == kCeiling) {
                EXPECT_EQ(l24[k][s], 0.0);
                continue;
            }
            EXPECT_NEAR(l24[k][s], l40[k][s], 1e-4 * l40[k][s]) << k;
            EXPECT_GT(l24[k][s], 0.0);
            EXPECT_LT(l24[k][s], f[k][s]);
        }
    }
}

}  // namespace
}  // namespace rad::testing
