// File: tests/engine/parser_regression_test.cc
// Inputs the fuzzers (tests/fuzz) found to crash a parser or to reach undefined behaviour,
// each now refused with a rad::Error naming what is wrong; and the from-text readers the
// harnesses call (ReadPolicyText, ReadCsv) against their file forms. The raw inputs are
// also kept under tests/fuzz/crashes/ and replayed through the harnesses (fuzz.*.replay).
#include <gtest/gtest.h>

#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "engine/builtin_scenes.h"
#include "engine/element_output.h"
#include "engine/elements.h"
#include "engine/gltf_loader.h"
#include "engine/obj_loader.h"
#include "engine/error.h"
#include "engine/output.h"
#include "engine/region.h"
#include "engine/survival.h"

namespace rad {
namespace {

// The message of the rad::Error that `f` throws ("" when it throws none).
template <class F>
std::string ErrorOf(F f) {
    try {
        f();
    } catch (const Error& e) {
        return e.what();
    }
    return "";
}

bool Contains(const std::string& text, const std::string& part) {
    return text.find(part) != std::string::npos;
}

const Scene& Box() {
    static const Scene scene = MakeBuiltinScene("builtin:box", {});
    return scene;
}

// The CSV header and one row for patch `index` of the box.
std::string Row(const std::string& index) { return index + ",0,1,1,1,1,0,0,0\n"; }
const std::string kHeader = "patch,face,area,B_r,B_g,B_b,var_r,var_g,var_b\n";

TEST(ParserRegression, PolicyTextReadsValuesAndComments) {
    std::istringstream in("0.5 0.25 # two\n\n1\n");
    EXPECT_EQ(ReadPolicyText(in, "p.txt"), (std::vector<float>{0.5f, 0.25f, 1.0f}));
    std::istringstream bad("0.5\n0.5 x\n");
    const std::string m = ErrorOf([&] { ReadPolicyText(bad, "p.txt"); });
    EXPECT_TRUE(Contains(m, "policy file p.txt:2") && Contains(m, "'x'")) << m;
}

TEST(ParserRegression, CsvTextReadsRowsInOrder) {
    std::string text = kHeader;
    for (size_t i = 0; i < Box().num_patches(); ++i) text += Row(std::to_string(i));
    std::istringstream in(text);
    EXPECT_EQ(ReadCsv(in, "r.csv", Box()).size(), Box().num_patches());
    std::istringstream bad(kHeader + Row("0") + "1,0,1,1,1\n");
    const std::string m = ErrorOf([&] { ReadCsv(bad, "r.csv", Box()); });
    EXPECT_TRUE(Contains(m, "result file r.csv:3")) << m;
}

// Loads `obj` with every mtllib answered by `mtl`.
Scene Load(const std::string& obj, const std::string& mtl) {
    return LoadObjFromText("t.obj", obj,
                           [&](const std::string&) { return std::optional<std::string>(mtl); },
                           {});
}

const std::string kLightMtl = "newmtl m\nKd 0.5 0.5 0.5\nKe 1 1 1\n";

// obj_loader crash (tests/fuzz/crashes/obj_loader/lone_cr_after_v): "v\r" was a vertex to
// the loader's checks, which split lines at "\n" only, but a line "v" to tinyobjloader,
// which also ends lines at a lone "\r"; a face's relative index then passed the check and
// read before the vertex array (UBSan: pointer overflow in operator[]).
TEST(ParserRegression, ObjLoneCarriageReturnEndsALineForTheChecksToo) {
    const std::string m = ErrorOf([&] {
        Load("mtllib a.mtl\nusemtl m\nv\r0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n", kLightMtl);
    });
    EXPECT_TRUE(Contains(m, "t.obj:3") && Contains(m, "vertex needs 3 to 6 numbers")) << m;
    // A file with old Mac line ends loads, and its lines are counted at each "\r".
    EXPECT_EQ(Load("mtllib a.mtl\rusemtl m\rv 0 0 0\rv 1 0 0\rv 0 1 0\rf 1 2 3\r", kLightMtl)
                  .num_patches(),
              1u);
    const std::string m2 = ErrorOf([&] {
        Load("mtllib a.mtl\r\nusemtl m\rv 0 0 0\r\nv 1 0 0\rf 1 2 3\n", kLightMtl);
    });
    EXPECT_TRUE(Contains(m2, "t.obj:5") && Contains(m2, "only 2 vertices")) << m2;
}

// service finding (tests/fuzz/crashes/service/tiny_max_edge_upload): an upload asking for a
// max edge of about 1e-300 made a face's split count inf before its conversion to int
// (UBSan: float-cast-overflow in Splits); now the count saturates and the patch limit
// refuses the scene, naming it.
TEST(ParserRegression, ATinyMaxEdgeIsRefusedByThePatchLimitNotOverflowed) {
    const std::string quad =
        "mtllib a.mtl\nusemtl m\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
    for (double max_edge : {1e-300, 1e-30, 5e-324}) {
        BuildOptions options;
        options.max_edge = max_edge;
        try {
            LoadObjFromText("t.obj", quad,
                            [&](const std::string&) { return std::optional(kLightMtl); },
                            options);
            ADD_FAILURE() << "max edge " << max_edge << " was accepted";
        } catch (const Error& e) {
            EXPECT_EQ(e.code(), ErrorCode::kResourceExhausted) << e.what();
            EXPECT_TRUE(Contains(e.what(), "subdivision would make more than")) << e.what();
        }
    }
}

// service finding (tests/fuzz/crashes/service/tiny_initial_edge), from CI's smoke run: an
// adaptive solve asking for an initial element edge of about 1e-300 converted a patch's
// cell count (about 1e300) to uint32_t (UBSan: float-cast-overflow in the ElementMesh
// constructor); now the count is checked as a double and the solve is refused, naming it.
TEST(ParserRegression, ATinyInitialElementEdgeIsRefusedNotOverflowed) {
    for (double edge : {1e-300, 1e-30, 5e-324}) {
        AdaptiveOptions options;
        options.initial_edge = edge;
        const std::string m = ErrorOf([&] { ElementMesh mesh(Box(), options); });
        EXPECT_TRUE(Contains(m, "initial edge") && Contains(m, "top cells on patch 0"))
            << edge << ": " << m;
    }
    AdaptiveOptions fine;
    fine.initial_edge = 0.1;
    EXPECT_GT(ElementMesh(Box(), fine).Leaves().size(), Box().num_patches());
}

// csv crash (tests/fuzz/crashes/csv/negative_patch_index): a patch index of -1 (or 1e300)
// was converted to size_t before the order check, which is undefined behaviour; NaN and
// infinite values were taken as radiosity.
TEST(ParserRegression, CsvIndexOutOfAnyRangeAndNonFiniteValuesAreRefused) {
    std::istringstream negative(kHeader + Row("-1"));
    std::string m = ErrorOf([&] { ReadCsv(negative, "r.csv", Box()); });
    EXPECT_TRUE(Contains(m, "r.csv:2") && Contains(m, "in order")) << m;
    std::istringstream huge(kHeader + Row("1e300"));
    m = ErrorOf([&] { ReadCsv(huge, "r.csv", Box()); });
    EXPECT_TRUE(Contains(m, "r.csv:2") && Contains(m, "in order")) << m;
    std::istringstream nan(kHeader + "0,0,1,nan,1,1,0,0,0\n");
    m = ErrorOf([&] { ReadCsv(nan, "r.csv", Box()); });
    EXPECT_TRUE(Contains(m, "r.csv:2") && Contains(m, "column 4 is not a finite number")) << m;
}

// ply crashes (tests/fuzz/crashes/ply/): a list length of int -1 and a float vertex index
// of -1 were converted to size_t and uint32_t unchecked, which is undefined behaviour.
TEST(ParserRegression, PlyListLengthsAndIndicesMustBeWholeAndInRange) {
    const std::string header = "ply\nformat binary_little_endian 1.0\nelement face 1\n";
    std::string m = ErrorOf([&] {
        ReadPly(header + "property list int uint vertex_indices\nend_header\n" +
                std::string("\xff\xff\xff\xff", 4));
    });
    EXPECT_TRUE(Contains(m, "PLY: a list length")) << m;
    m = ErrorOf([&] {
        ReadPly(header + "property list uchar float vertex_indices\nend_header\n" +
                std::string("\x01\x00\x00\x80\xbf", 5));
    });
    EXPECT_TRUE(Contains(m, "PLY: a vertex index")) << m;
}

// Region lists are marked per index, not listed per range, so a short spec of many whole
// ranges costs O(patches + text) (it listed every index once per range before); the result
// is the same sorted, unique list.
TEST(ParserRegression, RepeatedRegionRangesGiveEachPatchOnce) {
    const size_t n = Box().num_patches();
    std::string spec = "patches:";
    for (int k = 0; k < 1000; ++k) spec += "0-" + std::to_string(n - 1) + ",2,";
    spec += "1";
    const Region r = ParseRegion(Box(), spec);
    ASSERT_EQ(r.patches.size(), n);
    for (size_t i = 0; i < n; ++i) EXPECT_EQ(r.patches[i], i);
    const Region faces = ParseRegion(Box(), "faces:1,1,0-1");
    EXPECT_EQ(faces.patches.size(), 2u);
}

// A glTF node listed twice as a child (or reached from two parents) was read again with
// its whole subtree: nodes that each list the next one twice made 2^depth instances of the
// last one's mesh from a file of a few hundred bytes (gltf_fuzz; at depth 24 the load ran
// for minutes). glTF allows one parent per node, and such a file is now refused at once.
TEST(ParserRegression, GltfNodeReachedTwiceIsRefusedNotReadAgain) {
    // A square (two triangles, one emitting material) as a data: uri.
    const std::string square =
        "AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAACAPwAAgD8AAAAAAAAAAAAAgD8AAAAAAAAAAAEAAAACAAAAAAAAAAIAAAADAAAA";
    std::string nodes;
    const int depth = 10;  // 1,024 instances (2,048 patches) before the fix
    for (int k = 0; k < depth; ++k) {
        nodes += "{\"children\":[" + std::to_string(k + 1) + "," + std::to_string(k + 1) + "]},";
    }
    nodes += "{\"mesh\":0}";
    const std::string gltf =
        R"({"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0]}],"nodes":[)" + nodes +
        R"(],"meshes":[{"primitives":[{"attributes":{"POSITION":0},"indices":1,"material":0}]}],)"
        R"("materials":[{"pbrMetallicRoughness":{"baseColorFactor":[0.5,0.5,0.5,1]},"emissiveFactor":[1,1,1]}],)"
        R"("accessors":[{"bufferView":0,"componentType":5126,"type":"VEC3","count":4},)"
        R"({"bufferView":1,"componentType":5125,"type":"SCALAR","count":6}],)"
        R"("bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":48},{"buffer":0,"byteOffset":48,"byteLength":24}],)"
        R"("buffers":[{"byteLength":72,"uri":"data:application/octet-stream;base64,)" + square +
        R"("}]})";
    const auto no_files = [](const std::string&) { return std::optional<std::string>(); };
    const std::string m = ErrorOf([&] { LoadGltfFromBytes("dag.gltf", gltf, no_files, {}); });
    // Depth first: the last node is the first one reached again.
    EXPECT_TRUE(Contains(m, "dag.gltf: node " + std::to_string(depth) + " is reached twice"))
        << m;
    // One instance each of a mesh under two nodes is still two instances.
    const std::string two = R"({"mesh":0},{"mesh":0,"translation":[0,0,5]})";
    std::string ok = gltf;
    ok.replace(ok.find(nodes), nodes.size(), two);
    ok.replace(ok.find(R"("nodes":[0])"), 11, R"("nodes":[0,1])");
    EXPECT_EQ(LoadGltfFromBytes("two.gltf", ok, no_files, {}).num_patches(), 4u);
}

}  // namespace
}  // namespace rad
