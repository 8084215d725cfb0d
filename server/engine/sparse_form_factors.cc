#include "engine/sparse_form_factors.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

#include "engine/error.h"
#include "engine/rng.h"
#include "engine/sampling.h"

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
double EmitterFormFactor(const Scene& scene, const RayCaster& caster, uint32_t i,
                         uint32_t j, uint32_t samples, uint64_t seed) {
    const Triangle* triangles = scene.triangles().data();
    const Triangle* ti0 = triangles + scene.patch(i).first_triangle;
    const Triangle* tj0 = triangles + scene.patch(j).first_triangle;
    // Quick rejection: j entirely behind i, or i entirely behind j.
    const Patch& pi = scene.patch(i);
    const Patch& pj = scene.patch(j);
    auto behind = [&](const Patch& p, const Patch& q) {
        for (uint32_t v = 0; v < q.vertex_count; ++v) {
            if (Dot(scene.vertices()[q.first_vertex + v] - p.centroid, p.normal) >
                1e-7f) {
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
                        std::to_string(uint64_t(worst / (1 << 20))) + " MiB (limit " +
                        std::to_string(options.max_bytes >> 20) +
                        " MiB); use fewer rays per patch");
    }
    std::vector<std::vector<std::pair<uint32_t, float>>> rows(n);
    const Triangle* triangles = scene.triangles().data();
    // Form factors to small emitters set the direct light, the largest term of most B,
    // and a cosine ray finds a small light too rarely: at 1,093 Cornell patches and 27k
    // rays per patch that alone left the reference 1.3% off. Where the emitters are a
    // small part of the scene, their columns come instead from point pairs sampled on
    // both patches.
    double emitter_area = 0;
    for (uint32_t s : scene.emitters()) emitter_area += scene.area(s);
    // Pairs per emitter column: 4,096, or a quarter of the rays per patch when that is
    // more, so that the columns' error keeps falling with K (with a fixed 4,096 the
    // reference's own error stopped at 0.07% on the 993-patch box, from 3e5 rays per
    // patch on); at most 4e7 pairs in all, or n K / 4 when that is more.
    const double pair_budget = std::max(4e7, 0.25 * double(n) * double(k));
    const uint32_t pair_samples = uint32_t(std::min<double>(
        std::max(4096.0, 0.25 * double(k)),
        pair_budget / (double(n) * std::max<size_t>(1, scene.emitters().size()))));
    const bool sample_emitters = options.sample_emitters &&
                                 emitter_area < 0.1 * scene.total_area() &&
                                 pair_samples >= 64;
    // Rays from a randomised quasi-random sequence: the 4D Halton points (bases 2, 3, 5,
    // 7) shifted modulo 1 by a random vector per patch (Cranley-Patterson rotation). Each
    // row stays an unbiased estimate, and its error falls faster than K^-1/2 (measured on
    // the Cornell box at 1,093 patches and 27k rays per patch: the reference's own
    // relative RMS error is 0.13%, against 0.31% with independent rays).
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, n, 8), [&](const tbb::blocked_range<size_t>& r) {
            std::vector<uint32_t> hits;
            for (size_t i = r.begin(); i < r.end(); ++i) {
                if (stop.stop_requested()) return;
                Pcg32 rng(Mix64(options.seed ^ Mix64(i)), i);
                const double shift[4] = {rng.Uniform(), rng.Uniform(), rng.Uniform(),
                                         rng.Uniform()};
                const Patch& p = scene.patch(i);
                hits.clear();
                for (uint32_t ray = 0; ray < k; ++ray) {
                    double u[4];
                    for (int d = 0; d < 4; ++d) {
                        u[d] = RadicalInverse(kHaltonBases[d], ray + 1) + shift[d];
                        u[d] -= std::floor(u[d]);
                    }
                    // The first number picks the triangle and, rescaled, places the
                    // point.
                    float a;
                    const Triangle& t =
                        PickTriangleReusing(triangles + p.first_triangle, u[0], &a);
                    Ray q{UniformPointOnTriangle(t, a, float(u[1])) +
                              t.normal * scene.ray_offset(),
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
                        double v = EmitterFormFactor(scene, caster, uint32_t(i), s,
                                                     pair_samples, options.seed);
                        if (v > 0) row.push_back({s, float(v)});
                    }
                    std::sort(row.begin(), row.end());
                }
            }
        });
    if (stop.stop_requested())
        throw Error(ErrorCode::kCancelled, "form factors cancelled");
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

}  // namespace rad
