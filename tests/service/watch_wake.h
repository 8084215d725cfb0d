// File: tests/service/watch_wake.h
// The stalled-watcher scenario that watch_credit_test checks and watch_wake_bench
// measures: a watcher reads a running solve for a while, stops reading, then reads again,
// counting what it gets before the solve's newest state. Over WatchSolve (kPlain) what
// the transport took while it slept comes first; over WatchSolveWithCredit (kCredit) at
// most `credit` snapshots do.
#pragma once

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "client/remote_client.h"

namespace rad::service::testing {

namespace pb = ::radiosity::v1;
using rad::cli::RemoteClient;
using Flow = rad::cli::RemoteClient::WatchFlow;

// A watch call read one message at a time, over either RPC; the credit one acknowledges
// each complete snapshot when it is read.
class WatchCall {
  public:
    WatchCall(RemoteClient& client, const std::string& id, Flow flow, int credit)
        : flow_(flow) {
        pb::WatchSolveRequest request;
        request.set_solve_id(id);
        if (flow == Flow::kPlain) {
            reader_ = client.stub().WatchSolve(&context_, request);
        } else {
            stream_ = client.stub().WatchSolveWithCredit(&context_);
            pb::WatchSolveWithCreditRequest start;
            *start.mutable_start()->mutable_watch() = request;
            start.mutable_start()->set_credit(credit);
            stream_->Write(start);
        }
    }
    // The next message, false at the end; *completed: it completed a snapshot, whose
    // head it is.
    bool Read(pb::SolveUpdate* update, bool* completed) {
        const bool ok =
            flow_ == Flow::kPlain ? reader_->Read(update) : stream_->Read(update);
        if (!ok) return false;
        bytes_ += update->ByteSizeLong();
        *completed = update->part_index() + 1 >= update->part_count();
        if (*completed && flow_ == Flow::kCredit) {
            pb::WatchSolveWithCreditRequest ack;
            ack.mutable_ack()->set_snapshot(update->snapshot());
            stream_->Write(ack);
        }
        return true;
    }
    uint64_t bytes() const { return bytes_; }
    grpc::Status CancelAndFinish() {
        context_.TryCancel();
        return flow_ == Flow::kPlain ? reader_->Finish() : stream_->Finish();
    }

  private:
    const Flow flow_;
    grpc::ClientContext context_;
    std::unique_ptr<grpc::ClientReader<pb::SolveUpdate>> reader_;
    std::unique_ptr<
        grpc::ClientReaderWriter<pb::WatchSolveWithCreditRequest, pb::SolveUpdate>>
        stream_;
    uint64_t bytes_ = 0;
};

// What a watcher got on waking.
struct WakeResult {
    int before = 0;               // complete snapshots read before the stall
    int stale = 0;                // complete snapshots older than the newest at waking
    uint64_t stale_bytes = 0;     // bytes read after waking before the first fresh one
    uint64_t snapshot_bytes = 0;  // the largest snapshot's bytes (its parts together)
    double to_fresh = 0;          // seconds from waking to the first fresh snapshot
    bool reached = false;         // a fresh (or the final) snapshot came
};

inline bool IsFinalState(pb::SolveState s) {
    return s == pb::SOLVE_STATE_DONE || s == pb::SOLVE_STATE_CANCELLED ||
           s == pb::SOLVE_STATE_FAILED;
}

// Reads solve `id` for `read_s` seconds, sleeps `stall_s` without reading, then reads
// until a snapshot at least as new as the solve's newest at waking (GetSolve's progress,
// compared by paths) or the final one. The solve must be running throughout.
inline WakeResult StallAndWake(RemoteClient& client, const std::string& id, Flow flow,
                               int credit, double read_s, double stall_s) {
    using Clock = std::chrono::steady_clock;
    WakeResult r;
    WatchCall call(client, id, flow, credit);
    pb::SolveUpdate update;
    bool completed = false;
    uint64_t snapshot_start = 0;
    auto note_size = [&] {
        r.snapshot_bytes = std::max(r.snapshot_bytes, call.bytes() - snapshot_start);
        snapshot_start = call.bytes();
    };
    const auto read_until = Clock::now() + std::chrono::duration<double>(read_s);
    while (Clock::now() < read_until && call.Read(&update, &completed)) {
        if (!completed) continue;
        note_size();
        r.before++;
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(stall_s));
    const uint64_t newest = client.GetSolve(id).progress().paths();
    const auto woke = Clock::now();
    const uint64_t bytes0 = call.bytes();
    while (call.Read(&update, &completed)) {
        if (!completed) continue;
        note_size();
        if (update.progress().paths() >= newest || IsFinalState(update.state())) {
            r.reached = true;
            r.to_fresh = std::chrono::duration<double>(Clock::now() - woke).count();
            break;
        }
        r.stale++;
        r.stale_bytes = call.bytes() - bytes0;
    }
    call.CancelAndFinish();
    return r;
}

}  // namespace rad::service::testing
