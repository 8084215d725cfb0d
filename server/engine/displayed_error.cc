#include "engine/displayed_error.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <map>
#include <string>
#include <tuple>

#include "engine/error.h"
#include "engine/progressive_solve.h"

namespace rad {

SurfaceSamples SampleSurfaces(const Scene& scene, uint32_t n) {
    if (n == 0) ThrowInvalid("surface samples: need at least 1 point per triangle side");
    SurfaceSamples s;
    const size_t per_triangle = size_t(n) * n;
    s.points.reserve(scene.triangles().size() * per_triangle);
    s.patch.reserve(s.points.capacity());
    s.weight.reserve(s.points.capacity());
    for (uint32_t p = 0; p < scene.num_patches(); ++p) {
        const Patch& patch = scene.patch(p);
        double triangles_area = 0;
        for (uint32_t t = 0; t < patch.triangle_count; ++t) {
            const Triangle& tri = scene.triangles()[patch.first_triangle + t];
            triangles_area += 0.5 * double(Length(Cross(tri.e1, tri.e2)));
        }
        if (!(triangles_area > 0)) continue;
        for (uint32_t t = 0; t < patch.triangle_count; ++t) {
            const Triangle& tri = scene.triangles()[patch.first_triangle + t];
            // The patch's area shared by its triangles' areas, so that its weights add up
            // to Patch::area exactly as the other measures weigh it.
            const double w = double(patch.area) * 0.5 *
                             double(Length(Cross(tri.e1, tri.e2))) / triangles_area /
                             double(per_triangle);
            auto add = [&](double u, double v) {
                s.points.push_back(tri.p0 + tri.e1 * float(u / n) +
                                   tri.e2 * float(v / n));
                s.patch.push_back(p);
                s.weight.push_back(w);
            };
            // Sub-triangle (i, j) pointing like the triangle, and the one turned over
            // beside it: their centroids in the triangle's coordinates times n.
            for (uint32_t j = 0; j < n; ++j) {
                for (uint32_t i = 0; i + j < n; ++i) {
                    add(i + 1.0 / 3, j + 1.0 / 3);
                    if (i + j + 1 < n) add(i + 2.0 / 3, j + 2.0 / 3);
                }
            }
        }
    }
    return s;
}

std::vector<uint32_t> LocateSamples(const SurfaceSamples& samples, const Scene& sampled,
                                    const Scene& scene, const RayCaster& caster) {
    std::vector<uint32_t> located(samples.size(), 0);
    // Far enough in front of the point to clear a surface that the other mesh models a
    // little off (the Cornell box's red wall is warped by 3 mm: its fan and its bilinear
    // subdivision are up to 0.8 mm apart), near enough not to reach another surface.
    const float offset = 2e-3f * std::max(sampled.diagonal(), scene.diagonal());
    std::vector<char> failed(samples.size(), 0);
    tbb::parallel_for(
        tbb::blocked_range<size_t>(0, samples.size(), 4096),
        [&](const tbb::blocked_range<size_t>& r) {
            for (size_t k = r.begin(); k < r.end(); ++k) {
                const Vec3 n = sampled.patch(samples.patch[k]).normal;
                const Ray ray{samples.points[k] + n * offset, -n};
                const Hit h = caster.Intersect(ray);
                if (h.miss() || h.t > 2 * offset || Dot(ray.direction, h.ng) >= 0) {
                    failed[k] = 1;
                    continue;
                }
                located[k] = scene.triangle_patch(h.triangle);
            }
        });
    for (size_t k = 0; k < samples.size(); ++k) {
        if (!failed[k]) continue;
        const Vec3& x = samples.points[k];
        ThrowInvalid("displayed error: point (" + std::to_string(x.x) + ", " +
                     std::to_string(x.y) + ", " + std::to_string(x.z) + ") of patch " +
                     std::to_string(samples.patch[k]) + " of " + sampled.name() +
                     " has no front face of " + scene.name() +
                     " under it: the two scenes do not model the same surfaces");
    }
    return located;
}

std::vector<RgbD> SmoothAtSamples(const ElementMesh& mesh, const SmoothField& field,
                                  const SurfaceSamples& samples,
                                  std::span<const uint32_t> located) {
    if (located.size() != samples.size()) {
        ThrowInvalid("displayed error: " + std::to_string(located.size()) +
                     " located points for " + std::to_string(samples.size()) +
                     " samples");
    }
    std::vector<RgbD> out(samples.size());
    tbb::parallel_for(tbb::blocked_range<size_t>(0, samples.size(), 4096),
                      [&](const tbb::blocked_range<size_t>& r) {
                          for (size_t k = r.begin(); k < r.end(); ++k) {
                              out[k] =
                                  mesh.Evaluate(field, located[k], samples.points[k]);
                          }
                      });
    return out;
}

std::vector<RgbD> FlatAtSamples(std::span<const PatchResult> results,
                                std::span<const uint32_t> located) {
    std::vector<RgbD> out(located.size());
    for (size_t k = 0; k < located.size(); ++k) {
        if (located[k] >= results.size()) {
            ThrowInvalid("displayed error: a point lies on patch " +
                         std::to_string(located[k]) + " of a result with " +
                         std::to_string(results.size()) + " patches");
        }
        out[k] = results[located[k]].radiosity;
    }
    return out;
}

SampledReference SampleReference(const Scene& sampled, const SurfaceSamples& samples,
                                 std::vector<RgbD> radiosity) {
    if (radiosity.size() != sampled.num_patches()) {
        ThrowInvalid("displayed error: " + std::to_string(radiosity.size()) +
                     " reference values for " + std::to_string(sampled.num_patches()) +
                     " patches");
    }
    // Neighbours: patches of the same face that share a vertex position (bit for bit, as
    // subdivision makes them).
    std::map<std::tuple<uint32_t, uint32_t, uint32_t, uint32_t>, std::vector<uint32_t>>
        at;
    auto key = [&](uint32_t face, const Vec3& v) {
        return std::tuple{face, std::bit_cast<uint32_t>(v.x),
                          std::bit_cast<uint32_t>(v.y), std::bit_cast<uint32_t>(v.z)};
    };
    for (uint32_t p = 0; p < sampled.num_patches(); ++p) {
        const Patch& patch = sampled.patch(p);
        for (uint32_t k = 0; k < patch.vertex_count; ++k) {
            at[key(patch.face, sampled.vertices()[patch.first_vertex + k])].push_back(p);
        }
    }
    // Area centroids from the points (the midpoint rule gives each triangle's exactly),
    // so that R's mean over a patch is its B.
    std::vector<std::array<double, 3>> sum(sampled.num_patches(), {0, 0, 0});
    std::vector<double> weight(sampled.num_patches(), 0);
    for (size_t k = 0; k < samples.size(); ++k) {
        for (int c = 0; c < 3; ++c)
            sum[samples.patch[k]][c] += samples.weight[k] * samples.points[k][c];
        weight[samples.patch[k]] += samples.weight[k];
    }
    std::vector<Vec3> centroid(sampled.num_patches());
    for (uint32_t p = 0; p < sampled.num_patches(); ++p) {
        centroid[p] = weight[p] > 0 ? Vec3(float(sum[p][0] / weight[p]),
                                           float(sum[p][1] / weight[p]),
                                           float(sum[p][2] / weight[p]))
                                    : sampled.patch(p).centroid;
    }
    // Per patch: an orthonormal basis (u, v) of its plane and the least-squares gradient
    // of each channel in it, from the differences to its neighbours' B at their
    // centroids.
    struct Linear {
        Vec3 u, v;
        std::array<double, 3> gu{}, gv{};
    };
    std::vector<Linear> linear(sampled.num_patches());
    std::vector<uint32_t> near;
    for (uint32_t p = 0; p < sampled.num_patches(); ++p) {
        const Patch& patch = sampled.patch(p);
        near.clear();
        for (uint32_t k = 0; k < patch.vertex_count; ++k) {
            for (uint32_t q :
                 at[key(patch.face, sampled.vertices()[patch.first_vertex + k])]) {
                if (q != p) near.push_back(q);
            }
        }
        std::sort(near.begin(), near.end());
        near.erase(std::unique(near.begin(), near.end()), near.end());
        Linear& l = linear[p];
        const Vec3 edge = sampled.vertices()[patch.first_vertex + 1] -
                          sampled.vertices()[patch.first_vertex];
        l.u = Normalize(edge - patch.normal * Dot(edge, patch.normal));
        l.v = Cross(patch.normal, l.u);
        double suu = 0, suv = 0, svv = 0;
        std::array<double, 3> su{}, sv{};
        for (uint32_t q : near) {
            const Vec3 d = centroid[q] - centroid[p];
            const double du = Dot(d, l.u), dv = Dot(d, l.v);
            suu += du * du, suv += du * dv, svv += dv * dv;
            for (int c = 0; c < 3; ++c) {
                const double db = radiosity[q][c] - radiosity[p][c];
                su[c] += du * db, sv[c] += dv * db;
            }
        }
        // Neighbours on one line only (or none) fix no plane: the patch stays flat.
        const double det = suu * svv - suv * suv;
        if (!(det > 1e-9 * (suu + svv) * (suu + svv))) continue;
        for (int c = 0; c < 3; ++c) {
            l.gu[c] = (svv * su[c] - suv * sv[c]) / det;
            l.gv[c] = (suu * sv[c] - suv * su[c]) / det;
        }
    }
    SampledReference r;
    r.point.resize(samples.size());
    for (size_t k = 0; k < samples.size(); ++k) {
        const uint32_t p = samples.patch[k];
        const Linear& l = linear[p];
        const Vec3 d = samples.points[k] - centroid[p];
        const double du = Dot(d, l.u), dv = Dot(d, l.v);
        for (int c = 0; c < 3; ++c) {
            r.point[k][c] = radiosity[p][c] + l.gu[c] * du + l.gv[c] * dv;
        }
    }
    r.patch = std::move(radiosity);
    return r;
}

DisplayedError MeasureDisplayedError(const Scene& sampled, const SurfaceSamples& samples,
                                     std::span<const RgbD> displayed,
                                     const SampledReference& reference) {
    if (displayed.size() != samples.size() || reference.point.size() != samples.size() ||
        reference.patch.size() != sampled.num_patches()) {
        ThrowInvalid("displayed error: " + std::to_string(displayed.size()) +
                     " displayed values for " + std::to_string(samples.size()) +
                     " samples and a reference of " +
                     std::to_string(reference.point.size()) + " points and " +
                     std::to_string(reference.patch.size()) + " patches for " +
                     std::to_string(sampled.num_patches()) + " patches");
    }
    std::vector<char> measured(sampled.num_patches(), 0);
    for (uint32_t p : NonEmittingPatches(sampled)) measured[p] = 1;
    // Per patch: the sum of w D and of w over its points.
    std::vector<RgbD> weighted(sampled.num_patches());
    std::vector<double> area(sampled.num_patches(), 0);
    double pointwise = 0;
    for (size_t k = 0; k < samples.size(); ++k) {
        const uint32_t p = samples.patch[k];
        if (!measured[p]) continue;
        const double w = samples.weight[k];
        weighted[p] += displayed[k] * w;
        area[p] += w;
        const RgbD d = displayed[k] - reference.point[k];
        pointwise += w * (d * d).Sum();
    }
    double projected = 0, norm = 0;
    for (uint32_t p = 0; p < sampled.num_patches(); ++p) {
        if (!(area[p] > 0)) continue;
        const RgbD& b = reference.patch[p];
        const RgbD d = weighted[p] / area[p] - b;
        projected += area[p] * (d * d).Sum();
        norm += area[p] * (b * b).Sum();
    }
    if (!(norm > 0)) return {};
    return {std::sqrt(projected / norm), std::sqrt(pointwise / norm)};
}

}  // namespace rad
