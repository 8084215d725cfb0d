// glTF input (gltf_loader.h): files no one here wrote (the Cornell box as obj2gltf
// converts it, tests/data/README.md) give the solution the OBJ gives, and small files
// made here check transforms, indices, textures, emission, .glb and the errors.
#include "engine/gltf_loader.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "engine/error.h"
#include "engine/obj_loader.h"
#include "engine/output.h"
#include "test_util.h"

namespace rad::testing {
namespace {

const std::string kData = RADIOSITY_TEST_DATA;

std::string Base64(const std::string& bytes) {
    static const char* k =
        "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    std::string out;
    size_t i = 0;
    for (; i + 2 < bytes.size(); i += 3) {
        const uint32_t v = uint32_t(uint8_t(bytes[i])) << 16 |
                           uint32_t(uint8_t(bytes[i + 1])) << 8 | uint8_t(bytes[i + 2]);
        for (int s = 18; s >= 0; s -= 6) out += k[(v >> s) & 63];
    }
    if (i + 1 == bytes.size()) {
        const uint32_t v = uint32_t(uint8_t(bytes[i])) << 16;
        out += k[(v >> 18) & 63], out += k[(v >> 12) & 63], out += "==";
    } else if (i + 2 == bytes.size()) {
        const uint32_t v = uint32_t(uint8_t(bytes[i])) << 16 | uint32_t(uint8_t(bytes[i + 1])) << 8;
        out += k[(v >> 18) & 63], out += k[(v >> 12) & 63], out += k[(v >> 6) & 63], out += '=';
    }
    return out;
}

template <typename T>
void Put(std::string* out, T v) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    out->append(b, sizeof(T));
}

// A small glTF made in code: one buffer of float positions (and optional uvs and
// indices), accessors over it, and the JSON around them.
struct MiniGltf {
    std::vector<float> positions;  // x y z per vertex
    std::vector<float> uvs;        // u v per vertex, or empty
    std::vector<uint32_t> indices;  // or empty: not indexed
    std::string material = R"({"name":"grey","pbrMetallicRoughness":{"baseColorFactor":[0.5,0.5,0.5,1]},"emissiveFactor":[1,1,1]})";
    std::string nodes = R"([{"name":"only","mesh":0}])";
    std::string scene_nodes = "[0]";
    int mode = 4;  // the primitive's mode (4: TRIANGLES)
    std::string extra_primitives;  // appended to the primitive list, e.g. a LINES one
    std::string extra_top;         // appended to the top-level object
    std::string extra_views;       // appended to the bufferViews, e.g. ,{"buffer":0,...}
    std::string images;            // e.g. [{"uri":"data:image/png;base64,..."}]
    std::string samplers = R"([{"wrapS":33071,"wrapT":33071}])";  // with images

    std::string Bin() const {
        std::string bin;
        for (float f : positions) Put(&bin, f);
        for (float f : uvs) Put(&bin, f);
        for (uint32_t i : indices) Put(&bin, i);
        return bin;
    }
    // The JSON; `buffer_uri` empty for a .glb's own binary chunk.
    std::string Json(const std::string& buffer_uri) const {
        const size_t n = positions.size() / 3;
        const size_t pos_bytes = positions.size() * 4, uv_bytes = uvs.size() * 4;
        std::ostringstream j;
        j << R"({"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":)" << scene_nodes
          << "}],\"nodes\":" << nodes << R"(,"materials":[)" << material << "],";
        j << R"("meshes":[{"name":"m","primitives":[{"attributes":{"POSITION":0)";
        if (!uvs.empty()) j << R"(,"TEXCOORD_0":1)";
        j << "}";
        if (!indices.empty()) j << R"(,"indices":2)";
        j << R"(,"material":0,"mode":)" << mode << "}" << extra_primitives << "]}],";
        j << R"("accessors":[{"bufferView":0,"componentType":5126,"type":"VEC3","count":)" << n
          << R"(},{"bufferView":1,"componentType":5126,"type":"VEC2","count":)"
          << uvs.size() / 2 << R"(},{"bufferView":2,"componentType":5125,"type":"SCALAR","count":)"
          << indices.size() << "}],";
        j << R"("bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":)" << pos_bytes
          << R"(},{"buffer":0,"byteOffset":)" << pos_bytes << R"(,"byteLength":)"
          << std::max<size_t>(uv_bytes, 1) << R"(},{"buffer":0,"byteOffset":)"
          << pos_bytes + uv_bytes << R"(,"byteLength":)"
          << std::max<size_t>(indices.size() * 4, 1) << "}" << extra_views << "],";
        j << R"("buffers":[{"byteLength":)" << Bin().size() + 1;
        if (!buffer_uri.empty()) j << R"(,"uri":")" << buffer_uri << '"';
        j << "}]";
        if (!images.empty()) {
            j << R"(,"images":)" << images
              << R"(,"textures":[{"source":0,"sampler":0}],"samplers":)" << samplers;
        }
        j << extra_top << "}";
        return j.str();
    }
    // A .gltf with its buffer embedded as a data uri (one byte of padding, so that the
    // placeholder views of 1 byte stay inside it).
    std::string Gltf() const {
        return Json("data:application/octet-stream;base64," + Base64(Bin() + '\0'));
    }
    std::string Glb() const {
        std::string json = Json(""), bin = Bin() + '\0';
        json.resize((json.size() + 3) / 4 * 4, ' ');
        bin.resize((bin.size() + 3) / 4 * 4, '\0');
        std::string out = "glTF";
        Put(&out, uint32_t(2));
        Put(&out, uint32_t(12 + 8 + json.size() + 8 + bin.size()));
        Put(&out, uint32_t(json.size()));
        out += "JSON";
        out += json;
        Put(&out, uint32_t(bin.size()));
        out.append("BIN\0", 4);
        out += bin;
        return out;
    }
};

// A unit square in the z = 0 plane facing +z, as two indexed triangles.
MiniGltf Square() {
    MiniGltf g;
    g.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    g.indices = {0, 1, 2, 0, 2, 3};
    return g;
}

std::string PngUri(const std::string& png) {
    return R"({"uri":"data:image/png;base64,)" + Base64(png) + "\"}";
}

// The square with uvs over the unit square and one material: baseColorFactor 0.5 times a
// texture of width x height RGB texels, embedded as a PNG.
MiniGltf TexturedSquare(const std::vector<unsigned char>& rgb, int width, int height) {
    MiniGltf g = Square();
    g.uvs = {0, 0, 1, 0, 1, 1, 0, 1};
    RenderOptions size;
    size.width = width, size.height = height;
    g.images = "[" + PngUri(PngBytes(rgb, size)) + "]";
    g.material = R"({"pbrMetallicRoughness":{"baseColorFactor":[0.5,0.5,0.5,1],)"
                 R"("baseColorTexture":{"index":0}},"emissiveFactor":[1,1,1]})";
    return g;
}

const GltfFileReader kNoFiles = [](const std::string&) { return std::nullopt; };

Scene Load(const std::string& bytes, const std::string& name = "t.gltf") {
    return LoadGltfFromBytes(name, bytes, kNoFiles, {});
}

void ExpectError(const std::function<void()>& f, ErrorCode code, const std::string& part) {
    try {
        f();
        ADD_FAILURE() << "no error; expected one containing: " << part;
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), code) << e.what();
        EXPECT_NE(std::string(e.what()).find(part), std::string::npos)
            << "message: " << e.what() << "\nexpected to contain: " << part;
    }
}

bool Near(const Vec3& a, const Vec3& b, float tol = 1e-5f) {
    return Length(a - b) <= tol;
}

TEST(GltfLoader, IndexedSquareIsTwoTriangleFaces) {
    Scene s = Load(Square().Gltf());
    ASSERT_EQ(s.num_patches(), 2u);
    EXPECT_EQ(s.num_faces(), 2u);
    EXPECT_NEAR(s.total_area(), 1.0, 1e-6);
    for (size_t i = 0; i < 2; ++i) {
        EXPECT_TRUE(Near(s.patch(i).normal, {0, 0, 1})) << i;
        EXPECT_EQ(s.reflectance(i)[0], 0.5f);
        EXPECT_EQ(s.emission(i)[1], 1.0f);
    }
    EXPECT_TRUE(s.warnings().empty()) << s.warnings()[0];
}

TEST(GltfLoader, TrianglesWithoutIndices) {
    MiniGltf g = Square();
    g.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 0, 0, 1, 1, 0, 0, 1, 0};
    g.indices.clear();
    Scene s = Load(g.Gltf());
    ASSERT_EQ(s.num_patches(), 2u);
    EXPECT_NEAR(s.total_area(), 1.0, 1e-6);
}

TEST(GltfLoader, GlbGivesTheSameSceneAsGltf) {
    Scene a = Load(Square().Gltf()), b = Load(Square().Glb(), "t.glb");
    ASSERT_EQ(a.vertices().size(), b.vertices().size());
    for (size_t i = 0; i < a.vertices().size(); ++i) {
        EXPECT_EQ(a.vertices()[i].x, b.vertices()[i].x);
        EXPECT_EQ(a.vertices()[i].y, b.vertices()[i].y);
    }
    // The format is told by its bytes, not by the name.
    EXPECT_EQ(Load(Square().Glb(), "named.gltf").num_patches(), 2u);
}

TEST(GltfLoader, NodeTransformsComposeDownTheParentChain) {
    MiniGltf g = Square();
    // Root: translate by (10, 0, 0); child: scale 2; grandchild: rotate 90 degrees about
    // x (quaternion x = sin 45, w = cos 45), then a matrix node translating z by 3.
    const double h = std::sqrt(0.5);
    std::ostringstream n;
    n << R"([{"name":"root","translation":[10,0,0],"children":[1]},)"
      << R"({"name":"scaled","scale":[2,2,2],"children":[2]},)"
      << R"({"name":"turned","rotation":[)" << h << ",0,0," << h << R"(],"children":[3]},)"
      << R"({"name":"moved","matrix":[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,3,1],"mesh":0}])";
    g.nodes = n.str();
    Scene s = Load(g.Gltf());
    ASSERT_EQ(s.num_patches(), 2u);
    // p -> T(10,0,0) S(2) Rx(90) Tz(3) p: (x, y, z) -> (10 + 2x, -2(z + 3), 2y).
    EXPECT_TRUE(Near(s.bounds_min(), {10, -6, 0})) << s.bounds_min().y;
    EXPECT_TRUE(Near(s.bounds_max(), {12, -6, 2}));
    EXPECT_NEAR(s.total_area(), 4.0, 1e-5);
    // The square's +z normal turns to -y.
    EXPECT_TRUE(Near(s.patch(0).normal, {0, -1, 0}));
}

TEST(GltfLoader, MirroringTransformKeepsTheFrontSide) {
    MiniGltf g = Square();
    g.nodes = R"([{"name":"mirror","scale":[1,1,-1],"mesh":0}])";
    Scene s = Load(g.Gltf());
    // glTF takes clockwise triangles as the front under a mirroring transform, so the
    // front stays on the side the square faced: now -z.
    EXPECT_TRUE(Near(s.patch(0).normal, {0, 0, -1}));
}

TEST(GltfLoader, AMeshUnderTwoNodesIsTwoInstances) {
    MiniGltf g = Square();
    g.nodes = R"([{"mesh":0},{"mesh":0,"translation":[0,0,5]}])";
    g.scene_nodes = "[0,1]";
    EXPECT_EQ(Load(g.Gltf()).num_patches(), 4u);
}

TEST(GltfLoader, EmissionIsFactorTimesStrength) {
    MiniGltf g = Square();
    g.material =
        R"({"pbrMetallicRoughness":{"baseColorFactor":[0.2,0.3,0.4,1]},"emissiveFactor":[1,0.5,0.25],)"
        R"("extensions":{"KHR_materials_emissive_strength":{"emissiveStrength":40}}})";
    g.extra_top = R"(,"extensionsUsed":["KHR_materials_emissive_strength"])";
    Scene s = Load(g.Gltf());
    EXPECT_EQ(s.emission(0)[0], 40.0f);
    EXPECT_EQ(s.emission(0)[1], 20.0f);
    EXPECT_EQ(s.emission(0)[2], 10.0f);
    EXPECT_EQ(s.reflectance(0)[1], 0.3f);
    EXPECT_TRUE(s.warnings().empty());
}

TEST(GltfLoader, ReflectanceIsTheMeanOfTheTexelsEachTriangleCovers) {
    // 2 x 2 texels, sRGB: (0,0) white, (1,0) red, (0,1) blue, (1,1) grey 188.
    const MiniGltf g =
        TexturedSquare({255, 255, 255, 255, 0, 0, 0, 0, 255, 188, 188, 188}, 2, 2);
    Scene s = Load(g.Gltf());
    ASSERT_EQ(s.num_patches(), 2u);
    const double grey = std::pow((188 / 255.0 + 0.055) / 1.055, 2.4);
    // Texel centres in texel space sit at integers; triangle 0 (uv (0,0) (1,0) (1,1))
    // covers (0,0), (1,0) and (1,1), triangle 1 covers (0,0), (1,1) and (0,1): the
    // diagonal's texels count for both.
    EXPECT_NEAR(s.reflectance(0)[0], 0.5 * (1 + 1 + grey) / 3, 1e-6);
    EXPECT_NEAR(s.reflectance(0)[2], 0.5 * (1 + 0 + grey) / 3, 1e-6);
    EXPECT_NEAR(s.reflectance(1)[0], 0.5 * (1 + 0 + grey) / 3, 1e-6);
    EXPECT_NEAR(s.reflectance(1)[2], 0.5 * (1 + 1 + grey) / 3, 1e-6);
    EXPECT_NEAR(s.reflectance(1)[1], 0.5 * (1 + 0 + grey) / 3, 1e-6);
}

TEST(GltfLoader, ATinyTriangleTakesTheTexelUnderItsCentroid) {
    MiniGltf g = TexturedSquare({255, 255, 255, 255, 0, 0, 0, 0, 255, 0, 0, 0}, 2, 2);
    g.uvs = {0.70f, 0.20f, 0.71f, 0.20f, 0.71f, 0.21f, 0.70f, 0.21f};
    Scene s = Load(g.Gltf());
    // uv (0.7, 0.2) lies in texel (1, 0): red.
    EXPECT_NEAR(s.reflectance(0)[0], 0.5, 1e-6);
    EXPECT_NEAR(s.reflectance(0)[1], 0.0, 1e-6);
}

// A triangle repeating a white-and-black texture of 2 x 1 texels 4,096 times each way has
// 2^25 texels in its box: it is averaged over sample points, which must see both columns
// alike. The 2048 x 2048 grid this replaced stepped by exactly 4 texels here and read
// the white column only (R = 0.5 instead of 0.25).
TEST(GltfLoader, ATriangleRepeatingTheTextureIsAveragedOverAllItsTexels) {
    MiniGltf g = TexturedSquare({255, 255, 255, 0, 0, 0}, 2, 1);
    g.uvs = {0, 0, 4096, 0, 4096, 4096, 0, 4096};
    g.samplers = "[{}]";  // wrapS and wrapT REPEAT
    Scene s = Load(g.Gltf());
    ASSERT_EQ(s.num_patches(), 2u);
    // The texels' own mean is 0.5 to within 1/4096 (the columns alternate; the diagonal
    // cuts the rows' ends unevenly). 2^16 points of the R2 sequence give R within 1% of
    // 0.25 (measured: 0.24983 and 0.25001).
    for (uint32_t p = 0; p < 2; ++p) {
        for (int c = 0; c < 3; ++c) EXPECT_NEAR(s.reflectance(p)[c], 0.25, 0.0025) << p;
    }
}

TEST(GltfLoader, ATextureCoordinateBeyondTwoToThe24IsRefused) {
    MiniGltf g = TexturedSquare(std::vector<unsigned char>(12, 128), 2, 2);
    g.uvs = {0, 0, 1, 0, 1, 33554432.0f, 0, 1};
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "t.gltf: node 0 'only', mesh 0 'm', primitive 0, triangle 0: TEXCOORD_0 is "
                "beyond +-2^24 (a texture repeated more than 16,777,216 times)");
}

// tinygltf hands an image's buffer view to the image decoder as declared; one past its
// buffer had stb's PNG decoder read beyond the buffer (found by the gltf fuzzer; the
// input is tests/fuzz/crashes/gltf/image_view_past_its_buffer). It is refused first.
TEST(GltfLoader, AnImageViewPastItsBufferIsRefusedBeforeItIsDecoded) {
    MiniGltf g = TexturedSquare(std::vector<unsigned char>(12, 128), 2, 2);
    const size_t held = g.Bin().size() + 1;
    g.extra_views = R"(,{"buffer":0,"byteOffset":80,"byteLength":100})";
    g.images = R"([{"bufferView":3,"mimeType":"image/png"}])";
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "t.gltf: image 0: bufferView 3 (bytes 80 to 180) runs past its buffer (" +
                    std::to_string(held) + " bytes)");
}

TEST(GltfLoader, NanPositionNamesNodeMeshPrimitiveAndTriangle) {
    MiniGltf g = Square();
    g.positions[7] = std::nanf("");
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "t.gltf: node 0 'only', mesh 0 'm', primitive 0, triangle 0: face has a "
                "vertex that is not finite");
}

TEST(GltfLoader, OutOfRangeIndexIsRefused) {
    MiniGltf g = Square();
    g.indices[4] = 7;
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "t.gltf: node 0 'only', mesh 0 'm', primitive 0, triangle 1: index 7 is out "
                "of range (POSITION has 4 vertices)");
}

TEST(GltfLoader, IndicesThatAreNotWholeTrianglesAreRefused) {
    MiniGltf g = Square();
    g.indices.pop_back();
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "5 indices do not make whole triangles");
}

TEST(GltfLoader, AccessorPastItsBufferViewIsRefused) {
    MiniGltf g = Square();
    std::string json = g.Gltf();
    // Claim 40 vertices in a view of 4.
    const std::string from = R"("type":"VEC3","count":4)";
    json.replace(json.find(from), from.size(), R"("type":"VEC3","count":40)");
    ExpectError([&] { Load(json); }, ErrorCode::kInvalidArgument,
                "POSITION (accessor 0): 40 elements run past the end of its buffer view");
}

TEST(GltfLoader, ReflectanceOfOneOrMoreIsRefused) {
    MiniGltf g = Square();
    g.material = R"({"name":"white","pbrMetallicRoughness":{"baseColorFactor":[1,0.5,0.5,1]},"emissiveFactor":[1,1,1]})";
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "material 0 'white' has reflectance (baseColorFactor) 1 in channel R; it must "
                "be in [0, 1)");
    g.material = R"({"emissiveFactor":[1,1,1]})";  // glTF's default base colour is 1
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "has reflectance (baseColorFactor) 1 in channel R");
}

TEST(GltfLoader, PrimitiveWithoutMaterialIsRefused) {
    MiniGltf g = Square();
    std::string json = g.Gltf();
    const std::string from = R"("material":0,)";
    json.erase(json.find(from), from.size());
    ExpectError([&] { Load(json); }, ErrorCode::kInvalidArgument,
                "primitive 0 has no material; glTF's default material has base colour 1");
}

TEST(GltfLoader, NegativeEmissionIsRefused) {
    MiniGltf g = Square();
    g.material =
        R"({"pbrMetallicRoughness":{"baseColorFactor":[0.5,0.5,0.5,1]},"emissiveFactor":[1,1,1],)"
        R"("extensions":{"KHR_materials_emissive_strength":{"emissiveStrength":-2}}})";
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "has emission (emissiveFactor x emissiveStrength) -2 in channel R");
}

TEST(GltfLoader, OtherModesAreIgnoredWithANote) {
    MiniGltf g = Square();
    g.extra_primitives = R"(,{"attributes":{"POSITION":0},"material":0,"mode":1})";
    Scene s = Load(g.Gltf());
    EXPECT_EQ(s.num_patches(), 2u);
    ASSERT_EQ(s.warnings().size(), 1u);
    EXPECT_EQ(s.warnings()[0],
              "t.gltf: 1 primitive(s) not of mode TRIANGLES (points, lines, strips, fans) "
              "ignored");
}

TEST(GltfLoader, SceneWithOnlyOtherModesHasNoTriangles) {
    MiniGltf g = Square();
    g.mode = 0;
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "t.gltf: the scene has no triangles");
}

TEST(GltfLoader, WhatASolutionCannotUseIsNotedOncePerKind) {
    MiniGltf g = Square();
    g.material = R"({"name":"two","doubleSided":true,"alphaMode":"BLEND","pbrMetallicRoughness":)"
                 R"({"baseColorFactor":[0.5,0.5,0.5,1]},"emissiveFactor":[1,1,1]})";
    g.nodes = R"([{"mesh":0},{"mesh":0,"translation":[0,0,5]}])";
    g.scene_nodes = "[0,1]";
    g.extra_top = R"(,"cameras":[{"type":"perspective","perspective":{"yfov":1,"znear":0.1}}])";
    Scene s = Load(g.Gltf());
    ASSERT_EQ(s.warnings().size(), 3u);
    EXPECT_EQ(s.warnings()[0], "t.gltf: alphaMode BLEND (surfaces are opaque) ignored ('two')");
    EXPECT_EQ(s.warnings()[1], "t.gltf: cameras (pictures use the default view) ignored");
    EXPECT_NE(s.warnings()[2].find("t.gltf: doubleSided (patches are one-sided"),
              std::string::npos);
}

TEST(GltfLoader, RequiredExtensionItCannotReadIsRefused) {
    MiniGltf g = Square();
    g.extra_top = R"(,"extensionsUsed":["KHR_draco_mesh_compression"],)"
                  R"("extensionsRequired":["KHR_draco_mesh_compression"])";
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "t.gltf: the file requires extension KHR_draco_mesh_compression");
}

TEST(GltfLoader, NodeCycleIsRefused) {
    MiniGltf g = Square();
    g.nodes = R"([{"mesh":0,"children":[1]},{"children":[0]}])";
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kInvalidArgument,
                "node 0 is its own ancestor");
}

// Instances count towards the patch limit as they are read: a few hundred bytes of nodes
// that place one mesh many times are refused before their faces are all held.
TEST(GltfLoader, InstancesPastThePatchLimitAreRefusedAsTheyCome) {
    MiniGltf g = Square();  // 2 triangles
    g.nodes = R"([{"mesh":0},{"mesh":0},{"mesh":0}])";
    g.scene_nodes = "[0,1,2]";
    BuildOptions options;
    options.max_patches = 6;
    EXPECT_EQ(LoadGltfFromBytes("t.gltf", g.Gltf(), kNoFiles, options).num_patches(), 6u);
    options.max_patches = 5;
    ExpectError([&] { LoadGltfFromBytes("t.gltf", g.Gltf(), kNoFiles, options); },
                ErrorCode::kResourceExhausted,
                "node 2, mesh 0 'm', primitive 0, triangle 1: more than 5 faces, and every face "
                "makes at least one patch (the limit is 5 patches)");
}

// A PNG that declares `width` x `height` pixels and whose image data is empty: stb reads
// the size from its header (stb wants to see where the data starts), and decoding it
// would fail.
std::string PngHeaderOnly(uint32_t width, uint32_t height) {
    std::string png = "\x89PNG\r\n\x1a\n";
    auto big_endian = [&](uint32_t v) {
        for (int s = 24; s >= 0; s -= 8) png += char((v >> s) & 0xff);
    };
    big_endian(13);
    png += "IHDR";
    big_endian(width);
    big_endian(height);
    png += std::string("\x08\x02\x00\x00\x00", 5);  // 8-bit RGB, no interlace
    big_endian(0);                                     // CRC (stb does not check it)
    big_endian(0);
    png += "IDAT";
    big_endian(0);
    return png;
}

TEST(GltfLoader, AnImageLargerThanTheLimitIsRefusedBeforeItIsDecoded) {
    MiniGltf g = Square();
    // 432 MB as RGB: within stb's own bound for one image (2^30 bytes), past 2^27 pixels.
    g.images = "[" + PngUri(PngHeaderOnly(12000, 12000)) + "]";
    // Decoded, the empty data would fail with stb's own message; the size is read first.
    ExpectError([&] { Load(g.Gltf()); }, ErrorCode::kResourceExhausted,
                "t.gltf: image 0 (12000 x 12000 pixels) takes the file's images past the "
                "134217728 pixels they may have in all");
}

TEST(GltfLoader, ImagesTogetherPastTheLimitAreRefused) {
    RenderOptions size;
    size.width = size.height = 2;
    const std::string texel = PngUri(PngBytes(std::vector<unsigned char>(12, 128), size));
    MiniGltf g = Square();
    g.images = "[" + texel + "," + texel + "]";
    BuildOptions options;
    options.max_image_pixels = 8;
    EXPECT_EQ(LoadGltfFromBytes("t.gltf", g.Gltf(), kNoFiles, options).num_patches(), 2u);
    g.images = "[" + texel + "," + texel + "," + texel + "]";
    ExpectError([&] { LoadGltfFromBytes("t.gltf", g.Gltf(), kNoFiles, options); },
                ErrorCode::kResourceExhausted,
                "image 2 (2 x 2 pixels) takes the file's images past the 8 pixels");
}

TEST(GltfLoader, MissingExternalBufferIsNotFound) {
    const std::string json = Square().Json("square.bin");
    ExpectError([&] { Load(json); }, ErrorCode::kNotFound,
                "t.gltf: file 'square.bin' (a buffer or image uri) not found");
    // Served by the reader, it loads.
    const std::string bin = Square().Bin() + '\0';
    Scene s = LoadGltfFromBytes(
        "t.gltf", json,
        [&](const std::string& uri) -> std::optional<std::string> {
            if (uri == "square.bin") return bin;
            return std::nullopt;
        },
        {});
    EXPECT_EQ(s.num_patches(), 2u);
}

TEST(GltfLoader, MalformedJsonNamesTheFile) {
    ExpectError([] { Load("{\"asset\":"); }, ErrorCode::kInvalidArgument, "t.gltf: ");
    ExpectError([] { Load("glTF\x02\0\0\0garbage", "t.glb"); }, ErrorCode::kInvalidArgument,
                "t.glb: ");
}

TEST(GltfLoader, LoadSceneDispatchesOnTheExtension) {
    EXPECT_TRUE(IsGltfName("a/b.GLB"));
    EXPECT_TRUE(IsGltfName("x.gltf"));
    EXPECT_FALSE(IsGltfName("x.obj"));
    EXPECT_FALSE(IsGltfName("glb"));
    Scene s = LoadScene(kData + "/CornellBox-Original.glb", {});
    EXPECT_EQ(s.num_patches(), 36u);
    ExpectError([] { LoadScene("/nonexistent/x.gltf", {}); }, ErrorCode::kNotFound,
                "/nonexistent/x.gltf: cannot open scene file");
}

// The OBJ with each quad replaced by the two triangles obj2gltf made of it: the glTF's
// patches 2q and 2q + 1 must be halves of the OBJ's patch q (each corner one of the
// quad's corners, bit for bit; obj2gltf picks the diagonal by the quad's shape, so it is
// read from the converted file). Built from the OBJ's vertices and materials, this is the
// scene the converted file should be, face for face.
Scene ObjAsConverted(const Scene& obj, const Scene& gltf) {
    SceneBuilder b("obj as converted");
    std::map<std::string, uint32_t> ids;
    for (const Material& m : obj.materials()) ids[m.name] = b.AddMaterial(m, "obj");
    if (gltf.num_patches() != 2 * obj.num_patches()) ThrowInvalid("not two halves a quad");
    for (size_t q = 0; q < obj.num_patches(); ++q) {
        const Patch& quad = obj.patch(q);
        if (quad.vertex_count != 4) ThrowInvalid("the OBJ has a face that is not a quad");
        const Vec3* corners = obj.vertices().data() + quad.first_vertex;
        for (size_t h = 2 * q; h < 2 * q + 2; ++h) {
            std::vector<Vec3> tri;
            for (uint32_t k = 0; k < 3; ++k) {
                const Vec3 v = gltf.vertices()[gltf.patch(h).first_vertex + k];
                const Vec3* c = std::find_if(corners, corners + 4, [&](const Vec3& x) {
                    return x.x == v.x && x.y == v.y && x.z == v.z;
                });
                if (c == corners + 4) {
                    ThrowInvalid("glTF patch " + std::to_string(h) +
                                 " has a corner that is not one of OBJ face " +
                                 std::to_string(q) + "'s");
                }
                tri.push_back(*c);
            }
            // And its front is the quad's.
            const Vec3 n = Cross(tri[1] - tri[0], tri[2] - tri[0]);
            if (Dot(n, quad.normal) <= 0) {
                ThrowInvalid("glTF patch " + std::to_string(h) + " faces away from OBJ face " +
                             std::to_string(q));
            }
            b.AddFace(tri, ids[obj.materials()[quad.material].name], "obj");
        }
    }
    BuildOptions o;
    o.warp_tolerance = 1e-3;
    return std::move(b).Build(o);
}

Loaded Keep(Scene scene) {
    Loaded l;
    l.scene = std::make_unique<Scene>(std::move(scene));
    l.caster = MakeEmbreeRayCaster(*l.scene);
    return l;
}

std::string SolveCsv(const Loaded& l, uint64_t paths) {
    SolveSpec spec;
    spec.walk.seed = 7;
    spec.paths = paths;
    auto solver = SolveForTest(l, spec);
    std::ostringstream out;
    WriteCsv(out, *l.scene, solver->Results());
    return out.str();
}

class ConvertedCornell : public ::testing::TestWithParam<const char*> {};

TEST_P(ConvertedCornell, IsTheObjFaceForFaceAndSolvesToTheSameCsv) {
    const Loaded lg = Keep(LoadScene(kData + "/" + GetParam(), {}));
    const Scene obj = LoadScene(kData + "/CornellBox-Original.obj", {});
    const Loaded lr = Keep(ObjAsConverted(obj, *lg.scene));
    const Scene& gltf = *lg.scene;
    const Scene& ref = *lr.scene;
    ASSERT_EQ(gltf.num_patches(), ref.num_patches());
    double halves = 0;
    for (size_t i = 0; i < gltf.num_patches(); ++i) halves += gltf.area(i);
    // The quads are slightly warped (tests/data/README.md), so their halves' areas add up
    // to the quads' only nearly.
    EXPECT_NEAR(halves, obj.total_area(), 1e-3 * obj.total_area());
    for (size_t i = 0; i < ref.num_patches(); ++i) {
        EXPECT_EQ(gltf.area(i), ref.area(i)) << "patch " << i;
        for (int c = 0; c < 3; ++c) {
            EXPECT_EQ(gltf.reflectance(i)[c], ref.reflectance(i)[c]) << "patch " << i;
            EXPECT_EQ(gltf.emission(i)[c], ref.emission(i)[c]) << "patch " << i;
        }
        for (uint32_t k = 0; k < 3; ++k) {
            const Vec3 a = gltf.vertices()[gltf.patch(i).first_vertex + k];
            const Vec3 b = ref.vertices()[ref.patch(i).first_vertex + k];
            EXPECT_TRUE(a.x == b.x && a.y == b.y && a.z == b.z) << "patch " << i;
        }
    }
    EXPECT_EQ(SolveCsv(lg, 20000), SolveCsv(lr, 20000));
}

INSTANTIATE_TEST_SUITE_P(GltfLoader, ConvertedCornell,
                         ::testing::Values("CornellBox-Original.gltf",
                                           "CornellBox-Original.glb"));

// Against the OBJ itself (quads, where the glTF has their halves, so the CSVs have
// different rows): each material's area-weighted mean B agrees to 10%. Not better: the
// two are different meshes of constant patches, and a path leaves a fresh point of the
// patch it hit (discrete transitions), so each solves its own discrete system; the halves'
// solution differs from the quads' by that discretisation error (measured: 4.7% on the
// ceiling, 1% on the floor, far past the noise at 2e6 paths). Equality is checked above,
// against the OBJ built as the same triangles.
TEST(GltfLoader, ConvertedCornellSolvesLikeTheObj) {
    struct Mean {
        RgbD b;
        double area = 0;
    };
    auto means = [](const std::string& file) {
        const Loaded l = Keep(LoadScene(kData + "/" + file, {}));
        const Scene& s = *l.scene;
        SolveSpec spec;
        spec.paths = 400000;
        auto solver = SolveForTest(l, spec);
        const auto r = solver->Results();
        std::map<std::string, Mean> m;
        for (size_t i = 0; i < s.num_patches(); ++i) {
            Mean& x = m[s.materials()[s.patch(i).material].name];
            const double a = s.area(i);
            x.b += r[i].radiosity * a;
            x.area += a;
        }
        return m;
    };
    const auto a = means("CornellBox-Original.glb"), b = means("CornellBox-Original.obj");
    ASSERT_EQ(a.size(), b.size());
    for (const auto& [name, y] : b) {
        ASSERT_TRUE(a.count(name)) << name;
        const Mean& x = a.at(name);
        EXPECT_NEAR(x.area, y.area, 1e-3 * y.area) << name;
        for (int c = 0; c < 3; ++c) {
            const double gltf_mean = x.b[c] / x.area, obj_mean = y.b[c] / y.area;
            EXPECT_NEAR(gltf_mean, obj_mean, 0.1 * obj_mean) << name << " channel " << c;
        }
    }
}

}  // namespace
}  // namespace rad::testing
