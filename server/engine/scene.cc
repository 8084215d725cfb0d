#include "engine/scene.h"

#include <cmath>
#include <numeric>
#include <sstream>

#include "engine/error.h"

namespace rad {
namespace {

struct DVec {
    double x, y, z;
};
DVec ToD(const Vec3& v) { return {v.x, v.y, v.z}; }
Vec3 ToF(const DVec& v) { return Vec3(float(v.x), float(v.y), float(v.z)); }
DVec Lerp(const DVec& a, const DVec& b, double t) {
    return {a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t, a.z + (b.z - a.z) * t};
}
double Dist(const Vec3& a, const Vec3& b) {
    DVec d{double(a.x) - b.x, double(a.y) - b.y, double(a.z) - b.z};
    return std::sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
}

// Newell's method: twice the vector area of a (possibly slightly warped) polygon.
DVec NewellNormal(std::span<const Vec3> p) {
    DVec n{0, 0, 0};
    for (size_t i = 0; i < p.size(); ++i) {
        const Vec3& a = p[i];
        const Vec3& b = p[(i + 1) % p.size()];
        n.x += (double(a.y) - b.y) * (double(a.z) + b.z);
        n.y += (double(a.z) - b.z) * (double(a.x) + b.x);
        n.z += (double(a.x) - b.x) * (double(a.y) + b.y);
    }
    return n;
}
double Norm(const DVec& v) { return std::sqrt(v.x * v.x + v.y * v.y + v.z * v.z); }

double MaxEdge(std::span<const Vec3> p) {
    double m = 0;
    for (size_t i = 0; i < p.size(); ++i)
        m = std::max(m, Dist(p[i], p[(i + 1) % p.size()]));
    return m;
}

std::string Format(double v) {
    std::ostringstream s;
    s << v;
    return s.str();
}

bool InUnitInterval(float v) { return std::isfinite(v) && v >= 0 && v < 1; }

// Split counts for subdivision, so that no edge exceeds max_edge (see SplitQuad and
// SplitFan). Capped at 2^20 per edge before the conversion (a tiny max_edge or a huge face
// made the quotient overflow an int, or inf, found by the service fuzzer): a face's count is
// then at most 2^40, far past any patch limit, which PlanFaces refuses face by face.
int Splits(double length, double max_edge) {
    if (!(max_edge > 0)) return 1;
    constexpr double kMaxSplits = double(1 << 20);
    const double splits = std::ceil(length / max_edge - 1e-9);
    return splits < kMaxSplits ? std::max(1, int(splits)) : int(kMaxSplits);
}

// Largest distance of a polygon's vertices from the plane through its first vertex, with
// Newell normal n and area `area` (how warped the face is).
double OffPlane(std::span<const Vec3> p, const DVec& n, double area) {
    DVec u{n.x / (2 * area), n.y / (2 * area), n.z / (2 * area)};
    double off = 0;
    for (const Vec3& v : p) {
        off = std::max(
            off, std::abs((double(v.x) - p[0].x) * u.x + (double(v.y) - p[0].y) * u.y +
                          (double(v.z) - p[0].z) * u.z));
    }
    return off;
}

// A quad's grid: nu columns along edges 0-1 and 3-2, nv rows along 0-3 and 1-2.
struct Grid {
    int nu, nv;
};
Grid QuadSplits(std::span<const Vec3> p, double max_edge) {
    return {Splits(std::max(Dist(p[0], p[1]), Dist(p[3], p[2])), max_edge),
            Splits(std::max(Dist(p[0], p[3]), Dist(p[1], p[2])), max_edge)};
}

// The number of patches subdivision makes of a face (see SplitQuad and SplitFan).
size_t PatchCount(std::span<const Vec3> p, double max_edge) {
    if (max_edge <= 0) return 1;
    if (p.size() == 4) {
        Grid g = QuadSplits(p, max_edge);
        return size_t(g.nu) * g.nv;
    }
    size_t total = 0;
    for (size_t i = 1; i + 1 < p.size(); ++i) {
        Vec3 t[3] = {p[0], p[i], p[i + 1]};
        size_t m = Splits(MaxEdge(t), max_edge);
        total += m * m;
    }
    return total;
}

// A bilinear grid: sub-edges interpolate opposite edges, so none is longer than the
// longer of the two divided by the split count.
template <typename AddPatch>
void SplitQuad(const std::vector<DVec>& poly, Grid g, const AddPatch& add) {
    auto at = [&](int i, int j) {
        DVec a = Lerp(poly[0], poly[1], double(i) / g.nu);
        DVec b = Lerp(poly[3], poly[2], double(i) / g.nu);
        return Lerp(a, b, double(j) / g.nv);
    };
    for (int j = 0; j < g.nv; ++j) {
        for (int i = 0; i < g.nu; ++i) {
            add({at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)});
        }
    }
}

// Triangles (and the fan of a larger polygon) split into m^2 similar triangles.
template <typename AddPatch>
void SplitFan(const std::vector<DVec>& poly, double max_edge, const AddPatch& add) {
    for (size_t k = 1; k + 1 < poly.size(); ++k) {
        DVec a = poly[0], b = poly[k], c = poly[k + 1];
        Vec3 t[3] = {ToF(a), ToF(b), ToF(c)};
        int m = Splits(MaxEdge(t), max_edge);
        auto at = [&](int i, int j) {
            double u = double(i) / m, v = double(j) / m;
            return DVec{a.x + u * (b.x - a.x) + v * (c.x - a.x),
                        a.y + u * (b.y - a.y) + v * (c.y - a.y),
                        a.z + u * (b.z - a.z) + v * (c.z - a.z)};
        };
        for (int j = 0; j < m; ++j) {
            for (int i = 0; i + j < m; ++i) {
                add({at(i, j), at(i + 1, j), at(i, j + 1)});
                if (i + j + 1 < m) add({at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)});
            }
        }
    }
}

}  // namespace

size_t Scene::MemoryBytes() const {
    return patches_.capacity() * sizeof(Patch) +
           triangles_.capacity() * sizeof(Triangle) +
           triangle_patch_.capacity() * sizeof(uint32_t) +
           triangle_vertices_.capacity() * sizeof(std::array<uint32_t, 3>) +
           vertices_.capacity() * sizeof(Vec3) +
           (reflectance_.capacity() + emission_.capacity()) * sizeof(Rgb) +
           emitters_.capacity() * sizeof(uint32_t);
}

uint32_t SceneBuilder::AddMaterial(const Material& m, const std::string& where) {
    for (int c = 0; c < 3; ++c) {
        if (!InUnitInterval(m.reflectance[c])) {
            ThrowInvalid(where + ": material '" + m.name + "' has reflectance (Kd) " +
                         Format(m.reflectance[c]) + " in channel " + "RGB"[c] +
                         "; it must be in [0, 1) (R >= 1 has no radiosity solution)");
        }
        if (!std::isfinite(m.emission[c]) || m.emission[c] < 0) {
            ThrowInvalid(where + ": material '" + m.name + "' has emission (Ke) " +
                         Format(m.emission[c]) + " in channel " + "RGB"[c] +
                         "; it must be finite and >= 0");
        }
    }
    materials_.push_back(m);
    return uint32_t(materials_.size() - 1);
}

void SceneBuilder::AddFace(std::span<const Vec3> polygon, uint32_t material,
                           const std::string& where) {
    if (faces_.size() >= max_faces_) {
        throw Error(ErrorCode::kResourceExhausted,
                    where + ": more than " + std::to_string(max_faces_) +
                        " faces, and every face makes at least one patch (the limit is " +
                        std::to_string(max_faces_) + " patches)");
    }
    if (polygon.size() < 3) {
        ThrowInvalid(where + ": face has " + std::to_string(polygon.size()) +
                     " vertices; a face needs at least 3");
    }
    if (material >= materials_.size()) {
        ThrowInvalid(where + ": face refers to an unknown material");
    }
    for (const Vec3& v : polygon) {
        if (!IsFinite(v)) ThrowInvalid(where + ": face has a vertex that is not finite");
    }
    // Convexity: every turn must agree with the face normal. Collinear vertices (zero
    // turns) are allowed; a fold is not, because the fan split and the sampling assume
    // it.
    DVec n = NewellNormal(polygon);
    double len = Norm(n);
    if (len > 0) {
        const size_t k = polygon.size();
        const double scale = MaxEdge(polygon);
        for (size_t i = 0; i < k; ++i) {
            Vec3 a = polygon[(i + 1) % k] - polygon[i];
            Vec3 b = polygon[(i + 2) % k] - polygon[(i + 1) % k];
            Vec3 c = Cross(a, b);
            double turn = (c.x * n.x + c.y * n.y + c.z * n.z) / len;
            if (turn < -1e-6 * scale * scale) {
                ThrowInvalid(where + ": face is not convex (vertex " +
                             std::to_string(i + 2) + " of " + std::to_string(k) +
                             " turns the wrong way); split it into convex faces");
            }
        }
    }
    PendingFace f{uint32_t(vertices_.size()), uint32_t(polygon.size()), material, where};
    vertices_.insert(vertices_.end(), polygon.begin(), polygon.end());
    faces_.push_back(std::move(f));
}

// What the first pass of Build decides about the input faces, before anything is
// allocated.
struct SceneBuilder::FacePlan {
    std::vector<char> keep;  // per face: not dropped for (near-)zero area
    size_t patch_count = 0;  // patches the kept faces become
    size_t dropped = 0, warped = 0;
    double tolerance = 0;     // BuildOptions::warp_tolerance
    double worst_warp = 0;    // the most warped face's distance off its plane
    std::string worst_where;  // and where it is
};

// Appends patches to the scene being built: each patch's outline, its triangle fan with
// what sampling needs, and its material's R and E.
class SceneBuilder::PatchMaker {
  public:
    PatchMaker(const std::vector<Material>& materials, size_t patch_count, Scene* s)
        : materials_(materials), s_(*s) {
        s_.patches_.reserve(patch_count);
        s_.reflectance_.reserve(patch_count);
        s_.emission_.reserve(patch_count);
    }

    // Adds one patch from a convex polygon given in double precision.
    void Add(const std::vector<DVec>& poly, uint32_t face, uint32_t material) {
        Patch patch;
        patch.face = face;
        patch.material = material;
        patch.first_vertex = uint32_t(s_.vertices_.size());
        patch.vertex_count = uint32_t(poly.size());
        patch.first_triangle = uint32_t(s_.triangles_.size());
        DVec c{0, 0, 0};
        for (const DVec& v : poly) {
            s_.vertices_.push_back(ToF(v));
            c.x += v.x, c.y += v.y, c.z += v.z;
        }
        patch.centroid = ToF({c.x / poly.size(), c.y / poly.size(), c.z / poly.size()});
        std::span<const Vec3> fp(s_.vertices_.data() + patch.first_vertex, poly.size());
        DVec n = NewellNormal(fp);
        patch.normal = ToF({n.x / Norm(n), n.y / Norm(n), n.z / Norm(n)});
        patch.area = float(AddFan(poly, &patch));
        s_.patches_.push_back(patch);
        s_.reflectance_.push_back(materials_[material].reflectance);
        s_.emission_.push_back(materials_[material].emission);
    }

  private:
    // Adds the patch's triangle fan (collinear fan vertices add nothing) with each
    // triangle's cumulative area fraction; returns the patch's area.
    double AddFan(const std::vector<DVec>& poly, Patch* patch) {
        double area = 0;
        std::vector<double> tri_area;
        for (size_t i = 1; i + 1 < poly.size(); ++i) {
            DVec a = poly[0], b = poly[i], d = poly[i + 1];
            DVec e1{b.x - a.x, b.y - a.y, b.z - a.z}, e2{d.x - a.x, d.y - a.y, d.z - a.z};
            DVec cr{e1.y * e2.z - e1.z * e2.y, e1.z * e2.x - e1.x * e2.z,
                    e1.x * e2.y - e1.y * e2.x};
            double ta = 0.5 * Norm(cr);
            if (!(ta > 0)) continue;
            Triangle t;
            const Vec3* fv = s_.vertices_.data() + patch->first_vertex;
            t.p0 = fv[0];
            t.e1 = fv[i] - fv[0];
            t.e2 = fv[i + 1] - fv[0];
            t.normal = ToF({cr.x / (2 * ta), cr.y / (2 * ta), cr.z / (2 * ta)});
            t.inv_e1_length = 1 / Length(t.e1);
            s_.triangle_patch_.push_back(uint32_t(s_.patches_.size()));
            s_.triangle_vertices_.push_back({patch->first_vertex,
                                             patch->first_vertex + uint32_t(i),
                                             patch->first_vertex + uint32_t(i) + 1});
            s_.triangles_.push_back(t);
            tri_area.push_back(ta);
            area += ta;
        }
        patch->triangle_count = uint32_t(s_.triangles_.size() - patch->first_triangle);
        SetAreaFractions(std::span(s_.triangles_.data() + patch->first_triangle,
                                   patch->triangle_count),
                         tri_area, area);
        return area;
    }

    const std::vector<Material>& materials_;
    Scene& s_;
};

std::span<const Vec3> SceneBuilder::Polygon(const PendingFace& f) const {
    return std::span<const Vec3>(vertices_.data() + f.first_vertex, f.vertex_count);
}

void SceneBuilder::CheckBuildable(const BuildOptions& options) const {
    if (!(options.max_edge >= 0) || !std::isfinite(options.max_edge)) {
        ThrowInvalid("max edge length must be a finite number > 0, got " +
                     Format(options.max_edge));
    }
    if (faces_.empty()) ThrowInvalid(name_ + ": scene has no faces");
}

// Decides which faces are kept and how many patches each becomes, so that an oversized
// request is refused before anything is allocated, and refuses a scene with nothing to
// solve.
SceneBuilder::FacePlan SceneBuilder::PlanFaces(const BuildOptions& options,
                                               double min_area) const {
    FacePlan plan;
    plan.tolerance = options.warp_tolerance;
    plan.keep.assign(faces_.size(), 0);
    bool has_emitter = false;
    for (size_t f = 0; f < faces_.size(); ++f) {
        auto p = Polygon(faces_[f]);
        DVec n = NewellNormal(p);
        double area = 0.5 * Norm(n);
        if (!(area > min_area)) {
            ++plan.dropped;
            continue;
        }
        plan.keep[f] = 1;
        const double off = OffPlane(p, n, area);
        if (off > options.warp_tolerance * MaxEdge(p)) {
            ++plan.warped;
            if (off > plan.worst_warp) {
                plan.worst_warp = off;
                plan.worst_where = faces_[f].where;
            }
        }
        plan.patch_count += PatchCount(p, options.max_edge);
        if (plan.patch_count > options.max_patches) {
            throw Error(ErrorCode::kResourceExhausted,
                        name_ + ": subdivision would make more than " +
                            std::to_string(options.max_patches) +
                            " patches (the limit); use a larger max edge length");
        }
        if (!materials_[faces_[f].material].emission.IsZero()) has_emitter = true;
    }
    if (plan.patch_count == 0) ThrowInvalid(name_ + ": every face has zero area");
    if (!has_emitter) {
        ThrowInvalid(name_ + ": scene has no emitter (no face with emission Ke > 0)");
    }
    return plan;
}

void SceneBuilder::AddWarnings(const FacePlan& plan, Scene* s) {
    if (plan.dropped > 0) {
        s->warnings_.push_back(std::to_string(plan.dropped) +
                               " face(s) with (near-)zero area dropped");
    }
    if (plan.warped > 0) {
        s->warnings_.push_back(
            std::to_string(plan.warped) + " face(s) are not planar within " +
            Format(100 * plan.tolerance) + "% of their size (the most warped, at " +
            plan.worst_where + ", is " + Format(plan.worst_warp) +
            " off its plane); each is used as its triangle fan");
    }
}

void SceneBuilder::SubdivideFace(uint32_t face, double max_edge, PatchMaker* out) const {
    const PendingFace& pf = faces_[face];
    auto p = Polygon(pf);
    std::vector<DVec> poly;
    for (const Vec3& v : p) poly.push_back(ToD(v));
    auto add = [&](const std::vector<DVec>& patch) {
        out->Add(patch, face, pf.material);
    };
    if (max_edge <= 0) {
        add(poly);
    } else if (p.size() == 4) {
        SplitQuad(poly, QuadSplits(p, max_edge), add);
    } else {
        SplitFan(poly, max_edge, add);
    }
}

// Scene-wide values that follow from the patches: bounds, the ray offset, total area and
// power, the emitters.
void SceneBuilder::Finish(const Vec3& lo, const Vec3& hi, double diagonal, Scene* s) {
    s->bounds_min_ = lo;
    s->bounds_max_ = hi;
    s->ray_offset_ = float(1e-5 * diagonal);
    for (size_t i = 0; i < s->patches_.size(); ++i) {
        s->total_area_ += s->patches_[i].area;
        if (!s->emission_[i].IsZero()) {
            s->emitters_.push_back(uint32_t(i));
            s->total_power_ += RgbD(s->power(i));
        }
    }
}

Scene SceneBuilder::Build(const BuildOptions& options) && {
    CheckBuildable(options);

    Scene s;
    s.name_ = name_;
    s.camera_ = camera_;
    s.num_faces_ = faces_.size();
    s.materials_ = materials_;

    Vec3 lo = vertices_[0], hi = vertices_[0];
    for (const Vec3& v : vertices_) lo = Min(lo, v), hi = Max(hi, v);
    const double diagonal = Length(hi - lo);
    // A face whose area is below this is treated as degenerate: it has no well-defined
    // normal and its form factors are zero to working precision.
    const double min_area = 1e-10 * diagonal * diagonal;

    const FacePlan plan = PlanFaces(options, min_area);
    s.dropped_faces_ = plan.dropped;
    s.warnings_ = warnings_;
    AddWarnings(plan, &s);

    PatchMaker patches(materials_, plan.patch_count, &s);
    for (size_t f = 0; f < faces_.size(); ++f) {
        if (plan.keep[f]) SubdivideFace(uint32_t(f), options.max_edge, &patches);
    }

    Finish(lo, hi, diagonal, &s);
    return s;
}

}  // namespace rad
