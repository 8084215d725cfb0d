// The displayed-function error (engine/displayed_error.h): the sample points cover every
// patch with its area, points are found on another mesh of the same surfaces, and both
// measures give what they must for known differences (none, a constant offset, a
// variation inside the reference's patches that only the pointwise measure sees).
#include "engine/displayed_error.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <set>
#include <string>

#include "engine/builtin_scenes.h"
#include "engine/elements.h"
#include "engine/error.h"
#include "engine/progressive_solve.h"
#include "engine/scene_grouping.h"
#include "test_util.h"

namespace rad::testing {
namespace {

// Expects `f` to throw rad::Error with `code` and a message containing `part`.
void ExpectRadError(const std::function<void()>& f, ErrorCode code,
                    const std::string& part) {
    try {
        f();
        ADD_FAILURE() << "no error; expected one containing: " << part;
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), code) << e.what();
        EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
    }
}

// Some reference values: B of each patch from its position, so that neighbours differ.
std::vector<RgbD> SomeReference(const Scene& scene) {
    std::vector<RgbD> b(scene.num_patches());
    for (size_t p = 0; p < b.size(); ++p) {
        const Vec3 c = scene.patch(p).centroid;
        b[p] = RgbD(1 + c.x, 0.5 + c.y * c.y, 0.2 + c.z) + RgbD(scene.emission(p));
    }
    return b;
}

TEST(DisplayedError, SamplesCoverEveryPatchWithItsArea) {
    const Loaded l = LoadForTest("builtin:cornell", 0.1);
    for (uint32_t n : {1u, 3u}) {
        const SurfaceSamples s = SampleSurfaces(*l.scene, n);
        EXPECT_EQ(s.size(), l.scene->triangles().size() * n * n);
        std::vector<double> area(l.scene->num_patches(), 0);
        for (size_t k = 0; k < s.size(); ++k) {
            area[s.patch[k]] += s.weight[k];
            // On its patch's plane (within 0.1 mm: the red wall is warped by 3 mm, and so
            // a little are the cells it is subdivided into).
            const Patch& p = l.scene->patch(s.patch[k]);
            EXPECT_NEAR(Dot(s.points[k] - p.centroid, p.normal), 0, 1e-4);
        }
        for (size_t p = 0; p < area.size(); ++p) {
            EXPECT_NEAR(area[p], l.scene->area(p), 1e-9 * l.scene->area(p))
                << "patch " << p;
        }
    }
    ExpectRadError([&] { SampleSurfaces(*l.scene, 0); }, ErrorCode::kInvalidArgument,
                   "at least 1 point");
}

// The reference shown as itself (R at the points) has no error by either measure; shown
// flat on its own mesh (B_j), none by the projected measure and its own variation by the
// pointwise one.
TEST(DisplayedError, ZeroForTheReferenceItself) {
    const Loaded l = LoadForTest("builtin:cornell", 0.1);
    const SurfaceSamples s = SampleSurfaces(*l.scene, 2);
    const std::vector<uint32_t> located = LocateSamples(s, *l.scene, *l.scene, *l.caster);
    EXPECT_EQ(located, s.patch);
    const SampledReference ref = SampleReference(*l.scene, s, SomeReference(*l.scene));
    const DisplayedError itself = MeasureDisplayedError(*l.scene, s, ref.point, ref);
    EXPECT_LT(itself.projected, 1e-6);  // a patch's mean of R is B_j, but for rounding
    EXPECT_EQ(itself.pointwise, 0);
    std::vector<PatchResult> results(ref.patch.size());
    for (size_t p = 0; p < ref.patch.size(); ++p) results[p].radiosity = ref.patch[p];
    const DisplayedError flat =
        MeasureDisplayedError(*l.scene, s, FlatAtSamples(results, located), ref);
    EXPECT_LT(flat.projected, 1e-12);
    EXPECT_GT(flat.pointwise, 0.005);
}

// D = R + c everywhere: both measures are sqrt(sum A 3 c^2 / sum A |B|^2) over the
// non-emitting patches.
TEST(DisplayedError, ConstantOffset) {
    const Loaded l = LoadForTest("builtin:cornell", 0.1);
    const SurfaceSamples s = SampleSurfaces(*l.scene, 2);
    const SampledReference ref = SampleReference(*l.scene, s, SomeReference(*l.scene));
    const double c = 0.05;
    std::vector<RgbD> shown(s.size());
    for (size_t k = 0; k < s.size(); ++k) shown[k] = ref.point[k] + RgbD(c);
    double num = 0, den = 0;
    for (uint32_t p : NonEmittingPatches(*l.scene)) {
        num += l.scene->area(p) * 3 * c * c;
        den += l.scene->area(p) * (ref.patch[p] * ref.patch[p]).Sum();
    }
    const DisplayedError e = MeasureDisplayedError(*l.scene, s, shown, ref);
    EXPECT_NEAR(e.projected, std::sqrt(num / den), 1e-6);
    EXPECT_NEAR(e.pointwise, std::sqrt(num / den), 1e-9);
}

// The linear reconstruction is exact for B linear on a face: B of each patch from its
// area centroid by a linear function, then shown exactly, gives no pointwise error (but
// for patches at the face's edges, whose one-sided fits are exact too).
TEST(DisplayedError, ReconstructionIsExactForLinearB) {
    const Loaded l = LoadForTest("builtin:cornell", 0.05);
    const Scene& scene = *l.scene;
    const SurfaceSamples s = SampleSurfaces(scene, 3);
    auto linear = [](const Vec3& x) {
        return RgbD(1 + 2.0 * x.x, 0.5 + x.y - x.z, 0.3 + 0.5 * x.z);
    };
    // B_j: the mean of the linear function over patch j, from the points.
    std::vector<RgbD> b(scene.num_patches());
    std::vector<double> area(scene.num_patches(), 0);
    std::vector<RgbD> shown(s.size());
    for (size_t k = 0; k < s.size(); ++k) {
        shown[k] = linear(s.points[k]);
        b[s.patch[k]] += shown[k] * s.weight[k];
        area[s.patch[k]] += s.weight[k];
    }
    for (size_t p = 0; p < b.size(); ++p) b[p] = b[p] / area[p];
    const SampledReference ref = SampleReference(scene, s, b);
    const DisplayedError e = MeasureDisplayedError(scene, s, shown, ref);
    EXPECT_LT(e.projected, 1e-6);
    EXPECT_LT(e.pointwise, 1e-5);
}

// D = B_j + a linear function of zero mean on each triangle: the projection onto the
// reference mesh does not see it (the midpoint rule integrates it exactly), the pointwise
// measure does.
TEST(DisplayedError, VariationInsideAReferencePatchIsSeenOnlyPointwise) {
    const Loaded l = LoadForTest("builtin:cornell", 0.1);
    const Scene& scene = *l.scene;
    const uint32_t n = 4;
    const SurfaceSamples s = SampleSurfaces(scene, n);
    const SampledReference ref = SampleReference(scene, s, SomeReference(scene));
    std::vector<RgbD> shown(s.size());
    const size_t per_triangle = n * n;
    for (size_t k = 0; k < s.size(); ++k) {
        // The samples come triangle by triangle: the centroid of k's triangle is the mean
        // of its points.
        const size_t first = k / per_triangle * per_triangle;
        Vec3 centroid;
        for (size_t q = first; q < first + per_triangle; ++q) centroid += s.points[q];
        centroid = centroid / float(per_triangle);
        shown[k] = ref.patch[s.patch[k]] + RgbD(10.0 * (s.points[k].x - centroid.x));
    }
    const DisplayedError e = MeasureDisplayedError(scene, s, shown, ref);
    EXPECT_LT(e.projected, 1e-6);
    EXPECT_GT(e.pointwise, 0.02);
}

TEST(DisplayedError, PointsAreFoundOnAnotherMeshOfTheSameSurfaces) {
    const Loaded fine = LoadForTest("builtin:cornell", 0.05);
    const Grouping g =
        GroupCoplanarPatches(MakeBuiltinScene("builtin:cornell:split=4", {}));
    const auto caster = MakeEmbreeRayCaster(g.scene);
    const SurfaceSamples s = SampleSurfaces(*fine.scene, 2);
    const std::vector<uint32_t> located = LocateSamples(s, *fine.scene, g.scene, *caster);
    std::set<uint32_t> seen;
    for (size_t k = 0; k < s.size(); ++k) {
        const Patch& a = fine.scene->patch(s.patch[k]);
        const Patch& b = g.scene.patch(located[k]);
        ASSERT_EQ(a.material, b.material) << "point " << k;
        ASSERT_GT(Dot(a.normal, b.normal), 0.99f) << "point " << k;
        seen.insert(located[k]);
    }
    EXPECT_EQ(seen.size(), g.scene.num_patches());

    const Loaded box = LoadForTest("builtin:box");
    ExpectRadError([&] { LocateSamples(s, *fine.scene, *box.scene, *box.caster); },
                   ErrorCode::kInvalidArgument, "do not model the same surfaces");
}

// The smooth picture of elements whose every value is the same shows that value at every
// point, whatever the mesh the points come from.
TEST(DisplayedError, SmoothPictureOfAConstantIsThatConstant) {
    const Loaded fine = LoadForTest("builtin:cornell", 0.05);
    const Loaded coarse = LoadForTest("builtin:cornell");
    AdaptiveOptions a;
    a.enabled = true;
    a.initial_edge = 0.1;
    ElementMesh mesh(*coarse.scene, a);
    std::vector<PatchResult> results(mesh.size());
    for (PatchResult& r : results) r.radiosity = RgbD(0.25, 0.5, 0.75);
    const SurfaceSamples s = SampleSurfaces(*fine.scene, 2);
    const std::vector<RgbD> shown =
        SmoothAtSamples(mesh, mesh.Smooth(results), s,
                        LocateSamples(s, *fine.scene, *coarse.scene, *coarse.caster));
    for (size_t k = 0; k < s.size(); ++k) {
        for (int c = 0; c < 3; ++c) ASSERT_NEAR(shown[k][c], 0.25 * (c + 1), 1e-12);
    }
}

TEST(DisplayedError, SizesThatDoNotFitAreRefused) {
    const Loaded l = LoadForTest("builtin:cornell");
    const SurfaceSamples s = SampleSurfaces(*l.scene, 1);
    const SampledReference ref = SampleReference(*l.scene, s, SomeReference(*l.scene));
    std::vector<RgbD> shown(s.size() - 1);
    ExpectRadError([&] { MeasureDisplayedError(*l.scene, s, shown, ref); },
                   ErrorCode::kInvalidArgument, "displayed values for");
    ExpectRadError([&] { SampleReference(*l.scene, s, std::vector<RgbD>(3)); },
                   ErrorCode::kInvalidArgument, "3 reference values for 19 patches");
}

}  // namespace
}  // namespace rad::testing
