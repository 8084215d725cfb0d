// File: tests/engine/ray_caster_test.cc
// The ray caster's contract (engine/ray_caster.h) on builtin:box, a unit cube of six
// inward-facing patches: a ray reports the nearest triangle it hits, on either side, with
// t in direction lengths and the triangle's front-side geometric normal, so that a hit
// from behind shows as a normal along the ray; a ray that hits nothing reports a miss.
// And the Embree caster releases every Embree handle it took, also when its build fails.
#include "engine/ray_caster.h"

#include <gtest/gtest.h>

#include <vector>

#include "engine/builtin_scenes.h"
#include "engine/error.h"
#include "engine/ray_caster_testing.h"

namespace rad {
namespace {

// Patch indices of builtin:box (engine/builtin_scenes.h).
constexpr uint32_t kFloor = 0, kCeiling = 1, kBack = 2, kFront = 3;

struct BoxCaster {
    Scene scene = MakeBuiltinScene("builtin:box", {});
    std::unique_ptr<RayCaster> caster = MakeEmbreeRayCaster(scene);
};

TEST(RayCaster, FrontHitReportsTheNearestPatch) {
    BoxCaster box;
    // From inside, straight down, 0.2 above the floor: the floor, not the ceiling.
    const Ray ray{Vec3(0.5f, 0.2f, 0.5f), Vec3(0, -1, 0)};
    Hit hit = box.caster->Intersect(ray);
    ASSERT_FALSE(hit.miss());
    EXPECT_EQ(box.scene.triangle_patch(hit.triangle), kFloor);
    EXPECT_NEAR(hit.t, 0.2f, 1e-6f);
    // Front side: the normal faces the ray's origin.
    EXPECT_LT(Dot(ray.direction, hit.ng), 0);
}

TEST(RayCaster, TIsInDirectionLengths) {
    BoxCaster box;
    Hit hit = box.caster->Intersect({Vec3(0.5f, 0.5f, 0.5f), Vec3(0, 4, 0)});
    ASSERT_FALSE(hit.miss());
    EXPECT_EQ(box.scene.triangle_patch(hit.triangle), kCeiling);
    EXPECT_NEAR(hit.t, 0.125f, 1e-6f);  // 0.5 away along a direction of length 4
}

TEST(RayCaster, NormalIsTheTrianglesFrontNormal) {
    BoxCaster box;
    const std::vector<Ray> rays = {{Vec3(0.5f, 0.5f, 0.5f), Vec3(0, -1, 0)},
                                   {Vec3(0.5f, 0.5f, 0.5f), Vec3(0, 1, 0)},
                                   {Vec3(0.5f, 0.5f, 0.5f), Vec3(0, 0, -1)},
                                   {Vec3(0.5f, 0.5f, 0.5f), Vec3(0, 0, 1)},
                                   {Vec3(0.5f, 0.5f, 0.5f), Vec3(-1, 0, 0)},
                                   {Vec3(0.5f, 0.5f, 0.5f), Vec3(1, 0, 0)},
                                   {Vec3(0.3f, 0.6f, 0.2f), Vec3(0.3f, -1, 0.2f)}};
    for (const Ray& ray : rays) {
        Hit hit = box.caster->Intersect(ray);
        ASSERT_FALSE(hit.miss());
        const Vec3 want = box.scene.triangles()[hit.triangle].normal;
        const Vec3 got = Normalize(hit.ng);
        EXPECT_NEAR(got.x, want.x, 1e-6f);
        EXPECT_NEAR(got.y, want.y, 1e-6f);
        EXPECT_NEAR(got.z, want.z, 1e-6f);
    }
}

TEST(RayCaster, BackFaceHitIsReportedAsSuch) {
    BoxCaster box;
    // From below the box, upwards: the floor's back, 1 away, comes before the ceiling's
    // front.
    const Ray ray{Vec3(0.5f, -1, 0.5f), Vec3(0, 1, 0)};
    Hit hit = box.caster->Intersect(ray);
    ASSERT_FALSE(hit.miss());
    EXPECT_EQ(box.scene.triangle_patch(hit.triangle), kFloor);
    EXPECT_NEAR(hit.t, 1.0f, 1e-6f);
    // Back side: the front normal points along the ray, away from its origin.
    EXPECT_GT(Dot(ray.direction, hit.ng), 0);
    EXPECT_GT(Dot(ray.direction, box.scene.patch(kFloor).normal), 0);
}

TEST(RayCaster, MissReportsNoTriangle) {
    BoxCaster box;
    // Outside the box, pointing away from it.
    Hit away = box.caster->Intersect({Vec3(0.5f, 0.5f, 2), Vec3(0, 0, 1)});
    EXPECT_TRUE(away.miss());
    EXPECT_EQ(away.triangle, Hit::kMiss);
    // Through the open front of builtin:box:open=1.
    Scene open = MakeBuiltinScene("builtin:box:open=1", {});
    auto caster = MakeEmbreeRayCaster(open);
    EXPECT_TRUE(caster->Intersect({Vec3(0.5f, 0.5f, 0.5f), Vec3(0, 0, 1)}).miss());
    // ... while the closed box's front stops the same ray.
    Hit front = box.caster->Intersect({Vec3(0.5f, 0.5f, 0.5f), Vec3(0, 0, 1)});
    ASSERT_FALSE(front.miss());
    EXPECT_EQ(box.scene.triangle_patch(front.triangle), kFront);
}

TEST(RayCaster, IntersectAllAgreesWithIntersect) {
    BoxCaster box;
    const std::vector<Ray> rays = {{Vec3(0.5f, 0.5f, 0.5f), Vec3(0, 0, -1)},
                                   {Vec3(0.5f, -1, 0.5f), Vec3(0, 1, 0)},
                                   {Vec3(0.5f, 0.5f, 2), Vec3(0, 0, 1)},
                                   {Vec3(0.1f, 0.9f, 0.4f), Vec3(0.7f, -0.2f, 0.3f)}};
    std::vector<Hit> hits(rays.size());
    box.caster->IntersectAll(rays, hits);
    for (size_t i = 0; i < rays.size(); ++i) {
        Hit one = box.caster->Intersect(rays[i]);
        EXPECT_EQ(hits[i].triangle, one.triangle) << "ray " << i;
        EXPECT_EQ(hits[i].t, one.t) << "ray " << i;
    }
    EXPECT_EQ(box.scene.triangle_patch(hits[0].triangle), kBack);
    EXPECT_TRUE(hits[2].miss());
}

TEST(RayCaster, ReleasesEveryEmbreeHandle) {
    const int before = detail::LiveEmbreeHandles();
    {
        BoxCaster box;
        EXPECT_GT(detail::LiveEmbreeHandles(), before);  // a device and a scene at least
    }
    EXPECT_EQ(detail::LiveEmbreeHandles(), before);
}

// A build that runs out of memory (Embree's memory monitor refuses an allocation) throws
// kInternal and leaves no Embree handle behind, wherever in the construction it fails.
TEST(RayCaster, FailedBuildReleasesEveryEmbreeHandle) {
    BuildOptions fine;
    fine.max_edge = 0.05;  // 2,400 patches: a BVH worth several allocations
    const Scene scene = MakeBuiltinScene("builtin:box", fine);
    const size_t needed = MakeEmbreeRayCaster(scene)->MemoryBytes();
    ASSERT_GT(needed, 0u);
    const int before = detail::LiveEmbreeHandles();
    // 0 fails at the first allocation (the geometry's buffers); half of what the build
    // needs fails later, while the BVH is built.
    for (int64_t cap : {int64_t(0), int64_t(needed / 2)}) {
        SCOPED_TRACE(::testing::Message() << "memory cap " << cap << " of " << needed);
        detail::SetEmbreeMemoryCapForTesting(cap);
        try {
            MakeEmbreeRayCaster(scene);
            ADD_FAILURE() << "the build did not fail";
        } catch (const Error& e) {
            EXPECT_EQ(e.code(), ErrorCode::kInternal) << e.what();
            EXPECT_NE(std::string(e.what()).find("embree: "), std::string::npos)
                << e.what();
        }
        detail::SetEmbreeMemoryCapForTesting(-1);
        EXPECT_EQ(detail::LiveEmbreeHandles(), before);
    }
    // And the next build, with no cap, works.
    EXPECT_FALSE(MakeEmbreeRayCaster(scene)
                     ->Intersect({Vec3(0.5f, 0.5f, 0.5f), Vec3(0, -1, 0)})
                     .miss());
}

}  // namespace
}  // namespace rad
