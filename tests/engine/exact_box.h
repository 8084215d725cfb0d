// File: tests/engine/exact_box.h
//
// Exact answers for the built-in box scene (`builtin:box`), for the statistical tests.
//
// Each face of the box is one patch, so the radiosity system is a dense N x N system
// (N = 6, or 5 with the front face open) whose form factors have closed forms. This
// header gives those form factors, the exact radiosity, and the exact variance of one
// path's score and the expected number of rays per path for the shooting and gathering
// random walks of the paper (README.md, "The method": variances). The estimators' tests
// compare their sample means, sample variances and ray counts against these numbers.
//
// Test-only code: dense matrices, explicit inverses, double precision, standard library
// only. The formulas were checked against a brute-force simulation of the discrete walk
// in tests/engine/exact_box_test.cc.

#ifndef RAD_TESTS_EXACT_BOX_H_
#define RAD_TESTS_EXACT_BOX_H_

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <initializer_list>
#include <numbers>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace rad::testing {

// Row-major dense matrix, M[row][column].
using Matrix = std::vector<std::vector<double>>;

// ---------------------------------------------------------------------------------------
// Geometry of `builtin:box`.
// ---------------------------------------------------------------------------------------

// Patch indices of the closed box [0,w]x[0,h]x[0,d]. Every face is one one-sided patch
// facing the interior. With the front face open the patches are floor, ceiling, back,
// left, right = 0..4 (the indices after kFront shift down by one); use BoxPatchIndex().
enum BoxFace : int {
    kFloor = 0,
    kCeiling = 1,
    kBack = 2,
    kFront = 3,
    kLeft = 4,
    kRight = 5
};

// Index of `face` in the patch list of the box, or -1 for the front face of an open box.
inline int BoxPatchIndex(BoxFace face, bool open) {
    if (!open) return face;
    if (face == kFront) return -1;
    return face < kFront ? face : face - 1;
}

// Form factor between two directly opposed, parallel, equal a x b rectangles at distance
// c (closed form for two coaxial rectangles, e.g. Howell's catalogue C-11).
inline double ParallelRectFormFactor(double a, double b, double c) {
    const double x = a / c;
    const double y = b / c;
    const double x2 = x * x;
    const double y2 = y * y;
    const double sx = std::sqrt(1.0 + x2);
    const double sy = std::sqrt(1.0 + y2);
    const double sum = 0.5 * std::log((1.0 + x2) * (1.0 + y2) / (1.0 + x2 + y2)) +
                       x * sy * std::atan(x / sy) + y * sx * std::atan(y / sx) -
                       x * std::atan(x) - y * std::atan(y);
    return 2.0 / (std::numbers::pi * x * y) * sum;
}

// Form factor from rectangle 1 (l x a) to rectangle 2 (l x b), perpendicular to each
// other and sharing the full edge of length l; a and b are the widths measured away from
// the edge (closed form, e.g. Howell's catalogue C-14).
// Reciprocity: a F(l, a, b) = b F(l, b, a).
inline double PerpendicularRectFormFactor(double l, double a, double b) {
    const double w = a / l;
    const double h = b / l;
    const double w2 = w * w;
    const double h2 = h * h;
    const double r2 = w2 + h2;
    const double r = std::sqrt(r2);
    // The log of the product of the three powers, written as a sum of logs so that large
    // exponents cannot overflow.
    const double log_term = std::log((1.0 + w2) * (1.0 + h2) / (1.0 + r2)) +
                            w2 * std::log(w2 * (1.0 + r2) / ((1.0 + w2) * r2)) +
                            h2 * std::log(h2 * (1.0 + r2) / ((1.0 + h2) * r2));
    const double sum = w * std::atan(1.0 / w) + h * std::atan(1.0 / h) -
                       r * std::atan(1.0 / r) + 0.25 * log_term;
    return sum / (std::numbers::pi * w);
}

namespace internal {

inline std::vector<BoxFace> BoxFaces(bool open) {
    if (open) return {kFloor, kCeiling, kBack, kLeft, kRight};
    return {kFloor, kCeiling, kBack, kFront, kLeft, kRight};
}

// The axis of the face's normal: 0 = x, 1 = y, 2 = z.
inline int NormalAxis(BoxFace face) {
    switch (face) {
        case kFloor:
        case kCeiling:
            return 1;
        case kBack:
        case kFront:
            return 2;
        case kLeft:
        case kRight:
            return 0;
    }
    return -1;
}

}  // namespace internal

// Areas of the patches of the box, in patch order.
inline std::vector<double> BoxAreas(double w, double h, double d, bool open) {
    const double extent[3] = {w, h, d};
    std::vector<double> areas;
    for (BoxFace face : internal::BoxFaces(open)) {
        const int n = internal::NormalAxis(face);
        areas.push_back(extent[(n + 1) % 3] * extent[(n + 2) % 3]);
    }
    return areas;
}

// Exact patch-to-patch form factors F[i][j] of the box, F[i][i] = 0. In the open box the
// rows sum to 1 - F(i -> missing front face): that fraction of the rays escapes.
inline Matrix BoxFormFactors(double w, double h, double d, bool open) {
    const double extent[3] = {w, h, d};
    const std::vector<BoxFace> faces = internal::BoxFaces(open);
    const std::size_t n = faces.size();
    Matrix f(n, std::vector<double>(n, 0.0));
    for (std::size_t i = 0; i < n; ++i) {
        for (std::size_t j = 0; j < n; ++j) {
            if (i == j) continue;
            const int ni = internal::NormalAxis(faces[i]);
            const int nj = internal::NormalAxis(faces[j]);
            if (ni == nj) {
                // Opposite faces: separated along their common normal axis.
                f[i][j] = ParallelRectFormFactor(extent[(ni + 1) % 3],
                                                 extent[(ni + 2) % 3], extent[ni]);
            } else {
                // Adjacent faces share the edge along the third axis. Face i extends away
                // from it along face j's normal axis, and face j along face i's.
                const int edge_axis = 3 - ni - nj;
                f[i][j] = PerpendicularRectFormFactor(extent[edge_axis], extent[nj],
                                                      extent[ni]);
            }
        }
    }
    return f;
}

// ---------------------------------------------------------------------------------------
// Dense linear algebra.
// ---------------------------------------------------------------------------------------

// Solves A x = b by Gaussian elimination with partial pivoting. Throws std::domain_error
// if A is (numerically) singular.
inline std::vector<double> SolveLinear(Matrix a, std::vector<double> b) {
    const std::size_t n = a.size();
    if (b.size() != n) throw std::invalid_argument("SolveLinear: size mismatch");
    for (std::size_t k = 0; k < n; ++k) {
        std::size_t pivot = k;
        for (std::size_t r = k + 1; r < n; ++r) {
            if (std::abs(a[r][k]) > std::abs(a[pivot][k])) pivot = r;
        }
        if (!(std::abs(a[pivot][k]) > 1e-300)) {
            throw std::domain_error("SolveLinear: singular matrix");
        }
        std::swap(a[k], a[pivot]);
        std::swap(b[k], b[pivot]);
        for (std::size_t r = k + 1; r < n; ++r) {
            const double m = a[r][k] / a[k][k];
            if (m == 0.0) continue;
            for (std::size_t c = k; c < n; ++c) a[r][c] -= m * a[k][c];
            b[r] -= m * b[k];
        }
    }
    std::vector<double> x(n);
    for (std::size_t k = n; k-- > 0;) {
        double s = b[k];
        for (std::size_t c = k + 1; c < n; ++c) s -= a[k][c] * x[c];
        x[k] = s / a[k][k];
    }
    return x;
}

inline Matrix Identity(std::size_t n) {
    Matrix m(n, std::vector<double>(n, 0.0));
    for (std::size_t i = 0; i < n; ++i) m[i][i] = 1.0;
    return m;
}

inline Matrix Multiply(const Matrix& a, const Matrix& b) {
    const std::size_t n = a.size();
    const std::size_t k = b.size();
    const std::size_t m = k == 0 ? 0 : b[0].size();
    Matrix c(n, std::vector<double>(m, 0.0));
    for (std::size_t i = 0; i < n; ++i) {
        for (std::size_t l = 0; l < k; ++l) {
            for (std::size_t j = 0; j < m; ++j) c[i][j] += a[i][l] * b[l][j];
        }
    }
    return c;
}

inline std::vector<double> Multiply(const Matrix& a, const std::vector<double>& x) {
    std::vector<double> y(a.size(), 0.0);
    for (std::size_t i = 0; i < a.size(); ++i) {
        for (std::size_t j = 0; j < x.size(); ++j) y[i] += a[i][j] * x[j];
    }
    return y;
}

// diag(d) * M: scales row i of M by d[i].
inline Matrix ScaleRows(const std::vector<double>& d, Matrix m) {
    for (std::size_t i = 0; i < m.size(); ++i) {
        for (double& v : m[i]) v *= d[i];
    }
    return m;
}

// M * diag(d): scales column j of M by d[j].
inline Matrix ScaleColumns(Matrix m, const std::vector<double>& d) {
    for (auto& row : m) {
        for (std::size_t j = 0; j < row.size(); ++j) row[j] *= d[j];
    }
    return m;
}

// A^-1, one SolveLinear per column (fine for N <= 10).
inline Matrix Inverse(const Matrix& a) {
    const std::size_t n = a.size();
    Matrix inv(n, std::vector<double>(n, 0.0));
    for (std::size_t j = 0; j < n; ++j) {
        std::vector<double> e(n, 0.0);
        e[j] = 1.0;
        const std::vector<double> col = SolveLinear(a, e);
        for (std::size_t i = 0; i < n; ++i) inv[i][j] = col[i];
    }
    return inv;
}

// (I - M)^-1.
inline Matrix InverseOfIdentityMinus(const Matrix& m) {
    Matrix a = Identity(m.size());
    for (std::size_t i = 0; i < m.size(); ++i) {
        for (std::size_t j = 0; j < m.size(); ++j) a[i][j] -= m[i][j];
    }
    return Inverse(a);
}

// Spectral radius of an elementwise non-negative matrix (its Perron root), by power
// iteration on M + I: the shift keeps the iteration from oscillating when M is periodic
// and does not change the Perron vector; rho(M + I) = rho(M) + 1.
inline double NonNegativeSpectralRadius(const Matrix& m, int iterations = 20000) {
    const std::size_t n = m.size();
    std::vector<double> x(n, 1.0);
    double rho = 0.0;
    for (int it = 0; it < iterations; ++it) {
        std::vector<double> y = Multiply(m, x);
        double norm = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
            y[i] += x[i];
            norm = std::max(norm, std::abs(y[i]));
        }
        if (norm == 0.0) return 0.0;
        for (double& v : y) v /= norm;
        const double next = norm - 1.0;  // x is normalised to max-norm 1.
        x = std::move(y);
        if (it > 10 && std::abs(next - rho) < 1e-15 * std::max(1.0, next)) return next;
        rho = next;
    }
    return rho;
}

// ---------------------------------------------------------------------------------------
// Radiosity and the random walks of the paper (README.md, "The method") (one colour
// channel).
// ---------------------------------------------------------------------------------------

namespace internal {

inline void CheckSizes(const Matrix& f, std::initializer_list<std::size_t> sizes) {
    for (const auto& row : f) {
        if (row.size() != f.size())
            throw std::invalid_argument("form factors not square");
    }
    for (std::size_t s : sizes) {
        if (s != f.size())
            throw std::invalid_argument("vector size != number of patches");
    }
}

inline void CheckSurvival(const std::vector<double>& alpha) {
    for (double a : alpha) {
        if (!(a > 0.0 && a <= 1.0)) {
            throw std::invalid_argument("survival probability outside (0,1]: " +
                                        std::to_string(a));
        }
    }
}

// R'_k = R_k^2 / alpha_k, the reflectance of the "modified scene" of the paper
// (README.md, "The method").
inline std::vector<double> ModifiedReflectance(const std::vector<double>& r,
                                               const std::vector<double>& alpha) {
    std::vector<double> rp(r.size());
    for (std::size_t k = 0; k < r.size(); ++k) rp[k] = r[k] * r[k] / alpha[k];
    return rp;
}

// [diag(R) F (I - diag(R) F)^-1]_is: reflected radiosity at i per unit emission of s.
inline Matrix ReflectedResponse(const Matrix& f, const std::vector<double>& r) {
    const Matrix rf = ScaleRows(r, f);
    return Multiply(rf, InverseOfIdentityMinus(rf));
}

}  // namespace internal

// B = E + diag(R) F B.
inline std::vector<double> SolveRadiosity(const Matrix& f, const std::vector<double>& r,
                                          const std::vector<double>& e) {
    internal::CheckSizes(f, {r.size(), e.size()});
    Matrix a = ScaleRows(r, f);
    for (std::size_t i = 0; i < a.size(); ++i) {
        for (auto& v : a[i]) v = -v;
        a[i][i] += 1.0;
    }
    return SolveLinear(std::move(a), e);
}

// Reflected radiosity b = B - E, the quantity both walks estimate.
inline std::vector<double> ReflectedRadiosity(const Matrix& f,
                                              const std::vector<double>& r,
                                              const std::vector<double>& e) {
    std::vector<double> b = SolveRadiosity(f, r, e);
    for (std::size_t i = 0; i < b.size(); ++i) b[i] -= e[i];
    return b;
}

// Default source-selection probabilities of shooting, p_s = Phi_s / Phi_T with
// Phi_s = E_s A_s (zero for non-emitters).
inline std::vector<double> PowerProportional(const std::vector<double>& e,
                                             const std::vector<double>& a) {
    if (e.size() != a.size())
        throw std::invalid_argument("PowerProportional: size mismatch");
    std::vector<double> p(e.size());
    double total = 0.0;
    for (std::size_t s = 0; s < e.size(); ++s) total += p[s] = e[s] * a[s];
    if (!(total > 0.0)) throw std::invalid_argument("PowerProportional: no power");
    for (double& v : p) v /= total;
    return p;
}

// lambda_i = [F (I - diag(R) F)^-1]_ii: expected number of returns to i of an analog
// (alpha = R, unit weight) particle that leaves i.
inline std::vector<double> ReturnCount(const Matrix& f, const std::vector<double>& r) {
    internal::CheckSizes(f, {r.size()});
    const Matrix g = Multiply(f, InverseOfIdentityMinus(ScaleRows(r, f)));
    std::vector<double> lambda(f.size());
    for (std::size_t i = 0; i < f.size(); ++i) lambda[i] = g[i][i];
    return lambda;
}

// zeta[i][s] = [R'F (I - R'F)^-1]_is E_s with R' = R^2/alpha: the reflected radiosity at
// i due to source s in the modified scene (README.md, "The method").
inline Matrix Zeta(const Matrix& f, const std::vector<double>& r,
                   const std::vector<double>& e, const std::vector<double>& alpha) {
    internal::CheckSizes(f, {r.size(), e.size(), alpha.size()});
    internal::CheckSurvival(alpha);
    return ScaleColumns(
        internal::ReflectedResponse(f, internal::ModifiedReflectance(r, alpha)), e);
}

// rho(diag(R^2/alpha) F): the variance of both walks is finite iff this is < 1.
inline double VarianceSpectralRadius(const Matrix& f, const std::vector<double>& r,
                                     const std::vector<double>& alpha) {
    internal::CheckSurvival(alpha);
    return NonNegativeSpectralRadius(
        ScaleRows(internal::ModifiedReflectance(r, alpha), f));
}

// rho(diag(R^4/alpha^3) F): the fourth moment (and so the reliability of a sample
// variance) is finite iff this is < 1.
inline double FourthMomentSpectralRadius(const Matrix& f, const std::vector<double>& r,
                                         const std::vector<double>& alpha) {
    internal::CheckSurvival(alpha);
    std::vector<double> q(r.size());
    for (std::size_t k = 0; k < r.size(); ++k) {
        q[k] = std::pow(r[k], 4) / std::pow(alpha[k], 3);
    }
    return NonNegativeSpectralRadius(ScaleRows(q, f));
}

// Variance of ONE shooting path's score for b_i (the paper's variances (README.md, "The
// method"), shooting):
//   Var_i = alpha_i (1 + 2 R_i lambda_i) S_i - m_i^2,
//   S_i = sum_{s: p_s > 0} Phi_s zeta_is / (A_i p_s),
// for a path that picks source s with probability p_s and starts with weight
// w = Phi_s / p_s, Phi_s = E_s A_s of this same channel, and scores w R_i / A_i on every
// hit of i (w on arrival, before the survival test), the hits of one path summed into one
// score.
//
// m_i is the mean score: m_i = sum_{s: p_s > 0} [RF(I-RF)^-1]_is E_s, which is b_i when
// every emitter has p_s > 0 (an emitter with p_s = 0 is never shot, so the estimator then
// has mean m_i < b_i, and this returns the variance about that mean).
//
// Derivation (checked by simulation in exact_box_test.cc): with G' = F(I - R'F)^-1 the
// expected sum of squared arrival weights per unit start weight (each survival
// contributes alpha_l (R_l/alpha_l)^2 = R'_l), and R_i lambda_i the expected weighted
// future visits to i after surviving at i, E[X_i^2] = (R_i/A_i)^2 sum_s Phi_s^2/p_s G'_si
// (1 + 2 R_i lambda_i); reciprocity A_s G'_si = A_i G'_is turns it into the zeta form
// above. It needs exact (reciprocal) form factors, which BoxFormFactors gives.
inline std::vector<double> ShootingVariance(const Matrix& f, const std::vector<double>& r,
                                            const std::vector<double>& e,
                                            const std::vector<double>& a,
                                            const std::vector<double>& alpha,
                                            const std::vector<double>& p) {
    internal::CheckSizes(f, {r.size(), e.size(), a.size(), alpha.size(), p.size()});
    const std::size_t n = f.size();
    const Matrix zeta = Zeta(f, r, e, alpha);
    const Matrix response = internal::ReflectedResponse(f, r);
    const std::vector<double> lambda = ReturnCount(f, r);
    std::vector<double> var(n);
    for (std::size_t i = 0; i < n; ++i) {
        double second = 0.0;
        double mean = 0.0;
        for (std::size_t s = 0; s < n; ++s) {
            if (!(p[s] > 0.0)) continue;
            const double phi = e[s] * a[s];
            second += phi * zeta[i][s] / (a[i] * p[s]);
            mean += response[i][s] * e[s];
        }
        second *= alpha[i] * (1.0 + 2.0 * r[i] * lambda[i]);
        var[i] = second - mean * mean;
    }
    return var;
}

// Shooting with the default source selection p_s = Phi_s / Phi_T:
//   Var_i = alpha_i Phi_T (1 + 2 R_i lambda_i) zeta_i / A_i - b_i^2,
//   zeta_i = sum_s zeta_is.
inline std::vector<double> ShootingVariance(const Matrix& f, const std::vector<double>& r,
                                            const std::vector<double>& e,
                                            const std::vector<double>& a,
                                            const std::vector<double>& alpha) {
    return ShootingVariance(f, r, e, a, alpha, PowerProportional(e, a));
}

// Variance of ONE gathering path's score X/p_i for b_i, for a path started at i with
// probability p_i > 0 (the paper's variances (README.md, "The method"), gathering):
//   Var_i = (alpha_i / p_i) sum_s (E_s + 2 b_s) zeta_is - b_i^2.
// The path starts at i with weight R_i and no survival test at i, scores w E_j at every
// hit of j, then plays the survival test at j. The leading alpha_i cancels against the
// R'_i of zeta (alpha_i zeta_is = R_i^2 [F(I-R'F)^-1]_is E_s): the start itself has no
// survival test, and alpha_i enters only through the path's returns to i.
inline std::vector<double> GatheringVariance(const Matrix& f,
                                             const std::vector<double>& r,
                                             const std::vector<double>& e,
                                             const std::vector<double>& alpha,
                                             const std::vector<double>& p) {
    internal::CheckSizes(f, {r.size(), e.size(), alpha.size(), p.size()});
    const std::size_t n = f.size();
    const Matrix zeta = Zeta(f, r, e, alpha);
    const std::vector<double> b = ReflectedRadiosity(f, r, e);
    std::vector<double> var(n);
    for (std::size_t i = 0; i < n; ++i) {
        double second = 0.0;
        for (std::size_t s = 0; s < n; ++s) second += (e[s] + 2.0 * b[s]) * zeta[i][s];
        var[i] = alpha[i] / p[i] * second - b[i] * b[i];
    }
    return var;
}

// Gathering with a path that always starts at i (p_i = 1):
//   Var_i = alpha_i sum_s (E_s + 2 b_s) zeta_is - b_i^2.
inline std::vector<double> GatheringVariance(const Matrix& f,
                                             const std::vector<double>& r,
                                             const std::vector<double>& e,
                                             const std::vector<double>& alpha) {
    return GatheringVariance(f, r, e, alpha, std::vector<double>(f.size(), 1.0));
}

// Expected number of rays cast by a path that leaves patch k (the paper's variances
// (README.md, "The method"), expected cost):
//   h = (I - F diag(alpha))^-1 1,  i.e.  h_k = 1 + sum_l F_kl alpha_l h_l:
// the path casts one ray from k, lands on l with probability F_kl (or escapes), survives
// there with probability alpha_l and then is a path leaving l. There is no survival test
// at the start patch, for shooting (leaving the source s) and gathering (leaving i)
// alike. Verified against simulated ray counts in exact_box_test.cc, which also shows
// that the other orientation, (I - diag(alpha) F)^-1 1, is wrong when alpha is not
// constant. The expected cost of a shooting path is sum_s p_s h_s.
inline std::vector<double> ExpectedCost(const Matrix& f,
                                        const std::vector<double>& alpha) {
    internal::CheckSizes(f, {alpha.size()});
    internal::CheckSurvival(alpha);
    Matrix a = ScaleColumns(f, alpha);
    for (std::size_t i = 0; i < a.size(); ++i) {
        for (auto& v : a[i]) v = -v;
        a[i][i] += 1.0;
    }
    return SolveLinear(std::move(a), std::vector<double>(f.size(), 1.0));
}

// ---------------------------------------------------------------------------------------
// Gathering with light sampling (README.md, "Gathering with light sampling").
// ---------------------------------------------------------------------------------------

// A face of the box as the scene builds it (builtin_scenes.cc, BoxQuads): corner o, edges
// e1 and e2 (the quad is o, o + e1, o + e1 + e2, o + e2), unit normal n = e1 x e2 / |..|
// facing the interior.
struct BoxRect {
    double o[3], e1[3], e2[3], n[3];
    double area;
};

// The faces of the box in patch order.
inline std::vector<BoxRect> BoxRects(double w, double h, double d, bool open) {
    // Corner, first edge, second edge per face, as BoxQuads lists them.
    const double quads[6][3][3] = {
        {{0, 0, 0}, {0, 0, d}, {w, 0, 0}},  // floor, normal +y
        {{0, h, 0}, {w, 0, 0}, {0, 0, d}},  // ceiling, normal -y
        {{0, 0, 0}, {w, 0, 0}, {0, h, 0}},  // back z = 0, normal +z
        {{0, 0, d}, {0, h, 0}, {w, 0, 0}},  // front z = d, normal -z
        {{0, 0, 0}, {0, h, 0}, {0, 0, d}},  // left x = 0, normal +x
        {{w, 0, 0}, {0, 0, d}, {0, h, 0}},  // right x = w, normal -x
    };
    std::vector<BoxRect> rects;
    for (int f = 0; f < 6; ++f) {
        if (open && f == kFront) continue;
        BoxRect r;
        for (int c = 0; c < 3; ++c) {
            r.o[c] = quads[f][0][c];
            r.e1[c] = quads[f][1][c];
            r.e2[c] = quads[f][2][c];
        }
        const double cr[3] = {r.e1[1] * r.e2[2] - r.e1[2] * r.e2[1],
                              r.e1[2] * r.e2[0] - r.e1[0] * r.e2[2],
                              r.e1[0] * r.e2[1] - r.e1[1] * r.e2[0]};
        r.area = std::sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]);
        for (int c = 0; c < 3; ++c) r.n[c] = cr[c] / r.area;
        rects.push_back(r);
    }
    return rects;
}

// Gauss-Legendre nodes and weights on [0, 1], n points (Newton's method on P_n).
inline std::pair<std::vector<double>, std::vector<double>> GaussLegendre01(int n) {
    std::vector<double> x(n), w(n);
    for (int i = 0; i < n; ++i) {
        double z = std::cos(std::numbers::pi * (i + 0.75) / (n + 0.5));
        double dp = 0;
        for (int it = 0; it < 100; ++it) {
            double p0 = 1, p1 = z;  // P_0, P_1
            for (int k = 2; k <= n; ++k) {
                const double p2 = ((2.0 * k - 1) * z * p1 - (k - 1.0) * p0) / k;
                p0 = p1;
                p1 = p2;
            }
            dp = n * (z * p1 - p0) / (z * z - 1);
            const double step = p1 / dp;
            z -= step;
            if (std::abs(step) < 1e-15) break;
        }
        x[i] = 0.5 * (1 - z);
        w[i] =
            1.0 / ((1 - z * z) * dp * dp);  // 2 / ((1 - z^2) P_n'^2), halved for [0, 1]
    }
    return {x, w};
}

// (1/A_x) \int_x \int_y g(G(p, q)) dq dp over two faces of the (convex) box, where
// G = cos_p cos_q / (pi r^2) (every point of one face sees every point of another) and
// g(G) is bounded by a constant: a tensor Gauss-Legendre rule of n points per coordinate
// after the map t -> 3t^2 - 2t^3, which crowds the points towards the faces' edges (where
// two adjacent faces meet, G is unbounded and g(G) varies fastest).
template <typename Fn>
double BoxPairIntegral(const BoxRect& x, const BoxRect& y, int n, Fn g) {
    const auto [t, wt] = GaussLegendre01(n);
    std::vector<double> s(n), ws(n);
    for (int i = 0; i < n; ++i) {
        s[i] = t[i] * t[i] * (3 - 2 * t[i]);
        ws[i] = wt[i] * 6 * t[i] * (1 - t[i]);
    }
    double sum = 0;
    for (int a = 0; a < n; ++a) {
        for (int b = 0; b < n; ++b) {
            double p[3];
            for (int c = 0; c < 3; ++c) p[c] = x.o[c] + s[a] * x.e1[c] + s[b] * x.e2[c];
            const double wp = ws[a] * ws[b];
            for (int u = 0; u < n; ++u) {
                for (int v = 0; v < n; ++v) {
                    double dv[3], r2 = 0, cp = 0, cq = 0;
                    for (int c = 0; c < 3; ++c) {
                        dv[c] = y.o[c] + s[u] * y.e1[c] + s[v] * y.e2[c] - p[c];
                        r2 += dv[c] * dv[c];
                        cp += x.n[c] * dv[c];
                        cq -= y.n[c] * dv[c];
                    }
                    if (!(cp > 0 && cq > 0 && r2 > 0)) continue;
                    const double geometry = cp * cq / (std::numbers::pi * r2 * r2);
                    sum += wp * ws[u] * ws[v] * g(geometry);
                }
            }
        }
    }
    return sum * y.area;  // (1/A_x) * A_x * A_y from the unit-square parameters
}

// The light sample's share of the form factors, L[k][s] = (1/A_k) \int_k \int_s
// G p_s' / (p_s' + G) dy dx with p_s' = p_s / A_s the light sample's density on s: the
// part of F_ks that light sampling accounts for, and F_ks - L_ks the part left to the
// walk's own rays (their balance-heuristic weight G / (p_s' + G) integrated). Zero for a
// patch that does not emit. `p` is the emitter-selection probability per patch.
inline Matrix BoxLightShares(double w, double h, double d, bool open,
                             const std::vector<double>& p, int n = 24) {
    const std::vector<BoxRect> rects = BoxRects(w, h, d, open);
    const std::size_t m = rects.size();
    if (p.size() != m) throw std::invalid_argument("BoxLightShares: size mismatch");
    Matrix l(m, std::vector<double>(m, 0.0));
    for (std::size_t k = 0; k < m; ++k) {
        for (std::size_t s = 0; s < m; ++s) {
            if (k == s || !(p[s] > 0)) continue;
            const double density = p[s] / rects[s].area;
            l[k][s] = BoxPairIntegral(rects[k], rects[s], n, [density](double g) {
                return g * density / (density + g);
            });
        }
    }
    return l;
}

// Variance of ONE light-sampling gathering path's score for b_i (the path always starts
// at i), README.md, "Gathering with light sampling". With the bounce's share
// P = F - L (L from BoxLightShares), m = F (E + b) (so b = R m), and per patch
//   e_k = sum_s P_ks E_s          (mean emission score of the walk's ray from k)
//   l_k = sum_s L_ks E_s          (mean light-sample score at k)
//   c_k = sum_s P_ks E_s^2 + 2 l_k (e_k + sum_j F_kj b_j) + 2 sum_j P_kj E_j b_j,
// the second moment of the score of a path leaving k with unit weight is
//   M = (I - F diag(R^2/alpha))^-1 c,
// and Var_i = R_i^2 M_i - b_i^2. It is finite iff rho(diag(R^2/alpha) F) < 1, as for
// plain gathering. With L = 0 (no light sampling) c = F diag(E) (E + 2b) and this is
// GatheringVariance.
inline std::vector<double> LightSamplingGatheringVariance(
    const Matrix& f, const Matrix& light_share, const std::vector<double>& r,
    const std::vector<double>& e, const std::vector<double>& alpha) {
    internal::CheckSizes(f, {r.size(), e.size(), alpha.size(), light_share.size()});
    internal::CheckSurvival(alpha);
    const std::size_t n = f.size();
    const std::vector<double> b = ReflectedRadiosity(f, r, e);
    std::vector<double> c(n, 0.0);
    for (std::size_t k = 0; k < n; ++k) {
        double e_k = 0, l_k = 0, fb = 0, square = 0, cross = 0;
        for (std::size_t j = 0; j < n; ++j) {
            const double pk = f[k][j] - light_share[k][j];
            e_k += pk * e[j];
            l_k += light_share[k][j] * e[j];
            fb += f[k][j] * b[j];
            square += pk * e[j] * e[j];
            cross += pk * e[j] * b[j];
        }
        c[k] = square + 2 * l_k * (e_k + fb) + 2 * cross;
    }
    const Matrix frp = ScaleColumns(f, internal::ModifiedReflectance(r, alpha));
    const std::vector<double> m = Multiply(InverseOfIdentityMinus(frp), c);
    std::vector<double> var(n);
    for (std::size_t i = 0; i < n; ++i) var[i] = r[i] * r[i] * m[i] - b[i] * b[i];
    return var;
}

}  // namespace rad::testing

#endif  // RAD_TESTS_EXACT_BOX_H_
