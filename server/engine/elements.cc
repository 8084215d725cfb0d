#include "engine/elements.h"

#include <algorithm>
#include <cmath>
#include <compare>
#include <cstdio>
#include <map>

#include "engine/checkpoint.h"
#include "engine/error.h"

namespace rad {

namespace {

using Point2 = std::array<double, 2>;

constexpr double kLatticeUnits = double(uint32_t(1) << kLatticeBits);
// A quadrant whose clipped area is below this share of its cell is treated as outside
// the patch: only a rounding error can put a hit there.
constexpr double kEmptyShare = 1e-9;

double Cross2(const Point2& a, const Point2& b) { return a[0] * b[1] - a[1] * b[0]; }

double PolygonArea(const std::vector<Point2>& p) {
    double a = 0;
    for (size_t k = 0; k < p.size(); ++k) a += Cross2(p[k], p[(k + 1) % p.size()]);
    return 0.5 * a;
}

// Sutherland-Hodgman: the part of convex polygon `p` where coordinate `axis` is >= `at`
// (`keep_above`) or <= it.
std::vector<Point2> ClipAxis(const std::vector<Point2>& p, int axis, double at,
                             bool keep_above) {
    std::vector<Point2> out;
    if (p.empty()) return out;
    auto inside = [&](const Point2& q) { return keep_above ? q[axis] >= at : q[axis] <= at; };
    for (size_t k = 0; k < p.size(); ++k) {
        const Point2& a = p[k];
        const Point2& b = p[(k + 1) % p.size()];
        const bool ia = inside(a), ib = inside(b);
        if (ia) out.push_back(a);
        if (ia != ib) {
            const double t = (at - a[axis]) / (b[axis] - a[axis]);
            Point2 c;
            c[axis] = at;
            c[1 - axis] = a[1 - axis] + t * (b[1 - axis] - a[1 - axis]);
            out.push_back(c);
        }
    }
    return out;
}

// The chi-square distribution's upper quantile: the x with P(X > x) = odds for k degrees
// of freedom, by the Wilson-Hilferty cube-root approximation (within 3% of the exact
// quantile for k >= 1 at odds from 1e-4 to 0.5), with the normal quantile by bisection.
double ChiSquareQuantile(int k, double odds) {
    double lo = -10, hi = 10;
    for (int it = 0; it < 100; ++it) {
        const double mid = 0.5 * (lo + hi);
        (0.5 * std::erfc(mid / std::sqrt(2.0)) > odds ? lo : hi) = mid;
    }
    const double z = 0.5 * (lo + hi), a = 2.0 / (9.0 * k);
    const double c = 1 - a + z * std::sqrt(a);
    return k * c * c * c;
}

}  // namespace

ElementMesh::ElementMesh(const Scene& scene, const AdaptiveOptions& options)
    : scene_(scene), options_(options) {
    if (!(options.min_edge >= 0) || !std::isfinite(options.min_edge)) {
        ThrowInvalid("adaptive elements: the smallest element edge must be >= 0");
    }
    if (!(options.initial_edge >= 0) || !std::isfinite(options.initial_edge)) {
        ThrowInvalid("adaptive elements: the initial element edge must be >= 0");
    }
    if (!(options.target_error >= 0) || !std::isfinite(options.target_error)) {
        ThrowInvalid("adaptive elements: the target error must be >= 0");
    }
    if (options.max_elements == 0) {
        ThrowInvalid("adaptive elements: the element budget must be at least 1");
    }
    if (options.first_pass_paths == 0 || options.first_pass_paths % kBlockPaths != 0) {
        ThrowInvalid("adaptive elements: the first refinement pass must be a positive "
                     "multiple of " + std::to_string(kBlockPaths) + " paths");
    }
    if (!(options.split_odds > 0 && options.split_odds <= 0.5)) {
        ThrowInvalid("adaptive elements: the split test's odds must be in (0, 0.5]");
    }
    for (int k = 1; k <= 4; ++k) chi_square_[size_t(k)] = ChiSquareQuantile(k, options.split_odds);
    min_edge_ = options.min_edge > 0 ? options.min_edge : scene.diagonal() / 256.0;
    const auto& vertices = scene.vertices();
    frames_.resize(scene.num_patches());
    for (uint32_t p = 0; p < scene.num_patches(); ++p) {
        const Patch& patch = scene.patch(p);
        std::vector<Vec3> poly(vertices.begin() + patch.first_vertex,
                               vertices.begin() + patch.first_vertex + patch.vertex_count);
        // The frame of the smallest bounding rectangle: one of its sides lies along an
        // edge of the (convex) polygon.
        double best = INFINITY;
        Frame f;
        double umin = 0, vmin = 0, umax = 0, vmax = 0;
        for (size_t k = 0; k < poly.size(); ++k) {
            Vec3 edge = poly[(k + 1) % poly.size()] - poly[k];
            if (Length(edge) <= 0) continue;
            const Vec3 au = Normalize(edge);
            const Vec3 av = Normalize(Cross(patch.normal, au));
            double u0 = INFINITY, u1 = -INFINITY, v0 = INFINITY, v1 = -INFINITY;
            for (const Vec3& q : poly) {
                const double u = Dot(q - poly[0], au), v = Dot(q - poly[0], av);
                u0 = std::min(u0, u), u1 = std::max(u1, u);
                v0 = std::min(v0, v), v1 = std::max(v1, v);
            }
            const double a = (u1 - u0) * (v1 - v0);
            if (a < best * (1 - 1e-9)) {
                best = a;
                f.axis_u = au, f.axis_v = av;
                umin = u0, umax = u1, vmin = v0, vmax = v1;
            }
        }
        const double w = std::max(umax - umin, 1e-30), h = std::max(vmax - vmin, 1e-30);
        f.origin = poly[0] + f.axis_u * float(umin) + f.axis_v * float(vmin);
        // By default two cells across the shorter side: a peak at a cell's centre (a
        // light straight above the patch) leaves its quadrants alike, and only a
        // neighbour's view of it can start the refinement.
        const double h0 = options.initial_edge > 0 ? options.initial_edge : std::min(w, h) / 2;
        // The counts stay doubles until they are known to be small: a tiny initial edge
        // (1e-300) makes w / h0 far beyond what an integer holds.
        const double nx = std::max(1.0, std::ceil(w / h0 - 1e-9));
        const double ny = std::max(1.0, std::ceil(h / h0 - 1e-9));
        if (!(nx <= 4096) || !(ny <= 4096) || nx * ny > double(size_t(1) << 22)) {
            char what[96];
            std::snprintf(what, sizeof what, "initial edge %.3g would make %.3g top cells", h0,
                          nx * ny);
            ThrowInvalid(std::string("adaptive elements: ") + what + " on patch " +
                         std::to_string(p) + "; use a larger initial edge");
        }
        f.nx = uint32_t(nx);
        f.ny = uint32_t(ny);
        f.cell_u = w / f.nx, f.cell_v = h / f.ny;
        f.scale_u = float(kLatticeUnits / f.cell_u);
        f.scale_v = float(kLatticeUnits / f.cell_v);
        for (const Vec3& q : poly) {
            const Vec3 d = q - f.origin;
            f.outline.push_back({double(Dot(d, f.axis_u)) * kLatticeUnits / f.cell_u,
                                 double(Dot(d, f.axis_v)) * kLatticeUnits / f.cell_v});
        }
        if (PolygonArea(f.outline) < 0) std::reverse(f.outline.begin(), f.outline.end());
        f.first_top = uint32_t(top_.size());
        frames_[p] = std::move(f);
        const Frame& fr = frames_[p];
        for (uint32_t cy = 0; cy < fr.ny; ++cy) {
            for (uint32_t cx = 0; cx < fr.nx; ++cx) {
                top_.push_back(AddElement(p, Element::kNone, 0, cx << kLatticeBits,
                                          cy << kLatticeBits, 0));
            }
        }
        // A top cell outside the patch (a rounding error's only destination) aliases the
        // nearest one inside it, searched in growing square rings.
        auto inside = [&](int64_t cx, int64_t cy) {
            if (cx < 0 || cy < 0 || cx >= int64_t(fr.nx) || cy >= int64_t(fr.ny)) {
                return Element::kNone;
            }
            const uint32_t e = top_[fr.first_top + uint32_t(cy) * fr.nx + uint32_t(cx)];
            return elements_[e].empty() ? Element::kNone : e;
        };
        for (uint32_t cy = 0; cy < fr.ny; ++cy) {
            for (uint32_t cx = 0; cx < fr.nx; ++cx) {
                const uint32_t e = top_[fr.first_top + cy * fr.nx + cx];
                if (!elements_[e].empty()) continue;
                double best_d = INFINITY;
                for (int64_t r = 1; best_d == INFINITY && r < int64_t(std::max(fr.nx, fr.ny));
                     ++r) {
                    for (int64_t dy = -r; dy <= r; ++dy) {
                        for (int64_t dx = -r; dx <= r; ++dx) {
                            if (std::max(std::abs(dx), std::abs(dy)) != r) continue;
                            const uint32_t o = inside(int64_t(cx) + dx, int64_t(cy) + dy);
                            const double d = double(dx * dx + dy * dy);
                            if (o != Element::kNone && d < best_d) {
                                best_d = d;
                                nodes_[e].alias = o;
                            }
                        }
                    }
                }
            }
        }
    }
    for (const Frame& f : frames_) {
        locators_.push_back({f.origin, f.axis_u, f.axis_v, f.scale_u, f.scale_v, f.nx, f.ny,
                             f.first_top});
    }
    for (const Element& e : elements_) num_leaves_ += !e.empty();
    if (num_leaves_ > options.max_elements) {
        ThrowInvalid("adaptive elements: the scene starts with " +
                     std::to_string(num_leaves_) + " elements, more than the budget of " +
                     std::to_string(options.max_elements) +
                     " (raise --max-patches or the initial edge)");
    }
}

std::vector<Point2> ElementMesh::ClippedCell(uint32_t patch, uint32_t level, uint32_t i0,
                                             uint32_t j0) const {
    const double s = double(uint32_t(1) << (kLatticeBits - level));
    std::vector<Point2> p = frames_[patch].outline;
    p = ClipAxis(p, 0, double(i0), true);
    p = ClipAxis(p, 0, double(i0) + s, false);
    p = ClipAxis(p, 1, double(j0), true);
    p = ClipAxis(p, 1, double(j0) + s, false);
    return p;
}

double ElementMesh::ClippedArea(uint32_t patch, uint32_t level, uint32_t i0,
                                uint32_t j0) const {
    const Frame& f = frames_[patch];
    const double lattice_area = PolygonArea(ClippedCell(patch, level, i0, j0));
    return std::max(0.0, lattice_area) * (f.cell_u / kLatticeUnits) *
           (f.cell_v / kLatticeUnits);
}

uint32_t ElementMesh::AddElement(uint32_t patch, uint32_t parent, uint32_t level,
                                 uint32_t i0, uint32_t j0, uint32_t pass) {
    Element e;
    e.patch = patch, e.parent = parent, e.level = level, e.i0 = i0, e.j0 = j0;
    e.pass = pass;
    const Frame& f = frames_[patch];
    const double cell_area = f.cell_u * f.cell_v / double(uint64_t(1) << (2 * level));
    if (parent == Element::kNone) {
        e.area = ClippedArea(patch, level, i0, j0);
        if (e.area < kEmptyShare * cell_area) e.area = 0;
    } else {
        const Element& p = elements_[parent];
        const uint32_t q = ((i0 - p.i0) != 0 ? 1 : 0) | ((j0 - p.j0) != 0 ? 2 : 0);
        e.area = p.quadrant_area[q];
    }
    Node node;
    node.alias = uint32_t(elements_.size());
    if (e.area > 0 && level + 1 <= kLatticeBits - 1) {
        const uint32_t half = e.side() / 2;
        double largest = -1;
        uint8_t largest_q = 0;
        for (uint32_t q = 0; q < 4; ++q) {
            e.quadrant_area[q] = ClippedArea(patch, level + 1, i0 + (q & 1) * half,
                                             j0 + (q >> 1) * half);
            if (e.quadrant_area[q] > largest) largest = e.quadrant_area[q], largest_q = uint8_t(q);
        }
        // Empty quadrants give their (rounding-sized) area and their hits to the largest
        // one, so that the quadrants' areas still add up to the element's.
        double empty_area = 0;
        for (uint32_t q = 0; q < 4; ++q) {
            if (e.quadrant_area[q] < kEmptyShare * cell_area / 4) {
                empty_area += e.quadrant_area[q];
                e.quadrant_area[q] = 0;
                node.quadrant_alias[q] = largest_q;
            }
        }
        e.quadrant_area[largest_q] += empty_area;
        // The element's area is its quadrants' sum, so that a split conserves it.
        if (parent == Element::kNone) {
            e.area = e.quadrant_area[0] + e.quadrant_area[1] + e.quadrant_area[2] +
                     e.quadrant_area[3];
        }
    }
    elements_.push_back(e);
    nodes_.push_back(node);
    return node.alias;
}

std::vector<uint32_t> ElementMesh::Leaves() const {
    std::vector<uint32_t> out;
    out.reserve(num_leaves_);
    for (uint32_t e = 0; e < elements_.size(); ++e) {
        if (elements_[e].leaf() && !elements_[e].empty()) out.push_back(e);
    }
    return out;
}

PatchEstimate ElementMesh::Estimate(const Accumulator& acc, uint32_t e) const {
    const Element& el = elements_[e];
    const uint32_t born = el.parent == Element::kNone ? 0 : elements_[el.parent].pass;
    PatchEstimate pe = acc.Estimate(OwnSlot(e), pass_marks_[born]);
    if (el.area <= 0) return PatchEstimate{};
    pe.mean = pe.mean / el.area;
    pe.variance = pe.variance / (el.area * el.area);
    return pe;
}

PatchEstimate ElementMesh::QuadrantEstimate(const Accumulator& acc, uint32_t e,
                                            uint32_t q) const {
    const Element& el = elements_[e];
    PatchEstimate pe = acc.Estimate(QuadrantSlot(e, q), pass_marks_[el.pass]);
    const double a = el.quadrant_area[q];
    if (a <= 0) return PatchEstimate{};
    pe.mean = pe.mean / a;
    pe.variance = pe.variance / (a * a);
    return pe;
}

std::vector<PatchResult> ElementMesh::Results(const Accumulator& acc) const {
    std::vector<PatchResult> out(elements_.size());
    // Children come after their parent: inner elements are summed from the back.
    for (size_t k = elements_.size(); k-- > 0;) {
        const Element& el = elements_[k];
        const RgbD e(scene_.emission(el.patch));
        if (el.empty()) {
            out[k] = {e, RgbD()};
        } else if (el.leaf()) {
            const PatchEstimate pe = Estimate(acc, uint32_t(k));
            out[k] = {e + pe.mean, pe.variance};
        } else {
            RgbD b, var;
            for (uint32_t q = 0; q < 4; ++q) {
                const Element& c = elements_[el.first_child + q];
                if (c.empty()) continue;
                const double share = c.area / el.area;
                b += out[el.first_child + q].radiosity * share;
                var += out[el.first_child + q].variance * (share * share);
            }
            out[k] = {b, var};
        }
    }
    return out;
}

PatchResult ElementMesh::SubtreeResult(const Accumulator& acc, uint32_t e) const {
    const Element& el = elements_[e];
    if (el.leaf()) {
        const PatchEstimate pe = Estimate(acc, e);
        return {RgbD(scene_.emission(el.patch)) + pe.mean, pe.variance};
    }
    RgbD b, var;
    for (uint32_t q = 0; q < 4; ++q) {
        const Element& c = elements_[el.first_child + q];
        if (c.empty()) continue;
        const double share = c.area / el.area;
        const PatchResult r = SubtreeResult(acc, el.first_child + q);
        b += r.radiosity * share;
        var += r.variance * (share * share);
    }
    return {b, var};
}

PatchResult ElementMesh::PatchResultOf(const Accumulator& acc, uint32_t p) const {
    const Frame& f = frames_[p];
    RgbD b, var;
    double area = 0;
    for (uint32_t k = 0; k < f.nx * f.ny; ++k) {
        const uint32_t e = top_[f.first_top + k];
        const double a = elements_[e].area;
        if (a <= 0) continue;
        const PatchResult r = SubtreeResult(acc, e);
        area += a;
        b += r.radiosity * a;
        var += r.variance * (a * a);
    }
    if (area <= 0) return {RgbD(scene_.emission(p)), RgbD()};
    return {b / area, var / (area * area)};
}

std::vector<PatchResult> ElementMesh::PatchResults(const Accumulator& acc) const {
    std::vector<PatchResult> out(scene_.num_patches());
    for (uint32_t p = 0; p < scene_.num_patches(); ++p) out[p] = PatchResultOf(acc, p);
    return out;
}

double ElementMesh::RelativeError(const Accumulator& acc,
                                  std::span<const uint32_t> patches) const {
    std::vector<char> in(scene_.num_patches(), 0);
    for (uint32_t p : patches) in[p] = 1;
    double num = 0, den = 0;
    for (uint32_t e = 0; e < elements_.size(); ++e) {
        const Element& el = elements_[e];
        if (!el.leaf() || el.empty() || !in[el.patch]) continue;
        const PatchEstimate pe = Estimate(acc, e);
        const RgbD b = RgbD(scene_.emission(el.patch)) + pe.mean;
        num += el.area * pe.variance.Sum();
        den += el.area * (b * b).Sum();
    }
    return den > 0 ? std::sqrt(num / den) : 0;
}

double ElementMesh::MinEdgeLattice(uint32_t patch) const {
    const Frame& f = frames_[patch];
    return min_edge_ / std::max(f.cell_u, f.cell_v) * kLatticeUnits;
}

void ElementMesh::Split(uint32_t e, uint32_t pass) {
    const Element parent = elements_[e];
    const uint32_t half = parent.side() / 2;
    const uint32_t first = uint32_t(elements_.size());
    for (uint32_t q = 0; q < 4; ++q) {
        AddElement(parent.patch, e, parent.level + 1, parent.i0 + (q & 1) * half,
                   parent.j0 + (q >> 1) * half, pass);
    }
    // An empty child (outside the patch) sends what lands in it to its largest sibling.
    for (uint32_t q = 0; q < 4; ++q) {
        nodes_[first + q].alias = first + nodes_[e].quadrant_alias[q];
        num_leaves_ += !elements_[first + q].empty();
    }
    --num_leaves_;
    elements_[e].first_child = first;
    nodes_[e].first_child = first;
}

size_t ElementMesh::Refine(Accumulator* acc, uint64_t paths) {
    if (acc->has_open_block()) {
        throw Error(ErrorCode::kInternal, "elements: refined with a block open");
    }
    const uint32_t pass = uint32_t(pass_paths_.size());
    struct Candidate {
        double gain;
        uint32_t element;
    };
    std::vector<Candidate> candidates;
    // The target's share of squared error per unit area: (t / 2)^2 sum A |B|^2 / A_T.
    double budget_density = 0;
    if (options_.target_error > 0) {
        double energy = 0;
        for (uint32_t e = 0; e < elements_.size(); ++e) {
            const Element& el = elements_[e];
            if (!el.leaf() || el.empty()) continue;
            const PatchEstimate pe = Estimate(*acc, e);
            const RgbD b = RgbD(scene_.emission(el.patch)) + pe.mean;
            energy += el.area * (b * b).Sum();
        }
        const double t = options_.target_error / 2;
        budget_density = t * t * energy / scene_.total_area();
    }
    // The picture shown now, which the quadrants are compared with.
    const bool smooth = !options_.split_all && options_.gain == AdaptiveOptions::Gain::kSmooth;
    const std::vector<PatchResult> shown = smooth ? Results(*acc) : std::vector<PatchResult>{};
    const SmoothField field = smooth ? Smooth(shown) : SmoothField{};
    for (uint32_t e = 0; e < elements_.size(); ++e) {
        const Element& el = elements_[e];
        if (!el.leaf() || el.empty()) continue;
        const bool can_split = el.level + 1 <= kLatticeBits - 1 &&
                               double(el.side() / 2) >= MinEdgeLattice(el.patch);
        if (options_.split_all) {
            if (can_split) candidates.push_back({1, e});
            continue;
        }
        // The quadrants' means of b and their standard errors, and the chi-square
        // statistic of their differences from what they are compared with (the channels
        // summed, as one luminance-like value).
        std::array<PatchEstimate, 4> qe;
        std::array<double, 4> share{};
        int nonempty = 0;
        for (uint32_t q = 0; q < 4; ++q) {
            if (el.quadrant_area[q] <= 0) continue;
            qe[q] = QuadrantEstimate(*acc, e, q);
            share[q] = el.quadrant_area[q] / el.area;
            ++nonempty;
        }
        if (nonempty < 2 || qe[nodes_[e].quadrant_alias[0]].paths < 2 * kBlockPaths) {
            continue;
        }
        // A quadrant's variance is floored at the element's own, scaled to its area (a
        // quadrant without hits yet has a sample variance of 0, not a known mean).
        const PatchEstimate own = Estimate(*acc, e);
        std::array<RgbD, 4> var{};
        for (uint32_t q = 0; q < 4; ++q) {
            if (share[q] <= 0) continue;
            for (int c = 0; c < 3; ++c) {
                var[q][c] = std::max(qe[q].variance[c], own.variance[c] / share[q]);
            }
        }
        double chi = 0, gain = 0;
        // The channels' means come from the same paths and are correlated: the variance
        // of their sum is bounded by (sum of the standard errors)^2.
        auto add = [&](double weight, const RgbD& d, const RgbD& v) {
            const double sd = std::sqrt(v[0]) + std::sqrt(v[1]) + std::sqrt(v[2]);
            if (sd > 0) chi += d.Sum() * d.Sum() / (sd * sd);
            gain += weight * ((d * d).Sum() - v.Sum());
        };
        for (uint32_t q = 0; q < 4; ++q) {
            if (share[q] <= 0) continue;
            if (smooth) {
                // The picture's mean over the quadrant (bilinear: its value at the
                // quadrant's centre), as b; its own noise is about the leaf's.
                const RgbD shown_b =
                    EvaluateAt(field, e, 0.25 + 0.5 * (q & 1), 0.25 + 0.5 * (q >> 1)) -
                    RgbD(scene_.emission(el.patch));
                add(share[q], qe[q].mean - shown_b, var[q] + own.variance);
            } else {
                // Against the quadrants' area-weighted mean; Var(m_q - mean_all) for
                // independent quadrant means.
                RgbD mean_all;
                for (uint32_t k = 0; k < 4; ++k) mean_all += qe[k].mean * share[k];
                RgbD v = var[q] * (1 - 2 * share[q]);
                for (uint32_t k = 0; k < 4; ++k) v += var[k] * (share[k] * share[k]);
                add(share[q], qe[q].mean - mean_all, v);
            }
        }
        gain *= el.area;
        const int dof = smooth ? nonempty : nonempty - 1;
        if (chi <= chi_square_[size_t(dof)] || gain <= 0) continue;
        if (!can_split) {
            elements_[e].discontinuous = true;
            continue;
        }
        if (gain <= budget_density * el.area) continue;
        candidates.push_back({gain, e});
    }
    std::stable_sort(candidates.begin(), candidates.end(),
                     [](const Candidate& a, const Candidate& b) { return a.gain > b.gain; });
    size_t splits = 0;
    for (const Candidate& c : candidates) {
        const Element& el = elements_[c.element];
        int nonempty = 0;
        for (double a : el.quadrant_area) nonempty += a > 0;
        if (num_leaves_ + size_t(nonempty) - 1 > options_.max_elements) continue;
        Split(c.element, pass);
        ++splits;
    }
    pass_paths_.push_back(paths);
    pass_marks_.push_back(acc->Mark());
    if (splits == 0) return 0;
    // The new elements' slots, and the children's sums from their parents' quadrants.
    acc->Grow(num_slots());
    for (const Candidate& c : candidates) {
        const Element& el = elements_[c.element];
        if (el.leaf()) continue;
        for (uint32_t q = 0; q < 4; ++q) {
            if (elements_[el.first_child + q].empty()) continue;
            acc->CopySums(QuadrantSlot(c.element, q), OwnSlot(el.first_child + q));
        }
    }
    return splits;
}

Vec3 ElementMesh::LatticePoint(uint32_t patch, double i, double j) const {
    const Frame& f = frames_[patch];
    return f.origin + f.axis_u * float(i / kLatticeUnits * f.cell_u) +
           f.axis_v * float(j / kLatticeUnits * f.cell_v);
}

std::vector<Vec3> ElementMesh::Polygon(uint32_t e) const {
    const Element& el = elements_[e];
    std::vector<Vec3> out;
    for (const Point2& p : ClippedCell(el.patch, el.level, el.i0, el.j0)) {
        out.push_back(LatticePoint(el.patch, p[0], p[1]));
    }
    return out;
}

namespace {

struct VertexKey {
    uint32_t patch, i, j;
    auto operator<=>(const VertexKey&) const = default;
};

// The mean over a leaf's part of its cell of the four bilinear weights, in quadrant
// order: for a whole cell 1/4 each; for a cell the patch clips, from the moments of the
// clipped polygon (`cell` in lattice units, counter-clockwise), by Green's theorem.
std::array<double, 4> MeanBilinearWeights(const std::vector<Point2>& cell, double i0,
                                          double j0, double side) {
    double m00 = 0, m10 = 0, m01 = 0, m11 = 0;
    for (size_t k = 0; k < cell.size(); ++k) {
        const Point2& a = cell[k];
        const Point2& b = cell[(k + 1) % cell.size()];
        const double x0 = (a[0] - i0) / side, y0 = (a[1] - j0) / side;
        const double x1 = (b[0] - i0) / side, y1 = (b[1] - j0) / side;
        const double c = x0 * y1 - x1 * y0;
        m00 += c / 2;
        m10 += (x0 + x1) * c / 6;
        m01 += (y0 + y1) * c / 6;
        m11 += (x0 * y1 + 2 * x0 * y0 + 2 * x1 * y1 + x1 * y0) * c / 24;
    }
    if (!(m00 > 0)) return {0.25, 0.25, 0.25, 0.25};
    return {(m00 - m10 - m01 + m11) / m00, (m10 - m11) / m00, (m01 - m11) / m00,
            m11 / m00};
}

// Whether `cell`, a cell of side `side` clipped to its patch (lattice units), is the
// whole cell, up to rounding.
bool IsWholeCell(const std::vector<Point2>& cell, double side) {
    return PolygonArea(cell) >= side * side * (1 - 1e-9);
}

}  // namespace

uint32_t ElementMesh::Deepest(uint32_t patch, uint32_t i, uint32_t j) const {
    const Frame& f = frames_[patch];
    uint32_t n = top_[f.first_top + (j >> kLatticeBits) * f.nx + (i >> kLatticeBits)];
    int shift = kLatticeBits - 1;
    while (elements_[n].first_child != Element::kNone) {
        const uint32_t q = ((i >> shift) & 1) | (((j >> shift) & 1) << 1);
        n = elements_[n].first_child + q;
        --shift;
    }
    return n;
}

std::vector<uint32_t> ElementMesh::EdgePoints(uint32_t e, int axis, bool high) const {
    const Element& el = elements_[e];
    const Frame& f = frames_[el.patch];
    const uint32_t s = el.side();
    const uint64_t across_limit = uint64_t(axis == 0 ? f.ny : f.nx) << kLatticeBits;
    const uint32_t start = axis == 0 ? el.i0 : el.j0;
    const uint32_t fixed = (axis == 0 ? el.j0 : el.i0) + (high ? s : 0);
    // The lattice row just outside the edge.
    const int64_t outside = high ? int64_t(fixed) : int64_t(fixed) - 1;
    std::vector<uint32_t> points;
    if (outside < 0 || uint64_t(outside) >= across_limit) return points;
    for (uint64_t t = start; t < uint64_t(start) + s;) {
        const uint32_t n = axis == 0 ? Deepest(el.patch, uint32_t(t), uint32_t(outside))
                                     : Deepest(el.patch, uint32_t(outside), uint32_t(t));
        const Element& nb = elements_[n];
        const uint64_t end = uint64_t(axis == 0 ? nb.i0 : nb.j0) + nb.side();
        if (end < uint64_t(start) + s && !nb.empty()) points.push_back(uint32_t(end));
        t = end;
    }
    return points;
}

SmoothField ElementMesh::Smooth(const std::vector<PatchResult>& results,
                                int sweeps) const {
    SmoothField field;
    field.corners.resize(elements_.size());
    // Larger leaves first: a vertex inside a larger leaf's edge takes that edge's linear
    // value, and the edge's own ends are final by then (they can only lie inside still
    // larger leaves' edges).
    std::vector<uint32_t> leaves = Leaves();
    std::stable_sort(leaves.begin(), leaves.end(), [&](uint32_t a, uint32_t b) {
        return elements_[a].level < elements_[b].level;
    });
    std::map<VertexKey, uint32_t> index;
    auto vertex = [&](const VertexKey& k) {
        return index.try_emplace(k, uint32_t(index.size())).first->second;
    };
    auto corner_key = [&](const Element& el, uint32_t c) {
        return VertexKey{el.patch, el.i0 + (c & 1) * el.side(),
                         el.j0 + (c >> 1) * el.side()};
    };
    struct Smoothed {
        uint32_t element;
        std::array<uint32_t, 4> corners;  // vertex numbers, in quadrant order
        std::array<double, 4> weights;    // MeanBilinearWeights of its cell
        bool whole;                       // the cell is not clipped
    };
    // A vertex inside the edge of a larger leaf from vertex a to vertex b, at w of the
    // way.
    struct Anchor {
        uint32_t vertex, a, b;
        double w;
    };
    std::vector<Smoothed> smoothed;
    std::vector<Anchor> anchors;
    for (uint32_t e : leaves) {
        const Element& el = elements_[e];
        if (el.discontinuous) continue;
        Smoothed l{e, {}, {0.25, 0.25, 0.25, 0.25}, true};
        for (uint32_t c = 0; c < 4; ++c) l.corners[c] = vertex(corner_key(el, c));
        const double side = el.side();
        const std::vector<Point2> cell = ClippedCell(el.patch, el.level, el.i0, el.j0);
        if (!IsWholeCell(cell, side)) {
            l.weights = MeanBilinearWeights(cell, el.i0, el.j0, side);
            l.whole = false;
        }
        for (int axis = 0; axis < 2; ++axis) {
            for (bool high : {false, true}) {
                // The edge's corners, low end first.
                const uint32_t a = axis == 0 ? (high ? 2 : 0) : (high ? 1 : 0);
                const uint32_t b = a + (axis == 0 ? 1 : 2);
                const uint32_t start = axis == 0 ? el.i0 : el.j0;
                const uint32_t fixed = (axis == 0 ? el.j0 : el.i0) + (high ? el.side() : 0);
                for (uint32_t t : EdgePoints(e, axis, high)) {
                    const uint32_t v = vertex(axis == 0 ? VertexKey{el.patch, t, fixed}
                                                        : VertexKey{el.patch, fixed, t});
                    anchors.push_back(
                        {v, l.corners[a], l.corners[b], double(t - start) / side});
                }
            }
        }
        smoothed.push_back(l);
    }
    // Every vertex starts at the area-weighted mean of the leaves around it.
    const size_t n = index.size();
    std::vector<RgbD> value(n), sum(n);
    std::vector<double> weight(n);
    std::vector<char> anchored(n, 0);
    for (const Smoothed& l : smoothed) {
        const double a = elements_[l.element].area;
        for (uint32_t v : l.corners) {
            sum[v] += results[l.element].radiosity * a;
            weight[v] += a;
        }
    }
    for (size_t v = 0; v < n; ++v) {
        if (weight[v] > 0) value[v] = sum[v] / weight[v];
    }
    // Where a vertex may go. Sharpening overshoots at a step (a bright sliver gets a dark
    // halo), so a vertex inside the patch stays within the estimates of the leaves around
    // it (it makes no new extremum); one on the patch's border, where the flattening is
    // worst, may go past them by half the spread of the estimates one ring further, which
    // lets a ramp run on to the border. Never below 0.
    std::vector<RgbD> lo(n, RgbD(1e300, 1e300, 1e300)),
        hi(n, RgbD(-1e300, -1e300, -1e300));
    std::vector<std::vector<uint32_t>> around(n);  // the smoothed leaves at each vertex
    std::vector<int> full(n, 0);  // whole cells, discontinuous or not, at each vertex
    for (uint32_t k = 0; k < smoothed.size(); ++k) {
        const RgbD& b = results[smoothed[k].element].radiosity;
        for (uint32_t v : smoothed[k].corners) {
            around[v].push_back(k);
            full[v] += smoothed[k].whole;
            for (int ch = 0; ch < 3; ++ch) {
                lo[v][ch] = std::min(lo[v][ch], b[ch]);
                hi[v][ch] = std::max(hi[v][ch], b[ch]);
            }
        }
    }
    for (uint32_t e : leaves) {
        const Element& el = elements_[e];
        if (!el.discontinuous) continue;
        for (uint32_t c = 0; c < 4; ++c) {
            auto it = index.find(corner_key(el, c));
            if (it != index.end()) ++full[it->second];
        }
    }
    // The reach is measured on the ranges before any is widened, so that it does not
    // depend on the order of the vertices.
    const std::vector<RgbD> near_lo = lo, near_hi = hi;
    for (size_t v = 0; v < n; ++v) {
        if (around[v].empty() || full[v] >= 4) continue;
        RgbD far_lo = near_lo[v], far_hi = near_hi[v];
        for (uint32_t k : around[v]) {
            for (uint32_t u : smoothed[k].corners) {
                for (int ch = 0; ch < 3; ++ch) {
                    far_lo[ch] = std::min(far_lo[ch], near_lo[u][ch]);
                    far_hi[ch] = std::max(far_hi[ch], near_hi[u][ch]);
                }
            }
        }
        for (int ch = 0; ch < 3; ++ch) {
            const double reach = 0.5 * (far_hi[ch] - far_lo[ch]);
            lo[v][ch] = std::max(0.0, lo[v][ch] - reach);
            hi[v][ch] += reach;
        }
    }
    auto anchor = [&] {
        for (const Anchor& x : anchors) {
            value[x.vertex] = value[x.a] * (1 - x.w) + value[x.b] * x.w;
            anchored[x.vertex] = 1;
        }
    };
    anchor();
    // Those means flatten the picture: over a leaf it averages its neighbours too, and at
    // a patch's border a vertex has only the leaves inside. Each of `sweeps` sweeps moves
    // the free vertices towards a picture whose mean over each leaf is the leaf's
    // estimate: leaf e asks its corners for the change r w_c / sum w^2 (r the estimate
    // minus the picture's mean over e, w its mean bilinear weights; r for a whole cell),
    // and each vertex takes the mean of what its leaves ask, weighted by A_e w_c (by area
    // alone for whole cells). The part of r that the leaf's own noise explains is not
    // followed: r is scaled by r^2 / (r^2 + Var B_e) per channel, so that a noisy fine
    // mesh is not sharpened into its noise.
    for (int sweep = 0; sweep < sweeps; ++sweep) {
        std::fill(sum.begin(), sum.end(), RgbD());
        std::fill(weight.begin(), weight.end(), 0.0);
        for (const Smoothed& l : smoothed) {
            const PatchResult& r = results[l.element];
            RgbD shown;
            double norm = 0;
            for (uint32_t c = 0; c < 4; ++c) {
                shown += value[l.corners[c]] * l.weights[c];
                norm += l.weights[c] * l.weights[c];
            }
            RgbD residual = r.radiosity - shown;
            for (int ch = 0; ch < 3; ++ch) {
                const double d2 = residual[ch] * residual[ch];
                residual[ch] *= d2 > 0 ? d2 / (d2 + std::max(0.0, r.variance[ch])) : 0.0;
            }
            const double a = elements_[l.element].area;
            for (uint32_t c = 0; c < 4; ++c) {
                const double share = a * l.weights[c];  // how much of e the corner shapes
                sum[l.corners[c]] += residual * (share * l.weights[c] / norm);
                weight[l.corners[c]] += share;
            }
        }
        for (size_t v = 0; v < n; ++v) {
            if (anchored[v] || weight[v] == 0) continue;
            value[v] += sum[v] / weight[v];
            for (int ch = 0; ch < 3; ++ch) {
                value[v][ch] = std::clamp(value[v][ch], lo[v][ch], hi[v][ch]);
            }
        }
        anchor();
    }
    // A discontinuous leaf keeps its own value at its corners.
    for (uint32_t e : leaves) field.corners[e].fill(results[e].radiosity);
    for (const Smoothed& l : smoothed) {
        for (uint32_t c = 0; c < 4; ++c)
            field.corners[l.element][c] = value[l.corners[c]];
    }
    return field;
}

RgbD ElementMesh::EvaluateAt(const SmoothField& field, uint32_t leaf, double s,
                             double t) const {
    s = std::clamp(s, 0.0, 1.0), t = std::clamp(t, 0.0, 1.0);
    const auto& c = field.corners[leaf];
    return c[0] * ((1 - s) * (1 - t)) + c[1] * (s * (1 - t)) + c[2] * ((1 - s) * t) +
           c[3] * (s * t);
}

RgbD ElementMesh::Evaluate(const SmoothField& field, uint32_t patch, const Vec3& x) const {
    const Frame& f = frames_[patch];
    const Vec3 d = x - f.origin;
    const double i = std::clamp(double(Dot(d, f.axis_u)) * kLatticeUnits / f.cell_u, 0.0,
                                double(uint64_t(f.nx) << kLatticeBits) - 1);
    const double j = std::clamp(double(Dot(d, f.axis_v)) * kLatticeUnits / f.cell_v, 0.0,
                                double(uint64_t(f.ny) << kLatticeBits) - 1);
    const ElementHit h = LocateLattice(patch, uint32_t(i), uint32_t(j));
    const Element& el = elements_[h.leaf];
    return EvaluateAt(field, h.leaf, (i - el.i0) / el.side(), (j - el.j0) / el.side());
}

std::vector<ElementMesh::MeshFace> ElementMesh::LeafMesh(
    const std::vector<PatchResult>& results, const SmoothField& field) const {
    std::vector<MeshFace> out;
    for (uint32_t e : Leaves()) {
        const Element& el = elements_[e];
        const double s = el.side();
        std::vector<Point2> cell = ClippedCell(el.patch, el.level, el.i0, el.j0);
        if (IsWholeCell(cell, s)) {
            // The whole cell: its outline, counter-clockwise from (i0, j0), with the
            // corners of smaller neighbours on its edges, so that the mesh has no
            // T-junction gaps.
            const double i0 = el.i0, j0 = el.j0;
            cell.clear();
            cell.push_back({i0, j0});
            for (uint32_t t : EdgePoints(e, 0, false)) cell.push_back({double(t), j0});
            cell.push_back({i0 + s, j0});
            for (uint32_t t : EdgePoints(e, 1, true)) cell.push_back({i0 + s, double(t)});
            cell.push_back({i0 + s, j0 + s});
            const std::vector<uint32_t> top = EdgePoints(e, 0, true);
            for (auto t = top.rbegin(); t != top.rend(); ++t) cell.push_back({double(*t), j0 + s});
            cell.push_back({i0, j0 + s});
            const std::vector<uint32_t> left = EdgePoints(e, 1, false);
            for (auto t = left.rbegin(); t != left.rend(); ++t) cell.push_back({i0, double(*t)});
        }
        MeshFace face;
        face.element = e;
        face.radiosity = results[e].radiosity;
        for (const Point2& p : cell) {
            face.points.push_back(LatticePoint(el.patch, p[0], p[1]));
            face.values.push_back(
                EvaluateAt(field, e, (p[0] - el.i0) / s, (p[1] - el.j0) / s));
        }
        out.push_back(std::move(face));
    }
    return out;
}

size_t ElementMesh::MemoryBytes() const {
    size_t bytes = elements_.capacity() * sizeof(Element) + nodes_.capacity() * sizeof(Node) +
                   top_.capacity() * sizeof(uint32_t) + frames_.capacity() * sizeof(Frame) +
                   locators_.capacity() * sizeof(Locator);
    for (const Frame& f : frames_) bytes += f.outline.capacity() * sizeof(Point2);
    return bytes;
}

void ElementMesh::WriteOptions(CheckpointWriter& out, const AdaptiveOptions& o) {
    out.U64(o.max_elements);
    out.F64(o.min_edge);
    out.F64(o.initial_edge);
    out.F64(o.target_error);
    out.U64(o.first_pass_paths);
    out.U8(uint8_t(o.gain));
    out.F64(o.split_odds);
    out.Bool(o.split_all);
}

AdaptiveOptions ElementMesh::ReadOptions(CheckpointReader& in) {
    AdaptiveOptions o;
    o.enabled = true;
    o.max_elements = size_t(in.U64());
    o.min_edge = in.F64();
    o.initial_edge = in.F64();
    o.target_error = in.F64();
    o.first_pass_paths = in.U64();
    const uint8_t gain = in.U8();
    if (gain > uint8_t(AdaptiveOptions::Gain::kFlat)) {
        in.Fail("the adaptive elements' split gain holds " + std::to_string(gain));
    }
    o.gain = AdaptiveOptions::Gain(gain);
    o.split_odds = in.F64();
    o.split_all = in.Bool();
    return o;  // the values are checked where the mesh is built from them
}

namespace {

// What a checkpoint keeps of an element: how it was made. Its areas and its children
// follow from these (and are made again, not read).
struct SavedElement {
    uint32_t patch = 0, parent = 0, level = 0, i0 = 0, j0 = 0, pass = 0;
    bool discontinuous = false;
    bool Makes(const Element& e) const {
        return e.patch == patch && e.parent == parent && e.level == level && e.i0 == i0 &&
               e.j0 == j0 && e.pass == pass;
    }
};
constexpr size_t kSavedElementBytes = 6 * 4 + 1;

}  // namespace

void ElementMesh::Save(CheckpointWriter& out) const {
    out.U64(elements_.size());
    for (const Element& e : elements_) {
        out.U32(e.patch);
        out.U32(e.parent);
        out.U32(e.level);
        out.U32(e.i0);
        out.U32(e.j0);
        out.U32(e.pass);
        out.Bool(e.discontinuous);
    }
    out.Vector(pass_paths_);
    out.Vector(pass_marks_);
}

void ElementMesh::Restore(CheckpointReader& in) {
    const size_t tops = top_.size();
    if (elements_.size() != tops || pass_paths_.size() != 1) {
        throw Error(ErrorCode::kInternal, "elements: restored into a refined mesh");
    }
    const uint64_t n = in.U64();
    if (n < tops || (n - tops) % 4 != 0 || n > in.left() / kSavedElementBytes) {
        in.Fail("it lists " + std::to_string(n) +
                " adaptive elements, where the scene has " + std::to_string(tops) +
                " top cells and each split adds 4");
    }
    std::vector<SavedElement> saved(n);
    for (SavedElement& s : saved) {
        s.patch = in.U32();
        s.parent = in.U32();
        s.level = in.U32();
        s.i0 = in.U32();
        s.j0 = in.U32();
        s.pass = in.U32();
        s.discontinuous = in.Bool();
    }
    std::vector<uint64_t> pass_paths = in.Vector<uint64_t>();
    std::vector<Accumulator::PathMark> pass_marks = in.Vector<Accumulator::PathMark>(
        pass_paths.size(), "the refinement passes' marks");
    if (pass_paths.empty() || pass_paths[0] != 0) {
        in.Fail("its refinement passes do not start at path 0");
    }
    for (size_t k = 1; k < pass_paths.size(); ++k) {
        const Accumulator::PathMark &a = pass_marks[k - 1], &b = pass_marks[k];
        if (pass_paths[k] <= pass_paths[k - 1] || b.paths < a.paths ||
            b.rqmc_paths < a.rqmc_paths) {
            in.Fail("its refinement passes are out of order at pass " +
                    std::to_string(k));
        }
    }
    auto element = [](uint64_t k) { return "adaptive element " + std::to_string(k); };
    for (size_t k = 0; k < tops; ++k) {
        if (!saved[k].Makes(elements_[k])) {
            in.Fail(element(k) + " is not a top cell here");
        }
    }
    // The splits again, in the order they were made (a pass's together, passes in order).
    uint32_t last_pass = 1;
    for (size_t k = tops; k < n; k += 4) {
        const uint32_t parent = saved[k].parent, pass = saved[k].pass;
        if (parent >= k) in.Fail(element(k) + " comes before its parent");
        const Element& p = elements_[parent];
        if (!p.leaf() || p.empty() || p.level + 1 > kLatticeBits - 1) {
            in.Fail(element(k) + " splits element " + std::to_string(parent) +
                    ", which cannot be split");
        }
        if (pass < last_pass || pass >= pass_paths.size()) {
            in.Fail(element(k) + " is of pass " + std::to_string(pass) +
                    ", out of order");
        }
        last_pass = pass;
        Split(parent, pass);
        for (size_t q = k; q < k + 4; ++q) {
            if (!saved[q].Makes(elements_[q])) {
                in.Fail(element(q) + " is not what its parent's split makes");
            }
        }
    }
    if (num_leaves_ > options_.max_elements) {
        in.Fail("its " + std::to_string(num_leaves_) +
                " adaptive elements are more than their budget of " +
                std::to_string(options_.max_elements));
    }
    for (size_t k = 0; k < n; ++k) elements_[k].discontinuous = saved[k].discontinuous;
    pass_paths_ = std::move(pass_paths);
    pass_marks_ = std::move(pass_marks);
}

void ElementMesh::CheckRestored(const Accumulator& acc, CheckpointReader& in) const {
    if (acc.size() != num_slots()) {
        in.Fail("its sums are for " + std::to_string(acc.size()) + " slots, its " +
                std::to_string(elements_.size()) + " adaptive elements have " +
                std::to_string(num_slots()));
    }
    const Accumulator::PathMark now = acc.Mark();
    const Accumulator::PathMark& last = pass_marks_.back();
    bool within = last.paths <= now.paths && last.rqmc_paths <= now.rqmc_paths;
    for (const Accumulator::PathMark& m : pass_marks_) {
        for (size_t r = 0; r < size_t(kRqmcReplicates); ++r) {
            within = within && m.replicate_paths[r] <= now.replicate_paths[r];
        }
    }
    if (!within) in.Fail("a refinement pass is marked past the paths its sums hold");
}

}  // namespace rad
