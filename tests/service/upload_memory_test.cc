// File: tests/service/upload_memory_test.cc
// What uploads cost a real radiosity-server process, read from /proc (issue 12, defect 5
// and item 6): an upload that never ends is stopped at --max-scene-bytes; uploads
// together never hold more than --max-upload-bytes; one upload's peak memory is about
// its size, not twice it; memory comes back after upload and delete rounds; and a scene
// too big for the process's memory fails that request (RESOURCE_EXHAUSTED) while a solve
// goes on. The figures are printed for the record; the bounds asserted are stated with
// each test. Not run under sanitizers: their runtimes' memory is not the server's.

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <chrono>
#include <cstdlib>
#include <cstdio>
#include <fstream>
#include <future>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "radiosity/v1/radiosity.grpc.pb.h"
#include "sanitized.h"
#include "server_process.h"

namespace {

namespace pb = ::radiosity::v1;
using grpc::StatusCode;
using rad::soak::ReadMemory;
using rad::soak::ServerProcess;
using rad::service::testing::kSanitized;

constexpr double kMiB = 1 << 20;

#define SKIP_UNDER_SANITIZERS()                                                      \
    if (kSanitized)                                                                  \
    GTEST_SKIP() << "a sanitizer's runtime holds memory of its own (quarantine, "   \
                    "shadow) and reserves terabytes of address space, so the "      \
                    "server's RSS and address-space limits say nothing here"

// The server under test; $RADIOSITY_TEST_SERVER_BIN runs these tests against another
// build (to see them fail on an older one).
std::string ServerBin() {
    const char* other = std::getenv("RADIOSITY_TEST_SERVER_BIN");
    return other && *other ? other : RADIOSITY_SERVER_BIN;
}

bool Contains(const std::string& text, const std::string& part) {
    return text.find(part) != std::string::npos;
}

std::string ReadData(const std::string& name) {
    std::ifstream in(std::string(RADIOSITY_SERVICE_TEST_DATA) + "/" + name,
                     std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return std::move(s).str();
}

std::unique_ptr<pb::RadiosityService::Stub> Connect(const std::string& address) {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);  // a connection of its own
    args.SetMaxReceiveMessageSize(64 << 20);
    return pb::RadiosityService::NewStub(
        grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args));
}

std::string LogPath(const std::string& name) {
    return std::string(::testing::TempDir()) + "/upload_memory_" + name + ".log";
}

// The test room with a floor of `grid` x `grid` small quads over it (geometry the scene
// build has to hold), padded with comment lines to `bytes`.
std::string RoomObj(int grid, size_t bytes) {
    std::string obj = ReadData("room.obj");
    const int base = 8;  // room.obj's vertices
    obj += "usemtl wall\n";
    for (int i = 0; i <= grid; ++i) {
        for (int k = 0; k <= grid; ++k) {
            obj += "v " + std::to_string(double(i) / grid) + " 0.01 " +
                   std::to_string(double(k) / grid) + "\n";
        }
    }
    auto at = [&](int i, int k) { return std::to_string(base + 1 + i * (grid + 1) + k); };
    for (int i = 0; i < grid; ++i) {
        for (int k = 0; k < grid; ++k) {
            // Counter-clockwise seen from above: the quad faces the room's interior.
            obj += "f " + at(i, k) + " " + at(i, k + 1) + " " + at(i + 1, k + 1) + " " +
                   at(i + 1, k) + "\n";
        }
    }
    const std::string line = "# " + std::string(1021, 'p') + "\n";  // 1 KiB
    while (obj.size() + line.size() <= bytes) obj += line;
    return obj;
}

// Uploads the files whole; the call's status, and the scene in `info`.
grpc::Status Upload(pb::RadiosityService::Stub& stub, const std::string& obj,
                    pb::SceneInfo* info) {
    grpc::ClientContext c;
    auto writer = stub.UploadScene(&c, info);
    pb::UploadSceneRequest r;
    r.mutable_header()->set_obj_file("room.obj");
    writer->Write(r);
    const std::string mtl = ReadData("room.mtl");
    const std::vector<std::pair<std::string, const std::string*>> files = {
        {"room.mtl", &mtl}, {"room.obj", &obj}};
    for (const auto& [name, text] : files) {
        for (size_t at = 0; at < text->size(); at += 1 << 20) {
            r.Clear();
            r.mutable_chunk()->set_file(name);
            r.mutable_chunk()->set_data(text->substr(at, 1 << 20));
            if (!writer->Write(r)) break;
        }
    }
    writer->WritesDone();
    return writer->Finish();
}

size_t Rss(const ServerProcess& server) {
    auto m = ReadMemory(server.pid());
    EXPECT_TRUE(m.has_value());
    return m ? m->rss : 0;
}
size_t Peak(const ServerProcess& server) {
    auto m = ReadMemory(server.pid());
    EXPECT_TRUE(m.has_value());
    return m ? m->peak : 0;
}

void Settle(pb::RadiosityService::Stub& stub) {
    // A call that every earlier one has finished before, and a moment for gRPC's
    // buffers to go.
    grpc::ClientContext c;
    pb::ListScenesResponse r;
    EXPECT_TRUE(stub.ListScenes(&c, pb::ListScenesRequest(), &r).ok());
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
}

// A client that sends chunks without end is stopped at --max-scene-bytes, and the server
// holds no more than the limit for it: its peak RSS grows by at most the limit + 16 MiB
// (gRPC's receive buffers, the chunks the client had in flight when it was stopped, the
// message being parsed). Before: 2.05 x the limit (the bytes in a string that doubled).
TEST(UploadMemory, AnEndlessUploadIsStoppedAtTheLimit) {
    SKIP_UNDER_SANITIZERS();
    constexpr size_t kLimit = 64 << 20;
    ServerProcess server(ServerBin(),
                         {"--max-scene-bytes", std::to_string(kLimit), "--threads", "2",
                          "--log-level", "warn"},
                         LogPath("endless"), 20);
    auto stub = Connect(server.address());
    Settle(*stub);
    const size_t before = Rss(server);
    grpc::ClientContext c;
    pb::SceneInfo info;
    auto writer = stub->UploadScene(&c, &info);
    pb::UploadSceneRequest r;
    r.mutable_header()->set_obj_file("a.obj");
    writer->Write(r);
    r.Clear();
    r.mutable_chunk()->set_file("a.obj");
    r.mutable_chunk()->set_data(std::string(1 << 20, '#'));
    size_t sent = 0;
    while (sent < 4 * kLimit && writer->Write(r)) sent += 1 << 20;
    grpc::Status status = writer->Finish();
    EXPECT_EQ(status.error_code(), StatusCode::RESOURCE_EXHAUSTED)
        << status.error_message();
    EXPECT_TRUE(Contains(status.error_message(), "--max-scene-bytes"))
        << status.error_message();
    EXPECT_LT(sent, 2 * kLimit) << "the server kept taking chunks past the limit";
    const double growth = double(Peak(server)) - double(before);
    std::printf("[ figure ] endless upload: stopped after %.0f MiB sent; peak RSS "
                "+%.1f MiB = %.2f x the %.0f MiB limit\n",
                sent / kMiB, growth / kMiB, growth / kLimit, kLimit / kMiB);
    EXPECT_LT(growth, kLimit + 16 * kMiB);
}

// One upload of about the limit peaks at about its size: at most 1.6 x the text (the
// text once, the parser's arrays and the scene of 40,000 quads, gRPC's buffers). Before,
// the text was appended to a growing string, copied whole into the parser's stream and
// kept through the ray caster's build: 3.4 x here.
TEST(UploadMemory, OneUploadPeaksNearItsSizeNotTwice) {
    SKIP_UNDER_SANITIZERS();
    constexpr size_t kLimit = 64 << 20;
    const std::string obj = RoomObj(200, 60 << 20);
    ServerProcess server(ServerBin(),
                         {"--max-scene-bytes", std::to_string(kLimit), "--threads", "2",
                          "--log-level", "warn"},
                         LogPath("one"), 20);
    auto stub = Connect(server.address());
    Settle(*stub);
    const size_t before = Rss(server);
    pb::SceneInfo info;
    const auto t0 = std::chrono::steady_clock::now();
    grpc::Status status = Upload(*stub, obj, &info);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_EQ(info.patch_count(), 6u + 200u * 200u);
    std::printf("[ figure ] one upload of %.1f MiB took %.2f s, scene build included "
                "(%.2f s)\n",
                obj.size() / kMiB, seconds, info.load_seconds());
    const double growth = double(Peak(server)) - double(before);
    std::printf("[ figure ] one upload of %.1f MiB: peak RSS +%.1f MiB = %.2f x its "
                "size\n",
                obj.size() / kMiB, growth / kMiB, growth / double(obj.size()));
    EXPECT_LT(growth, 1.6 * double(obj.size()));
}

// Uploads together hold at most --max-upload-bytes: of 4 uploads of 15 MiB on a server
// that allows 40 MiB in flight, those past it fail RESOURCE_EXHAUSTED naming the flag,
// and the server's RSS grows by at most the cap + 16 MiB while they are open (gRPC's
// receive windows of four connections, 4 MiB each). Before: 80 MiB, the bytes in strings that
// doubled.
TEST(UploadMemory, FourUploadsPastTheTotalCapAreRefused) {
    SKIP_UNDER_SANITIZERS();
    constexpr size_t kCap = 40 << 20, kEach = 15 << 20;
    ServerProcess server(ServerBin(),
                         {"--max-scene-bytes", std::to_string(16 << 20),
                          "--max-upload-bytes", std::to_string(kCap), "--threads", "2",
                          "--log-level", "warn"},
                         LogPath("four"), 20);
    auto control = Connect(server.address());
    Settle(*control);
    const size_t before = Rss(server);
    struct Open {
        std::unique_ptr<pb::RadiosityService::Stub> stub = nullptr;
        grpc::ClientContext context;
        pb::SceneInfo info;
        std::unique_ptr<grpc::ClientWriter<pb::UploadSceneRequest>> writer;
        size_t sent = 0;
    };
    std::vector<std::unique_ptr<Open>> uploads;
    std::vector<std::future<void>> senders;
    for (int i = 0; i < 4; ++i) {
        auto& u = uploads.emplace_back(std::make_unique<Open>());
        u->stub = Connect(server.address());
        u->writer = u->stub->UploadScene(&u->context, &u->info);
        senders.push_back(std::async(std::launch::async, [&u = *u] {
            pb::UploadSceneRequest r;
            r.mutable_header()->set_obj_file("a.obj");
            u.writer->Write(r);
            r.Clear();
            r.mutable_chunk()->set_file("a.obj");
            r.mutable_chunk()->set_data(std::string(1 << 20, '#'));
            while (u.sent < kEach && u.writer->Write(r)) u.sent += 1 << 20;
        }));
    }
    for (auto& s : senders) s.get();
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const double growth = double(Peak(server)) - double(before);
    int refused = 0;
    size_t held = 0;
    for (auto& u : uploads) {
        u->writer->WritesDone();
        grpc::Status status = u->writer->Finish();
        if (status.error_code() == StatusCode::RESOURCE_EXHAUSTED) {
            ++refused;
            EXPECT_TRUE(Contains(status.error_message(), "--max-upload-bytes"))
                << status.error_message();
        } else {
            // Whole, it is not an OBJ file.
            EXPECT_EQ(status.error_code(), StatusCode::INVALID_ARGUMENT)
                << status.error_message();
            held += u->sent;
        }
    }
    std::printf("[ figure ] 4 uploads of 15 MiB, cap 40 MiB: %d refused; peak RSS "
                "+%.1f MiB\n",
                refused, growth / kMiB);
    EXPECT_GE(refused, 1);
    EXPECT_LE(held, kCap);
    EXPECT_LT(growth, kCap + 16 * kMiB);
    // The bytes came back: an upload goes through.
    pb::SceneInfo info;
    EXPECT_TRUE(Upload(*control, RoomObj(4, 4096), &info).ok());
}

// Memory comes back after upload and delete rounds: 12 rounds of a 15 MiB scene leave
// the server's RSS within 16 MiB of where the first round left it (before: 55 -> 190
// MiB here; 19 -> 294 MiB in the report of defect 5).
TEST(UploadMemory, UploadAndDeleteRoundsGiveTheMemoryBack) {
    SKIP_UNDER_SANITIZERS();
    const std::string obj = RoomObj(150, 15 << 20);
    ServerProcess server(ServerBin(),
                         {"--threads", "2", "--log-level", "warn"}, LogPath("rounds"),
                         20);
    auto stub = Connect(server.address());
    Settle(*stub);
    const size_t start = Rss(server);
    std::vector<size_t> after;
    for (int round = 0; round < 12; ++round) {
        pb::SceneInfo info;
        grpc::Status status = Upload(*stub, obj, &info);
        ASSERT_TRUE(status.ok()) << status.error_message();
        grpc::ClientContext c;
        pb::DeleteSceneRequest d;
        d.set_scene_id(info.scene_id());
        pb::DeleteSceneResponse dr;
        ASSERT_TRUE(stub->DeleteScene(&c, d, &dr).ok());
        Settle(*stub);
        after.push_back(Rss(server));
    }
    std::printf("[ figure ] 12 rounds of a %.1f MiB upload and delete: RSS %.1f MiB at "
                "the start, %.1f after round 1, %.1f after round 12 (peak %.1f)\n",
                obj.size() / kMiB, start / kMiB, after.front() / kMiB,
                after.back() / kMiB, Peak(server) / kMiB);
    EXPECT_LT(double(after.back()), double(after.front()) + 16 * kMiB);
}

// Out of memory for one scene fails that request RESOURCE_EXHAUSTED and leaves the rest
// running (item 6). The server runs under an address-space limit (RLIMIT_AS, 3 GiB) and
// is asked for a box of 600 million patches; a solve started before goes on, and the
// server serves afterwards.
TEST(OutOfMemory, ASceneTooBigForMemoryFailsAloneAndASolveGoesOn) {
    SKIP_UNDER_SANITIZERS();
    // The limit is set in this process around the fork, so that the server inherits it,
    // and this process gets its own back at once.
    rlimit old{};
    ASSERT_EQ(getrlimit(RLIMIT_AS, &old), 0);
    rlimit limited = old;
    limited.rlim_cur = rlim_t(3) << 30;
    if (old.rlim_max != RLIM_INFINITY && old.rlim_max < limited.rlim_cur)
        GTEST_SKIP() << "the address-space limit is already below 3 GiB";
    ASSERT_EQ(setrlimit(RLIMIT_AS, &limited), 0);
    std::unique_ptr<ServerProcess> server;
    try {
        server = std::make_unique<ServerProcess>(
            ServerBin(),
            std::vector<std::string>{"--threads", "2", "--max-patches",
                                     std::to_string(uint64_t(1) << 32), "--log-level",
                                     "warn"},
            LogPath("oom"), 20);
    } catch (...) {
        setrlimit(RLIMIT_AS, &old);
        throw;
    }
    ASSERT_EQ(setrlimit(RLIMIT_AS, &old), 0);

    auto stub = Connect(server->address());
    pb::SceneInfo cornell;
    {
        grpc::ClientContext c;
        pb::LoadBuiltinSceneRequest r;
        r.set_spec("builtin:cornell");
        ASSERT_TRUE(stub->LoadBuiltinScene(&c, r, &cornell).ok());
    }
    pb::SolveStatus solve;
    {
        grpc::ClientContext c;
        pb::StartSolveRequest r;
        r.set_scene_id(cornell.scene_id());
        r.mutable_options()->set_seed(1);
        r.mutable_options()->set_batch_paths(20000);
        ASSERT_TRUE(stub->StartSolve(&c, r, &solve).ok());
    }
    auto paths = [&] {
        grpc::ClientContext c;
        pb::GetSolveRequest r;
        r.set_solve_id(solve.solve_id());
        pb::SolveStatus s;
        EXPECT_TRUE(stub->GetSolve(&c, r, &s).ok());
        EXPECT_EQ(s.state(), pb::SOLVE_STATE_RUNNING);
        return s.progress().paths();
    };
    {
        grpc::ClientContext c;
        pb::LoadBuiltinSceneRequest r;
        r.set_spec("builtin:box");
        r.set_max_edge(1e-4);  // 6 x 10^8 patches: tens of GiB
        pb::SceneInfo info;
        const auto t0 = std::chrono::steady_clock::now();
        grpc::Status status = stub->LoadBuiltinScene(&c, r, &info);
        std::printf("[ figure ] a 6e8-patch scene under a 3 GiB limit: %d \"%s\" after "
                    "%.2f s\n",
                    int(status.error_code()), status.error_message().c_str(),
                    std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
                        .count());
        EXPECT_EQ(status.error_code(), StatusCode::RESOURCE_EXHAUSTED);
        EXPECT_TRUE(Contains(status.error_message(), "memory")) << status.error_message();
    }
    const uint64_t p1 = paths();
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    EXPECT_GT(paths(), p1) << "the solve stopped";
    {
        grpc::ClientContext c;
        pb::ListScenesResponse r;
        ASSERT_TRUE(stub->ListScenes(&c, pb::ListScenesRequest(), &r).ok());
        EXPECT_EQ(r.scenes_size(), 1);
    }
    std::string how;
    double seconds = 0;
    EXPECT_TRUE(server->Stop(15, &how, &seconds)) << how;
}

}  // namespace
