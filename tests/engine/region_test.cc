// File: tests/engine/region_test.cc
// Regions of interest (engine/region.h): the three forms patches:LIST, faces:LIST and
// material:NAMES select exactly the patches they name, sorted and unique, and every bad
// region is refused with kInvalidArgument and a message that says what is wrong.
#include "engine/region.h"

#include <gtest/gtest.h>

#include <numeric>
#include <string>
#include <vector>

#include "engine/builtin_scenes.h"
#include "engine/error.h"

namespace rad {
namespace {

// builtin:box split into 2 x 2 patches per face: 24 patches, face f holds 4f..4f+3, and
// each face has its own material (floor, ceiling, back, front, left, right).
Scene SplitBox() {
    BuildOptions b;
    b.max_edge = 0.5;
    return MakeBuiltinScene("builtin:box", b);
}

std::vector<uint32_t> Range(uint32_t first, uint32_t last) {
    std::vector<uint32_t> v(last - first + 1);
    std::iota(v.begin(), v.end(), first);
    return v;
}

// Expects ParseRegion to throw kInvalidArgument with exactly `message`.
void ExpectRefused(const Scene& scene, const std::string& text,
                   const std::string& message) {
    try {
        ParseRegion(scene, text);
        ADD_FAILURE() << "region '" << text << "' was accepted";
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << e.what();
        EXPECT_EQ(std::string(e.what()), message);
    }
}

TEST(Region, SceneHasTheLayoutTheTestsAssume) {
    Scene s = SplitBox();
    ASSERT_EQ(s.num_patches(), 24u);
    ASSERT_EQ(s.num_faces(), 6u);
    for (uint32_t i = 0; i < 24; ++i) ASSERT_EQ(s.patch(i).face, i / 4) << i;
}

TEST(Region, PatchesListTakesRangesAndSingleIndices) {
    Scene s = SplitBox();
    Region r = ParseRegion(s, "patches:0-9,12");
    std::vector<uint32_t> want = Range(0, 9);
    want.push_back(12);
    EXPECT_EQ(r.patches, want);
    EXPECT_EQ(r.text, "patches:0-9,12");
    EXPECT_FALSE(r.empty());
}

TEST(Region, PatchesAreSortedAndUnique) {
    Scene s = SplitBox();
    Region r = ParseRegion(s, "patches:20,3-5,4,3,23");
    EXPECT_EQ(r.patches, (std::vector<uint32_t>{3, 4, 5, 20, 23}));
}

TEST(Region, FacesSelectEveryPatchOfThoseFaces) {
    Scene s = SplitBox();
    Region r = ParseRegion(s, "faces:3,4");
    EXPECT_EQ(r.patches, Range(12, 19));
}

TEST(Region, MaterialsJoinedByPlus) {
    Scene s = SplitBox();
    Region r = ParseRegion(s, "material:left+floor");
    std::vector<uint32_t> want = Range(0, 3);
    for (uint32_t i : Range(16, 19)) want.push_back(i);
    EXPECT_EQ(r.patches, want);
}

TEST(Region, AreaIsTheSumOfItsPatches) {
    Scene s = SplitBox();
    Region r = ParseRegion(s, "faces:0");
    double a = 0;
    for (uint32_t i : r.patches) a += s.area(i);
    EXPECT_EQ(r.Area(s), a);
    EXPECT_NEAR(r.Area(s), 1.0, 1e-6);  // the floor of the unit box
}

TEST(Region, RefusesUnknownKindOrMissingList) {
    Scene s = SplitBox();
    const std::string expected =
        "': expected patches:LIST, faces:LIST or material:NAME[+NAME]";
    ExpectRefused(s, "walls:1", "region 'walls:1" + expected);
    ExpectRefused(s, "patches", "region 'patches" + expected);
    ExpectRefused(s, "patches:", "region 'patches:" + expected);
}

TEST(Region, RefusesWhatIsNotAnIndex) {
    Scene s = SplitBox();
    ExpectRefused(s, "patches:1,x", "region 'patches:1,x': 'x' is not an index");
    ExpectRefused(s, "patches:1-", "region 'patches:1-': '' is not an index");
    ExpectRefused(s, "faces:-1", "region 'faces:-1': '' is not an index");
    ExpectRefused(s, "patches:2.5", "region 'patches:2.5': '2.5' is not an index");
}

TEST(Region, RefusesIndicesOutOfRange) {
    Scene s = SplitBox();
    ExpectRefused(s, "patches:0-24",
                  "region 'patches:0-24': patch 0-24 is out of range (the scene has 24 "
                  "patches)");
    ExpectRefused(s, "faces:6",
                  "region 'faces:6': face 6 is out of range (the scene has 6 faces)");
    ExpectRefused(s, "patches:5-3",
                  "region 'patches:5-3': patch 5-3 is out of range (the scene has 24 "
                  "patches)");
}

TEST(Region, RefusesUnknownMaterialListingTheKnownOnes) {
    Scene s = SplitBox();
    ExpectRefused(s, "material:floor+red",
                  "region 'material:floor+red': no material named 'red' (the scene has: "
                  "floor, ceiling, back, front, left, right)");
}

TEST(Region, RefusesARegionWithNoPatch) {
    // A material that no face uses selects nothing.
    SceneBuilder b("test");
    const uint32_t lamp = b.AddMaterial({"lamp", Rgb(0.5f), Rgb(1.0f)}, "test");
    b.AddMaterial({"unused", Rgb(0.5f), Rgb(0.0f)}, "test");
    const Vec3 tri[3] = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0)};
    b.AddFace(tri, lamp, "test");
    Scene s = std::move(b).Build({});
    ExpectRefused(s, "material:unused", "region 'material:unused' holds no patch");
}

}  // namespace
}  // namespace rad
