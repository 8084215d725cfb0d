// File: ray_caster.h
// The one interface through which the engine casts rays. The walks need only the nearest
// hit along a ray (which triangle, how far); everything Embree-specific stays in
// embree_ray_caster.cc.
#pragma once

#include <cstdint>
#include <limits>
#include <memory>
#include <span>

#include "engine/scene.h"

namespace rad {

struct Ray {
    Vec3 origin;
    Vec3 direction;  // need not be normalised
};

struct Hit {
    static constexpr uint32_t kMiss = std::numeric_limits<uint32_t>::max();
    uint32_t triangle = kMiss;  // index into Scene::triangles(), or kMiss
    float t = 0;                // distance along the direction, in direction lengths
    Vec3 ng;                    // geometric normal of the hit triangle, unnormalised, on
                                // its front side (right-hand rule over its vertices)
    bool miss() const { return triangle == kMiss; }
};

class RayCaster {
  public:
    virtual ~RayCaster() = default;
    // Nearest intersection with any triangle, either side, for t in [0, inf).
    virtual Hit Intersect(const Ray& ray) const = 0;
    // The same for many rays; the benchmark's measure of raw ray casting speed.
    virtual void IntersectAll(std::span<const Ray> rays, std::span<Hit> hits) const = 0;
    // Bytes held by the acceleration structure and its copies of the geometry.
    virtual size_t MemoryBytes() const = 0;
};

// Builds the Embree 3 scene for `scene` once (robust, watertight triangle intersection).
// The caster keeps no reference to `scene` after construction.
std::unique_ptr<RayCaster> MakeEmbreeRayCaster(const Scene& scene);

}  // namespace rad
