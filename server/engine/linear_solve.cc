#include "engine/linear_solve.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "engine/error.h"

namespace rad {
namespace {

void ThrowIfStopped(const std::stop_token& stop, const char* what) {
    if (stop.stop_requested())
        throw Error(ErrorCode::kCancelled, std::string(what) + " cancelled");
}

}  // namespace

std::vector<double> SolveNeumann(const SparseRows& f, std::span<const double> r,
                                 std::span<const double> v, double tolerance,
                                 int max_iterations, std::stop_token stop) {
    const size_t n = f.rows();
    std::vector<double> x(v.begin(), v.end()), fx(n);
    for (int it = 0; it < max_iterations; ++it) {
        ThrowIfStopped(stop, "the linear solve");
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
    throw Error(
        ErrorCode::kFailedPrecondition,
        "the series x = v + R F x does not converge (spectral radius of R F >= 1?)");
}

ReferenceSolution SolveReference(const Scene& scene, const SparseRows& f,
                                 double tolerance, std::stop_token stop) {
    const size_t n = scene.num_patches();
    ReferenceSolution ref;
    ref.radiosity.resize(n);
    std::vector<double> r(n), e(n);
    for (int c = 0; c < 3; ++c) {
        for (size_t i = 0; i < n; ++i)
            r[i] = scene.reflectance(i)[c], e[i] = scene.emission(i)[c];
        std::vector<double> b =
            SolveNeumann(f, r, e, tolerance, kMaxNeumannIterations, stop);
        for (size_t i = 0; i < n; ++i) ref.radiosity[i][c] = b[i];
    }
    return ref;
}

double SpectralRadius(const SparseRows& f, std::span<const double> d, int iterations,
                      std::stop_token stop) {
    // Power method on (I + A) / 2, A = diag(d) F: the shift makes a nonnegative matrix
    // primitive, so the iteration converges even for periodic chains; rho(A) = 2 mu - 1.
    const size_t n = f.rows();
    std::vector<double> x(n, 1.0 / double(n)), ax(n);
    double mu = 0;
    for (int it = 0; it < iterations; ++it) {
        ThrowIfStopped(stop, "the spectral radius");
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
                   double* rho, double* rho_fourth, std::stop_token stop) {
    const size_t n = scene.num_patches();
    std::vector<double> d2(n), d4(n);
    *rho = *rho_fourth = 0;
    for (int c = 0; c < 3; ++c) {
        for (size_t i = 0; i < n; ++i) {
            const double r = scene.reflectance(i)[c], a = policy.alpha[i];
            d2[i] = a > 0 ? r * r / a : 0;
            d4[i] = a > 0 ? r * r * r * r / (a * a * a) : 0;
        }
        *rho = std::max(*rho, SpectralRadius(f, d2, kPowerIterations, stop));
        *rho_fourth =
            std::max(*rho_fourth, SpectralRadius(f, d4, kPowerIterations, stop));
    }
}

std::vector<std::string> VarianceCheck::Warnings() const {
    std::vector<std::string> w;
    char buf[320];
    if (!variance_exists()) {
        std::snprintf(
            buf, sizeof buf,
            "the variance of this policy is INFINITE: spectral radius of "
            "diag(R^2/alpha) F = %.4g >= 1; estimates converge slowly and erratically "
            "and the reported variance is meaningless",
            rho);
        w.push_back(buf);
    } else if (!variance_estimate_reliable()) {
        std::snprintf(
            buf, sizeof buf,
            "the reported variance is UNRELIABLE: spectral radius of "
            "diag(R^4/alpha^3) F = %.4g >= 1 (the variance exists, rho = %.4g, but its "
            "estimate has infinite variance)",
            rho_fourth, rho);
        w.push_back(buf);
    }
    return w;
}

VarianceCheck VarianceBounds(const Scene& scene, const SurvivalPolicy& policy) {
    VarianceCheck check;
    for (size_t i = 0; i < scene.num_patches(); ++i) {
        const double a = policy.alpha[i];
        if (a <= 0) continue;
        const double r = scene.reflectance(i).MaxComponent();
        check.rho = std::max(check.rho, r * r / a);
        check.rho_fourth = std::max(check.rho_fourth, r * r * r * r / (a * a * a));
    }
    return check;
}

uint32_t VarianceCheckRaysPerPatch(size_t patches) {
    return uint32_t(
        std::clamp<double>(4e6 / double(std::max<size_t>(1, patches)), 16, 256));
}

VarianceCheck CheckVariance(const Scene& scene, const RayCaster& caster,
                            const SurvivalPolicy& policy, uint32_t rays_per_patch,
                            std::stop_token stop) {
    VarianceCheck check = VarianceBounds(scene, policy);
    if (check.variance_exists() && check.variance_estimate_reliable()) return check;
    FormFactorOptions o;
    o.rays_per_patch = rays_per_patch > 0
                           ? rays_per_patch
                           : VarianceCheckRaysPerPatch(scene.num_patches());
    SparseRows f = EstimateFormFactors(scene, caster, o, stop);
    SpectralRadii(scene, f, policy, &check.rho, &check.rho_fourth, stop);
    check.estimated = true;
    return check;
}

}  // namespace rad
