#include "engine/form_factors.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cstdio>
#include <cmath>
#include <limits>

#include "engine/error.h"
#include "engine/rng.h"
#include "engine/sampling.h"
#include "engine/walk.h"

namespace rad {
namespace {

constexpr uint32_t kHaltonBases[4] = {2, 3, 5, 7};

// The radical inverse of k in base b: k's digits mirrored about the radix point.
double RadicalInverse(uint32_t base, uint64_t k) {
    double inv = 1.0 / base, f = inv, x = 0;
    while (k > 0) {
        x += double(k % base) * f;
        k /= base;
        f *= inv;
    }
    return x;
}

// F_ij for an emitter j by sampling point pairs x on i, y on j (randomised Halton points,
// one rotation per pair of patches): F_ij = A_j E[cos_x cos_y / (pi r^2) V(x, y)].
double EmitterFormFactor(const Scene& scene, const RayCaster& caster, uint32_t i, uint32_t j,
                         uint32_t samples, uint64_t seed) {
    const Triangle* triangles = scene.triangles().data();
    const Triangle* ti0 = triangles + scene.patch(i).first_triangle;
    const Triangle* tj0 = triangles + scene.patch(j).first_triangle;
    // Quick rejection: j entirely behind i, or i entirely behind j.
    const Patch& pi = scene.patch(i);
    const Patch& pj = scene.patch(j);
    auto behind = [&](const Patch& p, const Patch& q) {
        for (uint32_t v = 0; v < q.vertex_count; ++v) {
            if (Dot(scene.vertices()[q.first_vertex + v] - p.centroid, p.normal) > 1e-7f) {
                return false;
            }
        }
        return true;
    };
    if (behind(pi, pj) || behind(pj, pi)) return 0;
    Pcg32 rng(Mix64(seed ^ Mix64((uint64_t(i) << 32) | j)), 11);
    const double shift[4] = {rng.Uniform(), rng.Uniform(), rng.Uniform(), rng.Uniform()};
    double sum = 0;
    for (uint32_t k = 0; k < samples; ++k) {
        double u[4];
        for (int d = 0; d < 4; ++d) {
            u[d] = RadicalInverse(kHaltonBases[d], k + 1) + shift[d];
            u[d] -= std::floor(u[d]);
        }
        float a, b;
        const Triangle& ti = PickTriangleReusing(ti0, u[0], &a);
        const Vec3 x = UniformPointOnTriangle(ti, a, float(u[1]));
        const Triangle& tj = PickTriangleReusing(tj0, u[2], &b);
        const Vec3 y = UniformPointOnTriangle(tj, b, float(u[3]));
        const Vec3 d = y - x;
        const float r2 = Dot(d, d);
        const float cx = Dot(ti.normal, d), cy = -Dot(tj.normal, d);
        if (!(cx > 0 && cy > 0 && r2 > 0)) continue;
        // Visible when the first thing a ray from x towards y meets is j itself.
        const Vec3 origin = x + ti.normal * scene.ray_offset();
        Hit h = caster.Intersect(Ray{origin, y - origin});
        if (h.miss() || scene.triangle_patch(h.triangle) != j) continue;
        sum += double(cx) * cy / (M_PI * double(r2) * r2);
    }
    return sum / samples * scene.area(j);
}

}  // namespace

void SparseRows::Multiply(std::span<const double> x, std::span<double> y) const {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, rows(), 1024),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t i = r.begin(); i < r.end(); ++i) {
                              double s = 0;
                              for (uint64_t k = row_begin[i]; k < row_begin[i + 1]; ++k) {
                                  s += double(value[k]) * x[col[k]];
                              }
                              y[i] = s;
                          }
                      });
}

void SparseRows::MultiplyTransposed(std::span<const double> x, std::span<double> y) const {
    std::fill(y.begin(), y.end(), 0.0);
    for (size_t i = 0; i < rows(); ++i) {
        for (uint64_t k = row_begin[i]; k < row_begin[i + 1]; ++k) {
            y[col[k]] += double(value[k]) * x[i];
        }
    }
}

SparseRows EstimateFormFactors(const Scene& scene, const RayCaster& caster,
                               const FormFactorOptions& options, std::stop_token stop) {
    const size_t n = scene.num_patches();
    const uint32_t k = options.rays_per_patch;
    if (k == 0) ThrowInvalid("form factors need at least one ray per patch");
    const double worst = double(n) * double(std::min<size_t>(n, k)) * 8.0;
    if (worst > double(options.max_bytes)) {
        throw Error(ErrorCode::kResourceExhausted,
                    "form factors with " + std::to_string(k) + " rays per patch on " +
                        std::to_string(n) + " patches could need " +
                        std::to_string(uint64_t(worst / (1 << 20))) +
                        " MiB (limit " + std::to_string(options.max_bytes >> 20) +
                        " MiB); use fewer rays per patch");
    }
    std::vector<std::vector<std::pair<uint32_t, float>>> rows(n);
    const Triangle* triangles = scene.triangles().data();
    // Form factors to small emitters set the direct light, the largest term of most B, and a
    // cosine ray finds a small light too rarely: at 1,093 Cornell patches and 27k rays per
    // patch that alone left the reference 1.3% off. Where the emitters are a small part of
    // the scene, their columns come instead from point pairs sampled on both patches.
    double emitter_area = 0;
    for (uint32_t s : scene.emitters()) emitter_area += scene.area(s);
    const double pair_budget = 4e7;
    const uint32_t pair_samples = uint32_t(std::min<double>(
        4096, pair_budget / (double(n) * std::max<size_t>(1, scene.emitters().size()))));
    const bool sample_emitters = options.sample_emitters &&
                                 emitter_area < 0.1 * scene.total_area() && pair_samples >= 64;
    // Rays from a randomised quasi-random sequence: the 4D Halton points (bases 2, 3, 5, 7)
    // shifted modulo 1 by a random vector per patch (Cranley-Patterson rotation). Each row
    // stays an unbiased estimate, and its error falls faster than K^-1/2 (measured on the
    // Cornell box at 1,093 patches and 27k rays per patch: the reference's own relative RMS
    // error is 0.13%, against 0.31% with independent rays).
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 8), [&](const tbb::blocked_range<size_t>& r) {
        std::vector<uint32_t> hits;
        for (size_t i = r.begin(); i < r.end(); ++i) {
            if (stop.stop_requested()) return;
            Pcg32 rng(Mix64(options.seed ^ Mix64(i)), i);
            const double shift[4] = {rng.Uniform(), rng.Uniform(), rng.Uniform(), rng.Uniform()};
            const Patch& p = scene.patch(i);
            hits.clear();
            for (uint32_t ray = 0; ray < k; ++ray) {
                double u[4];
                for (int d = 0; d < 4; ++d) {
                    u[d] = RadicalInverse(kHaltonBases[d], ray + 1) + shift[d];
                    u[d] -= std::floor(u[d]);
                }
                // The first number picks the triangle and, rescaled, places the point.
                float a;
                const Triangle& t = PickTriangleReusing(triangles + p.first_triangle, u[0], &a);
                Ray q{UniformPointOnTriangle(t, a, float(u[1])) + t.normal * scene.ray_offset(),
                      CosineDirection(t, float(u[2]), float(u[3]))};
                Hit h = caster.Intersect(q);
                if (!h.miss() && Dot(q.direction, h.ng) < 0) {
                    hits.push_back(scene.triangle_patch(h.triangle));
                }
            }
            std::sort(hits.begin(), hits.end());
            auto& row = rows[i];
            for (size_t s = 0; s < hits.size();) {
                size_t e = s;
                while (e < hits.size() && hits[e] == hits[s]) ++e;
                if (!sample_emitters || scene.emission(hits[s]).IsZero()) {
                    row.push_back({hits[s], float(double(e - s) / k)});
                }
                s = e;
            }
            if (sample_emitters) {
                for (uint32_t s : scene.emitters()) {
                    if (s == i) continue;
                    double v = EmitterFormFactor(scene, caster, uint32_t(i), s, pair_samples,
                                                 options.seed);
                    if (v > 0) row.push_back({s, float(v)});
                }
                std::sort(row.begin(), row.end());
            }
        }
    });
    if (stop.stop_requested()) throw Error(ErrorCode::kCancelled, "form factors cancelled");
    SparseRows f;
    f.row_begin.resize(n + 1, 0);
    for (size_t i = 0; i < n; ++i) f.row_begin[i + 1] = f.row_begin[i] + rows[i].size();
    f.col.reserve(f.row_begin[n]);
    f.value.reserve(f.row_begin[n]);
    for (auto& row : rows) {
        for (auto [j, v] : row) f.col.push_back(j), f.value.push_back(v);
        std::vector<std::pair<uint32_t, float>>().swap(row);
    }
    return f;
}

std::vector<double> SolveNeumann(const SparseRows& f, std::span<const double> r,
                                 std::span<const double> v, double tolerance,
                                 int max_iterations) {
    const size_t n = f.rows();
    std::vector<double> x(v.begin(), v.end()), fx(n);
    for (int it = 0; it < max_iterations; ++it) {
        f.Multiply(x, fx);
        double change = 0, size = 0;
        for (size_t i = 0; i < n; ++i) {
            double next = v[i] + r[i] * fx[i];
            change = std::max(change, std::abs(next - x[i]));
            size = std::max(size, std::abs(next));
            x[i] = next;
        }
        if (!std::isfinite(size)) break;
        if (change <= tolerance * size) return x;
    }
    throw Error(ErrorCode::kFailedPrecondition,
                "the series x = v + R F x does not converge (spectral radius of R F >= 1?)");
}

ReferenceSolution SolveReference(const Scene& scene, const SparseRows& f, double tolerance) {
    const size_t n = scene.num_patches();
    ReferenceSolution ref;
    ref.radiosity.resize(n);
    std::vector<double> r(n), e(n);
    for (int c = 0; c < 3; ++c) {
        for (size_t i = 0; i < n; ++i) r[i] = scene.reflectance(i)[c], e[i] = scene.emission(i)[c];
        std::vector<double> b = SolveNeumann(f, r, e, tolerance);
        for (size_t i = 0; i < n; ++i) ref.radiosity[i][c] = b[i];
    }
    return ref;
}

double SpectralRadius(const SparseRows& f, std::span<const double> d, int iterations) {
    // Power method on (I + A) / 2, A = diag(d) F: the shift makes a nonnegative matrix
    // primitive, so the iteration converges even for periodic chains; rho(A) = 2 mu - 1.
    const size_t n = f.rows();
    std::vector<double> x(n, 1.0 / double(n)), ax(n);
    double mu = 0;
    for (int it = 0; it < iterations; ++it) {
        f.Multiply(x, ax);
        double norm = 0;
        for (size_t i = 0; i < n; ++i) {
            ax[i] = 0.5 * (x[i] + d[i] * ax[i]);
            norm += ax[i];
        }
        if (!(norm > 0)) return 0;
        mu = norm;  // x sums to 1, so this is the growth factor
        for (size_t i = 0; i < n; ++i) x[i] = ax[i] / norm;
    }
    return std::max(0.0, 2 * mu - 1);
}

void SpectralRadii(const Scene& scene, const SparseRows& f, const SurvivalPolicy& policy,
                   double* rho, double* rho_fourth) {
    const size_t n = scene.num_patches();
    std::vector<double> d2(n), d4(n);
    *rho = *rho_fourth = 0;
    for (int c = 0; c < 3; ++c) {
        for (size_t i = 0; i < n; ++i) {
            const double r = scene.reflectance(i)[c], a = policy.alpha[i];
            d2[i] = a > 0 ? r * r / a : 0;
            d4[i] = a > 0 ? r * r * r * r / (a * a * a) : 0;
        }
        *rho = std::max(*rho, SpectralRadius(f, d2));
        *rho_fourth = std::max(*rho_fourth, SpectralRadius(f, d4));
    }
}

std::vector<std::string> VarianceCheck::Warnings() const {
    std::vector<std::string> w;
    char buf[320];
    if (!variance_exists()) {
        std::snprintf(buf, sizeof buf,
                      "the variance of this policy is INFINITE: spectral radius of "
                      "diag(R^2/alpha) F = %.4g >= 1; estimates converge slowly and erratically "
                      "and the reported variance is meaningless",
                      rho);
        w.push_back(buf);
    } else if (!variance_estimate_reliable()) {
        std::snprintf(buf, sizeof buf,
                      "the reported variance is UNRELIABLE: spectral radius of "
                      "diag(R^4/alpha^3) F = %.4g >= 1 (the variance exists, rho = %.4g, but its "
                      "estimate has infinite variance)",
                      rho_fourth, rho);
        w.push_back(buf);
    }
    return w;
}

VarianceCheck CheckVariance(const Scene& scene, const RayCaster& caster,
                            const SurvivalPolicy& policy, uint32_t rays_per_patch) {
    VarianceCheck check;
    const size_t n = scene.num_patches();
    for (size_t i = 0; i < n; ++i) {
        const double a = policy.alpha[i];
        if (a <= 0) continue;
        const double r = scene.reflectance(i).MaxComponent();
        check.rho = std::max(check.rho, r * r / a);
        check.rho_fourth = std::max(check.rho_fourth, r * r * r * r / (a * a * a));
    }
    if (check.rho < 1 && check.rho_fourth < 1) return check;
    FormFactorOptions o;
    o.rays_per_patch = rays_per_patch > 0
                           ? rays_per_patch
                           : uint32_t(std::clamp<double>(4e6 / double(n), 16, 256));
    SparseRows f = EstimateFormFactors(scene, caster, o);
    SpectralRadii(scene, f, policy, &check.rho, &check.rho_fourth);
    check.estimated = true;
    return check;
}

namespace {

// lambda_i = [F (I - RF)^-1]_ii per channel: the expected weighted number of returns to i
// of a particle leaving i, by walks on the sparse chain (no rays cast). Survival uses the
// largest channel's R; the weights R_c / alpha keep each channel unbiased.
std::vector<RgbD> ReturnCounts(const Scene& scene, const SparseRows& f,
                               const PredictOptions& options) {
    const size_t n = scene.num_patches();
    std::vector<RgbD> lambda(n);
    const uint32_t walks = options.return_walks_per_patch;
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 16), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t i = r.begin(); i < r.end(); ++i) {
            Pcg32 rng(Mix64(options.seed ^ Mix64(i)), 3);
            RgbD total;
            for (uint32_t w = 0; w < walks; ++w) {
                size_t at = i;
                RgbD weight(1.0);
                for (int step = 0; step < 100000; ++step) {
                    // Next patch from row `at` (the row deficit ends the walk).
                    double u = rng.Uniform(), acc = 0;
                    size_t next = n;
                    for (uint64_t k = f.row_begin[at]; k < f.row_begin[at + 1]; ++k) {
                        acc += f.value[k];
                        if (u < acc) {
                            next = f.col[k];
                            break;
                        }
                    }
                    if (next == n) break;
                    if (next == i) total += weight;
                    const Rgb rr = scene.reflectance(next);
                    const float a = rr.MaxComponent();
                    if (a == 0 || rng.Uniform() >= a) break;
                    weight *= RgbD(rr[0] / a, rr[1] / a, rr[2] / a);
                    at = next;
                }
            }
            lambda[i] = total / double(walks);
        }
    });
    return lambda;
}

// Expected rays of a path leaving each patch: h = (I - F diag(alpha))^-1 1, or its first
// L terms when paths are capped at L rays.
std::vector<double> ExpectedRays(const SparseRows& f, const SurvivalPolicy& policy) {
    const size_t n = f.rows();
    std::vector<double> alpha(policy.alpha.begin(), policy.alpha.end());
    if (policy.max_length == 0) {
        // g = alpha h solves g = alpha + diag(alpha) F g; then h = 1 + F g.
        std::vector<double> g = SolveNeumann(f, alpha, alpha, 1e-10);
        std::vector<double> h(n);
        f.Multiply(g, h);
        for (double& v : h) v += 1;
        return h;
    }
    std::vector<double> h(n, 1.0), g(n), fg(n);
    for (uint32_t step = 1; step < std::min<uint32_t>(policy.max_length, 100000); ++step) {
        for (size_t i = 0; i < n; ++i) g[i] = alpha[i] * h[i];
        f.Multiply(g, fg);
        double change = 0;
        for (size_t i = 0; i < n; ++i) {
            change = std::max(change, std::abs(1 + fg[i] - h[i]));
            h[i] = 1 + fg[i];
        }
        if (change < 1e-12) break;
    }
    return h;
}

}  // namespace

Prediction Predict(const Scene& scene, const SparseRows& f, const ReferenceSolution& reference,
                   const SurvivalPolicy& policy, Estimator estimator,
                   const PredictOptions& options) {
    const size_t n = scene.num_patches();
    Prediction p;
    p.ratio_ave = policy.ratio_ave;
    SpectralRadii(scene, f, policy, &p.rho, &p.rho_fourth);
    p.variance.assign(n, RgbD());
    const double inf = std::numeric_limits<double>::infinity();

    // Cost first: it exists whenever paths end.
    std::vector<double> h = ExpectedRays(f, policy);
    const bool shooting = estimator == Estimator::kShooting;
    double power_sum = 0;
    for (uint32_t s : scene.emitters()) power_sum += scene.power(s).Sum();
    if (shooting) {
        for (uint32_t s : scene.emitters()) p.cost += scene.power(s).Sum() / power_sum * h[s];
    } else {
        size_t traced = 0;
        for (size_t i = 0; i < n; ++i) {
            if (!scene.reflectance(i).IsZero()) p.cost += h[i], ++traced;
        }
        p.cost /= double(n);  // untraced (black) patches cost no ray
        (void)traced;
    }

    if (!p.variance_exists()) {
        for (auto& v : p.variance) v = RgbD(inf);
        p.area_variance = RgbD(inf);
        p.efficiency = 0;
        return p;
    }

    std::vector<RgbD> lambda;
    if (shooting) lambda = ReturnCounts(scene, f, options);
    std::vector<double> rp(n), v(n), b(n), alpha(n);
    for (size_t i = 0; i < n; ++i) alpha[i] = policy.alpha[i];
    for (int c = 0; c < 3; ++c) {
        for (size_t i = 0; i < n; ++i) {
            const double r = scene.reflectance(i)[c], e = scene.emission(i)[c];
            rp[i] = alpha[i] > 0 ? r * r / alpha[i] : 0;
            b[i] = reference.radiosity[i][c] - e;
            if (shooting) {
                // (Phi_s / p_s) E_s with p_s = Phi_s(summed) / Phi_T(summed)
                const double ps = scene.power(i).Sum() / power_sum;
                v[i] = e > 0 ? (double(scene.area(i)) * e / ps) * e : 0;
            } else {
                v[i] = e * (e + 2 * b[i]);
            }
        }
        // M v with M = R'F (I - R'F)^-1: y = v + R'F y, then M v = y - v.
        std::vector<double> y = SolveNeumann(f, rp, v, 1e-12);
        double area_var = 0;
        for (size_t i = 0; i < n; ++i) {
            const double mv = y[i] - v[i];
            double var;
            if (shooting) {
                const double r = scene.reflectance(i)[c];
                var = alpha[i] * (1 + 2 * r * lambda[i][c]) * mv / scene.area(i) - b[i] * b[i];
            } else {
                var = alpha[i] * mv - b[i] * b[i];
            }
            var = std::max(0.0, var);
            p.variance[i][c] = var;
            // Per path of the solve's budget: gathering spreads it over the N patches.
            area_var += scene.area(i) * var * (shooting ? 1.0 : double(n));
        }
        p.area_variance[c] = area_var / scene.total_area();
    }
    const double mean_var = p.area_variance.Sum() / 3;
    p.efficiency = mean_var > 0 && p.cost > 0 ? 1 / (mean_var * p.cost) : 0;
    return p;
}

}  // namespace rad
