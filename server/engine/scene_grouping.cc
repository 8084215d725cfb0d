#include "engine/scene_grouping.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <numeric>
#include <optional>
#include <string>
#include <utility>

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

// A corner of a polygon in the group's plane, with the quantized 3-D position that
// names it, so that the corners members share are found exactly.
using Key = std::array<int64_t, 3>;
struct Corner {
    P2 p;
    Key key;
};
using Loop = std::vector<Corner>;

// The union of a group's members (convex polygons, counter-clockwise in the plane) as
// loops of its boundary: the members' directed edges that no member runs the other way,
// chained. The outer loop comes out counter-clockwise, holes clockwise. Nothing when
// they do not chain into clean loops: two members running one edge the same way (an
// overlap), the boundary touching itself at a corner, or an edge that a neighbour splits
// at a T-junction, which leaves the two sides' edges unmatched.
std::optional<std::vector<Loop>> BoundaryLoops(const std::vector<Loop>& faces) {
    std::map<std::pair<Key, Key>, int> count;
    for (const Loop& f : faces) {
        for (size_t k = 0; k < f.size(); ++k) {
            if (++count[{f[k].key, f[(k + 1) % f.size()].key}] > 1) return std::nullopt;
        }
    }
    std::map<Key, std::pair<Corner, Key>> from;  // a boundary edge by its first corner
    for (const Loop& f : faces) {
        for (size_t k = 0; k < f.size(); ++k) {
            const Corner& a = f[k];
            const Key& b = f[(k + 1) % f.size()].key;
            if (count.count({b, a.key})) continue;  // between two members
            if (!from.emplace(a.key, std::pair{a, b}).second) return std::nullopt;
        }
    }
    std::vector<Loop> loops;
    while (!from.empty()) {
        Loop loop;
        Key at = from.begin()->first;
        for (;;) {
            const auto it = from.find(at);
            if (it == from.end()) {
                if (at != loop.front().key) return std::nullopt;
                break;
            }
            loop.push_back(it->second.first);
            at = it->second.second;
            from.erase(it);
        }
        loops.push_back(std::move(loop));
    }
    return loops;
}

double Distance(const P2& a, const P2& b) { return std::hypot(b[0] - a[0], b[1] - a[1]); }

// `loop` without its corners within `tolerance` of the straight line through their
// neighbours: the boundary of an over-tessellated face passes through every split point
// of its sides, each off the side by its coordinates' rounding.
Loop WithoutStraightCorners(Loop loop, double tolerance) {
    for (bool removed = true; removed && loop.size() > 3;) {
        removed = false;
        for (size_t k = 0; k < loop.size() && loop.size() > 3; ++k) {
            const P2& a = loop[(k + loop.size() - 1) % loop.size()].p;
            const P2& b = loop[k].p;
            const P2& c = loop[(k + 1) % loop.size()].p;
            const double along =
                (b[0] - a[0]) * (c[0] - b[0]) + (b[1] - a[1]) * (c[1] - b[1]);
            if (std::abs(Cross(a, b, c)) <= tolerance * Distance(a, c) && along > 0) {
                loop.erase(loop.begin() + ptrdiff_t(k));
                removed = true;
            }
        }
    }
    return loop;
}

// `loop` started at its least corner (by position).
void RotateToLeast(Loop* loop) {
    const auto least =
        std::min_element(loop->begin(), loop->end(),
                         [](const Corner& a, const Corner& b) { return a.key < b.key; });
    std::rotate(loop->begin(), least, loop->end());
}

// Whether p lies in the triangle abc (counter-clockwise), its sides included.
bool InTriangle(const P2& p, const P2& a, const P2& b, const P2& c) {
    return Cross(a, b, p) >= 0 && Cross(b, c, p) >= 0 && Cross(c, a, p) >= 0;
}

// One loop out of the outer loop and its holes: each hole, rightmost first, is joined to
// a corner of the loop that its rightmost corner sees, by a cut walked both ways (after
// Eberly, "Triangulation by ear clipping"). Nothing when no corner is found.
std::optional<Loop> JoinHoles(Loop outer, std::vector<Loop> holes) {
    auto rightmost = [](const Loop& l) {
        size_t m = 0;
        for (size_t k = 1; k < l.size(); ++k) {
            if (l[k].p > l[m].p) m = k;
        }
        return m;
    };
    std::sort(holes.begin(), holes.end(), [&](const Loop& a, const Loop& b) {
        return a[rightmost(a)].p > b[rightmost(b)].p;
    });
    for (const Loop& hole : holes) {
        const size_t m = rightmost(hole);
        const P2 mp = hole[m].p;
        // The nearest point of the loop to the right of mp, on the horizontal through it.
        double best = std::numeric_limits<double>::infinity();
        size_t edge = outer.size();
        for (size_t k = 0; k < outer.size(); ++k) {
            const P2& a = outer[k].p;
            const P2& b = outer[(k + 1) % outer.size()].p;
            if (std::min(a[1], b[1]) > mp[1] || std::max(a[1], b[1]) < mp[1]) continue;
            const double x = a[1] == b[1]
                                 ? std::min(a[0], b[0])
                                 : a[0] + (mp[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if (x >= mp[0] && x < best) best = x, edge = k;
        }
        if (edge == outer.size()) return std::nullopt;
        const size_t k1 = (edge + 1) % outer.size();
        size_t to = outer[edge].p[0] >= outer[k1].p[0] ? edge : k1;
        const P2 hit = {best, mp[1]};
        if (outer[edge].p == hit) to = edge;
        if (outer[k1].p == hit) to = k1;
        if (outer[to].p != hit) {
            // A reflex corner inside the triangle of mp, the hit and that end could hide
            // it: take the one at the smallest angle from the horizontal, then the
            // nearest.
            const P2 pt = outer[to].p;
            const bool up = Cross(mp, hit, pt) >= 0;
            double best_slope = std::numeric_limits<double>::infinity(), best_d = 0;
            for (size_t k = 0; k < outer.size(); ++k) {
                const P2& r = outer[k].p;
                if (k == to || r == pt) continue;
                const P2& prev = outer[(k + outer.size() - 1) % outer.size()].p;
                const P2& next = outer[(k + 1) % outer.size()].p;
                if (Cross(prev, r, next) >= 0) continue;  // not reflex
                const bool inside =
                    up ? InTriangle(r, mp, hit, pt) : InTriangle(r, mp, pt, hit);
                if (!inside) continue;
                const double dx = r[0] - mp[0], dy = std::abs(r[1] - mp[1]);
                if (dx <= 0) continue;
                const double slope = dy / dx, d = dx * dx + dy * dy;
                if (slope < best_slope || (slope == best_slope && d < best_d)) {
                    best_slope = slope, best_d = d, to = k;
                }
            }
        }
        Loop joined(outer.begin(), outer.begin() + ptrdiff_t(to) + 1);
        for (size_t k = 0; k <= hole.size(); ++k) {
            joined.push_back(hole[(m + k) % hole.size()]);
        }
        joined.insert(joined.end(), outer.begin() + ptrdiff_t(to), outer.end());
        outer = std::move(joined);
    }
    return outer;
}

// Triangles of a simple counter-clockwise loop (whose cuts may walk corners twice), by
// clipping ears whose tip is more than `tolerance` off the line of its neighbours;
// nothing when no such ear is left.
std::optional<std::vector<std::vector<P2>>> ClipEars(const Loop& loop, double tolerance) {
    std::vector<P2> p;
    for (const Corner& c : loop) p.push_back(c.p);
    std::vector<size_t> left(p.size());
    std::iota(left.begin(), left.end(), size_t(0));
    std::vector<std::vector<P2>> triangles;
    while (left.size() > 3) {
        bool clipped = false;
        for (size_t k = 0; k < left.size() && !clipped; ++k) {
            const P2& a = p[left[(k + left.size() - 1) % left.size()]];
            const P2& b = p[left[k]];
            const P2& c = p[left[(k + 1) % left.size()]];
            // Reflex or straight: not an ear.
            if (Cross(a, b, c) <= tolerance * Distance(a, c)) continue;
            bool empty = true;
            for (size_t i : left) {
                const P2& q = p[i];
                if (q == a || q == b || q == c) continue;
                if (InTriangle(q, a, b, c)) {
                    empty = false;
                    break;
                }
            }
            if (!empty) continue;
            triangles.push_back({a, b, c});
            left.erase(left.begin() + ptrdiff_t(k));
            clipped = true;
        }
        if (!clipped) return std::nullopt;
    }
    const P2 &a = p[left[0]], &b = p[left[1]], &c = p[left[2]];
    if (Cross(a, b, c) <= tolerance * Distance(a, c)) return std::nullopt;
    triangles.push_back({a, b, c});
    return triangles;
}

// Convex pieces covering the union of `faces` exactly, few of them: the union's boundary
// (its straight corners dropped) cut into triangles, then neighbouring pieces merged
// while their union stays convex (Hertel and Mehlhorn's rule, which ends within 4 times
// the fewest pieces possible). Unlike growing pieces from the faces, it does not depend
// on how finely or how the faces cut the surface. Nothing when the boundary is not clean
// loops (BoundaryLoops), or is too long for this cubic work (`max_corners`), or the
// pieces' area misses the faces' (`area`, within 1e-6), or a piece is a sliver within
// `tolerance` (a length: the coordinates' rounding) of a line.
std::optional<std::vector<std::vector<P2>>> ConvexCover(
    const std::vector<Loop>& faces, double area, size_t max_corners, double tolerance,
    const std::vector<Loop>& cut_out = {}) {
    std::optional<std::vector<Loop>> loops = BoundaryLoops(faces);
    if (!loops) return std::nullopt;
    std::optional<Loop> outer;
    std::vector<Loop> holes;
    size_t corners = 0;
    double loops_area = 0;
    for (Loop& l : *loops) {
        l = WithoutStraightCorners(std::move(l), tolerance);
        // Cut along contact outlines, each loop from its least corner: how the group was
        // tessellated then changes neither where the cut starts nor the pieces.
        if (!cut_out.empty()) RotateToLeast(&l);
        corners += l.size();
        std::vector<P2> points;
        for (const Corner& c : l) points.push_back(c.p);
        const double a = Area(points);
        loops_area += a;
        // A slit, as T-junctions leave.
        if (std::abs(a) <= 1e-6 * area) return std::nullopt;
        if (a > 0) {
            // Two outer loops: parts touching at a corner.
            if (outer) return std::nullopt;
            outer = std::move(l);
        } else {
            holes.push_back(std::move(l));
        }
    }
    if (!outer || std::abs(loops_area - area) > 1e-6 * area) return std::nullopt;
    // Holes cut out of the union (contact outlines, which lie inside it, clockwise).
    double covered = area;
    for (const Loop& c : cut_out) {
        Loop l = WithoutStraightCorners(c, tolerance);
        RotateToLeast(&l);
        corners += l.size();
        std::vector<P2> points;
        for (const Corner& k : l) points.push_back(k.p);
        const double a = Area(points);
        if (!(a < -1e-6 * area)) return std::nullopt;
        covered += a;
        holes.push_back(std::move(l));
    }
    if (corners > max_corners || !(covered > 1e-6 * area)) return std::nullopt;
    std::optional<Loop> joined = JoinHoles(std::move(*outer), std::move(holes));
    if (!joined) return std::nullopt;
    std::optional<std::vector<std::vector<P2>>> pieces = ClipEars(*joined, tolerance);
    if (!pieces) return std::nullopt;
    std::vector<double> areas;
    double sum = 0;
    for (const std::vector<P2>& t : *pieces) sum += areas.emplace_back(Area(t));
    if (std::abs(sum - covered) > 1e-6 * area) return std::nullopt;
    auto neighbours = [](const std::vector<P2>& a, const std::vector<P2>& b) {
        int shared = 0;
        for (const P2& p : a) shared += std::find(b.begin(), b.end(), p) != b.end();
        return shared >= 2;
    };
    for (bool merged = true; merged;) {
        merged = false;
        for (size_t i = 0; i < pieces->size(); ++i) {
            for (size_t j = i + 1; j < pieces->size(); ++j) {
                std::vector<P2>& a = (*pieces)[i];
                const std::vector<P2>& b = (*pieces)[j];
                if (!neighbours(a, b)) continue;
                std::vector<P2> both = a;
                both.insert(both.end(), b.begin(), b.end());
                both = ConvexHull(std::move(both));
                const double ab = areas[i] + areas[j];
                if (std::abs(Area(both) - ab) > 1e-6 * ab) continue;
                a = std::move(both);
                areas[i] = ab;
                pieces->erase(pieces->begin() + ptrdiff_t(j));
                areas.erase(areas.begin() + ptrdiff_t(j));
                merged = true;
                --j;
            }
        }
    }
    for (const std::vector<P2>& h : *pieces) {
        // A convex polygon's width: over its sides, the farthest corner from the side.
        double width = std::numeric_limits<double>::infinity();
        for (size_t k = 0; k < h.size(); ++k) {
            const P2& a = h[k];
            const P2& b = h[(k + 1) % h.size()];
            double far = 0;
            for (const P2& q : h) far = std::max(far, Cross(a, b, q) / Distance(a, b));
            width = std::min(width, far);
        }
        if (!(width > 10 * tolerance)) return std::nullopt;
    }
    return pieces;
}

// The distance from p to the segment ab.
double SegmentDistance(const P2& p, const P2& a, const P2& b) {
    const double dx = b[0] - a[0], dy = b[1] - a[1], l2 = dx * dx + dy * dy;
    const double t =
        l2 > 0 ? std::clamp(((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2, 0.0, 1.0) : 0;
    return Distance(p, {a[0] + t * dx, a[1] + t * dy});
}

// Whether p lies inside the loops (an outer one and its holes: crossings of a ray from p
// to the right, counted over all of them) and farther than `margin` from all their sides.
bool StrictlyInside(const P2& p, const std::vector<Loop>& loops, double margin) {
    bool inside = false;
    for (const Loop& l : loops) {
        for (size_t k = 0; k < l.size(); ++k) {
            const P2& a = l[k].p;
            const P2& b = l[(k + 1) % l.size()].p;
            if (SegmentDistance(p, a, b) <= margin) return false;
            if ((a[1] > p[1]) != (b[1] > p[1]) &&
                p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])) {
                inside = !inside;
            }
        }
    }
    return inside;
}

// Whether segments ab and cd come within `margin` of each other.
bool SegmentsMeet(const P2& a, const P2& b, const P2& c, const P2& d, double margin) {
    const double d1 = Cross(a, b, c), d2 = Cross(a, b, d), d3 = Cross(c, d, a),
                 d4 = Cross(c, d, b);
    if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) &&
        ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0))) {
        return true;
    }
    return SegmentDistance(c, a, b) <= margin || SegmentDistance(d, a, b) <= margin ||
           SegmentDistance(a, c, d) <= margin || SegmentDistance(b, c, d) <= margin;
}

// An edge of another face that lies in a group's plane, in that face's direction.
struct ContactEdge {
    Corner a, b;
};

// The closed loops of `edges`, counter-clockwise: chained by corner, as the faces around
// a solid standing on a group run its outline. Open chains (the foot of a single wall,
// the walls meeting a floor along its border) and loops of no area (a thin wall's two
// sides) are left out; nothing at all when the edges branch (two leave one corner).
std::vector<Loop> ClosedLoops(const std::vector<ContactEdge>& edges, double area) {
    std::map<Key, std::pair<Corner, Key>> from;
    for (const ContactEdge& e : edges) {
        if (e.a.key == e.b.key) continue;
        if (!from.emplace(e.a.key, std::pair{e.a, e.b.key}).second) return {};
    }
    std::vector<Loop> loops;
    while (!from.empty()) {
        Loop loop;
        Key at = from.begin()->first;
        bool closed = false;
        for (;;) {
            const auto it = from.find(at);
            if (it == from.end()) {
                closed = !loop.empty() && at == loop.front().key;
                break;
            }
            loop.push_back(it->second.first);
            at = it->second.second;
            from.erase(it);
        }
        if (!closed || loop.size() < 3) continue;
        std::vector<P2> points;
        for (const Corner& c : loop) points.push_back(c.p);
        const double a = Area(points);
        if (std::abs(a) <= 1e-6 * area) continue;
        if (a < 0) std::reverse(loop.begin(), loop.end());
        loops.push_back(std::move(loop));
    }
    return loops;
}

// The contact outlines among `loops` (ClosedLoops): those strictly inside the group's
// union (`boundary`, its loops; every corner farther than `margin` from them). Nothing
// when two of them meet or nest: the group is then cut as if nothing stood on it.
std::vector<Loop> ContactOutlines(std::vector<Loop> loops,
                                  const std::vector<Loop>& boundary, double margin) {
    std::erase_if(loops, [&](const Loop& loop) {
        for (const Corner& c : loop) {
            if (!StrictlyInside(c.p, boundary, margin)) return true;
        }
        return false;
    });
    for (size_t i = 0; i < loops.size(); ++i) {
        for (size_t j = i + 1; j < loops.size(); ++j) {
            const Loop &li = loops[i], &lj = loops[j];
            if (StrictlyInside(li[0].p, {lj}, 0) || StrictlyInside(lj[0].p, {li}, 0)) {
                return {};
            }
            for (size_t k = 0; k < li.size(); ++k) {
                for (size_t m = 0; m < lj.size(); ++m) {
                    if (SegmentsMeet(li[k].p, li[(k + 1) % li.size()].p, lj[m].p,
                                     lj[(m + 1) % lj.size()].p, margin)) {
                        return {};
                    }
                }
            }
        }
    }
    return loops;
}

// The longest boundary (in corners, after its straight ones) that a group is cut afresh
// along: the cut costs the cube of it.
constexpr size_t kMaxCoverCorners = 256;
// Neighbours whose normals differ by at most this (1 - cos of the angle: 0.8 degrees) may
// group, if the group then lies within kGroupWarp of its size off its plane (the
// builder's own tolerance for one warped face is 1e-2).
constexpr double kGroupNormals = 1e-4;
constexpr double kGroupWarp = 5e-3;
// Another face's edge within this of a group's plane (a fraction of the scene's diagonal)
// lies in it, and a contact outline's corners keep at least this far from the group's
// border and from each other outline.
constexpr double kContactTolerance = 1e-4;

}  // namespace

Grouping GroupCoplanarPatches(const Scene& scene) {
    const size_t n = scene.num_patches();
    const auto& vertices = scene.vertices();
    const double quantum = 1e-6 * scene.diagonal();
    auto key = [&](const Vec3& v) {
        return Key{std::llround(v.x / quantum), std::llround(v.y / quantum),
                   std::llround(v.z / quantum)};
    };
    // Neighbours (patches sharing a vertex position) of one material whose normals are
    // within `cos_tolerance` (1 - cos of the angle) and whose centroids are within
    // `offset` of each other's planes join a group, in the order of their first patch.
    auto join = [&](const std::vector<uint32_t>& patches, double cos_tolerance,
                    double offset) {
        Dsu dsu(patches.size());
        std::map<Key, std::vector<uint32_t>> at;
        for (uint32_t i = 0; i < patches.size(); ++i) {
            const Patch& pi = scene.patch(patches[i]);
            for (uint32_t k = 0; k < pi.vertex_count; ++k) {
                auto& list = at[key(vertices[pi.first_vertex + k])];
                for (uint32_t j : list) {
                    const Patch& pj = scene.patch(patches[j]);
                    if (dsu.Find(j) == dsu.Find(i) || pj.material != pi.material ||
                        Dot(pj.normal, pi.normal) < 1 - cos_tolerance ||
                        std::abs(Dot(pj.normal, pi.centroid - pj.centroid)) > offset ||
                        std::abs(Dot(pi.normal, pj.centroid - pi.centroid)) > offset) {
                        continue;
                    }
                    dsu.Join(j, i);
                }
                if (list.empty() || list.back() != i) list.push_back(i);
            }
        }
        std::map<uint32_t, std::vector<uint32_t>> by_root;
        for (uint32_t i = 0; i < patches.size(); ++i) {
            by_root[dsu.Find(i)].push_back(patches[i]);
        }
        std::vector<std::vector<uint32_t>> groups;
        for (auto& [root, members] : by_root) groups.push_back(std::move(members));
        return groups;
    };
    // The plane of a group: its members' area-weighted normal through their area-weighted
    // centroid; and how far the farthest of their corners lies off it, against the size
    // of the group (the diagonal of its bounding box).
    struct Plane {
        Vec3 normal, point;
        double warp = 0;
    };
    auto plane_of = [&](const std::vector<uint32_t>& members) {
        Vec3 normal(0, 0, 0), point(0, 0, 0);
        double area = 0;
        for (uint32_t p : members) {
            const Patch& patch = scene.patch(p);
            normal = normal + patch.normal * patch.area;
            point = point + patch.centroid * patch.area;
            area += patch.area;
        }
        Plane plane{Normalize(normal), point / float(area)};
        Vec3 lo = vertices[scene.patch(members[0]).first_vertex], hi = lo;
        double off = 0;
        for (uint32_t p : members) {
            const Patch& patch = scene.patch(p);
            for (uint32_t k = 0; k < patch.vertex_count; ++k) {
                const Vec3& x = vertices[patch.first_vertex + k];
                lo = Min(lo, x), hi = Max(hi, x);
                off = std::max(off, double(std::abs(Dot(plane.normal, x - plane.point))));
            }
        }
        plane.warp = off / std::max(double(Length(hi - lo)), 1e-30);
        return plane;
    };
    std::vector<uint32_t> every(n);
    std::iota(every.begin(), every.end(), 0u);
    // Faces that are one plane within rounding, or within kGroupNormals of it as input
    // modelled flat but a little warped is (the Cornell box's red wall, a slightly warped
    // quad, split into the two triangles of its fan), as long as the group stays within
    // kGroupWarp of its plane. One that does not (a finely tessellated curve, whose
    // neighbours are all nearly coplanar) is grouped again by exact planes.
    std::vector<std::vector<uint32_t>> groups;
    for (std::vector<uint32_t>& loose :
         join(every, kGroupNormals, kGroupWarp * scene.diagonal())) {
        if (loose.size() == 1 || plane_of(loose).warp <= kGroupWarp) {
            groups.push_back(std::move(loose));
        } else {
            for (auto& g : join(loose, 1e-6, 1e-6 * scene.diagonal())) {
                groups.push_back(std::move(g));
            }
        }
    }
    std::sort(groups.begin(), groups.end());  // in the order of their first patch

    // Contact outlines (ClosedLoops, ContactOutlines) come from other faces' edges that
    // lie in a group's plane. They are found from a grid of the patches' corners, in
    // cells of about 1/R of the scene's size; a group looks only at the cells its
    // bounding box covers.
    std::vector<uint32_t> group_of(n, 0);
    for (uint32_t g = 0; g < groups.size(); ++g) {
        for (uint32_t p : groups[g]) group_of[p] = g;
    }
    const double contact_tolerance = kContactTolerance * scene.diagonal();
    const int grid = std::clamp(int(std::cbrt(double(vertices.size()) / 4)), 1, 64);
    const Vec3 grid_lo = scene.bounds_min();
    const Vec3 grid_size = scene.bounds_max() - grid_lo;
    auto cell_of = [&](const Vec3& x) {
        const Vec3 at = x - grid_lo;
        std::array<int, 3> c{};
        for (int a = 0; a < 3; ++a) {
            c[size_t(a)] = grid_size[a] > 0
                               ? std::clamp(int(at[a] / grid_size[a] * grid), 0, grid - 1)
                               : 0;
        }
        return c;
    };
    std::vector<std::vector<uint32_t>> cell_patches(size_t(grid) * grid * grid);
    for (uint32_t p = 0; p < n; ++p) {
        const Patch& patch = scene.patch(p);
        for (uint32_t k = 0; k < patch.vertex_count; ++k) {
            const auto c = cell_of(vertices[patch.first_vertex + k]);
            auto& list = cell_patches[(size_t(c[0]) * grid + c[1]) * grid + c[2]];
            if (list.empty() || list.back() != p) list.push_back(p);
        }
    }

    SceneBuilder builder(scene.name());
    for (const Material& m : scene.materials()) builder.AddMaterial(m, scene.name());
    if (scene.camera()) builder.SetCamera(*scene.camera());
    std::vector<uint32_t> patch_group(n, 0);
    size_t merged = 0;
    uint32_t next = 0;
    // Groups in the order of their first patch, so that the grouped scene keeps the
    // input's order.
    for (const std::vector<uint32_t>& members : groups) {
        // The group's plane, for the hulls: corners are projected onto it, and a piece's
        // corners, which are the members', are then written as they were in the input.
        const Patch& first = scene.patch(members[0]);
        const Plane plane =
            members.size() > 1 ? plane_of(members) : Plane{first.normal, first.centroid};
        const Vec3 o = vertices[first.first_vertex];
        const Vec3 e = vertices[first.first_vertex + 1] - o;
        const Vec3 u = Normalize(e - plane.normal * Dot(e, plane.normal));
        const Vec3 v = Normalize(Cross(plane.normal, u));
        auto project = [&](const Vec3& x) { return P2{Dot(x - o, u), Dot(x - o, v)}; };
        std::map<P2, Vec3> corner_at;  // the input position of each projected corner
        auto corner_of = [&](const P2& h) {
            const auto it = corner_at.find(h);
            return it != corner_at.end() ? it->second
                                         : o + u * float(h[0]) + v * float(h[1]);
        };
        auto points_of = [&](uint32_t p, std::vector<P2>* out) {
            const Patch& patch = scene.patch(p);
            for (uint32_t k = 0; k < patch.vertex_count; ++k) {
                const Vec3& x = vertices[patch.first_vertex + k];
                out->push_back(project(x));
                corner_at.emplace(out->back(), x);
            }
        };
        // The edges of other faces (not of this group, not parallel to it, in front of
        // it) whose both corners lie within contact_tolerance of its plane.
        auto contact_edges = [&] {
            const uint32_t g = group_of[members[0]];
            Vec3 lo = vertices[first.first_vertex], hi = lo;
            for (uint32_t p : members) {
                const Patch& patch = scene.patch(p);
                for (uint32_t k = 0; k < patch.vertex_count; ++k) {
                    lo = Min(lo, vertices[patch.first_vertex + k]);
                    hi = Max(hi, vertices[patch.first_vertex + k]);
                }
            }
            const float t = float(contact_tolerance);
            const Vec3 pad{t, t, t};
            const auto c0 = cell_of(lo - pad), c1 = cell_of(hi + pad);
            auto in_plane = [&](const Vec3& x) {
                return std::abs(Dot(plane.normal, x - plane.point)) <= contact_tolerance;
            };
            std::vector<uint32_t> near;
            for (int i = c0[0]; i <= c1[0]; ++i) {
                for (int j = c0[1]; j <= c1[1]; ++j) {
                    for (int k = c0[2]; k <= c1[2]; ++k) {
                        const auto& list =
                            cell_patches[(size_t(i) * grid + j) * grid + k];
                        near.insert(near.end(), list.begin(), list.end());
                    }
                }
            }
            std::sort(near.begin(), near.end());
            near.erase(std::unique(near.begin(), near.end()), near.end());
            std::vector<ContactEdge> edges;
            for (uint32_t p : near) {
                const Patch& patch = scene.patch(p);
                if (group_of[p] == g ||
                    std::abs(Dot(patch.normal, plane.normal)) > 0.999f ||
                    Dot(plane.normal, patch.centroid - plane.point) <=
                        contact_tolerance) {
                    continue;
                }
                for (uint32_t k = 0; k < patch.vertex_count; ++k) {
                    const Vec3& a = vertices[patch.first_vertex + k];
                    const Vec3& b =
                        vertices[patch.first_vertex + (k + 1) % patch.vertex_count];
                    if (!in_plane(a) || !in_plane(b)) continue;
                    edges.push_back({{project(a), key(a)}, {project(b), key(b)}});
                    corner_at.emplace(edges.back().a.p, a);
                    corner_at.emplace(edges.back().b.p, b);
                }
            }
            return edges;
        };
        // Members by the vertex positions they touch, to find neighbours.
        std::map<Key, std::vector<uint32_t>> touching;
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
            std::vector<uint32_t> members;  // sorted
            bool cut = false;               // cut from the union, not grown from members
            bool canonical = false;         // starts at its least corner (contact cuts)
        };
        std::vector<Piece> pieces(members.size());
        std::vector<double> member_area(members.size());  // in the plane, as the hulls'
        Dsu owner(members.size());
        for (uint32_t m = 0; m < members.size(); ++m) {
            points_of(members[m], &pieces[m].hull);
            pieces[m].hull = ConvexHull(std::move(pieces[m].hull));
            pieces[m].area = member_area[m] = Area(pieces[m].hull);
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
        std::erase_if(pieces, [](const Piece& pc) { return pc.members.empty(); });
        for (Piece& pc : pieces) std::sort(pc.members.begin(), pc.members.end());
        std::vector<Loop> faces(members.size());
        double area = 0;
        for (uint32_t m = 0; m < members.size(); ++m) {
            const Patch& patch = scene.patch(members[m]);
            for (uint32_t k = 0; k < patch.vertex_count; ++k) {
                const Vec3& x = vertices[patch.first_vertex + k];
                faces[m].push_back({project(x), key(x)});
            }
            area += member_area[m];
        }
        // Takes pieces cut from the union (and `inner`, pieces of no member), each member
        // going to the piece that holds its centre. With `canonical`, the pieces go in
        // the order of their corners' positions and each starts at its least corner, so
        // that they do not depend on how the group was tessellated (only which piece a
        // member goes to does).
        auto take_cut = [&](std::vector<std::vector<P2>> cover,
                            std::vector<std::vector<P2>> inner, bool canonical) {
            std::vector<Piece> cut(cover.size() + inner.size());
            for (size_t c = 0; c < cut.size(); ++c) {
                cut[c].hull =
                    std::move(c < cover.size() ? cover[c] : inner[c - cover.size()]);
                cut[c].cut = true;
                cut[c].canonical = canonical;
            }
            for (uint32_t m = 0; m < members.size(); ++m) {
                // The mean of the member's corners, inside it as it is convex.
                P2 centre = {0, 0};
                for (const Corner& k : faces[m]) {
                    centre[0] += k.p[0] / double(faces[m].size());
                    centre[1] += k.p[1] / double(faces[m].size());
                }
                // The piece the centre is deepest in (on a shared side, either).
                size_t best = 0;
                double depth = -std::numeric_limits<double>::infinity();
                for (size_t c = 0; c < cut.size(); ++c) {
                    const std::vector<P2>& h = cut[c].hull;
                    double d = std::numeric_limits<double>::infinity();
                    for (size_t k = 0; k < h.size(); ++k) {
                        const P2& a = h[k];
                        const P2& b = h[(k + 1) % h.size()];
                        d = std::min(d, Cross(a, b, centre) / Distance(a, b));
                    }
                    if (d > depth) depth = d, best = c;
                }
                cut[best].members.push_back(m);
            }
            if (canonical) {
                auto keys = [&](const Piece& pc) {
                    std::vector<Key> k;
                    for (const P2& h : pc.hull) k.push_back(key(corner_of(h)));
                    std::sort(k.begin(), k.end());
                    return k;
                };
                std::stable_sort(
                    cut.begin(), cut.end(),
                    [&](const Piece& a, const Piece& b) { return keys(a) < keys(b); });
            } else {
                // In the order of their first member, as the grown pieces are; a piece
                // holding no member's centre last.
                std::stable_sort(cut.begin(), cut.end(),
                                 [&](const Piece& a, const Piece& b) {
                                     const uint32_t none = uint32_t(members.size());
                                     return (a.members.empty() ? none : a.members[0]) <
                                            (b.members.empty() ? none : b.members[0]);
                                 });
            }
            pieces = std::move(cut);
        };
        // Where a solid stands on the group (ClosedLoops, ContactOutlines), its outline
        // is cut out of the union, and what it covers is a piece of its own. Then the
        // union is not cut again without it.
        bool contact_cut = false;
        std::vector<Loop> closed = ClosedLoops(contact_edges(), area);
        std::optional<std::vector<Loop>> boundary;
        if (!closed.empty()) boundary = BoundaryLoops(faces);
        if (boundary) {
            const std::vector<Loop> contacts =
                ContactOutlines(std::move(closed), *boundary, contact_tolerance);
            std::vector<Loop> holes;
            std::vector<std::vector<P2>> inner;
            bool ok = !contacts.empty();
            for (const Loop& c : contacts) {
                holes.emplace_back(c.rbegin(), c.rend());
                std::vector<P2> points;
                for (const Corner& k : c) points.push_back(k.p);
                auto covered = ConvexCover({c}, Area(points), kMaxCoverCorners, quantum);
                if (!covered) {
                    ok = false;
                    break;
                }
                inner.insert(inner.end(), covered->begin(), covered->end());
            }
            if (ok) {
                auto cover = ConvexCover(faces, area, kMaxCoverCorners, quantum, holes);
                if (cover) {
                    take_cut(std::move(*cover), std::move(inner), true);
                    contact_cut = true;
                }
            }
        }
        if (!contact_cut && pieces.size() > 1) {
            // Grown from the members, the pieces can stall where the members' own cuts
            // leave no single neighbour to add (the over-tessellated ceiling around the
            // light: 457 pieces of 2,048 triangles). The union cut afresh may need fewer.
            std::optional<std::vector<std::vector<P2>>> cover =
                ConvexCover(faces, area, kMaxCoverCorners, quantum);
            if (cover && cover->size() < pieces.size())
                take_cut(std::move(*cover), {}, false);
        }
        for (const Piece& pc : pieces) {
            std::vector<Vec3> polygon;
            if (pc.members.size() == 1 && !pc.cut) {  // a member left on its own
                const Patch& patch = scene.patch(members[pc.members[0]]);
                polygon.assign(vertices.begin() + patch.first_vertex,
                               vertices.begin() + patch.first_vertex + patch.vertex_count);
            } else {
                // From the first member's first corner when the piece has it, so that a
                // face split up comes back with its corners in the order it had.
                std::vector<P2> hull = pc.hull;
                if (pc.canonical) {
                    const auto least = std::min_element(
                        hull.begin(), hull.end(), [&](const P2& a, const P2& b) {
                            return key(corner_of(a)) < key(corner_of(b));
                        });
                    std::rotate(hull.begin(), least, hull.end());
                } else if (!pc.members.empty()) {
                    const P2 start = project(
                        vertices[scene.patch(members[pc.members[0]]).first_vertex]);
                    const auto at = std::find(hull.begin(), hull.end(), start);
                    if (at != hull.end()) std::rotate(hull.begin(), at, hull.end());
                }
                for (const P2& h : hull) polygon.push_back(corner_of(h));
            }
            const std::string from =
                pc.members.empty()
                    ? ""
                    : " from patch " + std::to_string(members[pc.members[0]]);
            builder.AddFace(polygon, first.material,
                            scene.name() + ": group of " +
                                std::to_string(pc.members.size()) + " faces" + from);
            for (uint32_t m : pc.members) patch_group[members[m]] = next;
            ++next;
        }
        merged += members.size() - std::min(members.size(), pieces.size());
    }
    Scene grouped = std::move(builder).Build(BuildOptions{});
    return Grouping{std::move(grouped), std::move(patch_group), merged};
}

}  // namespace rad
