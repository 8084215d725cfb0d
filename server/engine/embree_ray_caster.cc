// Embree 3 behind the RayCaster interface: RAII handles, errors routed to spdlog, geometry
// committed once and then the scene committed once.
#include <embree3/rtcore.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <limits>

#include "engine/error.h"
#include "engine/ray_caster.h"

namespace rad {
namespace {

void OnEmbreeError(void*, RTCError code, const char* message) {
    spdlog::error("embree error {}: {}", int(code), message ? message : "");
}

// Tracks the memory Embree allocates for this caster's scene.
bool OnEmbreeMemory(void* user, ssize_t bytes, bool) {
    static_cast<std::atomic<ssize_t>*>(user)->fetch_add(bytes, std::memory_order_relaxed);
    return true;
}

class EmbreeRayCaster final : public RayCaster {
public:
    explicit EmbreeRayCaster(const Scene& scene) {
        // Huge pages (transparent, where the kernel allows them) cut TLB misses in the
        // BVH of large scenes.
        device_ = rtcNewDevice("verbose=0,hugepages=1");
        if (!device_) {
            throw Error(ErrorCode::kInternal,
                        "embree: cannot create device (error " +
                            std::to_string(int(rtcGetDeviceError(nullptr))) + ")");
        }
        rtcSetDeviceErrorFunction(device_, OnEmbreeError, nullptr);
        rtcSetDeviceMemoryMonitorFunction(device_, OnEmbreeMemory, &memory_);

        scene_ = rtcNewScene(device_);
        // Robust mode makes the triangle test watertight across shared edges, so a closed
        // box does not leak rays through the seams between its faces.
        rtcSetSceneFlags(scene_, RTC_SCENE_FLAG_ROBUST);
        rtcSetSceneBuildQuality(scene_, RTC_BUILD_QUALITY_HIGH);

        RTCGeometry geom = rtcNewGeometry(device_, RTC_GEOMETRY_TYPE_TRIANGLE);
        const auto& vertices = scene.vertices();
        auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(
            geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float),
            vertices.size()));
        for (size_t i = 0; i < vertices.size(); ++i) {
            v[3 * i] = vertices[i].x, v[3 * i + 1] = vertices[i].y, v[3 * i + 2] = vertices[i].z;
        }
        const auto& triangles = scene.triangles();
        auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(
            geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned),
            triangles.size()));
        for (size_t i = 0; i < triangles.size(); ++i) {
            for (int k = 0; k < 3; ++k) idx[3 * i + k] = scene.triangle_vertices(i)[k];
        }
        rtcCommitGeometry(geom);
        rtcAttachGeometry(scene_, geom);
        rtcReleaseGeometry(geom);
        rtcCommitScene(scene_);
        if (RTCError e = rtcGetDeviceError(device_); e != RTC_ERROR_NONE) {
            throw Error(ErrorCode::kInternal,
                        "embree: scene build failed (error " + std::to_string(int(e)) + ")");
        }
    }
    ~EmbreeRayCaster() override {
        if (scene_) rtcReleaseScene(scene_);
        if (device_) rtcReleaseDevice(device_);
    }
    EmbreeRayCaster(const EmbreeRayCaster&) = delete;
    EmbreeRayCaster& operator=(const EmbreeRayCaster&) = delete;

    Hit Intersect(const Ray& ray) const override {
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        RTCRayHit rh;
        Fill(ray, &rh);
        rtcIntersect1(scene_, &context, &rh);
        return ToHit(rh);
    }

    void IntersectAll(std::span<const Ray> rays, std::span<Hit> hits) const override {
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        for (size_t i = 0; i < rays.size(); ++i) {
            RTCRayHit rh;
            Fill(rays[i], &rh);
            rtcIntersect1(scene_, &context, &rh);
            hits[i] = ToHit(rh);
        }
    }

    size_t MemoryBytes() const override {
        return size_t(std::max<ssize_t>(0, memory_.load(std::memory_order_relaxed)));
    }

private:
    static void Fill(const Ray& ray, RTCRayHit* rh) {
        rh->ray.org_x = ray.origin.x;
        rh->ray.org_y = ray.origin.y;
        rh->ray.org_z = ray.origin.z;
        rh->ray.dir_x = ray.direction.x;
        rh->ray.dir_y = ray.direction.y;
        rh->ray.dir_z = ray.direction.z;
        rh->ray.tnear = 0;
        rh->ray.tfar = std::numeric_limits<float>::infinity();
        rh->ray.mask = ~0u;
        rh->ray.time = 0;
        rh->ray.id = 0;
        rh->ray.flags = 0;
        rh->hit.geomID = RTC_INVALID_GEOMETRY_ID;
        rh->hit.primID = RTC_INVALID_GEOMETRY_ID;
        rh->hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
    }
    static Hit ToHit(const RTCRayHit& rh) {
        if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return Hit{};
        // Embree's Ng for vertices v0, v1, v2 is along (v1 - v0) x (v2 - v0), the same
        // right-hand rule as Triangle::normal (checked by the ray caster test).
        return Hit{rh.hit.primID, rh.ray.tfar, Vec3(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z)};
    }

    RTCDevice device_ = nullptr;
    RTCScene scene_ = nullptr;
    std::atomic<ssize_t> memory_{0};
};

}  // namespace

std::unique_ptr<RayCaster> MakeEmbreeRayCaster(const Scene& scene) {
    return std::make_unique<EmbreeRayCaster>(scene);
}

}  // namespace rad
