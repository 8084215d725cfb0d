// File: tests/service/watch_wake_bench.cc
// watch_wake_bench: what a stalled watcher gets on waking, over WatchSolve and over
// WatchSolveWithCredit side by side on one in-process server and one busy solve (issue
// 12, defect 3), and the update rate of a fast watcher over each. A measurement, not a
// test: it prints the figures and exits 0.
//
//   watch_wake_bench [ROUNDS] [STALL_SECONDS] [MAX_EDGE]
//
// Each round runs the plain watcher (also with a small client-side HTTP/2 window), then
// the credit ones (credit 1 and 2), each on its own connection, so that a drift in the
// machine's load touches every kind alike.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include "service_test_util.h"
#include "watch_wake.h"

using namespace rad::service::testing;

namespace {

struct Kind {
    const char* name;
    Flow flow;
    int credit;
    bool small_window = false;  // the client's HTTP/2 window pinned small (see Channel)
};

// A connection of its own. With `small_window` the client turns off BDP probing and asks
// for a 64 KiB stream window, the transport-side mitigation a WatchSolve client could use.
std::shared_ptr<grpc::Channel> Channel(const std::string& address, bool small_window) {
    if (!small_window) return rad::cli::MakeChannel(address);
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(64 << 20);
    args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
    args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, 64 << 10);
    return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
}

struct Sums {
    int rounds = 0, stale = 0, stale_max = 0;
    double mib = 0, mib_max = 0, to_fresh = 0, rate = 0;
};

// Snapshots per second a watcher that reads everything completes over `seconds`.
double FastRate(const std::string& address, const std::string& id, const Kind& kind,
                double seconds) {
    RemoteClient client(Channel(address, kind.small_window));
    pb::WatchSolveRequest w;
    w.set_solve_id(id);
    int n = 0;
    const auto start = std::chrono::steady_clock::now();
    const auto end = start + std::chrono::duration<double>(seconds);
    client.Watch(
        w,
        [&](const RemoteSnapshot&) {
            ++n;
            return std::chrono::steady_clock::now() < end;
        },
        kind.flow);
    return n / std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
                   .count();
}

}  // namespace

int main(int argc, char** argv) {
    const int rounds = argc > 1 ? std::atoi(argv[1]) : 3;
    const double stall = argc > 2 ? std::atof(argv[2]) : 5;
    const double edge = argc > 3 ? std::atof(argv[3]) : 0.012;
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", edge);
    const std::string id =
        client.StartSolve(SolveRequest(scene.scene_id(), 7, uint64_t(1) << 40, 4000))
            .solve_id();
    std::printf("scene builtin:cornell, max edge %g: %llu patches; stall %.1f s\n", edge,
                (unsigned long long)scene.patch_count(), stall);
    const std::vector<Kind> kinds = {{"WatchSolve", Flow::kPlain, 0},
                                     {"plain 64K", Flow::kPlain, 0, true},
                                     {"credit 1", Flow::kCredit, 1},
                                     {"credit 2", Flow::kCredit, 2}};
    std::map<std::string, Sums> sums;
    double snapshot_mib = 0;
    for (int r = 0; r < rounds; ++r) {
        for (const Kind& k : kinds) {
            RemoteClient own(Channel(server.address(), k.small_window));
            WakeResult w = StallAndWake(own, id, k.flow, k.credit, 2.0, stall);
            Sums& s = sums[k.name];
            s.rounds++;
            s.stale += w.stale;
            s.stale_max = std::max(s.stale_max, w.stale);
            s.mib += w.stale_bytes / 1048576.0;
            s.mib_max = std::max(s.mib_max, w.stale_bytes / 1048576.0);
            s.to_fresh += w.to_fresh;
            snapshot_mib = std::max(snapshot_mib, w.snapshot_bytes / 1048576.0);
            std::printf(
                "round %d %-10s: %d stale snapshots, %.2f MiB before the newest, "
                "%.3f s to it\n",
                r, k.name, w.stale, w.stale_bytes / 1048576.0, w.to_fresh);
            std::fflush(stdout);
        }
        for (const Kind& k : kinds) {
            if (k.flow == Flow::kCredit && k.credit != 2) continue;
            sums[k.name].rate += FastRate(server.address(), id, k, 3.0);
        }
    }
    std::printf("\nsnapshot size %.2f MiB\n", snapshot_mib);
    std::printf("%-10s  %-12s %-10s %-14s %-12s %s\n", "stream", "stale mean",
                "stale max", "MiB mean/max", "to newest s", "fast watcher snapshots/s");
    for (const Kind& k : kinds) {
        const Sums& s = sums[k.name];
        const double n = std::max(1, s.rounds);
        char rate[32] = "-";
        if (s.rate > 0) std::snprintf(rate, sizeof rate, "%.2f", s.rate / n);
        std::printf("%-10s  %-12.2f %-10d %5.2f/%-8.2f %-12.3f %s\n", k.name, s.stale / n,
                    s.stale_max, s.mib / n, s.mib_max, s.to_fresh / n, rate);
    }
    if (sums["WatchSolve"].rate > 0) {
        std::printf("fast watcher rate over WatchSolve's: credit 2 %.3f, plain 64K %.3f\n",
                    sums["credit 2"].rate / sums["WatchSolve"].rate,
                    sums["plain 64K"].rate / sums["WatchSolve"].rate);
    }
    client.CancelSolve(id);
    return 0;
}
