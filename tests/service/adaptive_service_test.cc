// File: tests/service/adaptive_service_test.cc
// Adaptive solves through the service: the streamed mesh (every element once, in creation
// order, with its polygon) and the values on its leaves equal, bit for bit, a
// ProgressiveSolve run in this process with the same options on the grouped scene; a late
// joiner gets the whole mesh first; parts keep to max_patches_per_message; the exports
// are the offline command's bytes; the grouped scene is built once per scene and counted
// in its memory; a prediction is unavailable and says why.

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <bit>
#include <filesystem>
#include <thread>

#include "engine/builtin_scenes.h"
#include "engine/element_output.h"
#include "engine/progressive_solve.h"
#include "engine/region.h"
#include "engine/scene_analysis.h"
#include "engine/scene_grouping.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

// 300 patches from 19 faces; grouping gives back one patch per wall, block face and
// light, so that the grouped scene is not the loaded one.
const std::string kSpec = "builtin:cornell";
constexpr double kMaxEdge = 0.1;

bool SameBits(double a, double b) {
    return std::bit_cast<uint64_t>(a) == std::bit_cast<uint64_t>(b);
}

bool SameBits(const rad::PatchResult& r, const double* radiosity,
              const double* variance) {
    for (int c = 0; c < 3; ++c) {
        if (!SameBits(r.radiosity[c], radiosity[c]) ||
            !SameBits(r.variance[c], variance[c]))
            return false;
    }
    return true;
}

rad::BuildOptions Build(double max_edge) {
    rad::BuildOptions b;
    b.max_edge = max_edge;
    return b;
}

// The offline side: the scene as the server loads it, grouped, and an adaptive solve on
// it with the options a request below asks for, run to its path budget.
struct LocalAdaptive {
    LocalAdaptive(uint64_t seed, uint64_t paths, size_t max_elements = 10'000)
        : loaded(rad::MakeBuiltinScene(kSpec, Build(kMaxEdge))),
          grouping(rad::GroupCoplanarPatches(loaded)),
          caster(rad::MakeEmbreeRayCaster(grouping.scene)),
          analysis(grouping.scene, *caster) {
        rad::SolveOptions o;
        o.walk.transition = rad::Transition::kContinuous;
        o.walk.seed = seed;
        o.policy = rad::PolicySpec::Parse("reflectance");
        o.stopping.max_paths = paths;
        o.adaptive.enabled = true;
        o.adaptive.max_elements = max_elements;
        tbb::task_arena(2).execute([&] {
            solve = std::make_unique<rad::ProgressiveSolve>(grouping.scene, *caster,
                                                            analysis, o);
            while (solve->StopReason(0).empty()) solve->RunBatch();
        });
    }
    const rad::ElementMesh& mesh() const { return *solve->elements(); }

    rad::Scene loaded;
    rad::Grouping grouping;
    std::unique_ptr<rad::RayCaster> caster;
    rad::SceneAnalysis analysis;
    std::unique_ptr<rad::ProgressiveSolve> solve;
};

pb::StartSolveRequest AdaptiveRequest(const std::string& scene_id, uint64_t seed,
                                      uint64_t paths, uint64_t batch_paths = 0) {
    pb::StartSolveRequest r = SolveRequest(scene_id, seed, paths, batch_paths);
    r.mutable_options()->set_transition(pb::TRANSITION_CONTINUOUS);
    r.mutable_options()->mutable_adaptive()->set_enabled(true);
    return r;
}

// Elements [0, n) of a streamed mesh are those of `mesh`: parent, patch, level, area and
// polygon, bit for bit.
void ExpectSameElements(const std::vector<pb::Element>& streamed,
                        const rad::ElementMesh& mesh, size_t n) {
    ASSERT_LE(n, streamed.size());
    ASSERT_LE(n, mesh.size());
    for (uint32_t e = 0; e < n; ++e) {
        const pb::Element& s = streamed[e];
        const rad::Element& el = mesh.element(e);
        ASSERT_EQ(s.id(), e);
        EXPECT_EQ(s.has_parent(), el.parent != rad::Element::kNone) << e;
        if (s.has_parent()) {
            EXPECT_EQ(s.parent(), el.parent) << e;
        }
        EXPECT_EQ(s.patch(), el.patch) << e;
        EXPECT_EQ(s.level(), el.level) << e;
        EXPECT_TRUE(SameBits(s.area(), el.area)) << e;
        const std::vector<rad::Vec3> polygon =
            el.empty() ? std::vector<rad::Vec3>{} : mesh.Polygon(e);
        ASSERT_EQ(size_t(s.polygon_size()), 3 * polygon.size()) << e;
        for (size_t k = 0; k < polygon.size(); ++k) {
            EXPECT_EQ(float(s.polygon(int(3 * k))), polygon[k].x) << e;
            EXPECT_EQ(float(s.polygon(int(3 * k + 1))), polygon[k].y) << e;
            EXPECT_EQ(float(s.polygon(int(3 * k + 2))), polygon[k].z) << e;
        }
    }
}

// The leaves and their values of a snapshot are the offline solve's.
void ExpectSameLeaves(const RemoteSnapshot& s, const LocalAdaptive& local) {
    ASSERT_TRUE(s.has_leaf_values);
    const std::vector<uint32_t> leaves = local.mesh().Leaves();
    ASSERT_EQ(s.leaf_ids, leaves);
    const std::vector<rad::PatchResult> results = local.solve->ElementResults();
    for (size_t k = 0; k < leaves.size(); ++k) {
        EXPECT_TRUE(SameBits(results[leaves[k]], &s.leaf_radiosity[3 * k],
                             &s.leaf_variance[3 * k]))
            << "leaf " << leaves[k];
    }
}

std::string LocalPng(const LocalAdaptive& local) {
    const std::string path = ::testing::TempDir() + "adaptive_service_test.png";
    rad::WriteElementPng(path, *local.caster, local.mesh(), local.solve->ElementResults(),
                         /*flat=*/false);
    std::ifstream in(path, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    std::filesystem::remove(path);
    return std::move(s).str();
}

// Watched from its start (created paused, resumed by the watcher), in batches smaller
// than the refinement passes' spacing: every snapshot holds the whole mesh up to its
// element count, each element came once (the assembler refuses one sent twice or out of
// order), and the final mesh, leaves, leaf values, per-patch values and the three exports
// are the offline solve's, bit for bit.
TEST(AdaptiveService, StreamedMeshAndLeafValuesEqualTheOfflineSolve) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin(kSpec, kMaxEdge);
    ASSERT_EQ(scene.patch_count(), 300u);
    const uint64_t seed = 11, paths = 300'000;
    pb::StartSolveRequest r = AdaptiveRequest(scene.scene_id(), seed, paths, 8192);
    r.set_start_paused(true);
    pb::SolveStatus st = client.StartSolve(r);
    LocalAdaptive local(seed, paths);
    ASSERT_TRUE(st.has_grouped_scene());
    EXPECT_EQ(st.grouped_scene().patch_count(), local.grouping.scene.num_patches());
    EXPECT_LT(st.grouped_scene().patch_count(), scene.patch_count());
    EXPECT_EQ(st.grouped_scene().scene_id(), scene.scene_id());
    EXPECT_EQ(st.patch_count(), local.grouping.scene.num_patches());
    EXPECT_TRUE(st.options().adaptive().enabled());
    EXPECT_EQ(st.options().adaptive().max_elements(), 10'000u);

    int snapshots = 0, grew = 0;
    uint32_t passes_before = 0;
    size_t elements_before = 0;
    RemoteSnapshot last = WatchToEnd(client, st.solve_id(), [&](const RemoteSnapshot& s) {
        if (snapshots++ == 0) {
            // The top cells, before any path.
            pb::UpdateSolveRequest resume;
            resume.set_solve_id(st.solve_id());
            resume.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
            client.UpdateSolve(resume);
        }
        const pb::Progress& p = s.head.progress();
        ASSERT_TRUE(s.elements);
        EXPECT_EQ(s.elements->size(), p.elements());
        if (snapshots > 1 && p.refinement_passes() == passes_before) {
            EXPECT_EQ(s.elements->size(), elements_before);
        }
        grew += s.elements->size() > elements_before;
        passes_before = p.refinement_passes();
        elements_before = s.elements->size();
    });
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE) << last.head.stop_reason();
    EXPECT_GE(snapshots, 3);
    EXPECT_GE(grew, 2);  // the top cells, then at least one pass's children

    const rad::ElementMesh& mesh = local.mesh();
    const pb::Progress& p = last.head.progress();
    EXPECT_EQ(p.paths(), paths);
    EXPECT_EQ(p.elements(), mesh.size());
    EXPECT_EQ(p.leaves(), mesh.num_leaves());
    EXPECT_EQ(p.refinement_passes(), mesh.passes().size() - 1);
    EXPECT_GE(p.refinement_passes(), 4u);
    ASSERT_EQ(last.elements->size(), mesh.size());
    ExpectSameElements(*last.elements, mesh, mesh.size());
    ExpectSameLeaves(last, local);
    EXPECT_TRUE(BitEqual(ToResults(last), local.solve->Results()));
    EXPECT_TRUE(last.paths.empty());

    std::ostringstream csv;
    rad::WriteElementCsv(csv, mesh, local.solve->ElementResults());
    EXPECT_EQ(client.Export(st.solve_id(), pb::EXPORT_FORMAT_CSV), csv.str());
    EXPECT_EQ(client.Export(st.solve_id(), pb::EXPORT_FORMAT_PLY),
              rad::ElementPlyBytes(mesh, local.solve->ElementResults()));
    EXPECT_EQ(client.Export(st.solve_id(), pb::EXPORT_FORMAT_PNG), LocalPng(local));
}

// A watcher that joins a running solve after some refinement passes gets the whole mesh
// as it stands in its first snapshot, then only what later passes add; one that joins
// after the end, and GetResult, get the whole final mesh with the leaf values at once.
TEST(AdaptiveService, ALateJoinerGetsTheWholeMeshFirst) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin(kSpec, kMaxEdge);
    const uint64_t seed = 12, paths = 1'000'000;
    pb::SolveStatus st =
        client.StartSolve(AdaptiveRequest(scene.scene_id(), seed, paths, 16384));
    for (;;) {
        pb::SolveStatus now = client.GetSolve(st.solve_id());
        if (now.progress().refinement_passes() >= 3 ||
            now.state() != pb::SOLVE_STATE_RUNNING)
            break;
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    LocalAdaptive local(seed, paths);
    int seen = 0;
    size_t first_size = 0;
    RemoteSnapshot last = WatchToEnd(client, st.solve_id(), [&](const RemoteSnapshot& s) {
        if (seen++ > 0) return;
        const pb::Progress& p = s.head.progress();
        EXPECT_GE(p.refinement_passes(), 3u);
        ASSERT_TRUE(s.elements);
        EXPECT_EQ(s.elements->size(), p.elements());
        first_size = s.elements->size();
        // Past the top cells: the first snapshot brought refined elements too.
        EXPECT_TRUE(std::any_of(s.elements->begin(), s.elements->end(),
                                [](const pb::Element& e) { return e.has_parent(); }));
    });
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
    ASSERT_GT(first_size, 0u);
    ExpectSameElements(*last.elements, local.mesh(), local.mesh().size());
    ExpectSameLeaves(last, local);

    int after_end = 0;
    RemoteSnapshot late =
        WatchToEnd(client, st.solve_id(), [&](const RemoteSnapshot&) { ++after_end; });
    EXPECT_EQ(after_end, 1);
    ASSERT_TRUE(late.elements);
    ASSERT_EQ(late.elements->size(), local.mesh().size());
    ExpectSameElements(*late.elements, local.mesh(), local.mesh().size());
    ExpectSameLeaves(late, local);

    grpc::ClientContext context;
    pb::GetResultRequest get;
    get.set_solve_id(st.solve_id());
    auto reader = client.stub().GetResult(&context, get);
    rad::cli::SnapshotAssembler assembler;
    pb::SolveUpdate u;
    bool complete = false;
    while (reader->Read(&u)) complete = assembler.Add(u) || complete;
    ASSERT_TRUE(reader->Finish().ok());
    ASSERT_TRUE(complete);
    ASSERT_TRUE(assembler.snapshot().elements);
    EXPECT_EQ(assembler.snapshot().elements->size(), local.mesh().size());
    ExpectSameLeaves(assembler.snapshot(), local);
}

// With 50 values a message, every part carries one kind of data, in the order per-patch
// values, elements, leaf values; at most 50 patches, 50 leaves, or elements of weight
// (2 + vertices) at most 50 and so at most 24 bytes a unit; every element comes once, and
// the parts put together are the whole snapshot. A watcher that selects `none` gets no
// elements and no values.
TEST(AdaptiveService, PartsKeepToTheMessageLimit) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin(kSpec, kMaxEdge);
    pb::SolveStatus st =
        client.StartSolve(AdaptiveRequest(scene.scene_id(), 13, 300'000));
    ASSERT_EQ(WatchToEnd(client, st.solve_id(), {}, false).head.state(),
              pb::SOLVE_STATE_DONE);
    const pb::Progress progress = client.GetSolve(st.solve_id()).progress();
    const uint64_t patches = st.patch_count();
    constexpr uint32_t kPer = 50;

    pb::WatchSolveRequest w;
    w.set_solve_id(st.solve_id());
    w.set_max_patches_per_message(kPer);
    grpc::ClientContext context;
    auto reader = client.stub().WatchSolve(&context, w);
    rad::cli::SnapshotAssembler assembler;
    pb::SolveUpdate u;
    uint32_t parts = 0, part_count = 0;
    int kind_before = 0;
    uint64_t patch_values = 0, elements = 0, leaves = 0;
    while (reader->Read(&u)) {
        EXPECT_EQ(u.part_index(), parts++);
        part_count = u.part_count();
        EXPECT_TRUE(u.has_patches());
        EXPECT_TRUE(u.has_leaf_values());
        const int kinds =
            (u.radiosity_size() > 0) + (u.elements_size() > 0) + (u.leaf_ids_size() > 0);
        EXPECT_EQ(kinds, 1) << "part " << u.part_index();
        const int kind = u.radiosity_size() > 0 ? 1 : u.elements_size() > 0 ? 2 : 3;
        EXPECT_GE(kind, kind_before);
        kind_before = kind;
        EXPECT_LE(u.radiosity_size(), int(3 * kPer));
        EXPECT_LE(u.leaf_ids_size(), int(kPer));
        EXPECT_EQ(u.leaf_offset(), kind == 3 ? leaves : 0);
        uint64_t weight = 0, bytes = 0;
        for (const pb::Element& e : u.elements()) {
            weight += 2 + e.polygon_size() / 3;
            bytes += e.ByteSizeLong() + 3;  // the field's tag and length
        }
        if (u.elements_size() > 1) {
            EXPECT_LE(weight, kPer);
        }
        EXPECT_LE(bytes, 24 * std::max<uint64_t>(weight, kPer));
        patch_values += uint64_t(u.radiosity_size() / 3);
        elements += uint64_t(u.elements_size());
        leaves += uint64_t(u.leaf_ids_size());
        EXPECT_LT(u.ByteSizeLong(), size_t(4) << 20);
        assembler.Add(u);
    }
    ASSERT_TRUE(reader->Finish().ok());
    EXPECT_EQ(parts, part_count);
    EXPECT_EQ(patch_values, patches);
    EXPECT_EQ(elements, progress.elements());
    EXPECT_EQ(leaves, progress.leaves());
    EXPECT_GT(part_count, (patches + kPer - 1) / kPer + (leaves + kPer - 1) / kPer + 1);

    // The same snapshot in default parts.
    RemoteSnapshot whole = WatchToEnd(client, st.solve_id());
    const RemoteSnapshot& cut = assembler.snapshot();
    ASSERT_TRUE(whole.elements && cut.elements);
    ASSERT_EQ(whole.elements->size(), cut.elements->size());
    for (size_t e = 0; e < whole.elements->size(); ++e) {
        EXPECT_EQ((*whole.elements)[e].SerializeAsString(),
                  (*cut.elements)[e].SerializeAsString());
    }
    EXPECT_EQ(whole.leaf_ids, cut.leaf_ids);
    EXPECT_EQ(whole.leaf_radiosity, cut.leaf_radiosity);
    EXPECT_EQ(whole.radiosity, cut.radiosity);

    RemoteSnapshot none = WatchToEnd(client, st.solve_id(), {}, /*patches=*/false);
    EXPECT_FALSE(none.has_patches);
    EXPECT_FALSE(none.has_leaf_values);
    EXPECT_FALSE(none.elements);
    EXPECT_EQ(none.head.progress().elements(), progress.elements());
}

// The grouped scene is built once per scene, shared by concurrent adaptive solves, and
// counted in the scene's memory; the region of interest is read on it; a prediction is
// unavailable and says why; an unset transition means continuous; max_elements is capped
// by the server's patch limit.
TEST(AdaptiveService, GroupedSceneIsSharedAndPerPatchExtrasAreOfIt) {
    Limits limits = TestLimits();
    limits.max_patches = 4000;
    TestServer server(limits);
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin(kSpec, kMaxEdge);
    const uint64_t bytes_before = scene.memory_bytes();

    pb::SolveStatus a, b;
    {
        pb::StartSolveRequest r = AdaptiveRequest(scene.scene_id(), 1, 100'000);
        r.mutable_options()->set_region("material:light");
        r.mutable_options()->mutable_adaptive()->set_max_elements(1'000'000);
        r.set_predict(true);
        std::thread other([&] { b = client.StartSolve(r); });
        r.mutable_options()->set_transition(pb::TRANSITION_UNSPECIFIED);
        a = client.StartSolve(r);
        other.join();
    }
    for (const pb::SolveStatus* s : {&a, &b}) {
        EXPECT_EQ(s->options().transition(), pb::TRANSITION_CONTINUOUS);
        EXPECT_EQ(s->options().adaptive().max_elements(), 4000u);
        EXPECT_EQ(s->progress().prediction().state(), pb::Prediction::STATE_UNAVAILABLE);
        EXPECT_NE(s->progress().prediction().note().find("adaptive"), std::string::npos)
            << s->progress().prediction().note();
    }
    // One build: the same object, so the same build time.
    EXPECT_EQ(a.grouped_scene().load_seconds(), b.grouped_scene().load_seconds());
    EXPECT_GE(client.GetScene(scene.scene_id()).memory_bytes(),
              bytes_before + a.grouped_scene().memory_bytes());
    EXPECT_GT(a.grouped_scene().memory_bytes(), 0u);

    LocalAdaptive local(1, 100'000, 4000);
    const size_t light_patches =
        rad::ParseRegion(local.grouping.scene, "material:light").patches.size();
    for (const pb::SolveStatus* s : {&a, &b}) {
        RemoteSnapshot last = WatchToEnd(client, s->solve_id());
        ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
        EXPECT_EQ(last.head.progress().region_patches(), light_patches);
        EXPECT_EQ(last.head.progress().prediction().state(),
                  pb::Prediction::STATE_UNAVAILABLE);
        EXPECT_EQ(last.head.progress().observed_area_variance(), 0);
        ExpectSameLeaves(last, local);
    }
}

}  // namespace
}  // namespace rad::service::testing
