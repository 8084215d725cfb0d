// File: tests/service/watch_credit_test.cc
// WatchSolveWithCredit (issue 12, defect 3): a watcher that stops reading gets, on
// waking, at most its credit of old snapshots before the newest, and the bytes they take
// are bounded; the final state arrives even with no acknowledgements; bad messages end
// the call with INVALID_ARGUMENT naming what is wrong while the server goes on serving;
// cancel and deadlines work; and the numbers are WatchSolve's, bit for bit.

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <vector>

#include "service_test_util.h"
#include "watch_wake.h"

namespace rad::service::testing {
namespace {

using grpc::StatusCode;

bool Contains(const std::string& text, const std::string& part) {
    return text.find(part) != std::string::npos;
}

// A solve that publishes large snapshots (about 1 MB of per-patch data) many times a
// second, long after the test is over (it is cancelled at the end).
std::string StartBusySolve(RemoteClient& client) {
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0.012);
    EXPECT_GT(scene.patch_count(), 10000u);
    pb::StartSolveRequest r = SolveRequest(scene.scene_id(), 7, uint64_t(1) << 40, 4000);
    return client.StartSolve(r).solve_id();
}

// Sends `messages` on a fresh credit call and returns how it ended.
grpc::Status CreditCallWith(RemoteClient& client,
                            const std::vector<pb::WatchSolveWithCreditRequest>& messages,
                            bool close = true) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    auto stream = client.stub().WatchSolveWithCredit(&context);
    for (const auto& m : messages) stream->Write(m);
    if (close) stream->WritesDone();
    pb::SolveUpdate update;
    while (stream->Read(&update)) {
    }
    return stream->Finish();
}

pb::WatchSolveWithCreditRequest Start(const std::string& id, int credit) {
    pb::WatchSolveWithCreditRequest m;
    m.mutable_start()->mutable_watch()->set_solve_id(id);
    m.mutable_start()->set_credit(credit);
    return m;
}

pb::WatchSolveWithCreditRequest Ack(uint64_t snapshot) {
    pb::WatchSolveWithCreditRequest m;
    m.mutable_ack()->set_snapshot(snapshot);
    return m;
}

// The defect: over WatchSolve a watcher that slept 15 s first got 4-8 snapshots 14-15 s
// old. Over the credit stream, with credit C, at most C come before the newest, and they
// are at most C snapshots' bytes. (watch_wake_bench measures both streams side by side;
// run over WatchSolve this scenario gave more stale snapshots than the bound.)
TEST(WatchCredit, StalledWatcherWakesToTheNewestAfterAtMostItsCredit) {
    TestServer server;
    RemoteClient client = server.Tcp();
    const std::string id = StartBusySolve(client);
    for (int credit : {1, 2}) {
        SCOPED_TRACE("credit " + std::to_string(credit));
        WakeResult w = StallAndWake(client, id, Flow::kCredit, credit, 1.0, 3.0);
        EXPECT_GE(w.before, 2);
        EXPECT_TRUE(w.reached);
        EXPECT_LE(w.stale, credit);
        EXPECT_LE(w.stale_bytes, uint64_t(credit) * w.snapshot_bytes);
        EXPECT_GT(w.snapshot_bytes, 500000u);  // the scenario's snapshots are large
        // Generous: the newest is one round trip and one snapshot away, not seconds.
        EXPECT_LT(w.to_fresh, 2.5);
    }
    client.CancelSolve(id);
}

// The final snapshot needs no credit: a client that never acknowledges anything still
// gets it, and the stream ends with OK.
TEST(WatchCredit, FinalStateArrivesWithoutAcknowledgements) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0.1);
    const std::string id =
        client.StartSolve(SolveRequest(scene.scene_id(), 3, 400000, 5000)).solve_id();
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    auto stream = client.stub().WatchSolveWithCredit(&context);
    ASSERT_TRUE(stream->Write(Start(id, 1)));
    pb::SolveUpdate update, last;
    int snapshots = 0;
    while (stream->Read(&update)) {
        if (update.part_index() + 1 == update.part_count()) snapshots++;
        last = update;
    }
    grpc::Status status = stream->Finish();
    EXPECT_TRUE(status.ok()) << status.error_message();
    EXPECT_EQ(last.state(), pb::SOLVE_STATE_DONE);
    EXPECT_EQ(last.progress().paths(), 400000u);
    // The first one (credit 1) and the final one: nothing between without an ack.
    EXPECT_LE(snapshots, 2);
}

TEST(WatchCredit, BadMessagesAreRefusedNamingWhatIsWrong) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0);
    const std::string id =
        client.StartSolve(SolveRequest(scene.scene_id(), 3, uint64_t(1) << 40, 2000))
            .solve_id();
    struct Case {
        const char* what;
        std::vector<pb::WatchSolveWithCreditRequest> messages;
        StatusCode code;
        const char* names;
    };
    pb::WatchSolveWithCreditRequest bad_interval = Start(id, 0);
    bad_interval.mutable_start()->mutable_watch()->set_min_interval_seconds(-1);
    const std::vector<Case> cases = {
        {"negative credit",
         {Start(id, -1)},
         StatusCode::INVALID_ARGUMENT,
         "start.credit"},
        {"huge credit",
         {Start(id, 1 << 30)},
         StatusCode::INVALID_ARGUMENT,
         "start.credit"},
        {"credit just past the limit",
         {Start(id, 5)},
         StatusCode::INVALID_ARGUMENT,
         "[0, 4]"},
        {"two starts",
         {Start(id, 1), Start(id, 1)},
         StatusCode::INVALID_ARGUMENT,
         "`start` is sent once"},
        {"ack first", {Ack(1)}, StatusCode::INVALID_ARGUMENT, "must be `start`"},
        {"empty message",
         {pb::WatchSolveWithCreditRequest()},
         StatusCode::INVALID_ARGUMENT,
         "`start` or `ack`"},
        {"ack of a snapshot not sent",
         {Start(id, 1), Ack(uint64_t(1) << 50)},
         StatusCode::INVALID_ARGUMENT,
         "ack.snapshot"},
        {"closed before start", {}, StatusCode::INVALID_ARGUMENT, "before its `start`"},
        {"unknown solve", {Start("solve-99", 0)}, StatusCode::NOT_FOUND, "solve-99"},
        {"bad interval",
         {bad_interval},
         StatusCode::INVALID_ARGUMENT,
         "min_interval_seconds"},
    };
    for (const Case& c : cases) {
        grpc::Status s = CreditCallWith(client, c.messages);
        EXPECT_EQ(s.error_code(), c.code) << c.what << ": " << s.error_message();
        EXPECT_TRUE(Contains(s.error_message(), c.names))
            << c.what << ": " << s.error_message();
    }
    // An old acknowledgement (a repeat, or below one sent before) is harmless.
    {
        grpc::ClientContext context;
        auto stream = client.stub().WatchSolveWithCredit(&context);
        ASSERT_TRUE(stream->Write(Start(id, 2)));
        pb::SolveUpdate update;
        int acked = 0;
        while (acked < 4 && stream->Read(&update)) {
            if (update.part_index() + 1 < update.part_count()) continue;
            stream->Write(Ack(update.snapshot()));
            stream->Write(Ack(update.snapshot()));
            stream->Write(Ack(0));
            acked++;
        }
        EXPECT_EQ(acked, 4);
        context.TryCancel();
        EXPECT_EQ(stream->Finish().error_code(), StatusCode::CANCELLED);
    }
    // The server goes on serving.
    EXPECT_EQ(client.GetSolve(id).state(), pb::SOLVE_STATE_RUNNING);
    client.CancelSolve(id);
    RemoteSnapshot last = WatchToEnd(client, id);
    EXPECT_EQ(last.head.state(), pb::SOLVE_STATE_CANCELLED);
}

TEST(WatchCredit, CancelAndDeadlineEndTheStream) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0.1);
    const std::string id =
        client.StartSolve(SolveRequest(scene.scene_id(), 5, uint64_t(1) << 40, 5000))
            .solve_id();
    {
        // A deadline ends a watch that is still reading.
        grpc::ClientContext context;
        context.set_deadline(std::chrono::system_clock::now() +
                             std::chrono::milliseconds(500));
        auto stream = client.stub().WatchSolveWithCredit(&context);
        stream->Write(Start(id, 0));
        pb::SolveUpdate update;
        while (stream->Read(&update)) {
            if (update.part_index() + 1 == update.part_count())
                stream->Write(Ack(update.snapshot()));
        }
        EXPECT_EQ(stream->Finish().error_code(), StatusCode::DEADLINE_EXCEEDED);
    }
    {
        // And one that is out of credit, not reading.
        grpc::ClientContext context;
        context.set_deadline(std::chrono::system_clock::now() +
                             std::chrono::milliseconds(500));
        auto stream = client.stub().WatchSolveWithCredit(&context);
        stream->Write(Start(id, 1));
        std::this_thread::sleep_for(std::chrono::milliseconds(800));
        EXPECT_EQ(stream->Finish().error_code(), StatusCode::DEADLINE_EXCEEDED);
    }
    // The client's Watch stops when its callback says so.
    pb::WatchSolveRequest w;
    w.set_solve_id(id);
    int seen = 0;
    client.Watch(w, [&](const RemoteSnapshot&) { return ++seen < 3; });
    EXPECT_EQ(seen, 3);
    // A cancelled solve's final state ends a credit watch with OK.
    pb::SolveState final_state = pb::SOLVE_STATE_UNSPECIFIED;
    int snapshots = 0;
    client.Watch(w, [&](const RemoteSnapshot& s) {
        if (++snapshots == 2) client.CancelSolve(id);
        final_state = s.head.state();
        return true;
    });
    EXPECT_EQ(final_state, pb::SOLVE_STATE_CANCELLED);
}

// Same seed, same budget: the credit stream's final numbers are WatchSolve's, bit for
// bit.
TEST(WatchCredit, FinalNumbersEqualWatchSolves) {
    TestServer server;
    RemoteClient client = server.Tcp();
    pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0.1);
    std::vector<std::vector<rad::PatchResult>> finals;
    for (Flow flow : {Flow::kCredit, Flow::kPlain}) {
        const std::string id =
            client.StartSolve(SolveRequest(scene.scene_id(), 11, 300000, 20000))
                .solve_id();
        pb::WatchSolveRequest w;
        w.set_solve_id(id);
        RemoteSnapshot last = client.Watch(
            w, [](const RemoteSnapshot&) { return true; }, flow);
        EXPECT_EQ(last.head.state(), pb::SOLVE_STATE_DONE);
        EXPECT_EQ(last.head.progress().paths(), 300000u);
        finals.push_back(ToResults(last));
        EXPECT_TRUE(BitEqual(finals.back(), client.GetResult(id)));
    }
    EXPECT_FALSE(finals[0].empty());
    EXPECT_TRUE(BitEqual(finals[0], finals[1]));
}

TEST(WatchCredit, NeedsTheBearerToken) {
    ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.limits = TestLimits();
    options.auth_token = "a token";
    RadiosityServer server(options);
    RemoteClient none(server.address());
    pb::WatchSolveRequest w;
    w.set_solve_id("solve-1");
    EXPECT_EQ(CodeOf([&] { none.Watch(w, [](auto&) { return true; }); }),
              StatusCode::UNAUTHENTICATED);
}

}  // namespace
}  // namespace rad::service::testing
