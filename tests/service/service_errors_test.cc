// File: tests/service/service_errors_test.cc
// Every error the API promises, with its code and a message a user can act on, plus the
// standard health service and server reflection.

#include <grpcpp/generic/generic_stub.h>
#include <gtest/gtest.h>

#include <cmath>
#include <thread>

#include "service_test_util.h"

namespace rad::service::testing {
namespace {

using grpc::StatusCode;

bool Contains(const std::string& text, const std::string& part) {
    return text.find(part) != std::string::npos;
}

TEST(Errors, InvalidArgumentNamesWhatIsWrong) {
    TestServer server;
    RemoteClient client = server.Tcp();
    std::string m;

    // A bad scene: the message names the file, the line and the value.
    const std::string bad_mtl =
        "newmtl wall\nKd 1.5 0.5 0.5\nnewmtl light\nKd 0.3 0.3 0.3\nKe 1 1 1\n";
    EXPECT_EQ(CodeOf(
                  [&] {
                      client.UploadText("room.obj", ReadTestFile("room.obj"),
                                        {{"room.mtl", bad_mtl}}, 0);
                  },
                  &m),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "room.mtl:1") && Contains(m, "Kd") && Contains(m, "1.5"))
        << m;
    // A material library that was not uploaded.
    EXPECT_EQ(
        CodeOf([&] { client.UploadText("room.obj", ReadTestFile("room.obj"), {}, 0); },
               &m),
        StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "room.mtl") && Contains(m, "not uploaded")) << m;
    // A stream that does not start with its header.
    {
        grpc::ClientContext context;
        pb::SceneInfo info;
        auto writer = client.stub().UploadScene(&context, &info);
        pb::UploadSceneRequest r;
        r.mutable_chunk()->set_file("a.obj");
        r.mutable_chunk()->set_data("v 0 0 0\n");
        writer->Write(r);
        writer->WritesDone();
        grpc::Status status = writer->Finish();
        EXPECT_EQ(status.error_code(), StatusCode::INVALID_ARGUMENT);
        EXPECT_TRUE(Contains(status.error_message(), "header")) << status.error_message();
    }
    EXPECT_EQ(CodeOf([&] { client.LoadBuiltin("builtin:cornell", -1); }, &m),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "max_edge")) << m;

    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    auto start = [&](auto&& edit) {
        pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 1, 1000);
        edit(r);
        return CodeOf([&] { client.StartSolve(r); }, &m);
    };
    EXPECT_EQ(
        start([](auto& r) { r.mutable_options()->set_batch_paths(uint64_t(1) << 40); }),
        StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "batch_paths 1099511627776")) << m;
    EXPECT_EQ(start([](auto& r) { r.mutable_options()->set_threads(5000); }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "threads 5000")) << m;
    // Quasi-random paths are for shooting; a sampler the server does not know.
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
                  r.mutable_options()->set_sampler(pb::SAMPLER_RQMC);
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "options.sampler") && Contains(m, "shooting only")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->set_sampler(static_cast<pb::Sampler>(9));
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "options.sampler: unknown value 9")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->mutable_policy()->set_spec("constant:2");
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "constant:2")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->mutable_policy()->set_spec("file:/etc/passwd");
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "reads no client files")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->mutable_policy()->set_spec("");
                  r.mutable_options()->mutable_policy()->add_alpha(0.5f);
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "1 values") && Contains(m, "19 patches")) << m;
    EXPECT_EQ(
        start([](auto& r) { r.mutable_options()->set_estimator(pb::Estimator(9)); }),
        StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "estimator")) << m;
    EXPECT_EQ(start([](auto& r) { r.mutable_stopping()->set_max_seconds(-1); }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "max_seconds")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
                  r.mutable_stopping()->set_max_paths(10);
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "at least 19")) << m;
    EXPECT_EQ(start([](auto& r) { r.mutable_options()->set_light_sampling(true); }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "light_sampling") && Contains(m, "shooting")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
                  r.mutable_options()->set_light_sampling(true);
              }),
              StatusCode::OK);
    // Region-of-interest policies: the server reads no result files, and a region must
    // exist. (A radiosity-driven policy without a file is fine: the solve starts with a
    // pilot, as offline.)
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->mutable_policy()->set_spec("radiosity-driven");
              }),
              StatusCode::OK);
    EXPECT_EQ(
        start([](auto& r) {
            r.mutable_options()->mutable_policy()->set_spec("radiosity-driven:b.csv");
        }),
        StatusCode::INVALID_ARGUMENT);
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->mutable_policy()->set_spec(
                      "importance-driven:patches:99");
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "99")) << m;

    pb::SolveStatus st = client.StartSolve(SolveRequest(scene.scene_id(), 1, 1000));
    pb::WatchSolveRequest w;
    w.set_solve_id(st.solve_id());
    w.mutable_patches()->add_indices(19);
    EXPECT_EQ(CodeOf([&] { client.Watch(w, [](auto&) { return true; }); }, &m),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "patch 19")) << m;
    pb::UpdateSolveRequest nothing;
    nothing.set_solve_id(st.solve_id());
    EXPECT_EQ(CodeOf([&] { client.UpdateSolve(nothing); }, &m),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "nothing to change")) << m;
    pb::UpdateSolveRequest shoot_with_light;
    shoot_with_light.set_solve_id(st.solve_id());
    shoot_with_light.mutable_walk()->set_estimator(pb::ESTIMATOR_SHOOTING);
    shoot_with_light.mutable_walk()->set_light_sampling(true);
    EXPECT_EQ(CodeOf([&] { client.UpdateSolve(shoot_with_light); }, &m),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "walk.light_sampling") && Contains(m, "shooting")) << m;
}

// Adaptive requests the engine cannot take are refused at StartSolve, naming the field;
// per-patch values are of the grouped scene, and the refusal says so; walk changes that
// leave shooting with continuous transitions are refused; the server goes on serving.
TEST(Errors, BadAdaptiveRequestsNameTheFieldAndTheServerGoesOn) {
    TestServer server;
    RemoteClient client = server.Tcp();
    std::string m;
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0.1);
    ASSERT_EQ(scene.patch_count(), 300u);
    auto start = [&](auto&& edit) {
        pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 1, 20'000);
        r.mutable_options()->set_transition(pb::TRANSITION_CONTINUOUS);
        r.mutable_options()->mutable_adaptive()->set_enabled(true);
        edit(r);
        return CodeOf([&] { client.StartSolve(r); }, &m);
    };
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "options.adaptive needs options.estimator shooting")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->set_transition(pb::TRANSITION_DISCRETE);
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "options.adaptive needs options.transition continuous")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->mutable_adaptive()->set_min_edge(std::nan(""));
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "options.adaptive.min_edge") && Contains(m, "nan")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->mutable_adaptive()->set_initial_edge(-0.5);
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "options.adaptive.initial_edge") && Contains(m, "-0.5")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->mutable_adaptive()->set_target_error(INFINITY);
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "options.adaptive.target_error")) << m;
    EXPECT_EQ(start([](auto& r) {
                  r.mutable_options()->mutable_adaptive()->set_enabled(false);
                  r.mutable_options()->mutable_adaptive()->set_max_elements(500);
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "options.adaptive") && Contains(m, "enabled")) << m;
    // One alpha per loaded patch does not fit the grouped scene the solve runs on.
    EXPECT_EQ(start([](auto& r) {
                  auto* p = r.mutable_options()->mutable_policy();
                  p->set_spec("");
                  for (int i = 0; i < 300; ++i) p->add_alpha(0.9f);
              }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "300 values") && Contains(m, "grouped scene")) << m;

    // Still serving: a good adaptive solve runs, and refuses walk changes it cannot take.
    pb::StartSolveRequest good = SolveRequest(scene.scene_id(), 2, 0, 8192);
    good.mutable_options()->mutable_adaptive()->set_enabled(true);
    good.set_start_paused(true);
    pb::SolveStatus st = client.StartSolve(good);
    EXPECT_EQ(st.options().transition(), pb::TRANSITION_CONTINUOUS);
    auto refine = [&](auto&& edit) {
        pb::UpdateSolveRequest u;
        u.set_solve_id(st.solve_id());
        edit(*u.mutable_walk());
        return CodeOf([&] { client.UpdateSolve(u); }, &m);
    };
    EXPECT_EQ(refine([](auto& w) { w.set_estimator(pb::ESTIMATOR_GATHERING); }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "walk.estimator") && Contains(m, "adaptive")) << m;
    EXPECT_EQ(refine([](auto& w) { w.set_transition(pb::TRANSITION_DISCRETE); }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "walk.transition") && Contains(m, "adaptive")) << m;
    EXPECT_EQ(refine([](auto& w) { w.set_region("patches:200"); }),
              StatusCode::INVALID_ARGUMENT);
    EXPECT_TRUE(Contains(m, "walk.region") && Contains(m, "grouped scene")) << m;
    pb::UpdateSolveRequest go;
    go.set_solve_id(st.solve_id());
    go.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    go.set_max_paths(50'000);
    client.UpdateSolve(go);
    RemoteSnapshot last = WatchToEnd(client, st.solve_id(), {}, false);
    EXPECT_EQ(last.head.state(), pb::SOLVE_STATE_DONE) << last.head.stop_reason();
    EXPECT_GT(last.head.progress().leaves(), 0u);
    EXPECT_EQ(client.ListScenes().size(), 1u);
}

TEST(Errors, NotFoundForUnknownIds) {
    TestServer server;
    RemoteClient client = server.Tcp();
    std::string m;
    EXPECT_EQ(CodeOf([&] { client.GetScene("scene-99"); }, &m), StatusCode::NOT_FOUND);
    EXPECT_TRUE(Contains(m, "scene-99")) << m;
    EXPECT_EQ(CodeOf([&] { client.DeleteScene("nonsense"); }), StatusCode::NOT_FOUND);
    EXPECT_EQ(CodeOf([&] { client.StartSolve(SolveRequest("scene-7", 1, 100)); }),
              StatusCode::NOT_FOUND);
    EXPECT_EQ(CodeOf([&] { client.GetSolve("solve-3"); }, &m), StatusCode::NOT_FOUND);
    EXPECT_TRUE(Contains(m, "solve-3")) << m;
    EXPECT_EQ(CodeOf([&] { client.CancelSolve("solve-3"); }), StatusCode::NOT_FOUND);
    EXPECT_EQ(CodeOf([&] { client.GetResult("solve-3"); }), StatusCode::NOT_FOUND);
    EXPECT_EQ(CodeOf([&] { client.Export("solve-3", pb::EXPORT_FORMAT_CSV); }),
              StatusCode::NOT_FOUND);
    pb::WatchSolveRequest w;
    w.set_solve_id("solve-3");
    EXPECT_EQ(CodeOf([&] { client.Watch(w, [](auto&) { return true; }); }),
              StatusCode::NOT_FOUND);
    EXPECT_EQ(CodeOf([&] { client.LoadBuiltin("builtin:teapot", 0); }, &m),
              StatusCode::NOT_FOUND);
    EXPECT_TRUE(Contains(m, "teapot")) << m;
}

TEST(Errors, ResourceExhaustedPastEachLimit) {
    Limits limits = TestLimits();
    limits.max_scene_bytes = 1000;
    limits.max_patches = 500;
    limits.max_scenes = 2;
    limits.max_active_solves = 1;
    TestServer server(limits);
    RemoteClient client = server.Tcp();
    std::string m;
    const std::string big(2000, '#');
    EXPECT_EQ(CodeOf([&] { client.UploadText("big.obj", big, {}, 0, 256); }, &m),
              StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_TRUE(Contains(m, "--max-scene-bytes")) << m;
    EXPECT_EQ(CodeOf([&] { client.LoadBuiltin("builtin:cornell", 0.05); }, &m),
              StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_TRUE(Contains(m, "--max-patches")) << m;

    pb::SceneInfo a = client.LoadBuiltin("builtin:cornell", 0);
    client.LoadBuiltin("builtin:furnace", 0);
    EXPECT_EQ(CodeOf([&] { client.LoadBuiltin("builtin:box", 0); }, &m),
              StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_TRUE(Contains(m, "--max-scenes")) << m;

    pb::StartSolveRequest r = SolveRequest(a.scene_id(), 1, 0);
    r.set_start_paused(true);
    pb::SolveStatus first = client.StartSolve(r);
    EXPECT_EQ(CodeOf([&] { client.StartSolve(r); }, &m), StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_TRUE(Contains(m, "--max-solves")) << m;
    // A finished solve frees its slot.
    client.CancelSolve(first.solve_id());
    WatchToEnd(client, first.solve_id(), {}, false);
    EXPECT_EQ(CodeOf([&] { client.StartSolve(r); }), StatusCode::OK);
}

TEST(Errors, FailedPreconditionForIllegalStateChanges) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    std::string m;
    auto act = [&](const std::string& id, pb::UpdateSolveRequest::Action a) {
        pb::UpdateSolveRequest u;
        u.set_solve_id(id);
        u.set_action(a);
        return CodeOf([&] { client.UpdateSolve(u); }, &m);
    };
    pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 1, 0);
    r.set_start_paused(true);
    pb::SolveStatus paused = client.StartSolve(r);
    EXPECT_EQ(act(paused.solve_id(), pb::UpdateSolveRequest::ACTION_PAUSE),
              StatusCode::FAILED_PRECONDITION);
    EXPECT_TRUE(Contains(m, "already paused")) << m;
    EXPECT_EQ(CodeOf([&] { client.DeleteSolve(paused.solve_id()); }, &m),
              StatusCode::FAILED_PRECONDITION);
    EXPECT_TRUE(Contains(m, "still active")) << m;
    EXPECT_EQ(act(paused.solve_id(), pb::UpdateSolveRequest::ACTION_RESUME),
              StatusCode::OK);
    // Running now (or about to be): resuming again is illegal.
    EXPECT_EQ(act(paused.solve_id(), pb::UpdateSolveRequest::ACTION_RESUME),
              StatusCode::FAILED_PRECONDITION);
    EXPECT_TRUE(Contains(m, "not paused")) << m;
    client.CancelSolve(paused.solve_id());

    pb::SolveStatus done = client.StartSolve(SolveRequest(scene.scene_id(), 1, 1000));
    ASSERT_EQ(WatchToEnd(client, done.solve_id(), {}, false).head.state(),
              pb::SOLVE_STATE_DONE);
    EXPECT_EQ(act(done.solve_id(), pb::UpdateSolveRequest::ACTION_RESUME),
              StatusCode::FAILED_PRECONDITION);
    EXPECT_TRUE(Contains(m, "has finished (DONE)")) << m;
    EXPECT_EQ(CodeOf([&] { client.CancelSolve(done.solve_id()); }, &m),
              StatusCode::FAILED_PRECONDITION);
    pb::UpdateSolveRequest policy;
    policy.set_solve_id(done.solve_id());
    policy.mutable_policy()->set_spec("constant:0.8");
    EXPECT_EQ(CodeOf([&] { client.UpdateSolve(policy); }),
              StatusCode::FAILED_PRECONDITION);
    EXPECT_EQ(CodeOf([&] { client.DeleteSolve(done.solve_id()); }), StatusCode::OK);
    EXPECT_EQ(CodeOf([&] { client.GetSolve(done.solve_id()); }), StatusCode::NOT_FOUND);
}

// A radiosity-driven switch follows the solve's estimate; with no samples yet there is
// nothing to follow, so the solve keeps its policy and its next update says why.
TEST(Errors, RadiosityDrivenWithoutSamplesIsNotAppliedAndSaysWhy) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 1, 0);
    r.set_start_paused(true);
    pb::SolveStatus st = client.StartSolve(r);
    pb::UpdateSolveRequest u;
    u.set_solve_id(st.solve_id());
    u.mutable_policy()->set_spec("radiosity-driven");
    EXPECT_EQ(CodeOf([&] { client.UpdateSolve(u); }), StatusCode::OK);
    pb::WatchSolveRequest w;
    w.set_solve_id(st.solve_id());
    std::string warning;
    RemoteSnapshot s = client.Watch(w, [&](const RemoteSnapshot& s) {
        for (const auto& e : s.head.events()) {
            if (e.kind() == pb::EVENT_KIND_WARNING) warning = e.description();
        }
        return warning.empty();
    });
    EXPECT_TRUE(Contains(warning, "radiosity-driven not applied")) << warning;
    EXPECT_EQ(s.head.state(), pb::SOLVE_STATE_PAUSED);
    EXPECT_EQ(s.head.progress().policy_epoch(), 0u);
    EXPECT_EQ(s.head.progress().policy(), "reflectance");
    client.CancelSolve(st.solve_id());
}

// A deleted scene disappears from the store but lives on in the solve that holds it.
TEST(Scenes, ListDescribeDeleteAndAScenesLifetime) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo a = client.LoadBuiltin("builtin:cornell", 0.1);
    pb::SceneInfo b = UploadRoom(client, 0);
    EXPECT_EQ(a.name(), "builtin:cornell");
    EXPECT_GT(a.memory_bytes(), 0u);
    EXPECT_EQ(a.total_power_size(), 3);
    EXPECT_NEAR(a.bounds_max().y(), 0.5488, 1e-6);
    ASSERT_EQ(client.ListScenes().size(), 2u);
    EXPECT_EQ(client.ListScenes()[1].scene_id(), b.scene_id());

    pb::StartSolveRequest r = SolveRequest(a.scene_id(), 1, 0);
    r.set_start_paused(true);
    pb::SolveStatus st = client.StartSolve(r);
    EXPECT_EQ(client.GetScene(a.scene_id()).solves(), 1u);
    client.DeleteScene(a.scene_id());
    EXPECT_EQ(CodeOf([&] { client.GetScene(a.scene_id()); }), StatusCode::NOT_FOUND);
    ASSERT_EQ(client.ListScenes().size(), 1u);
    // The solve still runs on it and exports it.
    pb::UpdateSolveRequest u;
    u.set_solve_id(st.solve_id());
    u.set_max_paths(20'000);
    u.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    client.UpdateSolve(u);
    EXPECT_EQ(WatchToEnd(client, st.solve_id(), {}, false).head.state(),
              pb::SOLVE_STATE_DONE);
    EXPECT_FALSE(client.Export(st.solve_id(), pb::EXPORT_FORMAT_CSV).empty());
    EXPECT_EQ(client.ListSolves().size(), 1u);
}

TEST(Server, HealthServiceAndReflectionAreOn) {
    TestServer server;
    RemoteClient client = server.Tcp();
    std::string text;
    EXPECT_TRUE(client.Healthy(5, &text));
    EXPECT_EQ(text, "SERVING");

    // Reflection, spoken raw: ServerReflectionRequest{list_services: ""} is field 7, an
    // empty string (bytes 0x3a 0x00); the answer names the services.
    grpc::GenericStub generic(client.channel());
    grpc::ClientContext context;
    grpc::CompletionQueue cq;
    auto call = generic.PrepareCall(
        &context, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
    void* tag;
    bool ok;
    call->StartCall(reinterpret_cast<void*>(1));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    const char request[] = {0x3a, 0x00};
    grpc::Slice slice(request, sizeof request);
    grpc::ByteBuffer out(&slice, 1);
    call->Write(out, reinterpret_cast<void*>(2));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    grpc::ByteBuffer in;
    call->Read(&in, reinterpret_cast<void*>(3));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    std::vector<grpc::Slice> slices;
    ASSERT_TRUE(in.Dump(&slices).ok());
    std::string answer;
    for (const auto& s : slices)
        answer.append(reinterpret_cast<const char*>(s.begin()), s.size());
    EXPECT_TRUE(Contains(answer, "radiosity.v1.RadiosityService")) << answer;
    EXPECT_TRUE(Contains(answer, "grpc.health.v1.Health")) << answer;
    context.TryCancel();
    grpc::Status status;
    call->Finish(&status, reinterpret_cast<void*>(4));
    while (cq.Next(&tag, &ok)) {
        if (tag == reinterpret_cast<void*>(4)) break;
    }
    cq.Shutdown();
    while (cq.Next(&tag, &ok)) {
    }
    server.server().Shutdown(1);
    EXPECT_FALSE(client.Healthy(1, &text));
}

}  // namespace
}  // namespace rad::service::testing
