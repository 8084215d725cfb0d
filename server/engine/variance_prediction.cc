#include "engine/variance_prediction.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "engine/error.h"
#include "engine/rng.h"

namespace rad {
namespace {

// lambda_i = [F (I - RF)^-1]_ii per channel: the expected weighted number of returns to i
// of a particle leaving i, by walks on the sparse chain (no rays cast). Survival uses the
// largest channel's R; the weights R_c / alpha keep each channel unbiased.
std::vector<RgbD> ReturnCounts(const Scene& scene, const SparseRows& f,
                               const PredictOptions& options, std::stop_token stop) {
    const size_t n = scene.num_patches();
    std::vector<RgbD> lambda(n);
    const uint32_t walks = options.return_walks_per_patch;
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, n, 16), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t i = r.begin(); i < r.end(); ++i) {
                if (stop.stop_requested()) return;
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
    if (stop.stop_requested())
        throw Error(ErrorCode::kCancelled, "the prediction cancelled");
    return lambda;
}

}  // namespace

std::vector<double> ExpectedRays(const SparseRows& f, const SurvivalPolicy& policy,
                                 std::stop_token stop) {
    const size_t n = f.rows();
    std::vector<double> alpha(policy.alpha.begin(), policy.alpha.end());
    if (policy.max_length == 0) {
        // g = alpha h solves g = alpha + diag(alpha) F g; then h = 1 + F g.
        std::vector<double> g =
            SolveNeumann(f, alpha, alpha, 1e-10, kMaxNeumannIterations, stop);
        std::vector<double> h(n);
        f.Multiply(g, h);
        for (double& v : h) v += 1;
        return h;
    }
    std::vector<double> h(n, 1.0), g(n), fg(n);
    for (uint32_t step = 1; step < std::min<uint32_t>(policy.max_length, 100000);
         ++step) {
        if (stop.stop_requested()) {
            throw Error(ErrorCode::kCancelled, "the prediction cancelled");
        }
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

Prediction Predict(const Scene& scene, const SparseRows& f,
                   const ReferenceSolution& reference, const SurvivalPolicy& policy,
                   Estimator estimator, const PredictOptions& options,
                   std::stop_token stop) {
    const size_t n = scene.num_patches();
    Prediction p;
    p.ratio_ave = policy.ratio_ave;
    SpectralRadii(scene, f, policy, &p.rho, &p.rho_fourth, stop);
    p.variance.assign(n, RgbD());
    const double inf = std::numeric_limits<double>::infinity();

    // Cost first: it exists whenever paths end.
    std::vector<double> h = ExpectedRays(f, policy, stop);
    const bool shooting = estimator == Estimator::kShooting;
    double power_sum = 0;
    for (uint32_t s : scene.emitters()) power_sum += scene.power(s).Sum();
    if (shooting) {
        for (uint32_t s : scene.emitters())
            p.cost += scene.power(s).Sum() / power_sum * h[s];
    } else {
        for (size_t i = 0; i < n; ++i) {
            if (!scene.reflectance(i).IsZero()) p.cost += h[i];
        }
        p.cost /= double(n);  // untraced (black) patches cost no ray
    }

    if (!p.variance_exists()) {
        for (auto& v : p.variance) v = RgbD(inf);
        p.area_variance = RgbD(inf);
        p.efficiency = 0;
        return p;
    }

    std::vector<RgbD> lambda;
    if (shooting) lambda = ReturnCounts(scene, f, options, stop);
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
        std::vector<double> y =
            SolveNeumann(f, rp, v, 1e-12, kMaxNeumannIterations, stop);
        double area_var = 0;
        for (size_t i = 0; i < n; ++i) {
            const double mv = y[i] - v[i];
            double var;
            if (shooting) {
                const double r = scene.reflectance(i)[c];
                var = alpha[i] * (1 + 2 * r * lambda[i][c]) * mv / scene.area(i) -
                      b[i] * b[i];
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
    p.efficiency = Efficiency(p.area_variance, p.cost);
    return p;
}

Prediction PredictForStartShares(const Scene& scene, const SparseRows& f,
                                 const SurvivalPolicy& policy, const Prediction& even,
                                 std::span<const double> start_share,
                                 std::stop_token stop) {
    const size_t n = scene.num_patches();
    std::vector<double> h = ExpectedRays(f, policy, stop);
    // A black patch casts no ray: its paths carry weight R = 0 and end before the first.
    for (size_t i = 0; i < n; ++i) {
        if (scene.reflectance(i).IsZero()) h[i] = 0;
    }
    Prediction p = even;
    double area = 0;
    RgbD weighted;
    p.cost = 0;
    for (size_t i = 0; i < n; ++i) {
        const double w = start_share[i];
        if (w <= 0) continue;
        area += scene.area(i);
        weighted += even.variance[i] * (scene.area(i) / w);
        p.cost += w * h[i];
    }
    if (even.variance_exists()) p.area_variance = weighted / area;
    p.efficiency = Efficiency(p.area_variance, p.cost);
    return p;
}

double Efficiency(const RgbD& area_variance, double cost) {
    const double mean = area_variance.Sum() / 3;
    return std::isfinite(mean) && mean > 0 && cost > 0 ? 1 / (mean * cost) : 0;
}

}  // namespace rad
