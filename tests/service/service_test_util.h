// File: tests/service/service_test_util.h
// What the service tests and the service benchmark share: a radiosity server started in
// this process on a free loopback port, clients for it over TCP and over the in-process
// channel, and the offline reference solve the served results must equal bit for bit.
#pragma once

#include <grpcpp/grpcpp.h>
#include <tbb/task_arena.h>

#include <bit>
#include <chrono>
#include <cstdint>
#include <fstream>
#include <functional>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "client/remote_client.h"
#include "engine/obj_loader.h"
#include "engine/solver.h"
#include "engine/survival.h"
#include "service/server.h"

namespace rad::service::testing {

namespace pb = ::radiosity::v1;
using rad::cli::RemoteClient;
using rad::cli::RemoteError;
using rad::cli::RemoteSnapshot;

inline Limits TestLimits() {
    Limits limits;
    limits.threads = 2;
    return limits;
}

class TestServer {
  public:
    explicit TestServer(Limits limits = TestLimits()) {
        ServerOptions options;
        options.listen = "127.0.0.1:0";
        options.limits = limits;
        server_ = std::make_unique<RadiosityServer>(options);
    }
    RadiosityServer& server() { return *server_; }
    const std::string& address() const { return server_->address(); }
    // A client over loopback TCP (its own channel, so its own connection).
    RemoteClient Tcp() const { return RemoteClient(address()); }
    RemoteClient InProcess() { return RemoteClient(server_->InProcessChannel()); }

  private:
    std::unique_ptr<RadiosityServer> server_;
};

inline std::string ReadTestFile(const std::string& name) {
    // Appended, not a chain of +: gcc 12 at -O1 warns (-Warray-bounds) of a copy past
    // the temporary's short-string buffer that does not happen.
    std::string path = RADIOSITY_SERVICE_TEST_DATA;
    path.append("/").append(name);
    std::ifstream in(path, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return std::move(s).str();
}

// The uploaded test room, loaded here as the server loads it.
inline rad::Scene LocalRoom(double max_edge) {
    rad::BuildOptions options;
    options.max_edge = max_edge;
    const std::string mtl = ReadTestFile("room.mtl");
    return rad::LoadObjFromText(
        "room.obj", ReadTestFile("room.obj"),
        [&](const std::string&) { return std::optional<std::string>(mtl); }, options);
}

inline pb::SceneInfo UploadRoom(RemoteClient& client, double max_edge,
                                size_t chunk_bytes = 1 << 20) {
    return client.UploadText("room.obj", ReadTestFile("room.obj"),
                             {{"room.mtl", ReadTestFile("room.mtl")}}, max_edge,
                             chunk_bytes);
}

// An offline solve as `radiosity solve` runs it: one batch of `paths`, `threads` threads.
inline std::vector<rad::PatchResult> LocalSolve(const rad::Scene& scene,
                                                const rad::WalkOptions& walk,
                                                const rad::PolicySpec& policy, bool clamp,
                                                uint64_t paths, int threads = 2) {
    auto caster = rad::MakeEmbreeRayCaster(scene);
    tbb::task_arena arena(threads);
    std::vector<rad::PatchResult> results;
    arena.execute([&] {
        rad::Solver solver(scene, *caster, walk,
                           rad::MakeSurvivalPolicy(scene, policy, clamp));
        solver.RunBatch(paths);
        results = solver.Results();
    });
    return results;
}

// Bitwise equality of two result arrays (== would let -0 equal +0).
inline bool BitEqual(const std::vector<rad::PatchResult>& a,
                     const std::vector<rad::PatchResult>& b) {
    if (a.size() != b.size()) return false;
    for (size_t i = 0; i < a.size(); ++i) {
        for (int c = 0; c < 3; ++c) {
            if (std::bit_cast<uint64_t>(double(a[i].radiosity[c])) !=
                    std::bit_cast<uint64_t>(double(b[i].radiosity[c])) ||
                std::bit_cast<uint64_t>(double(a[i].variance[c])) !=
                    std::bit_cast<uint64_t>(double(b[i].variance[c]))) {
                return false;
            }
        }
    }
    return true;
}

inline pb::StartSolveRequest SolveRequest(const std::string& scene_id, uint64_t seed,
                                          uint64_t max_paths, uint64_t batch_paths = 0,
                                          const std::string& policy = "reflectance") {
    pb::StartSolveRequest r;
    r.set_scene_id(scene_id);
    r.mutable_options()->set_seed(seed);
    r.mutable_options()->set_batch_paths(batch_paths);
    r.mutable_options()->mutable_policy()->set_spec(policy);
    r.mutable_stopping()->set_max_paths(max_paths);
    return r;
}

// Watches a solve to its final update (with every patch unless `patches` says otherwise).
inline RemoteSnapshot WatchToEnd(
    RemoteClient& client, const std::string& id,
    const std::function<void(const RemoteSnapshot&)>& each = {}, bool patches = true) {
    pb::WatchSolveRequest request;
    request.set_solve_id(id);
    request.mutable_patches()->set_none(!patches);
    return client.Watch(request, [&](const RemoteSnapshot& s) {
        if (each) each(s);
        return true;
    });
}

inline std::vector<rad::PatchResult> ToResults(const RemoteSnapshot& s) {
    std::vector<rad::PatchResult> r(s.patches.size());
    for (size_t k = 0; k < r.size(); ++k) {
        for (int c = 0; c < 3; ++c) {
            r[k].radiosity[c] = s.radiosity[3 * k + c];
            r[k].variance[c] = s.variance[3 * k + c];
        }
    }
    return r;
}

// The status code a call fails with (OK if it succeeds); its message in *message.
template <typename Fn>
grpc::StatusCode CodeOf(Fn&& fn, std::string* message = nullptr) {
    try {
        fn();
    } catch (const RemoteError& e) {
        if (message) *message = e.what();
        return e.code();
    }
    return grpc::StatusCode::OK;
}

// Polls `done` every 10 ms for up to `limit` (60 s by default: the machine may be busy);
// whether it came true.
template <typename Fn>
bool WaitFor(Fn&& done, std::chrono::milliseconds limit = std::chrono::seconds(60)) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (!done()) {
        if (std::chrono::steady_clock::now() > deadline) return false;
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return true;
}

}  // namespace rad::service::testing
