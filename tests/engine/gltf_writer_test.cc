// The outputs people open elsewhere: the solved mesh as .glb (gltf_writer.h), read back
// with tinygltf, and the linear HDR picture as EXR (exr_writer.h), read back with
// OpenEXR and compared with the float image and with the PNG's pixels. The Khronos
// validator's verdict on the exported files is the ctest cli.gltf_validator.
#include "engine/gltf_writer.h"

#include <gtest/gtest.h>
#include <tiny_gltf.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "engine/error.h"
#include "engine/exr_writer.h"
#include "engine/output.h"
#include "test_util.h"

namespace rad::testing {
namespace {

tinygltf::Model Parse(const std::string& glb) {
    tinygltf::TinyGLTF parser;
    tinygltf::Model model;
    std::string err, warn;
    const bool ok = parser.LoadBinaryFromMemory(
        &model, &err, &warn, reinterpret_cast<const unsigned char*>(glb.data()),
        unsigned(glb.size()));
    EXPECT_TRUE(ok) << err;
    return model;
}

// Element i of a float VEC3 accessor.
Vec3 Get(const tinygltf::Model& m, int accessor, size_t i) {
    const tinygltf::Accessor& a = m.accessors[size_t(accessor)];
    const tinygltf::BufferView& v = m.bufferViews[size_t(a.bufferView)];
    float f[3];
    std::memcpy(f, m.buffers[0].data.data() + v.byteOffset + a.byteOffset + 12 * i, 12);
    return {f[0], f[1], f[2]};
}

uint32_t Index(const tinygltf::Model& m, int accessor, size_t i) {
    const tinygltf::Accessor& a = m.accessors[size_t(accessor)];
    const tinygltf::BufferView& v = m.bufferViews[size_t(a.bufferView)];
    uint32_t k;
    std::memcpy(&k, m.buffers[0].data.data() + v.byteOffset + a.byteOffset + 4 * i, 4);
    return k;
}

struct Solved {
    Loaded l;
    std::vector<PatchResult> results;
};

Solved Cornell() {
    Solved s;
    s.l = LoadForTest("builtin:cornell");
    SolveSpec spec;
    spec.paths = 20000;
    s.results = SolveForTest(s.l, spec)->Results();
    return s;
}

TEST(GltfWriter, MeshCarriesEachPatchsRadiosityAndTheToneMappedColour) {
    const Solved s = Cornell();
    const Scene& scene = *s.l.scene;
    const tinygltf::Model m = Parse(GltfBytes(scene, s.results));
    ASSERT_EQ(m.meshes.size(), 1u);
    ASSERT_EQ(m.meshes[0].primitives.size(), 1u);
    const tinygltf::Primitive& p = m.meshes[0].primitives[0];
    EXPECT_EQ(p.mode, TINYGLTF_MODE_TRIANGLES);
    const int pos = p.attributes.at("POSITION"), col = p.attributes.at("COLOR_0"),
              rad = p.attributes.at("_RADIOSITY");
    EXPECT_EQ(m.accessors[size_t(rad)].type, TINYGLTF_TYPE_VEC3);
    EXPECT_EQ(m.accessors[size_t(rad)].componentType, TINYGLTF_COMPONENT_TYPE_FLOAT);
    EXPECT_EQ(m.extensionsUsed, std::vector<std::string>{"KHR_materials_unlit"});
    const float exposure = Exposure(scene, s.results);
    EXPECT_FLOAT_EQ(float(m.extras.Get("exposure").GetNumberAsDouble()), exposure);

    // Every patch's fan, in patch order, with the patch's B at each corner.
    size_t t = 0;
    double area = 0;
    for (size_t i = 0; i < scene.num_patches(); ++i) {
        const Patch& patch = scene.patch(i);
        for (uint32_t k = 1; k + 1 < patch.vertex_count; ++k, ++t) {
            Vec3 corner[3];
            for (int c = 0; c < 3; ++c) {
                const uint32_t v = Index(m, p.indices, 3 * t + size_t(c));
                corner[c] = Get(m, pos, v);
                const Vec3 b = Get(m, rad, v), colour = Get(m, col, v);
                for (int ch = 0; ch < 3; ++ch) {
                    EXPECT_EQ(b[ch], float(s.results[i].radiosity[ch])) << "patch " << i;
                    EXPECT_EQ(colour[ch],
                              std::clamp(float(s.results[i].radiosity[ch]) * exposure, 0.0f,
                                         1.0f));
                }
            }
            const Vec3 expect = scene.vertices()[patch.first_vertex + k];
            EXPECT_EQ(corner[1].x, expect.x);
            EXPECT_EQ(corner[1].z, expect.z);
            area += 0.5 * Length(Cross(corner[1] - corner[0], corner[2] - corner[0]));
        }
    }
    EXPECT_EQ(3 * t, m.accessors[size_t(p.indices)].count);
    EXPECT_NEAR(area, scene.total_area(), 1e-4 * scene.total_area());
}

TEST(GltfWriter, SameResultsGiveTheSameBytes) {
    const Solved s = Cornell();
    EXPECT_EQ(GltfBytes(*s.l.scene, s.results), GltfBytes(*s.l.scene, s.results));
}

TEST(ExrWriter, ReadsBackAsTheFloatPictureBeforeTheToneMap) {
    const Solved s = Cornell();
    const Scene& scene = *s.l.scene;
    RenderOptions options;
    options.width = 64;
    options.height = 48;
    const ExrImage exr = ReadExr(SolutionExrBytes(scene, *s.l.caster, s.results, options));
    ASSERT_EQ(exr.width, 64);
    ASSERT_EQ(exr.height, 48);
    const Shader shade = [&](uint32_t p, const Vec3&) { return s.results[p].radiosity; };
    const std::vector<float> linear = RenderLinear(scene, *s.l.caster, 1, shade, options);
    ASSERT_EQ(exr.rgb.size(), linear.size());
    EXPECT_EQ(std::memcmp(exr.rgb.data(), linear.data(), 4 * linear.size()), 0);

    // The values survive: the light's pixels hold its B (W/m^2), far past 1.
    EXPECT_GT(*std::max_element(exr.rgb.begin(), exr.rgb.end()), 10.0f);
    // Under the PNG's exposure and sRGB curve it is the PNG's picture (to one level:
    // the exposure is applied after the sample mean here, before it there).
    const std::vector<unsigned char> png = RenderRgb8(scene, *s.l.caster, s.results, options);
    const float e = Exposure(scene, s.results);
    int worst = 0;
    for (size_t i = 0; i < png.size(); ++i) {
        worst = std::max(worst, std::abs(int(ToSrgb8(exr.rgb[i] * e)) - int(png[i])));
    }
    EXPECT_LE(worst, 1);
}

TEST(ExrWriter, GarbageIsRefusedNamingTheFormat) {
    try {
        ReadExr("not an exr");
        ADD_FAILURE() << "no error";
    } catch (const Error& e) {
        EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
        EXPECT_NE(std::string(e.what()).find("not a readable EXR file"), std::string::npos)
            << e.what();
    }
}

}  // namespace
}  // namespace rad::testing
