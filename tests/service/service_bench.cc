// File: tests/service/service_bench.cc
// Figures for the service's closing note, in one run (not a ctest test):
//   1. solve throughput through the service vs the offline solver, same scene, seed and
//      threads, with 0, 1 and 10 watchers (each on its own TCP connection, receiving
//      every patch of every snapshot); the results are checked bit-equal to the offline
//      ones;
//   2. update latency, from the end of a batch to a watcher holding the whole snapshot,
//      for about 1e3 and 1e5 patches (and 1e6 with --large);
//   3. memory per patch of a loaded scene (resident and peak) and of a running solve;
//   4. cancel latency: CancelSolve sent to a watcher holding the final (CANCELLED)
//   update.
// The server runs in this process on a loopback port; memory is read from /proc.
//
//   service_bench [--paths N] [--repetitions K] [--large] [--cancel-only]
#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "engine/builtin_scenes.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

using Clock = std::chrono::steady_clock;

// Resident and peak resident set of this process, bytes.
size_t ProcStatusBytes(const char* key) {
    std::ifstream in("/proc/self/status");
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind(key, 0) == 0)
            return size_t(std::stoull(line.substr(std::strlen(key)))) * 1024;
    }
    return 0;
}
size_t Rss() { return ProcStatusBytes("VmRSS:"); }
size_t Hwm() { return ProcStatusBytes("VmHWM:"); }
void ResetPeak() { std::ofstream("/proc/self/clear_refs") << "5"; }

double Median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0 : v[v.size() / 2];
}
double Percentile(std::vector<double> v, double q) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0 : v[std::min(v.size() - 1, size_t(q * v.size()))];
}

struct Offline {
    double rays_per_second;
    std::vector<rad::PatchResult> results;
};

Offline RunOffline(const rad::Scene& scene, uint64_t paths, uint64_t seed) {
    auto caster = rad::MakeEmbreeRayCaster(scene);
    tbb::task_arena arena(2);
    Offline out;
    arena.execute([&] {
        rad::WalkOptions walk;
        walk.seed = seed;
        rad::Solver solver(
            scene, *caster, walk,
            rad::MakeSurvivalPolicy(scene, rad::PolicySpec::Parse("reflectance"), true));
        const auto t0 = Clock::now();
        solver.RunBatch(paths);
        const double t = std::chrono::duration<double>(Clock::now() - t0).count();
        out.rays_per_second = solver.stats().rays / t;
        out.results = solver.Results();
    });
    return out;
}

struct Served {
    double rays_per_second;  // over the solve's running time as the server measures it
    double client_seconds;   // StartSolve to the final update, at the client
    bool exact;
    std::vector<double> latencies;  // seconds, per snapshot of the first watcher
};

Served RunServed(TestServer& server, const std::string& scene_id, uint64_t paths,
                 uint64_t seed, int watchers,
                 const std::vector<rad::PatchResult>& expected) {
    RemoteClient client = server.Tcp();
    pb::StartSolveRequest r = SolveRequest(scene_id, seed, paths);
    r.set_start_paused(true);  // so that every watcher is attached before the first path
    pb::SolveStatus st = client.StartSolve(r);
    std::vector<std::thread> threads;
    std::atomic<int> attached{0};
    Served out{};
    for (int w = 0; w < watchers; ++w) {
        threads.emplace_back([&, w] {
            RemoteClient own = server.Tcp();
            WatchToEnd(
                own, st.solve_id(), [&, first = true](const RemoteSnapshot& s) mutable {
                    if (first) {
                        first = false;
                        ++attached;
                        return;
                    }
                    if (w == 0 && s.head.progress().paths() > 0) {
                        const int64_t now =
                            std::chrono::duration_cast<std::chrono::nanoseconds>(
                                std::chrono::system_clock::now().time_since_epoch())
                                .count();
                        out.latencies.push_back(
                            (now - s.head.progress().snapshot_unix_nanos()) * 1e-9);
                    }
                });
        });
    }
    while (attached < watchers) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    const auto t0 = Clock::now();
    pb::UpdateSolveRequest resume;
    resume.set_solve_id(st.solve_id());
    resume.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    client.UpdateSolve(resume);
    RemoteSnapshot last = WatchToEnd(client, st.solve_id(), {}, false);
    out.client_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    for (auto& t : threads) t.join();
    const pb::Progress& p = last.head.progress();
    out.rays_per_second = p.rays_per_second();
    out.exact = expected.empty() || BitEqual(client.GetResult(st.solve_id()), expected);
    client.DeleteSolve(st.solve_id());
    return out;
}

void Throughput(TestServer& server, const std::string& spec, double max_edge,
                uint64_t paths, int repetitions) {
    rad::BuildOptions options;
    options.max_edge = max_edge;
    rad::Scene scene = rad::MakeBuiltinScene(spec, options);
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin(spec, max_edge);
    std::printf(
        "\nthroughput: %s max_edge %g (%zu patches), %llu paths, 2 threads, best of %d\n",
        spec.c_str(), max_edge, scene.num_patches(), (unsigned long long)paths,
        repetitions);
    double offline = 0;
    std::vector<rad::PatchResult> expected;
    for (int k = 0; k < repetitions; ++k) {
        Offline o = RunOffline(scene, paths, 77);
        offline = std::max(offline, o.rays_per_second);
        expected = std::move(o.results);
    }
    std::printf("  offline            %8.3f Mrays/s\n", offline / 1e6);
    for (int watchers : {0, 1, 10}) {
        double best = 0, client_best = 1e30;
        bool exact = true;
        for (int k = 0; k < repetitions; ++k) {
            Served s = RunServed(server, info.scene_id(), paths, 77, watchers, expected);
            best = std::max(best, s.rays_per_second);
            client_best = std::min(client_best, s.client_seconds);
            exact = exact && s.exact;
        }
        std::printf(
            "  service, %2d watchers %8.3f Mrays/s  ratio %.3f  (client-side wall %.3f "
            "s)  "
            "results %s\n",
            watchers, best / 1e6, best / offline, client_best,
            exact ? "bit-identical" : "DIFFERENT");
    }
    client.DeleteScene(info.scene_id());
}

void Latency(TestServer& server, double max_edge, uint64_t paths) {
    RemoteClient client = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:cornell", max_edge);
    Served s = RunServed(server, info.scene_id(), paths, 5, 1, {});
    std::printf(
        "  %8llu patches (%5.1f MB a snapshot): %3zu updates, latency median %6.2f ms, "
        "p95 %6.2f ms, max %6.2f ms\n",
        (unsigned long long)info.patch_count(), info.patch_count() * 48e-6,
        s.latencies.size(), Median(s.latencies) * 1e3,
        Percentile(s.latencies, 0.95) * 1e3,
        *std::max_element(s.latencies.begin(), s.latencies.end()) * 1e3);
    client.DeleteScene(info.scene_id());
}

void Memory(TestServer& server, double max_edge) {
    RemoteClient client = server.Tcp();
    const size_t rss0 = Rss();
    ResetPeak();
    const size_t hwm0 = Hwm();
    pb::SceneInfo info = client.LoadBuiltin("builtin:cornell", max_edge);
    const size_t rss1 = Rss(), hwm1 = Hwm();
    const double n = double(info.patch_count());
    pb::StartSolveRequest r = SolveRequest(info.scene_id(), 1, 0);
    r.set_start_paused(true);
    pb::SolveStatus st = client.StartSolve(r);
    const size_t rss2 = Rss();
    client.CancelSolve(st.solve_id());
    WatchToEnd(client, st.solve_id(), {}, false);
    client.DeleteSolve(st.solve_id());
    client.DeleteScene(info.scene_id());
    std::printf(
        "  %8.0f patches: scene resident %6.0f B/patch (accounted %6.0f), peak while "
        "loading %6.0f B/patch; a paused solve %5.0f B/patch\n",
        n, (double(rss1) - double(rss0)) / n, info.memory_bytes() / n,
        (double(hwm1) - double(std::max(hwm0, rss0))) / n,
        (double(rss2) - double(rss1)) / n);
}

void CancelLatency(TestServer& server, double max_edge, int rounds) {
    RemoteClient client = server.Tcp(), watcher = server.Tcp();
    pb::SceneInfo info = client.LoadBuiltin("builtin:cornell", max_edge);
    std::vector<double> latencies;
    for (int i = 0; i < rounds; ++i) {
        pb::SolveStatus st = client.StartSolve(SolveRequest(info.scene_id(), 1, 0));
        std::atomic<int> seen{0};
        std::chrono::steady_clock::time_point final_at;
        std::thread t([&] {
            WatchToEnd(
                watcher, st.solve_id(),
                [&](const RemoteSnapshot& s) {
                    ++seen;
                    if (s.head.state() == pb::SOLVE_STATE_CANCELLED)
                        final_at = std::chrono::steady_clock::now();
                },
                false);
        });
        while (seen < 3) std::this_thread::sleep_for(std::chrono::milliseconds(5));
        const auto t0 = std::chrono::steady_clock::now();
        client.CancelSolve(st.solve_id());
        t.join();
        latencies.push_back(std::chrono::duration<double>(final_at - t0).count());
        client.DeleteSolve(st.solve_id());
    }
    std::printf(
        "  %8llu patches: %d cancels, CancelSolve to the watcher's final update median "
        "%6.2f ms, max %6.2f ms\n",
        (unsigned long long)info.patch_count(), rounds, Median(latencies) * 1e3,
        *std::max_element(latencies.begin(), latencies.end()) * 1e3);
    client.DeleteScene(info.scene_id());
}

}  // namespace
}  // namespace rad::service::testing

int main(int argc, char** argv) {
    using namespace rad::service::testing;
    uint64_t paths = 10'000'000;
    int repetitions = 3;
    bool large = false, cancel_only = false;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--cancel-only")
            cancel_only = true;
        else if (a == "--paths" && i + 1 < argc)
            paths = std::stoull(argv[++i]);
        else if (a == "--repetitions" && i + 1 < argc)
            repetitions = std::stoi(argv[++i]);
        else if (a == "--large")
            large = true;
        else {
            std::fprintf(stderr,
                         "usage: service_bench [--paths N] [--repetitions K] [--large] "
                         "[--cancel-only]\n");
            return 2;
        }
    }
    spdlog::set_level(spdlog::level::warn);
    TestServer server;
    std::printf("service benchmark, %u hardware threads, server --threads 2\n",
                std::thread::hardware_concurrency());
    if (cancel_only) {
        std::printf("\ncancel latency (TCP loopback):\n");
        CancelLatency(server, 0, 10);
        CancelLatency(server, 0.05, 10);
        return 0;
    }
    // Memory first, while the heap holds nothing freed that a load could reuse.
    std::printf("\nmemory (process RSS deltas, Cornell box subdivided):\n");
    Memory(server, 0.0048);
    if (large) Memory(server, 0.00153);
    Throughput(server, "builtin:cornell", 0, paths, repetitions);
    Throughput(server, "builtin:cornell", 0.05, paths, repetitions);
    std::printf(
        "\nupdate latency, batch end to the whole snapshot at a watcher (TCP "
        "loopback):\n");
    Latency(server, 0.05, paths / 2);
    Latency(server, 0.0048, paths / 2);
    if (large) Latency(server, 0.00153, paths / 2);
    std::printf("\ncancel latency (TCP loopback):\n");
    CancelLatency(server, 0, 10);
    CancelLatency(server, 0.05, 10);
    return 0;
}
