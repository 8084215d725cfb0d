#include "engine/scene_grouping.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <numeric>
#include <string>

namespace rad {

namespace {

struct Dsu {
    std::vector<uint32_t> parent;
    explicit Dsu(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
    uint32_t Find(uint32_t a) {
        while (parent[a] != a) a = parent[a] = parent[parent[a]];
        return a;
    }
    void Join(uint32_t a, uint32_t b) {
        a = Find(a), b = Find(b);
        if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
};

using P2 = std::array<double, 2>;

double Cross(const P2& o, const P2& a, const P2& b) {
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
}

// Andrew's monotone chain, counter-clockwise, collinear points dropped.
std::vector<P2> ConvexHull(std::vector<P2> p) {
    std::sort(p.begin(), p.end());
    p.erase(std::unique(p.begin(), p.end()), p.end());
    if (p.size() < 3) return p;
    std::vector<P2> h(2 * p.size());
    size_t k = 0;
    for (size_t i = 0; i < p.size(); ++i) {
        while (k >= 2 && Cross(h[k - 2], h[k - 1], p[i]) <= 0) --k;
        h[k++] = p[i];
    }
    for (size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
        while (k >= t && Cross(h[k - 2], h[k - 1], p[i - 1]) <= 0) --k;
        h[k++] = p[i - 1];
    }
    h.resize(k - 1);
    return h;
}

double Area(const std::vector<P2>& p) {
    double a = 0;
    for (size_t k = 0; k < p.size(); ++k) {
        const P2& u = p[k];
        const P2& v = p[(k + 1) % p.size()];
        a += u[0] * v[1] - u[1] * v[0];
    }
    return 0.5 * a;
}

}  // namespace

Grouping GroupCoplanarPatches(const Scene& scene) {
    const size_t n = scene.num_patches();
    const auto& vertices = scene.vertices();
    const double quantum = 1e-6 * scene.diagonal();
    auto key = [&](const Vec3& v) {
        return std::array<int64_t, 3>{std::llround(v.x / quantum), std::llround(v.y / quantum),
                                      std::llround(v.z / quantum)};
    };
    auto compatible = [&](uint32_t a, uint32_t b) {
        const Patch& pa = scene.patch(a);
        const Patch& pb = scene.patch(b);
        if (pa.material != pb.material) return false;
        if (Dot(pa.normal, pb.normal) < 1 - 1e-6) return false;
        return std::abs(Dot(pa.normal, pb.centroid - pa.centroid)) <= 1e-6 * scene.diagonal();
    };
    // Patches that share a vertex position and can be grouped.
    Dsu dsu(n);
    std::map<std::array<int64_t, 3>, std::vector<uint32_t>> at;
    for (uint32_t p = 0; p < n; ++p) {
        const Patch& patch = scene.patch(p);
        for (uint32_t k = 0; k < patch.vertex_count; ++k) {
            auto& list = at[key(vertices[patch.first_vertex + k])];
            for (uint32_t q : list) {
                if (dsu.Find(q) != dsu.Find(p) && compatible(q, p)) dsu.Join(q, p);
            }
            if (list.empty() || list.back() != p) list.push_back(p);
        }
    }
    std::map<uint32_t, std::vector<uint32_t>> groups;  // by smallest member, in order
    for (uint32_t p = 0; p < n; ++p) groups[dsu.Find(p)].push_back(p);

    SceneBuilder builder(scene.name());
    for (const Material& m : scene.materials()) builder.AddMaterial(m, scene.name());
    if (scene.camera()) builder.SetCamera(*scene.camera());
    std::vector<uint32_t> patch_group(n, 0);
    size_t merged = 0;
    uint32_t next = 0;
    // Groups in the order of their first patch, so that the grouped scene keeps the
    // input's order.
    for (const auto& [root, members] : groups) {
        std::vector<Vec3> hull3;
        if (members.size() > 1) {
            const Patch& first = scene.patch(root);
            const Vec3 o = vertices[first.first_vertex];
            const Vec3 u = Normalize(vertices[first.first_vertex + 1] - o);
            const Vec3 v = Normalize(Cross(first.normal, u));
            std::vector<P2> points;
            double area = 0;
            for (uint32_t p : members) {
                const Patch& patch = scene.patch(p);
                area += patch.area;
                for (uint32_t k = 0; k < patch.vertex_count; ++k) {
                    const Vec3 d = vertices[patch.first_vertex + k] - o;
                    points.push_back({Dot(d, u), Dot(d, v)});
                }
            }
            const std::vector<P2> hull = ConvexHull(points);
            if (hull.size() >= 3 && std::abs(Area(hull) - area) <= 1e-6 * area) {
                for (const P2& h : hull) hull3.push_back(o + u * float(h[0]) + v * float(h[1]));
            }
        }
        if (!hull3.empty()) {
            builder.AddFace(hull3, scene.patch(root).material,
                            scene.name() + ": group of " + std::to_string(members.size()) +
                                " faces from patch " + std::to_string(root));
            for (uint32_t p : members) patch_group[p] = next;
            merged += members.size() - 1;
            ++next;
        } else {
            for (uint32_t p : members) {
                const Patch& patch = scene.patch(p);
                std::vector<Vec3> poly(vertices.begin() + patch.first_vertex,
                                       vertices.begin() + patch.first_vertex +
                                           patch.vertex_count);
                builder.AddFace(poly, patch.material,
                                scene.name() + ": patch " + std::to_string(p));
                patch_group[p] = next++;
            }
        }
    }
    Scene grouped = std::move(builder).Build(BuildOptions{});
    return Grouping{std::move(grouped), std::move(patch_group), merged};
}

}  // namespace rad
