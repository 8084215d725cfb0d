// glTF through the service: the converted Cornell box (tests/data) uploaded as a .glb,
// solved, and exported as glTF and EXR gives the bytes the engine writes offline for the
// same solve, so `radiosity result --gltf/--exr` and `radiosity solve --gltf/--exr` agree.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "engine/exr_writer.h"
#include "engine/gltf_loader.h"
#include "engine/gltf_writer.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

std::string ReadData(const std::string& name) {
    std::string path = RADIOSITY_SERVICE_TEST_DATA;  // appended, as in ReadTestFile
    path.append("/../../data/").append(name);
    std::ifstream in(path, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return std::move(s).str();
}

TEST(GltfExport, UploadedGlbExportsTheOfflineGltfAndExrBytes) {
    TestServer server;
    RemoteClient client = server.Tcp();
    const std::string glb = ReadData("CornellBox-Original.glb");
    ASSERT_GT(glb.size(), 1000u);
    pb::SceneInfo scene = client.UploadText("CornellBox-Original.glb", glb, {}, 0);
    EXPECT_EQ(scene.patch_count(), 36u);
    pb::SolveStatus st = client.StartSolve(SolveRequest(scene.scene_id(), 3, 20000));
    ASSERT_EQ(WatchToEnd(client, st.solve_id(), {}, false).head.state(),
              pb::SOLVE_STATE_DONE);

    const rad::Scene local = rad::LoadGltfFromBytes(
        "CornellBox-Original.glb", glb,
        [](const std::string&) { return std::optional<std::string>(); }, {});
    rad::WalkOptions walk;
    walk.seed = 3;
    const auto results =
        LocalSolve(local, walk, rad::PolicySpec::Parse("reflectance"), true, 20000);
    EXPECT_EQ(client.Export(st.solve_id(), pb::EXPORT_FORMAT_GLTF),
              rad::GltfBytes(local, results));
    auto caster = rad::MakeEmbreeRayCaster(local);
    rad::RenderOptions size;
    size.width = 64;
    size.height = 48;
    EXPECT_EQ(client.Export(st.solve_id(), pb::EXPORT_FORMAT_EXR, 64, 48),
              rad::SolutionExrBytes(local, *caster, results, size));
}

}  // namespace
}  // namespace rad::service::testing
