// File: tests/service/service_test.cc
// End-to-end tests of the radiosity service over real loopback TCP (a server on a free
// port in this process) and, where marked, over the in-process channel as well: served
// results equal offline solves bit for bit, watch streams (late join, reconnect,
// decimation, slow readers), concurrent solves, pause and resume, cancel latency and
// graceful shutdown. Timing bounds are generous (10-50x what they measure here), so a
// loaded machine does not fail them.

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <thread>

#include "engine/builtin_scenes.h"
#include "engine/output.h"
#include "sanitized.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

rad::Scene Builtin(const std::string& spec, double max_edge = 0) {
    rad::BuildOptions options;
    options.max_edge = max_edge;
    return rad::MakeBuiltinScene(spec, options);
}

std::string LocalCsv(const rad::Scene& scene,
                     const std::vector<rad::PatchResult>& results) {
    std::ostringstream out;
    rad::WriteCsv(out, scene, results);
    return std::move(out).str();
}

enum class Transport { kTcp, kInProcess };

class EndToEnd : public ::testing::TestWithParam<Transport> {
  protected:
    RemoteClient Client() {
        return GetParam() == Transport::kTcp ? server_.Tcp() : server_.InProcess();
    }
    TestServer server_;
};

// The uploaded room, chunked into 100-byte pieces, solved in batches of 1000 paths (not a
// multiple of the engine's 1,024-path chunk) to a budget that is a multiple of neither:
// the watched final snapshot, GetResult and the CSV export all equal the offline solve
// with the same seed, bit for bit.
TEST_P(EndToEnd, UploadSolveWatchMatchesOfflineBitForBit) {
    RemoteClient client = Client();
    pb::SceneInfo scene = UploadRoom(client, /*max_edge=*/0.5, /*chunk_bytes=*/100);
    EXPECT_EQ(scene.patch_count(), 24u);
    EXPECT_EQ(scene.face_count(), 6u);
    EXPECT_EQ(scene.emitter_count(), 4u);

    const uint64_t paths = 50'000 + 17;
    pb::SolveStatus st =
        client.StartSolve(SolveRequest(scene.scene_id(), 42, paths, 1000));
    int snapshots = 0;
    RemoteSnapshot last =
        WatchToEnd(client, st.solve_id(), [&](const RemoteSnapshot&) { ++snapshots; });
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE) << last.head.stop_reason();
    EXPECT_EQ(last.head.progress().paths(), paths);
    EXPECT_GE(snapshots, 2);

    rad::Scene local = LocalRoom(0.5);
    rad::WalkOptions walk;
    walk.seed = 42;
    auto expected =
        LocalSolve(local, walk, rad::PolicySpec::Parse("reflectance"), true, paths);
    EXPECT_TRUE(BitEqual(ToResults(last), expected));
    EXPECT_TRUE(BitEqual(client.GetResult(st.solve_id()), expected));
    EXPECT_EQ(client.Export(st.solve_id(), pb::EXPORT_FORMAT_CSV),
              LocalCsv(local, expected));
}

INSTANTIATE_TEST_SUITE_P(Transports, EndToEnd,
                         ::testing::Values(Transport::kTcp, Transport::kInProcess),
                         [](const auto& info) {
                             return info.param == Transport::kTcp ? "Tcp" : "InProcess";
                         });

// Gathering on the Cornell box with a per-patch policy sent as an array: same bytes as
// offline, and the PNG and PLY exports are well formed.
TEST(Service, GatheringWithAlphaArrayAndExports) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    ASSERT_EQ(scene.patch_count(), 19u);
    std::vector<float> alpha(19, 0.75f);
    alpha[18] = 0.9f;
    pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 5, 19 * 1000);
    r.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
    r.mutable_options()->mutable_policy()->Clear();
    r.mutable_options()->mutable_policy()->mutable_alpha()->Assign(alpha.begin(),
                                                                   alpha.end());
    pb::SolveStatus st = client.StartSolve(r);
    ASSERT_EQ(WatchToEnd(client, st.solve_id(), {}, false).head.state(),
              pb::SOLVE_STATE_DONE);

    rad::Scene local = Builtin("builtin:cornell");
    rad::WalkOptions walk;
    walk.estimator = rad::Estimator::kGathering;
    walk.seed = 5;
    rad::PolicySpec spec;
    spec.kind = rad::PolicySpec::Kind::kArray;
    spec.values = alpha;
    auto expected = LocalSolve(local, walk, spec, true, 19 * 1000);
    EXPECT_EQ(client.Export(st.solve_id(), pb::EXPORT_FORMAT_CSV),
              LocalCsv(local, expected));

    std::string png = client.Export(st.solve_id(), pb::EXPORT_FORMAT_PNG, 64, 48);
    ASSERT_GT(png.size(), 8u);
    EXPECT_EQ(png.substr(1, 3), "PNG");
    std::string ply = client.Export(st.solve_id(), pb::EXPORT_FORMAT_PLY);
    const size_t header_end = ply.find("end_header\n");
    ASSERT_NE(header_end, std::string::npos);
    const std::string header = ply.substr(0, header_end);
    EXPECT_NE(header.find("format binary_little_endian 1.0"), std::string::npos);
    EXPECT_NE(header.find("element vertex 76"), std::string::npos);  // 19 quads
    EXPECT_NE(header.find("element face 19"), std::string::npos);
    // 76 vertices of 3 floats and 3 colour bytes, 19 faces of a count byte and 4 indices.
    EXPECT_EQ(ply.size() - header_end - 11, 76u * 27 + 19u * 29);
}

// Per-patch arrays are split into parts of at most max_patches_per_message, and subsets
// (a range, a list of indices) carry exactly the patches asked for.
TEST(Service, SnapshotsSplitIntoPartsAndSelectPatches) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0.05);
    const uint64_t n = scene.patch_count();
    ASSERT_GT(n, 1000u);
    pb::SolveStatus st = client.StartSolve(SolveRequest(scene.scene_id(), 3, 20'000));
    std::vector<rad::PatchResult> all = client.GetResult(st.solve_id());
    ASSERT_EQ(WatchToEnd(client, st.solve_id(), {}, false).head.state(),
              pb::SOLVE_STATE_DONE);
    all = client.GetResult(st.solve_id());
    ASSERT_EQ(all.size(), n);

    pb::WatchSolveRequest w;
    w.set_solve_id(st.solve_id());
    w.set_max_patches_per_message(100);
    int parts = 0;
    {
        grpc::ClientContext context;
        auto reader = client.stub().WatchSolve(&context, w);
        pb::SolveUpdate u;
        while (reader->Read(&u)) {
            EXPECT_LE(u.radiosity_size(), 300);
            EXPECT_EQ(u.part_index(), uint32_t(parts));
            EXPECT_EQ(u.part_count(), (n + 99) / 100);
            ++parts;
        }
        EXPECT_TRUE(reader->Finish().ok());
    }
    EXPECT_EQ(uint64_t(parts), (n + 99) / 100);

    w.mutable_patches()->set_first(10);
    w.mutable_patches()->set_count(250);
    RemoteSnapshot range = client.Watch(w, [](const RemoteSnapshot&) { return true; });
    ASSERT_EQ(range.patches.size(), 250u);
    for (size_t k = 0; k < 250; ++k) {
        EXPECT_EQ(range.patches[k], 10 + k);
        EXPECT_EQ(range.radiosity[3 * k], all[10 + k].radiosity[0]);
        EXPECT_EQ(range.variance[3 * k + 2], all[10 + k].variance[2]);
    }
    w.mutable_patches()->Clear();
    for (uint32_t i : {7u, 3u, 999u}) w.mutable_patches()->add_indices(i);
    RemoteSnapshot list = client.Watch(w, [](const RemoteSnapshot&) { return true; });
    ASSERT_EQ(list.patches, (std::vector<uint32_t>{7, 3, 999}));
    EXPECT_EQ(list.radiosity[3 * 2 + 1], all[999].radiosity[1]);
}

// A watcher that joins a running solve gets its current state first, with the whole
// event history; one that reconnects gets the then-current snapshot; one that joins a
// finished solve gets the final snapshot and the end of the stream.
TEST(Service, LateJoinAndReconnectGetTheCurrentStateFirst) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 9, 0, 8192);
    r.mutable_stopping()->set_max_seconds(1.5);
    pb::SolveStatus st = client.StartSolve(r);
    // Joins once the solve has played a batch or more: 300 ms in, or later if its first
    // batch takes longer (under TSan on a slow machine it had not ended 300 ms in, in 3
    // of 11 runs).
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    uint64_t before = 0;
    WaitFor(
        [&] {
            before = client.GetSolve(st.solve_id()).progress().paths();
            return before > 0;
        },
        std::chrono::seconds(5));
    ASSERT_GT(before, 0u);

    pb::WatchSolveRequest w;
    w.set_solve_id(st.solve_id());
    const auto t0 = Clock::now();
    double first_after = -1;
    uint64_t first_paths = 0, last_snapshot = 0;
    int seen = 0;
    client.Watch(w, [&](const RemoteSnapshot& s) {
        if (seen++ == 0) {
            first_after = Seconds(t0);
            first_paths = s.head.progress().paths();
            EXPECT_GE(s.head.events_size(), 1);
            EXPECT_EQ(s.head.events(0).kind(), pb::EVENT_KIND_STARTED);
        } else {
            EXPECT_TRUE(s.has_patches);  // from the second snapshot on at the latest
        }
        last_snapshot = s.head.snapshot();
        return seen < 3;  // then disconnect
    });
    EXPECT_GE(first_paths, before);
    EXPECT_LT(first_after, 1.0);
    EXPECT_EQ(seen, 3);

    // Reconnect: the first snapshot is the newest, not an old one replayed.
    uint64_t reconnect_snapshot = 0;
    client.Watch(w, [&](const RemoteSnapshot& s) {
        reconnect_snapshot = s.head.snapshot();
        EXPECT_GE(s.head.events_size(), 1);  // the history again, for a new stream
        return false;
    });
    EXPECT_GE(reconnect_snapshot, last_snapshot);

    // A result mid-run: the current estimate, waited for at the next batch boundary.
    EXPECT_EQ(client.GetResult(st.solve_id()).size(), 19u);

    RemoteSnapshot final_state = WatchToEnd(client, st.solve_id());
    ASSERT_EQ(final_state.head.state(), pb::SOLVE_STATE_DONE);
    EXPECT_NE(final_state.head.stop_reason().find("time budget"), std::string::npos);
    int after_end = 0;
    RemoteSnapshot late =
        WatchToEnd(client, st.solve_id(), [&](const RemoteSnapshot&) { ++after_end; });
    EXPECT_EQ(after_end, 1);
    EXPECT_EQ(late.head.snapshot(), final_state.head.snapshot());
    EXPECT_TRUE(late.has_patches);
}

// Two solves at once, on different scenes and seeds, share the threads (one each) and
// both equal their offline solves.
TEST(Service, TwoConcurrentSolvesBothMatchOffline) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo cornell = client.LoadBuiltin("builtin:cornell", 0.1);
    pb::SceneInfo room = UploadRoom(client, 0.25);
    const uint64_t paths = 400'000;
    pb::SolveStatus a =
        client.StartSolve(SolveRequest(cornell.scene_id(), 1, paths, 16384));
    pb::SolveStatus b = client.StartSolve(SolveRequest(room.scene_id(), 2, paths, 16384));
    std::atomic<uint32_t> min_threads_a{99};
    std::thread watch_a([&] {
        RemoteClient own = server.Tcp();
        WatchToEnd(
            own, a.solve_id(),
            [&](const RemoteSnapshot& s) {
                if (s.head.progress().paths() > 0) {
                    min_threads_a =
                        std::min(min_threads_a.load(), s.head.progress().threads());
                }
            },
            false);
    });
    RemoteSnapshot fb = WatchToEnd(client, b.solve_id());
    watch_a.join();
    ASSERT_EQ(fb.head.state(), pb::SOLVE_STATE_DONE);
    ASSERT_EQ(client.GetSolve(a.solve_id()).state(), pb::SOLVE_STATE_DONE);
    EXPECT_EQ(min_threads_a.load(), 1u);  // while both ran, each had half of 2 threads

    rad::WalkOptions walk;
    walk.seed = 1;
    EXPECT_TRUE(BitEqual(client.GetResult(a.solve_id()),
                         LocalSolve(Builtin("builtin:cornell", 0.1), walk,
                                    rad::PolicySpec::Parse("reflectance"), true, paths)));
    walk.seed = 2;
    EXPECT_TRUE(BitEqual(ToResults(fb),
                         LocalSolve(LocalRoom(0.25), walk,
                                    rad::PolicySpec::Parse("reflectance"), true, paths)));
}

// A watcher that stops reading holds at most a snapshot or two in flight; the solve and a
// fast watcher go on, and when the slow one reads again it gets the newest state, not a
// backlog. Snapshots here are ~520 KB (10844 patches); the slow client's channel keeps
// HTTP/2's initial 64 KB flow-control window (no BDP probing), so what the transport
// buffers between its reads is less than one snapshot.
TEST(Service, SlowWatcherDoesNotStallTheSolveOrOtherWatchers) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0.015);
    const uint64_t batch = 4096, batches = 100;
    pb::SolveStatus st =
        client.StartSolve(SolveRequest(scene.scene_id(), 4, batch * batches, batch));

    std::atomic<bool> solve_done{false};
    int slow_seen = 0;
    pb::SolveState slow_last = pb::SOLVE_STATE_UNSPECIFIED;
    std::thread slow([&] {
        grpc::ChannelArguments args;
        args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
        args.SetMaxReceiveMessageSize(64 << 20);
        RemoteClient own(grpc::CreateCustomChannel(
            server.address(), grpc::InsecureChannelCredentials(), args));
        pb::WatchSolveRequest w;
        w.set_solve_id(st.solve_id());
        own.Watch(w, [&](const RemoteSnapshot& s) {
            if (slow_seen++ == 0) {
                while (!solve_done)
                    std::this_thread::sleep_for(std::chrono::milliseconds(5));
            }
            slow_last = s.head.state();
            return true;
        });
    });
    int fast_seen = 0;
    RemoteSnapshot fast_last =
        WatchToEnd(client, st.solve_id(), [&](const RemoteSnapshot&) { ++fast_seen; });
    solve_done = true;
    slow.join();
    ASSERT_EQ(fast_last.head.state(), pb::SOLVE_STATE_DONE);
    // The fast watcher kept getting updates while the slow one held its stream: most
    // batches, the 2-core machine coalescing a few. Under a sanitizer the watcher's own
    // decoding competes with four instrumented solve threads, and a loaded CI machine ran
    // it at 18 of 100 (coalescing is then what the stream is meant to do), so there the
    // test asks only that updates went on arriving. Whether stalled watchers slow fast
    // ones at all is the soak benchmark's figure (README, "Soak and load").
    EXPECT_GE(fast_seen, kSanitized ? 5 : int(batches / 2));
    // The slow one: its first, what was in flight when it stalled, and the newest.
    EXPECT_LE(slow_seen, 6);
    EXPECT_EQ(slow_last, pb::SOLVE_STATE_DONE);
}

// A solve with one huge batch stops within 64 paths per thread of the cancel: measured
// from the CancelSolve call to the final update's arrival at a watcher.
TEST(Service, CancelStopsWithinAFewPaths) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    pb::SolveStatus st = client.StartSolve(
        SolveRequest(scene.scene_id(), 6, uint64_t(1) << 40, uint64_t(1) << 30));
    std::atomic<double> cancelled_at{0};
    const auto t0 = Clock::now();
    std::thread canceller([&] {
        RemoteClient own = server.Tcp();
        std::this_thread::sleep_for(std::chrono::milliseconds(300));
        cancelled_at = Seconds(t0);
        own.CancelSolve(st.solve_id());
    });
    RemoteSnapshot last = WatchToEnd(client, st.solve_id(), {}, false);
    const double latency = Seconds(t0) - cancelled_at;
    canceller.join();
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_CANCELLED);
    EXPECT_EQ(last.head.stop_reason(), "cancelled by a client");
    const uint64_t paths = last.head.progress().paths();
    EXPECT_GT(paths, 0u);
    EXPECT_EQ(paths % rad::kStopPollPaths, 0u);  // it stopped at one of the chunks' polls
    // 64 Cornell paths take ~0.02 ms; the bound allows for a loaded machine.
    EXPECT_LT(latency, 0.25) << "cancel latency " << latency << " s";
    std::printf("cancel latency: %.2f ms\n", latency * 1e3);
    // The estimate so far is kept.
    EXPECT_EQ(client.GetResult(st.solve_id()).size(), 19u);
}

// Pausing interrupts a batch within 64 paths per thread, mid-block, which keeps
// determinism (the next batch carries on from the first path not played): a solve paused
// and resumed (and extended while paused) equals the offline solve of the same budget.
TEST(Service, PauseResumeAndBudgetChangesKeepTheResultExact) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 8, 100'000, 1 << 20);
    r.set_start_paused(true);
    pb::SolveStatus st = client.StartSolve(r);
    EXPECT_EQ(st.state(), pb::SOLVE_STATE_PAUSED);

    pb::UpdateSolveRequest u;
    u.set_solve_id(st.solve_id());
    u.set_max_paths(3'000'000);
    u.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    client.UpdateSolve(u);
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    u.Clear();
    u.set_solve_id(st.solve_id());
    u.set_action(pb::UpdateSolveRequest::ACTION_PAUSE);
    client.UpdateSolve(u);

    pb::WatchSolveRequest w;
    w.set_solve_id(st.solve_id());
    RemoteSnapshot paused = client.Watch(w, [](const RemoteSnapshot& s) {
        return s.head.state() != pb::SOLVE_STATE_PAUSED || s.head.progress().paths() == 0;
    });
    ASSERT_EQ(paused.head.state(), pb::SOLVE_STATE_PAUSED);
    const uint64_t at_pause = paused.head.progress().paths();
    EXPECT_GT(at_pause, 0u);
    EXPECT_LT(at_pause, 3'000'000u);
    EXPECT_TRUE(paused.has_patches);
    EXPECT_EQ(client.GetSolve(st.solve_id()).progress().paths(), at_pause);

    u.set_action(pb::UpdateSolveRequest::ACTION_RESUME);
    client.UpdateSolve(u);
    RemoteSnapshot last = WatchToEnd(client, st.solve_id());
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
    EXPECT_EQ(last.head.progress().paths(), 3'000'000u);
    std::vector<pb::EventKind> kinds;
    const pb::SolveStatus final_status = client.GetSolve(st.solve_id());
    for (const auto& e : final_status.events()) kinds.push_back(e.kind());
    EXPECT_NE(std::find(kinds.begin(), kinds.end(), pb::EVENT_KIND_PAUSED), kinds.end());
    EXPECT_NE(std::find(kinds.begin(), kinds.end(), pb::EVENT_KIND_RESUMED), kinds.end());
    EXPECT_NE(std::find(kinds.begin(), kinds.end(), pb::EVENT_KIND_STOPPING_CHANGED),
              kinds.end());

    rad::WalkOptions walk;
    walk.seed = 8;
    EXPECT_TRUE(
        BitEqual(ToResults(last),
                 LocalSolve(Builtin("builtin:cornell"), walk,
                            rad::PolicySpec::Parse("reflectance"), true, 3'000'000)));
}

// A target error stops the solve once it is reached; the decimated watcher gets updates
// no more often than it asked for.
TEST(Service, TargetErrorStopsTheSolveAndWatchersMayDecimate) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 10, 0, 4096);
    r.mutable_stopping()->set_target_relative_error(0.001);
    pb::SolveStatus st = client.StartSolve(r);
    pb::WatchSolveRequest w;
    w.set_solve_id(st.solve_id());
    w.set_min_interval_seconds(0.1);
    w.mutable_patches()->set_none(true);
    // Arrival times of the updates that the interval governs: a change of state (and the
    // final update) is sent at once, so each of those starts a new run of arrivals.
    std::vector<std::vector<double>> runs;
    pb::SolveState state = pb::SOLVE_STATE_UNSPECIFIED;
    const auto t0 = Clock::now();
    RemoteSnapshot last = client.Watch(w, [&](const RemoteSnapshot& s) {
        EXPECT_FALSE(s.has_patches);
        if (runs.empty() || s.head.state() != state) runs.emplace_back();
        state = s.head.state();
        runs.back().push_back(Seconds(t0));
        return true;
    });
    ASSERT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
    EXPECT_NE(last.head.stop_reason().find("target relative error"), std::string::npos);
    EXPECT_LE(last.head.progress().relative_standard_error(), 0.001);
    // Within a run the server starts an update at least 0.1 s after the one before. What
    // the client sees is that spacing plus each message's delivery delay, which a loaded
    // machine can stretch for one message and not the next, so single gaps are not
    // checked: over a run of n updates, n - 1 intervals of 0.1 s must fit in the time
    // from its first arrival to its last, give or take two deliveries' delays (0.05 s).
    size_t intervals = 0;
    for (const std::vector<double>& run : runs) {
        const size_t n = run.size();
        if (n < 2) continue;
        intervals += n - 1;
        EXPECT_LE(0.1 * double(n - 1), run.back() - run.front() + 0.05)
            << n << " updates in " << run.back() - run.front() << " s";
    }
    // The solve runs for about a second, so the check above had something to check.
    EXPECT_GE(intervals, 3u);
}

// SIGTERM's path: Shutdown cancels running solves, their watchers get the final update,
// and it returns promptly.
TEST(Service, ShutdownEndsSolvesAndStreamsGracefully) {
    auto server = std::make_unique<TestServer>();
    RemoteClient client = server->Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    pb::SolveStatus st = client.StartSolve(SolveRequest(scene.scene_id(), 12, 0, 8192));
    RemoteSnapshot last;
    grpc::StatusCode watch_code = grpc::StatusCode::UNKNOWN;
    std::thread watcher([&] {
        RemoteClient own = server->Tcp();
        watch_code = CodeOf([&] { last = WatchToEnd(own, st.solve_id(), {}, false); });
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    const auto t0 = Clock::now();
    server->server().Shutdown(5);
    watcher.join();
    EXPECT_LT(Seconds(t0), 2.0);
    EXPECT_EQ(watch_code, grpc::StatusCode::OK);
    EXPECT_EQ(last.head.state(), pb::SOLVE_STATE_CANCELLED);
    EXPECT_EQ(last.head.stop_reason(), "the server is shutting down");
}

}  // namespace
}  // namespace rad::service::testing
