// File: scene.h
// The scene as the walks see it: patches (planar convex polygons, each split into a
// triangle fan for sampling and ray casting), their reflectance R and emitted radiosity
// E, and what is derived from them once (areas, powers, bounds). A Scene is immutable
// after SceneBuilder builds it, so any number of concurrent solves may share one instance
// read-only.
//
// Sidedness: patches are one-sided. A patch emits and reflects only into the hemisphere
// its normal points to; the normal follows the right-hand rule over the vertex order
// (counter-clockwise seen from the front). A ray that reaches a patch from behind is
// absorbed there: the path ends and the hit is counted as a back-face hit.
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "engine/huge_pages.h"
#include "engine/vec.h"

namespace rad {

struct Material {
    std::string name;
    Rgb reflectance;  // R per channel, in [0, 1)
    Rgb emission;     // E per channel, emitted radiosity in W/m^2, >= 0
};

// One triangle of a patch's fan, with what sampling needs precomputed, in one cache line:
// the walk reads it at every bounce. Which patch it belongs to and its vertex indices are
// kept apart (Scene::triangle_patch, Scene::triangle_vertices).
struct alignas(64) Triangle {
    Vec3 p0, e1, e2;          // point = p0 + u e1 + v e2, u, v >= 0, u + v <= 1
    Vec3 normal;              // unit normal of the front side
    float inv_e1_length = 1;  // 1 / |e1|, which makes the tangent
    float cdf_below = 0;      // the patch's cumulative area fraction before this one
    float inv_width = 1;      // 1 / (cdf - cdf_below), or 0 for an empty slice
    float cdf = 1;            // cumulative area fraction within the patch, ends at 1

    // The unit tangent e1 / |e1|, in the plane; bitangent = normal x tangent. Computed
    // where a direction needs it (a multiplication: a division would compete with the
    // walk's square roots), so that the line has room for the slice's bounds, with
    // which a quasi-random pick rescales its number without a division.
    Vec3 tangent() const { return e1 * inv_e1_length; }
};
static_assert(sizeof(Triangle) == 64);

// Sets the cumulative area fractions (cdf, its slice's lower bound and inverse width) of
// a patch's triangles from their areas (all > 0, summing to `total`); the last cdf is
// exactly 1.
inline void SetAreaFractions(std::span<Triangle> fan, std::span<const double> areas,
                             double total) {
    double acc = 0;
    float below = 0;
    for (size_t k = 0; k < fan.size(); ++k) {
        acc += areas[k];
        Triangle& t = fan[k];
        t.cdf = k + 1 == fan.size() ? 1.0f : float(acc / total);
        t.cdf_below = below;
        t.inv_width = t.cdf > below ? 1 / (t.cdf - below) : 0;
        below = t.cdf;
    }
}

struct Patch {
    uint32_t face = 0;      // index of the source face, 0-based, in input order
    uint32_t material = 0;  // index into Scene::materials()
    uint32_t first_triangle = 0, triangle_count = 0;
    uint32_t first_vertex = 0, vertex_count = 0;  // polygon outline in Scene::vertices()
    float area = 0;                               // m^2 (scene units squared)
    Vec3 normal;  // unit normal of the front side (Newell's method)
    Vec3 centroid;
};

// A pinhole camera for pictures of the solution.
struct Camera {
    Vec3 eye, look_at, up{0, 1, 0};
    float vertical_fov_degrees = 40;
};

class Scene {
  public:
    const std::string& name() const { return name_; }
    size_t num_patches() const { return patches_.size(); }
    size_t num_faces() const { return num_faces_; }
    const std::vector<Patch>& patches() const { return patches_; }
    const Patch& patch(size_t i) const { return patches_[i]; }
    const HugeVector<Triangle>& triangles() const { return triangles_; }
    // Patch of each triangle, and its vertices (indices into vertices(); a patch's
    // triangles share its outline's vertices, so the ray caster's mesh is watertight).
    const HugeVector<uint32_t>& triangle_patches() const { return triangle_patch_; }
    uint32_t triangle_patch(size_t t) const { return triangle_patch_[t]; }
    const std::array<uint32_t, 3>& triangle_vertices(size_t t) const {
        return triangle_vertices_[t];
    }
    const std::vector<Vec3>& vertices() const { return vertices_; }
    const std::vector<Material>& materials() const { return materials_; }

    // Per-patch copies of the material data, laid out for the walk's inner loop.
    const Rgb& reflectance(size_t i) const { return reflectance_[i]; }
    const Rgb& emission(size_t i) const { return emission_[i]; }
    float area(size_t i) const { return patches_[i].area; }
    // Emitted power Phi_i = E_i A_i per channel, in W.
    Rgb power(size_t i) const { return emission_[i] * patches_[i].area; }
    // Indices of the patches with non-zero emission.
    const std::vector<uint32_t>& emitters() const { return emitters_; }
    RgbD total_power() const { return total_power_; }
    double total_area() const { return total_area_; }

    Vec3 bounds_min() const { return bounds_min_; }
    Vec3 bounds_max() const { return bounds_max_; }
    float diagonal() const { return Length(bounds_max_ - bounds_min_); }
    // Distance to move a ray origin off its patch, along the normal, so that the ray
    // cannot hit the surface it leaves (a fixed fraction of the scene's size).
    float ray_offset() const { return ray_offset_; }

    const std::optional<Camera>& camera() const { return camera_; }
    // Input faces dropped for (near-)zero area, and other non-fatal findings.
    size_t dropped_faces() const { return dropped_faces_; }
    const std::vector<std::string>& warnings() const { return warnings_; }

    // Approximate resident bytes of this scene's own arrays (not counting the ray
    // caster).
    size_t MemoryBytes() const;

  private:
    friend class SceneBuilder;
    Scene() = default;

    std::string name_;
    std::vector<Patch> patches_;
    HugeVector<Triangle> triangles_;
    HugeVector<uint32_t> triangle_patch_;
    std::vector<std::array<uint32_t, 3>> triangle_vertices_;
    std::vector<Vec3> vertices_;
    std::vector<Material> materials_;
    std::vector<Rgb> reflectance_, emission_;
    std::vector<uint32_t> emitters_;
    RgbD total_power_;
    double total_area_ = 0;
    Vec3 bounds_min_, bounds_max_;
    float ray_offset_ = 0;
    std::optional<Camera> camera_;
    size_t num_faces_ = 0;
    size_t dropped_faces_ = 0;
    std::vector<std::string> warnings_;
};

struct BuildOptions {
    // Split faces until no patch edge is longer than this (scene units); 0 = no
    // subdivision.
    double max_edge = 0;
    // Refuse to build scenes with more patches than this.
    size_t max_patches = 20'000'000;
    // The pixels a glTF file's images may decode to, all of them together (2^27: 512 MiB
    // as the RGBA8 that tinygltf decodes to, e.g. 32 textures of 2048 x 2048).
    uint64_t max_image_pixels = uint64_t(1) << 27;
    // A face whose vertices stray further than this fraction of its longest edge from
    // its plane draws a warning (the OBJ loader asks for 0.1%: a file's walls warped by
    // a centimetre should say so; the built-in scenes keep 1%).
    double warp_tolerance = 1e-2;
};

// Collects validated materials and faces, then builds a Scene or throws rad::Error.
// Errors name the place they come from (`where`, e.g. "box.obj:12") and what is wrong;
// nothing is built until every face has been checked, so a bad input never yields a
// partial scene.
class SceneBuilder {
  public:
    // `max_faces`: AddFace refuses faces past it (kResourceExhausted). Loaders pass the
    // patch limit, as every face kept makes at least one patch: faces are then refused
    // as they come, before a small file that instances one mesh many times (glTF nodes)
    // has held more of them than any buildable scene has.
    explicit SceneBuilder(std::string name,
                          size_t max_faces = std::numeric_limits<size_t>::max())
        : name_(std::move(name)), max_faces_(max_faces) {}

    // Returns the material's index. Throws if R is outside [0,1) or E is negative or not
    // finite, naming `where`.
    uint32_t AddMaterial(const Material& m, const std::string& where);
    // Adds one input face (a convex planar polygon, vertices counter-clockwise seen from
    // its front). The face index is the number of faces added before it.
    void AddFace(std::span<const Vec3> polygon, uint32_t material,
                 const std::string& where);
    void SetCamera(const Camera& camera) { camera_ = camera; }
    // A loader's note for Scene::warnings() (e.g. what of the input it ignored).
    void AddWarning(std::string warning) { warnings_.push_back(std::move(warning)); }

    Scene Build(const BuildOptions& options) &&;

  private:
    struct PendingFace {
        uint32_t first_vertex, vertex_count, material;
        std::string where;
    };
    // The steps of Build, in order (scene.cc).
    struct FacePlan;
    class PatchMaker;
    void CheckBuildable(const BuildOptions& options) const;
    FacePlan PlanFaces(const BuildOptions& options, double min_area) const;
    static void AddWarnings(const FacePlan& plan, Scene* s);
    void SubdivideFace(uint32_t face, double max_edge, PatchMaker* out) const;
    static void Finish(const Vec3& lo, const Vec3& hi, double diagonal, Scene* s);
    std::span<const Vec3> Polygon(const PendingFace& f) const;

    std::string name_;
    size_t max_faces_;
    std::vector<Material> materials_;
    std::vector<Vec3> vertices_;
    std::vector<PendingFace> faces_;
    std::optional<Camera> camera_;
    std::vector<std::string> warnings_;
};

}  // namespace rad
