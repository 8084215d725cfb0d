// Embree 3 behind the RayCaster interface: RAII handles, errors routed to spdlog,
// geometry committed once and then the scene committed once.
#include <embree3/rtcore.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <limits>
#include <string>
#include <utility>

#include "engine/error.h"
#include "engine/ray_caster.h"
#include "engine/ray_caster_testing.h"

namespace rad {
namespace {

// Embree handles alive now, and the test-only memory cap (ray_caster_testing.h).
std::atomic<int> live_handles{0};
std::atomic<int64_t> memory_cap{-1};

// Sole ownership of one Embree handle, released when the owner goes: a throw anywhere in
// a caster's construction gives back whatever it had taken.
template <typename Handle, void (*Release)(Handle)>
class EmbreeHandle {
  public:
    EmbreeHandle() = default;
    explicit EmbreeHandle(Handle handle) : handle_(handle) {
        if (handle_) live_handles.fetch_add(1, std::memory_order_relaxed);
    }
    ~EmbreeHandle() { Reset(); }
    EmbreeHandle(EmbreeHandle&& other) noexcept
        : handle_(std::exchange(other.handle_, nullptr)) {}
    EmbreeHandle& operator=(EmbreeHandle&& other) noexcept {
        if (this != &other) {
            Reset();
            handle_ = std::exchange(other.handle_, nullptr);
        }
        return *this;
    }

    Handle get() const { return handle_; }
    explicit operator bool() const { return handle_ != nullptr; }

  private:
    void Reset() {
        if (!handle_) return;
        ReleaseInEmbree(std::exchange(handle_, nullptr));
        live_handles.fetch_sub(1, std::memory_order_relaxed);
    }
    // A frame of its own, so that ThreadSanitizer's suppression for the memory Embree frees
    // here can name it (tests/sanitizers/tsan.supp): Embree's own frames never show.
    [[gnu::noinline]] static void ReleaseInEmbree(Handle handle) { Release(handle); }

    Handle handle_ = nullptr;
};

using DeviceHandle = EmbreeHandle<RTCDevice, rtcReleaseDevice>;
using SceneHandle = EmbreeHandle<RTCScene, rtcReleaseScene>;
using GeometryHandle = EmbreeHandle<RTCGeometry, rtcReleaseGeometry>;

void OnEmbreeError(void*, RTCError code, const char* message) {
    spdlog::error("embree error {}: {}", int(code), message ? message : "");
}

// The memory Embree allocates for one caster's device.
struct MemoryUse {
    std::atomic<ssize_t> bytes{0};
    int64_t cap = -1;  // refuse allocations past this many bytes; negative: no cap
};

bool OnEmbreeMemory(void* user, ssize_t bytes, bool) {
    auto* use = static_cast<MemoryUse*>(user);
    const ssize_t now = use->bytes.fetch_add(bytes, std::memory_order_relaxed) + bytes;
    // Refusing an allocation makes Embree fail the call with RTC_ERROR_OUT_OF_MEMORY.
    return use->cap < 0 || bytes <= 0 || now <= use->cap;
}

// The error for a failed Embree call: what failed and Embree's error code.
Error EmbreeError(const char* what, RTCError code) {
    return Error(ErrorCode::kInternal, std::string("embree: ") + what + " (error " +
                                           std::to_string(int(code)) + ")");
}

// Throws if Embree recorded an error on this thread since the last check.
void CheckEmbree(RTCDevice device, const char* what) {
    if (RTCError e = rtcGetDeviceError(device); e != RTC_ERROR_NONE) {
        throw EmbreeError(what, e);
    }
}

class EmbreeRayCaster final : public RayCaster {
  public:
    explicit EmbreeRayCaster(const Scene& scene) {
        memory_.cap = memory_cap.load(std::memory_order_relaxed);
        // Huge pages (transparent, where the kernel allows them) cut TLB misses in the
        // BVH of large scenes.
        device_ = DeviceHandle(rtcNewDevice("verbose=0,hugepages=1"));
        if (!device_) {
            throw EmbreeError("cannot create device", rtcGetDeviceError(nullptr));
        }
        rtcSetDeviceErrorFunction(device_.get(), OnEmbreeError, nullptr);
        rtcSetDeviceMemoryMonitorFunction(device_.get(), OnEmbreeMemory, &memory_);

        scene_ = SceneHandle(rtcNewScene(device_.get()));
        if (!scene_) Fail("cannot create scene");
        // Robust mode makes the triangle test watertight across shared edges, so a closed
        // box does not leak rays through the seams between its faces.
        rtcSetSceneFlags(scene_.get(), RTC_SCENE_FLAG_ROBUST);
        rtcSetSceneBuildQuality(scene_.get(), RTC_BUILD_QUALITY_HIGH);
        AttachTriangles(scene);
        rtcCommitScene(scene_.get());
        CheckEmbree(device_.get(), "scene build failed");
    }
    EmbreeRayCaster(const EmbreeRayCaster&) = delete;
    EmbreeRayCaster& operator=(const EmbreeRayCaster&) = delete;

    Hit Intersect(const Ray& ray) const override {
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        RTCRayHit rh;
        Fill(ray, &rh);
        rtcIntersect1(scene_.get(), &context, &rh);
        return ToHit(rh);
    }

    void IntersectAll(std::span<const Ray> rays, std::span<Hit> hits) const override {
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        for (size_t i = 0; i < rays.size(); ++i) {
            RTCRayHit rh;
            Fill(rays[i], &rh);
            rtcIntersect1(scene_.get(), &context, &rh);
            hits[i] = ToHit(rh);
        }
    }

    size_t MemoryBytes() const override {
        const ssize_t bytes = memory_.bytes.load(std::memory_order_relaxed);
        return size_t(std::max<ssize_t>(0, bytes));
    }

  private:
    // One triangle mesh of the scene's triangles over its shared vertices, committed and
    // attached; the scene keeps its own reference to it.
    void AttachTriangles(const Scene& scene) {
        GeometryHandle geom(rtcNewGeometry(device_.get(), RTC_GEOMETRY_TYPE_TRIANGLE));
        if (!geom) Fail("cannot create geometry");
        const auto& vertices = scene.vertices();
        auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(
            geom.get(), RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float),
            vertices.size()));
        if (!v) Fail("cannot allocate the vertex buffer");
        for (size_t i = 0; i < vertices.size(); ++i) {
            v[3 * i] = vertices[i].x, v[3 * i + 1] = vertices[i].y,
                  v[3 * i + 2] = vertices[i].z;
        }
        const auto& triangles = scene.triangles();
        auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(
            geom.get(), RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned),
            triangles.size()));
        if (!idx) Fail("cannot allocate the index buffer");
        for (size_t i = 0; i < triangles.size(); ++i) {
            for (int k = 0; k < 3; ++k) idx[3 * i + k] = scene.triangle_vertices(i)[k];
        }
        rtcCommitGeometry(geom.get());
        rtcAttachGeometry(scene_.get(), geom.get());
        CheckEmbree(device_.get(), "cannot attach the geometry");
    }

    // Throws for a call that failed on this caster's device.
    [[noreturn]] void Fail(const char* what) const {
        throw EmbreeError(what, rtcGetDeviceError(device_.get()));
    }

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
        return Hit{rh.hit.primID, rh.ray.tfar,
                   Vec3(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z)};
    }

    // Declared first so that it outlives the device, which reports its frees to it.
    MemoryUse memory_;
    // The scene is released before the device it was made on.
    DeviceHandle device_;
    SceneHandle scene_;
};

}  // namespace

namespace detail {

int LiveEmbreeHandles() { return live_handles.load(std::memory_order_relaxed); }

void SetEmbreeMemoryCapForTesting(int64_t bytes) {
    memory_cap.store(bytes, std::memory_order_relaxed);
}

}  // namespace detail

std::unique_ptr<RayCaster> MakeEmbreeRayCaster(const Scene& scene) {
    return std::make_unique<EmbreeRayCaster>(scene);
}

}  // namespace rad
