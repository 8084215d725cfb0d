// Scene construction: built-ins, subdivision, and the loader's handling of bad input.
// Every bad-input case must give rad::Error with the right code and a message that names
// the place (file:line) and what is wrong.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <map>
#include <string>

#include "engine/builtin_scenes.h"
#include "engine/error.h"
#include "engine/obj_loader.h"
#include "engine/scene_grouping.h"

namespace rad {
namespace {

// Loads an OBJ from text with the given MTL files.
Scene LoadText(const std::string& obj, const std::map<std::string, std::string>& mtl = {},
               double max_edge = 0) {
    BuildOptions b;
    b.max_edge = max_edge;
    return LoadObjFromText(
        "test.obj", obj,
        [&](const std::string& name) -> std::optional<std::string> {
            auto it = mtl.find(name);
            if (it == mtl.end()) return std::nullopt;
            return it->second;
        },
        b);
}

const std::map<std::string, std::string> kMtl = {
    {"m.mtl", "newmtl white\nKd 0.5 0.5 0.5\nnewmtl lamp\nKd 0 0 0\nKe 4 4 4\n"}};
const std::string kQuad =
    "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nv 0 1 0\nv 1 1 0\nv 1 1 1\n"
    "usemtl white\nf 1 4 3 2\nusemtl lamp\nf 5 6 7\n";

// Expects loading to fail with `code` and a message containing every one of `parts`.
void ExpectError(const std::function<void()>& load, ErrorCode code,
                 std::initializer_list<std::string> parts) {
    try {
        load();
        FAIL() << "no error";
    } catch (const Error& e) {
        EXPECT_EQ(int(e.code()), int(code)) << e.what();
        for (const auto& p : parts)
            EXPECT_NE(std::string(e.what()).find(p), std::string::npos)
                << "message '" << e.what() << "' lacks '" << p << "'";
    }
}

TEST(Scene, LoadsPolygonsAsPatchesWithMaterials) {
    Scene s = LoadText(kQuad, kMtl);
    ASSERT_EQ(s.num_patches(), 2u);
    EXPECT_EQ(s.patch(0).triangle_count, 2u);  // the quad is one patch, two triangles
    EXPECT_FLOAT_EQ(s.area(0), 1.0f);
    EXPECT_FLOAT_EQ(s.area(1), 0.5f);
    EXPECT_FLOAT_EQ(s.reflectance(0)[1], 0.5f);
    EXPECT_FLOAT_EQ(s.emission(1)[2], 4.0f);
    EXPECT_EQ(s.emitters(), std::vector<uint32_t>{1});
    // Counter-clockwise seen from above: the floor quad faces +y.
    EXPECT_FLOAT_EQ(s.patch(0).normal.y, 1.0f);
    EXPECT_EQ(s.patch(1).face, 1u);
}

// Each triangle keeps its share of the patch's area as a slice [cdf_below, cdf) of [0,
// 1), with the slice's inverse width, and the unit tangent along e1 that directions use.
TEST(Scene, TrianglesKeepTheirAreaSlicesAndTangent) {
    // A pentagon (a fan of three unequal triangles) and the quad and triangle of kQuad.
    Scene s = LoadText(kQuad +
                           "v 0 2 0\nv 2 2 0\nv 3 2 1\nv 1 2 3\nv -1 2 1\n"
                           "usemtl white\nf 8 12 11 10 9\n",
                       kMtl);
    ASSERT_EQ(s.num_patches(), 3u);
    ASSERT_EQ(s.patch(2).triangle_count, 3u);
    for (size_t i = 0; i < s.num_patches(); ++i) {
        const Patch& p = s.patch(i);
        float below = 0;
        for (uint32_t k = 0; k < p.triangle_count; ++k) {
            const Triangle& t = s.triangles()[p.first_triangle + k];
            const float share = 0.5f * Length(Cross(t.e1, t.e2)) / s.area(i);
            EXPECT_EQ(t.cdf_below, below) << "patch " << i << ", triangle " << k;
            EXPECT_NEAR(t.cdf - t.cdf_below, share, 1e-6);
            EXPECT_NEAR(t.inv_width * (t.cdf - t.cdf_below), 1.0f, 1e-6);
            const Vec3 tangent = t.tangent();
            EXPECT_NEAR(Length(tangent), 1.0f, 1e-6);
            EXPECT_NEAR(Dot(tangent, t.normal), 0.0f, 1e-6);
            EXPECT_NEAR(Dot(tangent, t.e1), Length(t.e1), 1e-6);  // along e1
            below = t.cdf;
        }
        EXPECT_EQ(below, 1.0f) << "patch " << i;  // the last slice ends at exactly 1
    }
}

TEST(Scene, SubdivisionRespectsMaxEdgeAndRemembersFaces) {
    Scene s = LoadText(kQuad, kMtl, 0.3);
    // Quad 1x1 -> 4x4 sub-quads; triangle with legs 1 (hypotenuse 1.414) -> 5^2
    // triangles.
    EXPECT_EQ(s.num_patches(), 16u + 25u);
    double quad_area = 0;
    for (size_t i = 0; i < s.num_patches(); ++i) {
        const Patch& p = s.patch(i);
        for (uint32_t k = 0; k < p.vertex_count; ++k) {
            Vec3 a = s.vertices()[p.first_vertex + k];
            Vec3 b = s.vertices()[p.first_vertex + (k + 1) % p.vertex_count];
            EXPECT_LE(Length(b - a), 0.3f * 1.0001f);
        }
        if (p.face == 0) quad_area += p.area;
    }
    EXPECT_NEAR(quad_area, 1.0, 1e-6);
    EXPECT_EQ(s.patch(s.num_patches() - 1).face, 1u);
}

TEST(Scene, CornellBuiltinFacesInwardAndIsOpenAtTheFront) {
    Scene s = MakeBuiltinScene("builtin:cornell", {});
    EXPECT_EQ(s.num_patches(), 19u);
    EXPECT_EQ(s.emitters().size(), 1u);
    EXPECT_TRUE(s.camera().has_value());
    const Vec3 room_center(0.278f, 0.274f, 0.28f);
    for (size_t i = 0; i < s.num_patches(); ++i) {
        const Patch& p = s.patch(i);
        const std::string& m = s.materials()[p.material].name;
        // Walls, floor, ceiling and light face the room; block faces point away from the
        // block's own axis, which we check by requiring that they do not face the room
        // centre's opposite side of their plane for the tops (which face up).
        if (p.face < 8 || m == "light") {
            EXPECT_GT(Dot(p.normal, room_center - p.centroid), 0) << "patch " << i;
        }
        if (p.face == 8 || p.face == 13) {
            EXPECT_GT(p.normal.y, 0.99f) << "block top " << i;
        }
    }
    // The box is the published one: 0.5592 m deep, open at z = 0.
    EXPECT_NEAR(s.bounds_max().z, 0.5592f, 1e-6f);
    EXPECT_NEAR(s.bounds_min().z, 0.0f, 1e-6f);
}

// builtin:cornell:split=K is the same box as 2 K^2 triangles per face: the same area,
// bounds, materials and light, and no crack where faces meet (every edge of a triangle
// is shared by another triangle or lies on the box's open front, its light's rim or a
// block's foot, as in the unsplit box).
TEST(Scene, CornellSplitIsTheSameBoxAsTriangles) {
    const Scene plain = MakeBuiltinScene("builtin:cornell", {});
    const int k = 16;
    const Scene split =
        MakeBuiltinScene("builtin:cornell:split=" + std::to_string(k), {});
    ASSERT_EQ(split.num_patches(), plain.num_patches() * 2 * k * k);
    EXPECT_EQ(split.num_faces(), split.num_patches());
    EXPECT_TRUE(split.warnings().empty());
    EXPECT_NEAR(split.total_area(), plain.total_area(), 1e-6 * plain.total_area());
    for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR(split.total_power()[c], plain.total_power()[c],
                    1e-5 * plain.total_power()[c]);
        EXPECT_EQ(split.bounds_min()[c], plain.bounds_min()[c]);
        EXPECT_EQ(split.bounds_max()[c], plain.bounds_max()[c]);
    }
    EXPECT_EQ(split.materials().size(), plain.materials().size());
    // Face f of the plain box is faces [f 2k^2, (f+1) 2k^2) of the split one, with its
    // material, area and facing.
    for (size_t f = 0; f < plain.num_patches(); ++f) {
        double area = 0;
        for (size_t t = f * 2 * k * k; t < (f + 1) * 2 * k * k; ++t) {
            const Patch& p = split.patch(t);
            EXPECT_EQ(p.vertex_count, 3u);
            EXPECT_EQ(p.material, plain.patch(f).material) << "face " << f;
            EXPECT_GT(Dot(p.normal, plain.patch(f).normal), 0.999f) << "face " << f;
            area += p.area;
        }
        EXPECT_NEAR(area, plain.area(f), 1e-5 * plain.area(f)) << "face " << f;
    }
    // Edges shared bit for bit: an interior edge of a face is used twice, once each way.
    std::map<std::array<float, 6>, int> edges;
    for (size_t t = 0; t < split.num_patches(); ++t) {
        const Patch& p = split.patch(t);
        for (uint32_t e = 0; e < 3; ++e) {
            const Vec3 a = split.vertices()[p.first_vertex + e];
            const Vec3 b = split.vertices()[p.first_vertex + (e + 1) % 3];
            ++edges[{a.x, a.y, a.z, b.x, b.y, b.z}];
        }
    }
    size_t paired = 0;
    for (const auto& [e, n] : edges) {
        paired += edges.count({e[3], e[4], e[5], e[0], e[1], e[2]}) > 0;
    }
    // Unpaired, as in the unsplit box: the open front (the floor's, the ceiling's and
    // both side walls' front edges) and the blocks' eight feet, k segments each.
    EXPECT_EQ(edges.size() - paired, size_t(k) * (4 + 8));
}

// Grouping the over-tessellated box gives back the unsplit box's grouping: the same
// patches, with the same corners in the same order (the slightly warped red wall too: its
// fan's two triangles are 0.3 degrees apart). That is each face as it was, but for the
// floor, which both cut along the blocks' feet
// (AFloorIsCutAlongTheFeetOfABoxStandingOnIt). The ceiling is four quads around the
// light, a union with a hole: it is cut afresh into four convex pieces (grown from its
// 2,048 triangles, pieces stalled at 457).
TEST(Scene, CornellSplitGroupsBackIntoItsFaces) {
    const Scene plain = MakeBuiltinScene("builtin:cornell", {});
    const Grouping grouped_plain = GroupCoplanarPatches(plain);
    const Scene& expected = grouped_plain.scene;
    const int k = 16;
    const Scene split =
        MakeBuiltinScene("builtin:cornell:split=" + std::to_string(k), {});
    const Grouping g = GroupCoplanarPatches(split);
    // The floor, 1 face, is 7 pieces around the feet and the 2 footprints.
    EXPECT_EQ(expected.num_patches(), plain.num_patches() + 8);
    ASSERT_EQ(g.scene.num_patches(), expected.num_patches());
    double area = 0;
    for (size_t p = 0; p < g.scene.num_patches(); ++p) area += g.scene.area(p);
    EXPECT_NEAR(area, plain.total_area(), 1e-6 * plain.total_area());
    auto corners = [](const Scene& s, uint32_t p) {
        std::vector<std::array<float, 3>> c;
        for (uint32_t k = 0; k < s.patch(p).vertex_count; ++k) {
            const Vec3& x = s.vertices()[s.patch(p).first_vertex + k];
            c.push_back({x.x, x.y, x.z});
        }
        return c;
    };
    for (uint32_t p = 0; p < expected.num_patches(); ++p) {
        EXPECT_EQ(corners(g.scene, p), corners(expected, p)) << "patch " << p;
        EXPECT_EQ(g.scene.patch(p).material, expected.patch(p).material);
    }
    for (uint32_t f = 1; f < plain.num_patches(); ++f) {
        std::map<uint32_t, int> groups;
        for (size_t t = f * 2 * k * k; t < (f + 1) * 2 * k * k; ++t) {
            ++groups[g.patch_group[t]];
        }
        ASSERT_EQ(groups.size(), 1u) << "face " << f;
        const uint32_t group = groups.begin()->first;
        EXPECT_EQ(groups.begin()->second, 2 * k * k) << "face " << f;
        EXPECT_EQ(grouped_plain.patch_group[f], group) << "face " << f;
        EXPECT_NEAR(g.scene.area(group), plain.area(f), 1e-5 * plain.area(f))
            << "face " << f;
        // The corners exactly, not as projected onto a plane (the red wall stays warped
        // as it was, and shares its edges with its neighbours bit for bit), and in the
        // face's order.
        EXPECT_EQ(corners(g.scene, group), corners(plain, f)) << "face " << f;
    }
}

// A tessellated curve is not flattened: 20 strips of a cylinder 0.5 degrees apart are
// each nearly coplanar with their neighbours, but all of them together lie 1/79 of their
// size off their plane (more than kGroupWarp, 1/200), so they are grouped by exact
// planes, each on its own.
TEST(Grouping, ACurveOfNearlyCoplanarStripsIsNotFlattened) {
    // `count` unit-high strips of a cylinder of radius 10 about the y axis, and a light.
    auto strips = [](int count) {
        SceneBuilder b("cylinder");
        const uint32_t wall = b.AddMaterial({"wall", Rgb(0.5f), Rgb(0.0f)}, "test");
        const double step = 0.5 * 3.14159265358979 / 180;
        const double r = 10;
        for (int i = 0; i < count; ++i) {
            const Vec3 a(float(r * std::cos(i * step)), 0, float(r * std::sin(i * step)));
            const Vec3 c(float(r * std::cos((i + 1) * step)), 0,
                         float(r * std::sin((i + 1) * step)));
            const Vec3 up(0, 1, 0);
            b.AddFace(std::vector<Vec3>{a, a + up, c + up, c}, wall, "strip");
        }
        const uint32_t light = b.AddMaterial({"light", Rgb(0.0f), Rgb(1.0f)}, "test");
        b.AddFace(
            std::vector<Vec3>{
                {0, 0.4f, 0.4f}, {0, 0.6f, 0.4f}, {0, 0.6f, 0.6f}, {0, 0.4f, 0.6f}},
            light, "light");
        return std::move(b).Build({});
    };
    const Scene scene = strips(20);
    const Grouping g = GroupCoplanarPatches(scene);
    EXPECT_EQ(g.scene.num_patches(), scene.num_patches());
    EXPECT_EQ(g.merged_faces, 0u);
    // Two strips alone are within the warp allowed: they lie 1/5,300 of their size off
    // their plane, and become one patch.
    EXPECT_EQ(GroupCoplanarPatches(strips(2)).scene.num_patches(), 2u);
}

// A unit floor at y = 0 of n x n squares, two triangles each, but for the squares
// `skip` names.
template <typename Skip>
void AddTriangulatedFloor(SceneBuilder* b, uint32_t material, int n, Skip skip) {
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j < n; ++j) {
            if (skip(i, j)) continue;
            const float x0 = float(i) / n, x1 = float(i + 1) / n;
            const float z0 = float(j) / n, z1 = float(j + 1) / n;
            b->AddFace(std::vector<Vec3>{{x0, 0, z0}, {x0, 0, z1}, {x1, 0, z1}}, material,
                       "t");
            b->AddFace(std::vector<Vec3>{{x0, 0, z0}, {x1, 0, z1}, {x1, 0, z0}}, material,
                       "t");
        }
    }
}

// A square light facing down at y = 1 over the floor's middle, last: a group of its own.
void AddLightAbove(SceneBuilder* b) {
    const uint32_t light = b->AddMaterial({"light", Rgb(0.0f), Rgb(1.0f)}, "test");
    b->AddFace(
        std::vector<Vec3>{
            {0.4f, 1, 0.4f}, {0.6f, 1, 0.4f}, {0.6f, 1, 0.6f}, {0.4f, 1, 0.6f}},
        light, "light");
}

// A floor of n x n squares, each two triangles, with the middle 2 x 2 squares left out:
// one group whose union has a hole. Cut afresh, it is four convex pieces of the floor's
// area less the hole's, and every triangle goes to the piece its centroid lies in.
TEST(Grouping, AFloorWithAHoleIsCutIntoFewConvexPieces) {
    SceneBuilder b("floor with a hole");
    const uint32_t floor = b.AddMaterial({"floor", Rgb(0.5f), Rgb(0.0f)}, "test");
    const int n = 8;
    AddTriangulatedFloor(&b, floor, n, [](int i, int j) {
        return (i == 3 || i == 4) && (j == 3 || j == 4);
    });
    AddLightAbove(&b);  // above the hole
    const Scene scene = std::move(b).Build({});
    const Grouping g = GroupCoplanarPatches(scene);
    const size_t pieces = g.scene.num_patches() - 1;
    // A square ring is no fewer than 4 convex pieces; grown from the triangles it was 5.
    EXPECT_EQ(pieces, 4u);
    double area = 0;
    for (size_t p = 0; p < pieces; ++p) area += g.scene.area(p);
    EXPECT_NEAR(area, 1.0 - 4.0 / (n * n), 1e-6);
    EXPECT_EQ(g.merged_faces, scene.num_patches() - g.scene.num_patches());
    EXPECT_EQ(g.patch_group.back(), pieces);
    // Each triangle's centroid lies in (or on the side of) the piece it was given.
    for (size_t t = 0; t + 1 < scene.num_patches(); ++t) {
        const Patch& piece = g.scene.patch(g.patch_group[t]);
        const Vec3 c = scene.patch(t).centroid;
        for (uint32_t k = 0; k < piece.vertex_count; ++k) {
            const Vec3& a = g.scene.vertices()[piece.first_vertex + k];
            const Vec3& e =
                g.scene.vertices()[piece.first_vertex + (k + 1) % piece.vertex_count];
            // Inside: on the normal's side of every edge, within rounding.
            EXPECT_GE(Dot(Cross(e - a, c - a), piece.normal), -1e-6) << "triangle " << t;
        }
    }
}

// T-junctions (a large square beside two small ones whose shared side it spans) leave
// the boundary's edges unmatched, so the union is not cut afresh: the pieces grown from
// the faces stand, and still cover them.
TEST(Grouping, TJunctionsKeepThePiecesGrownFromTheFaces) {
    SceneBuilder b("t-junction");
    const uint32_t floor = b.AddMaterial({"floor", Rgb(0.5f), Rgb(0.0f)}, "test");
    // An L: the big square [0,2]^2, and [2,3] x [0,1], [2,3] x [1,2] beside it, and
    // [0,1] x [2,3] above it.
    b.AddFace(std::vector<Vec3>{{0, 0, 0}, {0, 0, 2}, {2, 0, 2}, {2, 0, 0}}, floor,
              "big");
    b.AddFace(std::vector<Vec3>{{2, 0, 0}, {2, 0, 1}, {3, 0, 1}, {3, 0, 0}}, floor, "a");
    b.AddFace(std::vector<Vec3>{{2, 0, 1}, {2, 0, 2}, {3, 0, 2}, {3, 0, 1}}, floor, "b");
    b.AddFace(std::vector<Vec3>{{0, 0, 2}, {0, 0, 3}, {1, 0, 3}, {1, 0, 2}}, floor, "c");
    const uint32_t light = b.AddMaterial({"light", Rgb(0.0f), Rgb(1.0f)}, "test");
    b.AddFace(std::vector<Vec3>{{1, 1, 1}, {2, 1, 1}, {2, 1, 2}, {1, 1, 2}}, light,
              "light");
    const Scene scene = std::move(b).Build({});
    const Grouping g = GroupCoplanarPatches(scene);
    double area = 0;
    for (size_t p = 0; p + 1 < g.scene.num_patches(); ++p) area += g.scene.area(p);
    EXPECT_NEAR(area, 7.0, 1e-5);
    // Grown: the big square takes the two beside it (a 3 x 2 rectangle); the one above
    // stays on its own. Then the light.
    EXPECT_EQ(g.scene.num_patches(), 3u);
    EXPECT_EQ(g.patch_group[1], g.patch_group[0]);
    EXPECT_EQ(g.patch_group[2], g.patch_group[0]);
    EXPECT_NE(g.patch_group[3], g.patch_group[0]);
}

// A unit floor of n x n squares (AddTriangulatedFloor) with a box standing on it: its
// four sides, their feet on the floor, and its top, no bottom. `at` is the box's
// corner nearest the origin, `side` its width; a light above.
Scene FloorWithABox(int n, Vec3 at, float side) {
    SceneBuilder b("floor with a box");
    const uint32_t floor = b.AddMaterial({"floor", Rgb(0.5f), Rgb(0.0f)}, "test");
    const uint32_t box = b.AddMaterial({"box", Rgb(0.6f), Rgb(0.0f)}, "test");
    AddTriangulatedFloor(&b, floor, n, [](int, int) { return false; });
    const float h = 0.3f;
    const Vec3 c[4] = {at, at + Vec3(side, 0, 0), at + Vec3(side, 0, side),
                       at + Vec3(0, 0, side)};
    const Vec3 up(0, h, 0);
    // Sides counter-clockwise from outside: the foot first, left to right.
    for (int k = 0; k < 4; ++k) {
        const Vec3 &a = c[k], &e = c[(k + 1) % 4];
        b.AddFace(std::vector<Vec3>{a, e, e + up, a + up}, box, "side");
    }
    b.AddFace(std::vector<Vec3>{c[0] + up, c[1] + up, c[2] + up, c[3] + up}, box, "top");
    AddLightAbove(&b);
    return std::move(b).Build({});
}

// Where a box stands on a floor, the light cannot reach the floor inside its feet and
// reaches it right up to them: the floor is cut along the feet, so that no patch (and no
// element) straddles the jump. The floor becomes convex pieces around the footprint and
// the footprint, a piece of its own, whose corners are the feet's.
TEST(Grouping, AFloorIsCutAlongTheFeetOfABoxStandingOnIt) {
    const float side = 0.25f;
    const Vec3 at(0.3f, 0, 0.35f);
    const Scene scene = FloorWithABox(8, at, side);
    const Grouping g = GroupCoplanarPatches(scene);
    // Floor pieces, then the box's five faces and the light.
    const size_t floor_pieces = g.scene.num_patches() - 6;
    EXPECT_GE(floor_pieces, 5u);  // a square ring is 4 convex pieces, and the footprint
    EXPECT_LE(floor_pieces, 9u);  // within Hertel and Mehlhorn's bound
    double area = 0;
    int footprints = 0;
    for (uint32_t p = 0; p < floor_pieces; ++p) {
        area += g.scene.area(p);
        const Vec3 centre = g.scene.patch(p).centroid;
        const bool under = centre.x > at.x && centre.x < at.x + side && centre.z > at.z &&
                           centre.z < at.z + side;
        if (under) {
            ++footprints;
            EXPECT_NEAR(g.scene.area(p), side * side, 1e-6);
        }
        // No piece straddles the feet: every corner of a piece inside the footprint lies
        // in it, and no piece outside has a corner inside it.
        for (uint32_t k = 0; k < g.scene.patch(p).vertex_count; ++k) {
            const Vec3& x = g.scene.vertices()[g.scene.patch(p).first_vertex + k];
            const bool in = x.x > at.x + 1e-6f && x.x < at.x + side - 1e-6f &&
                            x.z > at.z + 1e-6f && x.z < at.z + side - 1e-6f;
            EXPECT_FALSE(in) << "piece " << p << " has a corner inside the footprint";
        }
        EXPECT_EQ(g.scene.patch(p).material, 0u);
    }
    EXPECT_EQ(footprints, 1);
    EXPECT_NEAR(area, 1.0, 1e-5);
    // The same cut with the floor as one face.
    const Grouping one = GroupCoplanarPatches(FloorWithABox(1, at, side));
    EXPECT_EQ(one.scene.num_patches(), g.scene.num_patches());
}

// Only a closed outline strictly inside a face cuts it: a box whose side stands on the
// floor's border, or a single wall standing on it (an open foot), leaves the floor one
// patch.
TEST(Grouping, OnlyAClosedOutlineInsideTheFloorCutsIt) {
    // The floor's two triangles one patch, the box's five faces and the light.
    const Scene at_border = FloorWithABox(1, Vec3(0, 0, 0.3f), 0.25f);
    EXPECT_EQ(GroupCoplanarPatches(at_border).scene.num_patches(), 7u);
    EXPECT_EQ(GroupCoplanarPatches(FloorWithABox(1, Vec3(0.3f, 0, 0.3f), 0.25f))
                  .scene.num_patches(),
              7u - 1 + 5)
        << "the same box off the border: four pieces around it, and the footprint";
    SceneBuilder b("floor with a wall");
    const uint32_t floor = b.AddMaterial({"floor", Rgb(0.5f), Rgb(0.0f)}, "test");
    b.AddFace(std::vector<Vec3>{{0, 0, 0}, {0, 0, 1}, {1, 0, 1}, {1, 0, 0}}, floor, "f");
    b.AddFace(
        std::vector<Vec3>{
            {0.2f, 0, 0.5f}, {0.8f, 0, 0.5f}, {0.8f, 0.3f, 0.5f}, {0.2f, 0.3f, 0.5f}},
        floor, "wall");
    AddLightAbove(&b);
    const Scene wall = std::move(b).Build({});
    EXPECT_EQ(GroupCoplanarPatches(wall).scene.num_patches(), wall.num_patches());
}

TEST(Scene, BuiltinBoxParameters) {
    Scene closed = MakeBuiltinScene("builtin:box:w=2,h=1,d=3", {});
    EXPECT_EQ(closed.num_patches(), 6u);
    EXPECT_FLOAT_EQ(closed.area(0), 6.0f);  // floor w x d
    EXPECT_FLOAT_EQ(closed.area(2), 2.0f);  // back w x h
    EXPECT_FLOAT_EQ(closed.area(4), 3.0f);  // left d x h
    Scene open = MakeBuiltinScene("builtin:box:open=1", {});
    EXPECT_EQ(open.num_patches(), 5u);
    Scene furnace = MakeBuiltinScene("builtin:furnace", {});
    for (size_t i = 0; i < 6; ++i) {
        EXPECT_FLOAT_EQ(furnace.reflectance(i)[0], 0.5f);
        EXPECT_FLOAT_EQ(furnace.emission(i)[2], 1.0f);
    }
}

TEST(Scene, BuiltinErrors) {
    ExpectError([] { MakeBuiltinScene("builtin:teapot", {}); }, ErrorCode::kNotFound,
                {"unknown built-in scene 'builtin:teapot'"});
    ExpectError([] { MakeBuiltinScene("builtin:box:w=x", {}); },
                ErrorCode::kInvalidArgument, {"parameter w is not a number"});
    ExpectError([] { MakeBuiltinScene("builtin:cornell:split=2.5", {}); },
                ErrorCode::kInvalidArgument,
                {"split must be a whole number in [1, 256]"});
    ExpectError([] { MakeBuiltinScene("builtin:box:depth=2", {}); },
                ErrorCode::kInvalidArgument, {"bad parameter 'depth=2'"});
    ExpectError([] { MakeBuiltinScene("builtin:box:w=0", {}); },
                ErrorCode::kInvalidArgument, {"must be > 0"});
}

TEST(Scene, SubdivisionPastThePatchLimitIsRefused) {
    BuildOptions b;
    b.max_edge = 1e-4;
    b.max_patches = 1'000'000;
    ExpectError([&] { MakeBuiltinScene("builtin:furnace", b); },
                ErrorCode::kResourceExhausted, {"more than 1000000 patches"});
}

TEST(Loader, MalformedNumber) {
    ExpectError([] { LoadText("v 0 0 zero\n", kMtl); }, ErrorCode::kInvalidArgument,
                {"test.obj:1", "vertex value 'zero' is not a finite number"});
}

TEST(Loader, NanCoordinate) {
    ExpectError([] { LoadText("mtllib m.mtl\nv 0 0 0\nv nan 0 0\n", kMtl); },
                ErrorCode::kInvalidArgument,
                {"test.obj:3", "'nan' is not a finite number"});
}

TEST(Loader, InfiniteCoordinate) {
    ExpectError([] { LoadText("v 1e999 0 0\n", kMtl); }, ErrorCode::kInvalidArgument,
                {"test.obj:1", "not a finite number"});
}

TEST(Loader, NegativeReflectance) {
    std::map<std::string, std::string> m = {
        {"m.mtl", "newmtl lamp\nKd 0.5 -0.1 0.5\nKe 1 1 1\n"}};
    ExpectError(
        [&] {
            LoadText("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl lamp\nf 1 2 3\n",
                     m);
        },
        ErrorCode::kInvalidArgument,
        {"m.mtl:1", "material 'lamp'", "reflectance (Kd) -0.1 in channel G", "[0, 1)"});
}

TEST(Loader, ReflectanceOfOneHasNoSolution) {
    std::map<std::string, std::string> m = {
        {"m.mtl", "newmtl lamp\nKd 1 1 1\nKe 1 1 1\n"}};
    ExpectError(
        [&] {
            LoadText("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl lamp\nf 1 2 3\n",
                     m);
        },
        ErrorCode::kInvalidArgument,
        {"reflectance (Kd) 1 in channel R", "no radiosity solution"});
}

TEST(Loader, NegativeOrInfiniteEmission) {
    std::map<std::string, std::string> neg = {
        {"m.mtl", "newmtl lamp\nKd 0.1 0.1 0.1\nKe 1 -2 1\n"}};
    const std::string tri =
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl lamp\nf 1 2 3\n";
    ExpectError([&] { LoadText(tri, neg); }, ErrorCode::kInvalidArgument,
                {"emission (Ke) -2 in channel G", "finite and >= 0"});
    std::map<std::string, std::string> inf = {
        {"m.mtl", "newmtl lamp\nKd 0.1 0.1 0.1\nKe inf 1 1\n"}};
    ExpectError([&] { LoadText(tri, inf); }, ErrorCode::kInvalidArgument,
                {"m.mtl:3", "Ke (emission) value 'inf' is not a finite number"});
}

TEST(Loader, ZeroAreaFacesAreDroppedWithAWarning) {
    // Face 1 is degenerate (collinear vertices); face 0 and face 2 survive with their
    // original face indices.
    std::string obj =
        kQuad + "v 2 0 0\nv 3 0 0\nv 4 0 0\nusemtl white\nf 8 9 10\nf 1 2 3\n";
    Scene s = LoadText(obj, kMtl);
    EXPECT_EQ(s.num_faces(), 4u);
    EXPECT_EQ(s.dropped_faces(), 1u);
    ASSERT_EQ(s.num_patches(), 3u);
    EXPECT_EQ(s.patch(2).face, 3u);
    ASSERT_EQ(s.warnings().size(), 1u);
    EXPECT_NE(s.warnings()[0].find("1 face(s) with (near-)zero area dropped"),
              std::string::npos);
}

TEST(Loader, NoEmitter) {
    std::map<std::string, std::string> m = {{"m.mtl", "newmtl white\nKd 0.5 0.5 0.5\n"}};
    ExpectError(
        [&] {
            LoadText("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl white\nf 1 2 3\n",
                     m);
        },
        ErrorCode::kInvalidArgument, {"test.obj", "no emitter"});
}

TEST(Loader, VertexIndexOutOfRange) {
    ExpectError(
        [] { LoadText("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nusemtl white\nf 1 2 3\n", kMtl); },
        ErrorCode::kInvalidArgument,
        {"test.obj:5", "refers to vertex 3 but only 2 vertices are defined"});
}

TEST(Loader, FaceWithTwoVertices) {
    ExpectError([] { LoadText("v 0 0 0\nv 1 0 0\nf 1 2\n", kMtl); },
                ErrorCode::kInvalidArgument, {"test.obj:3", "face has 2 vertices"});
}

TEST(Loader, MissingMaterialLibrary) {
    ExpectError([] { LoadText("mtllib nowhere.mtl\nv 0 0 0\n", kMtl); },
                ErrorCode::kNotFound, {"material library 'nowhere.mtl'"});
}

// Names that differ may be one file (the service also matches a name's last component),
// so an OBJ may name only so many libraries; a name given again is read once.
TEST(Loader, AtMost64MaterialLibrariesEachReadOnce) {
    auto load = [](int names, int repeats, int* reads) {
        std::string obj;
        for (int r = 0; r < repeats; ++r) {
            for (int i = 0; i < names; ++i) obj += "mtllib d" + std::to_string(i) + "/m.mtl\n";
        }
        obj += kQuad.substr(kQuad.find('\n') + 1);  // the quad without its own mtllib
        LoadObjFromText(
            "test.obj", obj,
            [&](const std::string&) -> std::optional<std::string> {
                ++*reads;
                return kMtl.at("m.mtl");
            },
            {});
    };
    int reads = 0;
    load(64, 20, &reads);
    EXPECT_EQ(reads, 64);
    reads = 0;
    ExpectError([&] { load(65, 1, &reads); }, ErrorCode::kInvalidArgument,
                {"test.obj: more than 64 material libraries (mtllib names)"});
    EXPECT_EQ(reads, 64);  // the 65th was not read
}

// Faces count towards the patch limit as they are read, before the scene is built.
TEST(Loader, FacesPastThePatchLimitAreRefusedAsTheyCome) {
    BuildOptions b;
    b.max_patches = 1;
    ExpectError(
        [&] {
            LoadObjFromText(
                "test.obj", kQuad, [](const std::string&) { return kMtl.at("m.mtl"); }, b);
        },
        ErrorCode::kResourceExhausted,
        {"test.obj:", "more than 1 faces, and every face makes at least one patch"});
}

TEST(Loader, FaceWithoutMaterial) {
    ExpectError(
        [] { LoadText("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 3\n", kMtl); },
        ErrorCode::kInvalidArgument, {"test.obj:6", "face has no material"});
}

TEST(Loader, NonConvexFace) {
    const std::string obj =
        "mtllib m.mtl\nv 0 0 0\nv 2 0 0\nv 2 2 0\nv 1 0.5 0\nv 0 2 0\nusemtl lamp\n"
        "f 1 2 3 4 5\n";
    ExpectError([&] { LoadText(obj, kMtl); }, ErrorCode::kInvalidArgument,
                {"test.obj:8", "face is not convex"});
}

TEST(Loader, MissingFile) {
    ExpectError([] { LoadObjFile("/nonexistent/scene.obj", {}); }, ErrorCode::kNotFound,
                {"/nonexistent/scene.obj: cannot open scene file"});
}

TEST(Loader, ThirdPartyCornellBox) {
    // The Williams College OBJ, kept as published (tests/data/README.md): its blocks have
    // Kd 0 (they are specular only), so they are black here, and its quads are slightly
    // warped, which draws a warning rather than an error.
    Scene s =
        LoadObjFile(std::string(RADIOSITY_TEST_DATA) + "/CornellBox-Original.obj", {});
    EXPECT_EQ(s.num_faces(), 18u);
    EXPECT_EQ(s.num_patches(), 18u);
    EXPECT_EQ(s.emitters().size(), 1u);
    EXPECT_FLOAT_EQ(s.emission(s.emitters()[0])[0], 17.0f);
    // The left wall's quad is 1 cm off its plane over 2 m (issue 12, defect 7: the
    // warning was promised but not drawn at a 1% tolerance).
    ASSERT_EQ(s.warnings().size(), 1u);
    EXPECT_NE(s.warnings()[0].find("1 face(s) are not planar within 0.1% of their size"),
              std::string::npos)
        << s.warnings()[0];
    EXPECT_NE(s.warnings()[0].find("CornellBox-Original.obj:"), std::string::npos)
        << s.warnings()[0];
}

}  // namespace
}  // namespace rad
