// File: tests/service/hardening_test.cc
// A server one can leave running (issue 12): bearer tokens and TLS, the health service
// for the API's own name, finished solves kept to --max-finished-solves, the keepalive
// policy that lets a quiet watch stream live, deadlines, the server's worker threads
// bounded by --threads however many solves run, and uploads' limits (bytes together,
// idle timeout, uploads per connection).

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <thread>

#include "grpc/health/v1/health.grpc.pb.h"
#include "service/error_status.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

using grpc::StatusCode;
using rad::cli::ChannelSecurity;
namespace health = grpc::health::v1;

const std::string kTlsDir = std::string(RADIOSITY_SERVICE_TEST_DATA) + "/tls";

bool Contains(const std::string& text, const std::string& part) {
    return text.find(part) != std::string::npos;
}

std::unique_ptr<RadiosityServer> StartServer(ServerOptions options) {
    options.listen = "127.0.0.1:0";
    if (options.limits.threads == 0) options.limits = TestLimits();
    return std::make_unique<RadiosityServer>(options);
}

// The grpc.health.v1 answer for `service`, or the call's failure code.
StatusCode HealthOf(const std::shared_ptr<grpc::Channel>& channel,
                    const std::string& service, health::HealthCheckResponse* response) {
    auto stub = health::Health::NewStub(channel);
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    health::HealthCheckRequest request;
    request.set_service(service);
    return stub->Check(&context, request, response).error_code();
}

TEST(Health, AnswersForTheServerAndForTheApisServiceName) {
    TestServer server;
    RemoteClient client = server.Tcp();
    health::HealthCheckResponse r;
    EXPECT_EQ(HealthOf(client.channel(), "", &r), StatusCode::OK);
    EXPECT_EQ(r.status(), health::HealthCheckResponse::SERVING);
    EXPECT_EQ(HealthOf(client.channel(), "radiosity.v1.RadiosityService", &r),
              StatusCode::OK);
    EXPECT_EQ(r.status(), health::HealthCheckResponse::SERVING);
    EXPECT_EQ(HealthOf(client.channel(), "no.such.Service", &r), StatusCode::NOT_FOUND);
}

TEST(Auth, CallsNeedTheBearerTokenAndHealthChecksDoNot) {
    ServerOptions options;
    options.auth_token = "correct horse battery staple";
    auto server = StartServer(options);
    const std::string address = server->address();
    std::string m;

    RemoteClient none(address);
    EXPECT_EQ(CodeOf([&] { none.ListScenes(); }, &m), StatusCode::UNAUTHENTICATED);
    EXPECT_TRUE(Contains(m, "authorization: Bearer") && Contains(m, "--auth-token-file"))
        << m;
    EXPECT_EQ(CodeOf([&] { none.LoadBuiltin("builtin:cornell", 0); }),
              StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(CodeOf([&] { UploadRoom(none, 0); }), StatusCode::UNAUTHENTICATED);
    pb::WatchSolveRequest w;
    w.set_solve_id("solve-1");
    EXPECT_EQ(CodeOf([&] { none.Watch(w, [](auto&) { return true; }); }),
              StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(CodeOf([&] { none.Export("solve-1", pb::EXPORT_FORMAT_CSV); }),
              StatusCode::UNAUTHENTICATED);
    // Health checks stay open, for load balancers and orchestrators.
    std::string text;
    EXPECT_TRUE(none.Healthy(5, &text)) << text;

    ChannelSecurity wrong;
    wrong.token = "correct horse battery stapler";
    RemoteClient bad(address, wrong);
    EXPECT_EQ(CodeOf([&] { bad.ListScenes(); }), StatusCode::UNAUTHENTICATED);
    wrong.token = "correct horse battery stapl";
    RemoteClient shorter(address, wrong);
    EXPECT_EQ(CodeOf([&] { shorter.ListScenes(); }), StatusCode::UNAUTHENTICATED);

    ChannelSecurity right;
    right.token = options.auth_token;
    RemoteClient good(address, right);
    pb::SceneInfo scene = good.LoadBuiltin("builtin:cornell", 0);
    pb::SolveStatus st = good.StartSolve(SolveRequest(scene.scene_id(), 1, 1000));
    EXPECT_EQ(WatchToEnd(good, st.solve_id(), {}, false).head.state(),
              pb::SOLVE_STATE_DONE);
    EXPECT_EQ(UploadRoom(good, 0).name(), "room.obj");
    EXPECT_EQ(good.ListScenes().size(), 2u);
}

TEST(Tls, TheRightCaConnectsAndTheWrongCaOrPlaintextDoNot) {
    ServerOptions options;
    options.tls_cert_file = kTlsDir + "/server.crt";
    options.tls_key_file = kTlsDir + "/server.key";
    auto server = StartServer(options);
    const std::string address = "localhost:" + std::to_string(server->port());

    ChannelSecurity tls;
    tls.tls_ca_file = kTlsDir + "/server.crt";
    RemoteClient good(address, tls);
    std::string text;
    EXPECT_TRUE(good.Healthy(5, &text)) << text;
    EXPECT_EQ(good.LoadBuiltin("builtin:cornell", 0).patch_count(), 19u);

    ChannelSecurity other;
    other.tls_ca_file = kTlsDir + "/other_ca.crt";
    RemoteClient untrusting(address, other);
    EXPECT_EQ(CodeOf([&] { untrusting.ListScenes(); }), StatusCode::UNAVAILABLE);

    RemoteClient plaintext(address);
    EXPECT_EQ(CodeOf([&] { plaintext.ListScenes(); }), StatusCode::UNAVAILABLE);
    EXPECT_FALSE(plaintext.Healthy(2, &text));
}

TEST(Tls, ACertificateWithoutItsKeyIsRefused) {
    ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.tls_cert_file = kTlsDir + "/server.crt";
    try {
        RadiosityServer server(options);
        FAIL() << "started without --tls-key";
    } catch (const rad::Error& e) {
        EXPECT_TRUE(Contains(e.what(), "--tls-cert and --tls-key")) << e.what();
    }
    options.tls_key_file = kTlsDir + "/missing.key";
    try {
        RadiosityServer server(options);
        FAIL() << "started with a key file that does not exist";
    } catch (const rad::Error& e) {
        EXPECT_TRUE(Contains(e.what(), "--tls-key") && Contains(e.what(), "missing.key"))
            << e.what();
    }
}

// Defect 7: the third-party Cornell box's warped wall shows in SceneInfo.warnings.
TEST(Scenes, AnUploadedWarpedWallIsReportedInTheScenesWarnings) {
    TestServer server;
    RemoteClient client = server.Tcp();
    const std::string data = std::string(RADIOSITY_SERVICE_TEST_DATA) + "/../../data";
    pb::SceneInfo scene = client.UploadObj(data + "/CornellBox-Original.obj", 0);
    ASSERT_EQ(scene.warnings_size(), 1);
    EXPECT_TRUE(Contains(scene.warnings(0), "not planar within 0.1%"))
        << scene.warnings(0);
    EXPECT_EQ(client.LoadBuiltin("builtin:cornell", 0).warnings_size(), 0);
}

// Defect 5 (in part): the size limit was per upload, with no cap over concurrent ones.
// Open uploads together may hold at most --max-upload-bytes; one past it is refused, and
// the bytes come back when an upload ends.
TEST(Uploads, ConcurrentUploadsShareOneByteLimit) {
    Limits limits = TestLimits();
    limits.max_scene_bytes = 1000;
    limits.max_upload_bytes_in_flight = 1500;
    TestServer server(limits);
    RemoteClient a = server.Tcp(), b = server.Tcp();
    auto open_upload = [](RemoteClient& c, grpc::ClientContext* context,
                          pb::SceneInfo* info) {
        auto writer = c.stub().UploadScene(context, info);
        pb::UploadSceneRequest r;
        r.mutable_header()->set_obj_file("a.obj");
        writer->Write(r);
        r.Clear();
        r.mutable_chunk()->set_file("a.obj");
        r.mutable_chunk()->set_data(std::string(800, '#'));
        writer->Write(r);
        return writer;
    };
    grpc::ClientContext ca, cb;
    pb::SceneInfo ia, ib;
    auto first = open_upload(a, &ca, &ia);
    // The first upload's chunk has arrived once the store holds it.
    for (int i = 0; i < 200 && server.server().service().upload_bytes_in_flight() < 800;
         ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    ASSERT_EQ(server.server().service().upload_bytes_in_flight(), 800u);
    auto second = open_upload(b, &cb, &ib);
    second->WritesDone();
    grpc::Status refused = second->Finish();
    EXPECT_EQ(refused.error_code(), StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_TRUE(Contains(refused.error_message(), "--max-upload-bytes"))
        << refused.error_message();
    first->WritesDone();
    EXPECT_EQ(first->Finish().error_code(), StatusCode::INVALID_ARGUMENT);  // not an OBJ
    EXPECT_EQ(server.server().service().upload_bytes_in_flight(), 0u);
    EXPECT_EQ(UploadRoom(b, 0).name(), "room.obj");
    EXPECT_EQ(server.server().service().upload_bytes_in_flight(), 0u);
}

// Defect 5 (in part): an upload that went quiet was kept open for ever with what it held.
// One that sends nothing for --upload-idle-timeout ends DEADLINE_EXCEEDED naming the
// flag, and its bytes come back; one that keeps sending is not ended.
TEST(Uploads, AQuietUploadEndsAfterTheIdleTimeout) {
    Limits limits = TestLimits();
    // Ten times the gap between chunks: under TSan on a loaded machine a 0.3 s timeout
    // against 0.1 s gaps ended the upload while it was sending in 1 run of 8.
    limits.upload_idle_seconds = 1.0;
    TestServer server(limits);
    RemoteClient client = server.Tcp();
    // The connection and the server's first call made before the upload starts, so that
    // the idle time measured is between its chunks: under TSan a first call's set-up
    // alone took longer than the timeout.
    EXPECT_TRUE(client.ListScenes().empty());
    grpc::ClientContext context;
    pb::SceneInfo info;
    auto writer = client.stub().UploadScene(&context, &info);
    pb::UploadSceneRequest r;
    r.mutable_header()->set_obj_file("a.obj");
    ASSERT_TRUE(writer->Write(r));
    r.Clear();
    r.mutable_chunk()->set_file("a.obj");
    r.mutable_chunk()->set_data(std::string(1000, '#'));
    // Chunks every 0.1 s for 2 s keep it open (twice the timeout).
    for (int i = 0; i < 20; ++i) {
        ASSERT_TRUE(writer->Write(r)) << "ended while it was sending";
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    EXPECT_EQ(server.server().service().upload_bytes_in_flight(), 20000u);
    const auto t0 = std::chrono::steady_clock::now();
    grpc::Status status = writer->Finish();  // sends nothing more
    const double waited =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_EQ(status.error_code(), StatusCode::DEADLINE_EXCEEDED) << status.error_message();
    EXPECT_TRUE(Contains(status.error_message(), "--upload-idle-timeout"))
        << status.error_message();
    EXPECT_GT(waited, 0.5);  // its last chunk came 0.1 s before
    EXPECT_LT(waited, 5.0);
    EXPECT_EQ(server.server().service().upload_bytes_in_flight(), 0u);
    for (int i = 0; i < 200 && server.server().service().open_uploads() > 0; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    EXPECT_EQ(server.server().service().open_uploads(), 0u);
    EXPECT_EQ(UploadRoom(client, 0).name(), "room.obj");
}

// One connection may have --max-uploads-per-connection uploads open; one more is refused
// RESOURCE_EXHAUSTED naming the flag, while another connection may still upload.
TEST(Uploads, OneConnectionHasAtMostItsUploadsOpen) {
    Limits limits = TestLimits();
    limits.max_uploads_per_connection = 2;
    TestServer server(limits);
    RemoteClient a = server.Tcp();
    // Channels with the same arguments share a connection unless told not to.
    grpc::ChannelArguments own;
    own.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    RemoteClient b(grpc::CreateCustomChannel(server.address(),
                                             grpc::InsecureChannelCredentials(), own));
    std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
    std::vector<std::unique_ptr<grpc::ClientWriter<pb::UploadSceneRequest>>> open;
    pb::SceneInfo info;
    for (int i = 0; i < 2; ++i) {
        contexts.push_back(std::make_unique<grpc::ClientContext>());
        open.push_back(a.stub().UploadScene(contexts.back().get(), &info));
        pb::UploadSceneRequest r;
        r.mutable_header()->set_obj_file("a.obj");
        ASSERT_TRUE(open.back()->Write(r));
    }
    for (int i = 0; i < 200 && server.server().service().open_uploads() < 2; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    ASSERT_EQ(server.server().service().open_uploads(), 2u);
    {
        grpc::ClientContext context;
        auto third = a.stub().UploadScene(&context, &info);
        pb::UploadSceneRequest r;
        r.mutable_header()->set_obj_file("a.obj");
        third->Write(r);
        third->WritesDone();
        grpc::Status status = third->Finish();
        EXPECT_EQ(status.error_code(), StatusCode::RESOURCE_EXHAUSTED);
        EXPECT_TRUE(Contains(status.error_message(), "--max-uploads-per-connection"))
            << status.error_message();
    }
    EXPECT_EQ(UploadRoom(b, 0).name(), "room.obj");  // another connection
    for (auto& w : open) {
        w->WritesDone();
        EXPECT_EQ(w->Finish().error_code(), StatusCode::INVALID_ARGUMENT);  // no bytes
    }
    EXPECT_EQ(UploadRoom(a, 0).name(), "room.obj");
    // An upload that has its status no longer counts, although gRPC ends the call on the
    // server (OnDone) a little later: two uploads answered, then at once two more, again
    // and again, are never refused. (Counted until OnDone, this failed within a few
    // rounds.)
    for (int round = 0; round < 20; ++round) {
        grpc::ClientContext c1, c2;
        auto w1 = a.stub().UploadScene(&c1, &info);
        auto w2 = a.stub().UploadScene(&c2, &info);
        w1->WritesDone();
        w2->WritesDone();
        ASSERT_EQ(w1->Finish().error_code(), StatusCode::INVALID_ARGUMENT) << round;
        ASSERT_EQ(w2->Finish().error_code(), StatusCode::INVALID_ARGUMENT) << round;
    }
}

// Out of memory for one request fails that request RESOURCE_EXHAUSTED, not INTERNAL
// (every handler passes what escapes it to ToGrpcStatus).
TEST(Memory, OutOfMemoryAtARequestBoundaryIsResourceExhausted) {
    grpc::Status s = ToGrpcStatus(std::make_exception_ptr(std::bad_alloc()), "Test");
    EXPECT_EQ(s.error_code(), StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_TRUE(Contains(s.error_message(), "out of memory")) << s.error_message();
    s = ToGrpcStatus(std::make_exception_ptr(std::length_error("vector::reserve")),
                     "Test");
    EXPECT_EQ(s.error_code(), StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_TRUE(Contains(s.error_message(), "vector::reserve")) << s.error_message();
}

// Defect 1: --max-finished-solves N kept N + 1 until the next solve started.
TEST(Retention, MaxFinishedSolvesKeepsExactlyThatMany) {
    for (size_t keep : {size_t(0), size_t(2)}) {
        Limits limits = TestLimits();
        limits.max_finished_solves = keep;
        TestServer server(limits);
        RemoteClient client = server.Tcp();
        pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
        std::string last;
        for (int i = 0; i < 4; ++i) {
            // Paused until its watcher is there: with 0 kept, a solve that ended first
            // would be gone before it could be watched.
            pb::StartSolveRequest r =
                SolveRequest(scene.scene_id(), uint64_t(i + 1), 1000);
            r.set_start_paused(true);
            last = client.StartSolve(r).solve_id();
            std::promise<void> watching;
            pb::SolveState state = pb::SOLVE_STATE_UNSPECIFIED;
            std::thread watcher([&] {
                bool first = true;
                state = WatchToEnd(
                            client, last,
                            [&](const RemoteSnapshot&) {
                                if (first) watching.set_value();
                                first = false;
                            },
                            false)
                            .head.state();
            });
            watching.get_future().wait();
            pb::UpdateSolveRequest go;
            go.set_solve_id(last);
            go.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
            client.UpdateSolve(go);
            watcher.join();
            EXPECT_EQ(state, pb::SOLVE_STATE_DONE);
        }
        std::vector<pb::SolveStatus> kept = client.ListSolves();
        ASSERT_EQ(kept.size(), keep) << "--max-finished-solves " << keep;
        if (keep > 0) {
            EXPECT_EQ(kept.back().solve_id(), last);
        }
    }
}

// Defect 2: each solve took max(1, T / running) threads, so 8 solves on --threads 1
// used 8 (1.98 cores on the reporter's machine). Now the walks of all solves together
// never hold more than --threads, and the solves beyond it take turns: every one of them
// makes progress.
TEST(Threads, SolvesTogetherNeverUseMoreThanTheServersThreads) {
    Limits limits = TestLimits();
    limits.threads = 1;
    TestServer server(limits);
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    std::vector<std::string> ids;
    for (int i = 0; i < 4; ++i) {
        // No stopping rule, small batches: they run until cancelled, taking turns.
        ids.push_back(
            client.StartSolve(SolveRequest(scene.scene_id(), uint64_t(i + 1), 0, 2000))
                .solve_id());
    }
    // Until each has played at least two batches (bounded, so a broken turn-taking
    // fails instead of hanging).
    for (int round = 0; round < 600; ++round) {
        bool all = true;
        for (const std::string& id : ids) {
            all = all && client.GetSolve(id).progress().paths() >= 4000;
        }
        if (all) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    for (const std::string& id : ids) {
        EXPECT_GE(client.GetSolve(id).progress().paths(), 4000u) << id;
        client.CancelSolve(id);
    }
    EXPECT_EQ(server.server().service().thread_shares().peak_in_use(), 1);
}

// Defect 6: a client that pings every second on a quiet WatchSolve got GOAWAY
// too_many_pings (UNAVAILABLE) within seconds; the watch must live until the solve ends.
TEST(Keepalive, AWatchThatPingsEverySecondSurvivesAQuietSolve) {
    TestServer server;
    RemoteClient control = server.Tcp();
    pb::SceneInfo scene = control.LoadBuiltin("builtin:cornell", 0);
    pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 1, 0);
    r.set_start_paused(true);  // publishes once, then nothing until it is cancelled
    pb::SolveStatus st = control.StartSolve(r);

    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, 1000);
    args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 5000);
    args.SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
    args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
    RemoteClient pinging(grpc::CreateCustomChannel(
        server.address(), grpc::InsecureChannelCredentials(), args));
    std::atomic<int> snapshots{0};
    grpc::StatusCode code = grpc::StatusCode::UNKNOWN;
    pb::SolveState final_state = pb::SOLVE_STATE_UNSPECIFIED;
    std::thread watcher([&] {
        code = CodeOf([&] {
            final_state = WatchToEnd(
                              pinging, st.solve_id(),
                              [&](const RemoteSnapshot&) { ++snapshots; }, false)
                              .head.state();
        });
    });
    // Eight pings without data: past gRPC's default of two strikes.
    std::this_thread::sleep_for(std::chrono::seconds(8));
    control.CancelSolve(st.solve_id());
    watcher.join();
    EXPECT_EQ(code, grpc::StatusCode::OK);
    EXPECT_EQ(final_state, pb::SOLVE_STATE_CANCELLED);
    EXPECT_GE(snapshots.load(), 2);
}

// Every RPC honours its deadline: a watch of a quiet solve and an upload that never ends
// stop with DEADLINE_EXCEEDED.
TEST(Deadlines, AQuietWatchAndAnUnfinishedUploadEndAtTheirDeadline) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 1, 0);
    r.set_start_paused(true);
    pb::SolveStatus st = client.StartSolve(r);
    {
        grpc::ClientContext context;
        context.set_deadline(std::chrono::system_clock::now() +
                             std::chrono::milliseconds(300));
        pb::WatchSolveRequest w;
        w.set_solve_id(st.solve_id());
        auto reader = client.stub().WatchSolve(&context, w);
        pb::SolveUpdate u;
        while (reader->Read(&u)) {
        }
        EXPECT_EQ(reader->Finish().error_code(), StatusCode::DEADLINE_EXCEEDED);
    }
    {
        grpc::ClientContext context;
        context.set_deadline(std::chrono::system_clock::now() +
                             std::chrono::milliseconds(300));
        pb::SceneInfo info;
        auto writer = client.stub().UploadScene(&context, &info);
        pb::UploadSceneRequest h;
        h.mutable_header()->set_obj_file("a.obj");
        writer->Write(h);
        EXPECT_EQ(writer->Finish().error_code(), StatusCode::DEADLINE_EXCEEDED);
    }
    client.CancelSolve(st.solve_id());
    EXPECT_EQ(client.ListScenes().size(), 1u);
}

}  // namespace
}  // namespace rad::service::testing
