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

// Andrew's monotone chain, counter-clockwise. Points within rounding of the line through
// their neighbours are dropped, so that the hull is convex in float coordinates too.
std::vector<P2> ConvexHull(std::vector<P2> p) {
    std::sort(p.begin(), p.end());
    p.erase(std::unique(p.begin(), p.end()), p.end());
    if (p.size() < 3) return p;
    const double dx = p.back()[0] - p.front()[0];
    double ylo = p[0][1], yhi = p[0][1];
    for (const P2& q : p) ylo = std::min(ylo, q[1]), yhi = std::max(yhi, q[1]);
    const double tol = 1e-6 * (dx * dx + (yhi - ylo) * (yhi - ylo));
    std::vector<P2> h(2 * p.size());
    size_t k = 0;
    for (size_t i = 0; i < p.size(); ++i) {
        while (k >= 2 && Cross(h[k - 2], h[k - 1], p[i]) <= tol) --k;
        h[k++] = p[i];
    }
    for (size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
        while (k >= t && Cross(h[k - 2], h[k - 1], p[i - 1]) <= tol) --k;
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
        // The group's plane, for the hulls.
        const Patch& first = scene.patch(root);
        const Vec3 o = vertices[first.first_vertex];
        const Vec3 u = Normalize(vertices[first.first_vertex + 1] - o);
        const Vec3 v = Normalize(Cross(first.normal, u));
        auto points_of = [&](uint32_t p, std::vector<P2>* out) {
            const Patch& patch = scene.patch(p);
            for (uint32_t k = 0; k < patch.vertex_count; ++k) {
                const Vec3 d = vertices[patch.first_vertex + k] - o;
                out->push_back({Dot(d, u), Dot(d, v)});
            }
        };
        // Members by the vertex positions they touch, to find neighbours.
        std::map<std::array<int64_t, 3>, std::vector<uint32_t>> touching;
        for (uint32_t m = 0; m < members.size(); ++m) {
            const Patch& patch = scene.patch(members[m]);
            for (uint32_t k = 0; k < patch.vertex_count; ++k) {
                touching[key(vertices[patch.first_vertex + k])].push_back(m);
            }
        }
        // Convex pieces: every member starts as one, and two neighbouring pieces merge
        // while their hull has the area of the two (so their union is that hull), in
        // sweeps until none does. A group whose union is convex ends as one piece.
        struct Piece {
            std::vector<P2> hull;
            double area = 0;
            std::vector<uint32_t> members;
        };
        std::vector<Piece> pieces(members.size());
        Dsu owner(members.size());
        for (uint32_t m = 0; m < members.size(); ++m) {
            points_of(members[m], &pieces[m].hull);
            pieces[m].hull = ConvexHull(std::move(pieces[m].hull));
            pieces[m].area = scene.patch(members[m]).area;
            pieces[m].members = {m};
        }
        auto try_merge = [&](uint32_t i, uint32_t j) {
            std::vector<P2> joined = pieces[i].hull;
            joined.insert(joined.end(), pieces[j].hull.begin(), pieces[j].hull.end());
            joined = ConvexHull(std::move(joined));
            const double both = pieces[i].area + pieces[j].area;
            if (std::abs(Area(joined) - both) > 1e-6 * both) return false;
            pieces[i].hull = std::move(joined);
            pieces[i].area = both;
            pieces[i].members.insert(pieces[i].members.end(), pieces[j].members.begin(),
                                     pieces[j].members.end());
            pieces[j] = Piece{};
            owner.Join(i, j);  // the smaller index, i, stays the owner
            return true;
        };
        std::vector<uint32_t> all(members.size());
        std::iota(all.begin(), all.end(), 0u);
        {
            // The whole group at once first: the common case of a face split up.
            std::vector<P2> points;
            double area = 0;
            for (uint32_t m : all) {
                points.insert(points.end(), pieces[m].hull.begin(), pieces[m].hull.end());
                area += pieces[m].area;
            }
            const std::vector<P2> hull = ConvexHull(std::move(points));
            if (members.size() > 1 && std::abs(Area(hull) - area) <= 1e-6 * area) {
                pieces[0].hull = hull;
                pieces[0].area = area;
                pieces[0].members = all;
                for (uint32_t m = 1; m < members.size(); ++m) {
                    pieces[m] = Piece{};
                    owner.Join(0, m);
                }
            }
        }
        for (bool merged_any = members.size() > 1; merged_any;) {
            merged_any = false;
            for (uint32_t i = 0; i < pieces.size(); ++i) {
                if (pieces[i].members.empty()) continue;
                std::vector<uint32_t> next_to;
                for (uint32_t m : pieces[i].members) {
                    const Patch& at = scene.patch(members[m]);
                    for (uint32_t k = 0; k < at.vertex_count; ++k) {
                        for (uint32_t n : touching[key(vertices[at.first_vertex + k])]) {
                            const uint32_t j = owner.Find(n);
                            if (j != i) next_to.push_back(j);
                        }
                    }
                }
                std::sort(next_to.begin(), next_to.end());
                next_to.erase(std::unique(next_to.begin(), next_to.end()), next_to.end());
                for (uint32_t j : next_to) {
                    if (j > i && !pieces[j].members.empty() && try_merge(i, j)) {
                        merged_any = true;
                    }
                }
            }
        }
        for (uint32_t seed = 0; seed < pieces.size(); ++seed) {
            const Piece& pc = pieces[seed];
            if (pc.members.empty()) continue;
            const std::vector<P2>& hull = pc.hull;
            std::vector<uint32_t> piece = pc.members;
            std::sort(piece.begin(), piece.end());
            std::vector<Vec3> polygon;
            if (piece.size() > 1) {
                for (const P2& h : hull) polygon.push_back(o + u * float(h[0]) + v * float(h[1]));
            } else {
                const Patch& patch = scene.patch(members[piece[0]]);
                polygon.assign(vertices.begin() + patch.first_vertex,
                               vertices.begin() + patch.first_vertex + patch.vertex_count);
            }
            builder.AddFace(polygon, first.material,
                            scene.name() + ": group of " + std::to_string(piece.size()) +
                                " faces from patch " + std::to_string(members[piece[0]]));
            for (uint32_t m : piece) patch_group[members[m]] = next;
            merged += piece.size() - 1;
            ++next;
        }
    }
    Scene grouped = std::move(builder).Build(BuildOptions{});
    return Grouping{std::move(grouped), std::move(patch_group), merged};
}

}  // namespace rad
