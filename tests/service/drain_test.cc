// File: tests/service/drain_test.cc
// A real radiosity-server process stopped with SIGTERM while clients hold calls that do
// not end by themselves (issue 12, item 6): a connected channel with no call, an upload
// opened and never finished, a watcher that stops reading, and one that reads. The stop
// must not wait for the whole --grace, and every client must hear why its call ended.
// The measured SIGTERM-to-exit time is printed; the test asserts only a generous bound.

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <cstdio>
#include <future>
#include <memory>
#include <string>
#include <thread>

#include "radiosity/v1/radiosity.grpc.pb.h"
#include "server_process.h"

namespace {

namespace pb = ::radiosity::v1;
using grpc::StatusCode;

// The server under test; $RADIOSITY_TEST_SERVER_BIN runs these tests against another
// build (to see them fail on an older one).
std::string ServerBin() {
    const char* other = std::getenv("RADIOSITY_TEST_SERVER_BIN");
    return other && *other ? other : RADIOSITY_SERVER_BIN;
}

bool Contains(const std::string& text, const std::string& part) {
    return text.find(part) != std::string::npos;
}

// A channel with a TCP connection of its own (channels with the same arguments would
// otherwise share one), connected before it returns.
std::shared_ptr<grpc::Channel> OwnConnection(const std::string& address) {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    args.SetMaxReceiveMessageSize(64 << 20);
    auto channel =
        grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
    EXPECT_TRUE(channel->WaitForConnected(std::chrono::system_clock::now() +
                                          std::chrono::seconds(10)));
    return channel;
}

std::string LogPath(const char* name) {
    return std::string(::testing::TempDir()) + "/drain_" + name + ".log";
}

// What each client holds when the server is told to stop.
struct Holders {
    bool idle_channel, open_upload, stalled_watcher, active_watcher;
    const char* name;
};

class Drain : public ::testing::TestWithParam<Holders> {};

TEST_P(Drain, SigtermEndsEveryCallPromptlyAndSaysWhy) {
    const Holders h = GetParam();
    rad::soak::ServerProcess server(ServerBin(),
                                    {"--grace", "10", "--threads", "2", "--log-level",
                                     "info"},
                                    LogPath(h.name), 20);
    auto control = pb::RadiosityService::NewStub(OwnConnection(server.address()));
    pb::SceneInfo scene;
    {
        grpc::ClientContext c;
        pb::LoadBuiltinSceneRequest r;
        r.set_spec("builtin:cornell");
        r.set_max_edge(0.05);  // some thousand patches: a watcher's updates fill windows
        ASSERT_TRUE(control->LoadBuiltinScene(&c, r, &scene).ok());
    }
    pb::SolveStatus solve;
    {
        grpc::ClientContext c;
        pb::StartSolveRequest r;
        r.set_scene_id(scene.scene_id());
        r.mutable_options()->set_seed(1);
        r.mutable_options()->set_batch_paths(20000);
        ASSERT_TRUE(control->StartSolve(&c, r, &solve).ok());  // runs until stopped
    }

    std::shared_ptr<grpc::Channel> idle;
    if (h.idle_channel) idle = OwnConnection(server.address());

    // An upload that sent its header and one chunk, then nothing.
    std::unique_ptr<pb::RadiosityService::Stub> upload_stub;
    grpc::ClientContext upload_context;
    pb::SceneInfo upload_info;
    std::unique_ptr<grpc::ClientWriter<pb::UploadSceneRequest>> upload;
    if (h.open_upload) {
        upload_stub = pb::RadiosityService::NewStub(OwnConnection(server.address()));
        upload = upload_stub->UploadScene(&upload_context, &upload_info);
        pb::UploadSceneRequest r;
        r.mutable_header()->set_obj_file("a.obj");
        ASSERT_TRUE(upload->Write(r));
        r.Clear();
        r.mutable_chunk()->set_file("a.obj");
        r.mutable_chunk()->set_data("v 0 0 0\n");
        ASSERT_TRUE(upload->Write(r));
    }

    // A watcher of every patch that reads one update, then stops reading.
    std::unique_ptr<pb::RadiosityService::Stub> stalled_stub;
    grpc::ClientContext stalled_context;
    std::unique_ptr<grpc::ClientReader<pb::SolveUpdate>> stalled;
    if (h.stalled_watcher) {
        // A fixed 64 KiB window (no BDP probing, which would grow it to megabytes), so
        // that the updates it does not read stop the server's writes.
        grpc::ChannelArguments args;
        args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
        args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
        args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, 64 << 10);
        args.SetMaxReceiveMessageSize(64 << 20);
        stalled_stub = pb::RadiosityService::NewStub(grpc::CreateCustomChannel(
            server.address(), grpc::InsecureChannelCredentials(), args));
        pb::WatchSolveRequest r;
        r.set_solve_id(solve.solve_id());
        stalled = stalled_stub->WatchSolve(&stalled_context, r);
        pb::SolveUpdate u;
        ASSERT_TRUE(stalled->Read(&u));
    }

    // A watcher that reads everything, to the end.
    std::future<std::pair<grpc::Status, pb::SolveUpdate>> active;
    if (h.active_watcher) {
        active = std::async(std::launch::async, [&server, id = solve.solve_id()] {
            auto stub = pb::RadiosityService::NewStub(OwnConnection(server.address()));
            grpc::ClientContext c;
            pb::WatchSolveRequest r;
            r.set_solve_id(id);
            r.mutable_patches()->set_none(true);
            auto reader = stub->WatchSolve(&c, r);
            pb::SolveUpdate u, last;
            while (reader->Read(&u)) last = u;
            return std::make_pair(reader->Finish(), last);
        });
    }
    // Long enough for the stalled watcher's updates to fill the flow-control windows.
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));

    std::string how;
    double seconds = 0;
    const bool clean = server.Stop(15, &how, &seconds);
    std::printf("[ figure ] %s: SIGTERM to exit %.3f s (--grace 10)\n", h.name, seconds);
    EXPECT_TRUE(clean) << how;
    EXPECT_LT(seconds, 4.0) << "the stop waited for --grace";

    if (h.active_watcher) {
        auto [status, last] = active.get();
        // The final update says why the solve stopped (or, had it not been sent in time,
        // the status would).
        EXPECT_TRUE(status.ok()) << status.error_message();
        EXPECT_EQ(last.state(), pb::SOLVE_STATE_CANCELLED);
        EXPECT_TRUE(Contains(last.stop_reason(), "shutting down")) << last.stop_reason();
    }
    if (h.open_upload) {
        grpc::Status status = upload->Finish();
        EXPECT_EQ(status.error_code(), StatusCode::UNAVAILABLE) << status.error_message();
        EXPECT_TRUE(Contains(status.error_message(), "shutting down"))
            << status.error_message();
    }
    if (h.stalled_watcher) {
        pb::SolveUpdate u;
        while (stalled->Read(&u)) {
        }
        grpc::Status status = stalled->Finish();
        // It read nothing it could have been told with; its call ended, not hung.
        EXPECT_FALSE(status.ok());
        std::printf("[ figure ] %s: stalled watcher ended %d \"%s\"\n", h.name,
                    int(status.error_code()), status.error_message().c_str());
    }
    if (h.idle_channel) {
        // The server is gone: the channel says so rather than hanging.
        auto stub = pb::RadiosityService::NewStub(idle);
        grpc::ClientContext c;
        c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
        pb::ListScenesResponse r;
        EXPECT_EQ(stub->ListScenes(&c, pb::ListScenesRequest(), &r).error_code(),
                  StatusCode::UNAVAILABLE);
    }
}

INSTANTIATE_TEST_SUITE_P(
    Clients, Drain,
    ::testing::Values(Holders{true, false, false, false, "idle_channel"},
                      Holders{false, true, false, false, "open_upload"},
                      Holders{false, false, true, false, "stalled_watcher"},
                      Holders{false, false, false, true, "active_watcher"},
                      Holders{true, true, true, true, "all"}),
    [](const ::testing::TestParamInfo<Holders>& info) { return info.param.name; });

}  // namespace
