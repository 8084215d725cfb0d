// File: tests/service/metrics_bench.cc
// The cost of the metrics to a solve (not a ctest test): the same solve (built-in Cornell
// box, same seed and path budget, the server's 2 threads) run alternately, which one goes
// first alternating too, with the metrics endpoint idle and with a scraper fetching
// /metrics every 10 ms, a thousand times more often than Prometheus' usual 15 s; prints
// the solve's rays/s each way, their medians and the ratio, measured side by side in one
// run. The counters themselves tick in both modes (a few relaxed atomic adds per batch
// and per streamed message); what scraping adds is the endpoint's thread answering and
// the scrape reading the service's state.
//
//   metrics_bench [--paths N] [--repetitions K]
#include <httplib.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <string>
#include <thread>
#include <vector>

#include "service/metrics.h"
#include "service/metrics_http.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

double Median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0 : v[v.size() / 2];
}

double ThreadCpuSeconds() {
    timespec t{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}

// One solve to its end; its rays/s over its running time as the server measures it.
double RunSolve(RemoteClient& client, const std::string& scene_id, uint64_t paths) {
    const std::string id =
        client.StartSolve(SolveRequest(scene_id, 11, paths)).solve_id();
    WatchToEnd(client, id, {}, /*patches=*/false);
    const pb::SolveStatus st = client.GetSolve(id);
    client.DeleteSolve(id);
    return st.progress().rays_per_second();
}

int Main(int argc, char** argv) {
    uint64_t paths = 400000;
    int repetitions = 5;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!std::strcmp(argv[i], "--paths")) paths = std::stoull(argv[i + 1]);
        if (!std::strcmp(argv[i], "--repetitions")) repetitions = std::stoi(argv[i + 1]);
    }
    spdlog::set_level(spdlog::level::warn);
    TestServer server;
    MetricsHttpServer http("127.0.0.1:0");
    auto render = [&] {
        ServiceSample sample;
        server.server().service().SampleMetrics(&sample);
        return RenderMetrics(Metrics::Global(), sample);
    };
    std::atomic<uint64_t> scrapes{0};
    std::atomic<uint64_t> scrape_nanos{0};  // the scrapes' time at the client
    http.Start(render);
    RemoteClient client = server.InProcess();
    const std::string scene = client.LoadBuiltin("builtin:cornell", 0.05).scene_id();
    RunSolve(client, scene, paths / 4);  // warm-up: caches, the first allocations

    // What one scrape costs the server, in CPU time of the thread that renders it (which
    // the machine's load does not inflate as it does wall time), with one solve kept.
    const std::string kept = client.StartSolve(SolveRequest(scene, 3, 1000)).solve_id();
    WatchToEnd(client, kept, {}, /*patches=*/false);
    constexpr int kRenders = 2000;
    size_t bytes = 0;
    const double cpu0 = ThreadCpuSeconds();
    for (int i = 0; i < kRenders; ++i) bytes += render().size();
    const double render_us = (ThreadCpuSeconds() - cpu0) / kRenders * 1e6;
    client.DeleteSolve(kept);

    std::vector<double> off, on;
    for (int k = 0; k < repetitions; ++k) {
        // Which mode goes first alternates, so that a drift of the machine's load does
        // not favour one.
        for (int mode = 0; mode < 2; ++mode) {
            const bool scraped = (mode == 0) == (k % 2 == 1);
            if (!scraped) {
                off.push_back(RunSolve(client, scene, paths));
                continue;
            }
            std::atomic<bool> stop{false};
            std::thread scraper([&] {
                httplib::Client c("127.0.0.1", http.port());
                while (!stop) {
                    const auto t0 = std::chrono::steady_clock::now();
                    auto res = c.Get("/metrics");
                    const auto t = std::chrono::steady_clock::now() - t0;
                    scrape_nanos += uint64_t(
                        std::chrono::duration_cast<std::chrono::nanoseconds>(t).count());
                    if (res && res->status == 200) ++scrapes;
                    std::this_thread::sleep_for(std::chrono::milliseconds(10));
                }
            });
            on.push_back(RunSolve(client, scene, paths));
            stop = true;
            scraper.join();
        }
        std::printf("repetition %d: rays/s idle %.4g, scraped %.4g\n", k + 1, off.back(),
                    on.back());
    }
    const double m_off = Median(off), m_on = Median(on);
    // Each repetition's pair ran back to back, so its ratio sees the least drift.
    std::vector<double> ratios;
    for (size_t k = 0; k < on.size(); ++k) ratios.push_back(on[k] / off[k]);
    std::printf(
        "metrics_bench: render_cpu_us=%.1f render_bytes=%zu paths=%llu repetitions=%d "
        "scrapes=%llu mean_scrape_ms=%.3f median rays/s idle=%.4g scraped=%.4g "
        "ratio_of_medians=%.3f median_pair_ratio=%.3f\n",
        render_us, bytes / kRenders, (unsigned long long)paths, repetitions,
        (unsigned long long)scrapes.load(),
        scrapes ? double(scrape_nanos) * 1e-6 / double(scrapes) : 0.0, m_off, m_on,
        m_on / m_off, Median(ratios));
    http.Stop();
    return 0;
}

}  // namespace
}  // namespace rad::service::testing

int main(int argc, char** argv) { return rad::service::testing::Main(argc, argv); }
