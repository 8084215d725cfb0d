// File: reactors.h
// The streaming calls, one reactor object per call.
//
// SnapshotStream (WatchSolve, GetResult) and CreditStream (WatchSolveWithCredit) send a
// solve's snapshots through a SnapshotFeed: one write in flight, coalesced to the newest
// snapshot, each sent whole; a credit stream also bounds the snapshots in flight by the
// client's acknowledgements (see SnapshotFeed).
//
// ExportStream (ExportResult) waits on a background job for an estimate with per-patch
// values, writes the file into memory there, then streams it in 1 MiB chunks.
//
// UploadStream (UploadScene) collects the files' chunks, checking the byte limits as they
// come, and builds the scene on a background job when the client closes its side.
// OpenUploads ends the uploads that go quiet, and all of them when the server stops.
#pragma once

#include <grpcpp/grpcpp.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <map>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "radiosity/v1/radiosity.pb.h"
#include "service/proto_convert.h"
#include "service/scene_store.h"
#include "service/service_context.h"
#include "service/snapshot.h"
#include "service/solve.h"

namespace rad::service {

// A stream that fails at once (bad request, unknown id).
template <typename Message>
class FailedStream : public grpc::ServerWriteReactor<Message> {
  public:
    explicit FailedStream(const grpc::Status& status) { this->Finish(status); }
    void OnDone() override { delete this; }
};

// An upload refused before its first read (no credentials).
class FailedUpload : public grpc::ServerReadReactor<pb::UploadSceneRequest> {
  public:
    explicit FailedUpload(const grpc::Status& status) { this->Finish(status); }
    void OnDone() override { delete this; }
};

// A WatchSolveWithCredit call refused before its first read (no credentials).
class FailedCreditStream
    : public grpc::ServerBidiReactor<pb::WatchSolveWithCreditRequest, pb::SolveUpdate> {
  public:
    explicit FailedCreditStream(const grpc::Status& status) { this->Finish(status); }
    void OnDone() override { delete this; }
};

// What a watch stream sends, and when: the core that SnapshotStream and CreditStream
// share. It keeps exactly one write in flight. Snapshots reach it from the solve's hub;
// while a write is in flight only the newest one is kept (`pending_`), so a slow client
// coalesces to the latest estimate and never makes the solve, the hub or other watchers
// wait. A snapshot is sent whole, part after part, before the next one starts, so a
// client always assembles a consistent estimate. Of an adaptive solve's mesh a stream
// sends what it has not sent yet: all of it first, then the elements each refinement
// pass made (the mesh only grows).
//
// A finished write only means that gRPC took the bytes, so without credit the transport
// (HTTP/2 windows, socket buffers) may hold several snapshots a client has not read. With
// credit C a new snapshot starts only while fewer than C sent ones are unacknowledged by
// the client (the final one excepted, so that it always arrives): a client that stops
// reading holds at most C old snapshots, and the next one after them is the newest.
class SnapshotFeed {
  public:
    // The reactor that carries the feed's messages; the feed calls it with no lock held,
    // except ReadNext (see there).
    class Port {
      public:
        virtual void WriteUpdate(const pb::SolveUpdate* message) = 0;
        virtual void FinishCall(const grpc::Status& status) = 0;
        // Starts the next read of the client's messages (CreditStream).
        virtual void ReadNext() {}

      protected:
        ~Port() = default;
    };

    explicit SnapshotFeed(Port* port) : port_(port) {}
    // Subscribes to the solve's snapshots and sends the latest one. `once`: send one
    // snapshot with per-patch values (or the final one), then finish. `credit`: the
    // unacknowledged snapshots allowed in flight; 0 = no bound but the transport's.
    void Start(std::shared_ptr<Solve> solve, Selection selection, double min_interval,
               bool once, uint32_t credit);
    void OnWriteDone(bool ok);
    void Cancel();
    // Ends the call with `status` once no write is in flight (a bad client message); the
    // first failure wins, and none after the call has finished.
    void Fail(const grpc::Status& status);
    // The client has processed every snapshot up to sequence `snapshot`; one this stream
    // has not sent fails the call (INVALID_ARGUMENT), an older one than acked is a no-op.
    void Ack(uint64_t snapshot);
    // Has the port start its next read unless the call is over.
    void ReadNext();
    // Detaches from the hub (OnDone).
    void Stop();

  private:
    class Sink;
    // What to do once no lock is held: gRPC calls are never made under a lock, so that a
    // reaction gRPC might run on this thread cannot deadlock. Once `writing_` or
    // `finished_` is set, nothing else touches the message or finishes the call.
    enum class Action { kNone, kWrite, kFinish };
    Action Offer(const std::shared_ptr<const Snapshot>& snapshot);  // mu_ not held
    Action Pump();                                                  // mu_ held
    void Perform(Action action);                                    // no lock held
    bool Due(const Snapshot& s) const;                              // mu_ held

    Port* const port_;
    std::shared_ptr<Solve> solve_;  // set by Start, then constant
    Selection selection_;
    std::chrono::duration<double> min_interval_{0};
    bool once_ = false;
    uint32_t credit_ = 0;
    bool counted_ = false;  // in the metrics' watcher gauge (a watch, not a GetResult)
    std::shared_ptr<Sink> sink_;

    std::mutex mu_;
    std::shared_ptr<const Snapshot> current_;  // being sent, part by part
    UpdatePlan plan_;                          // its parts
    uint32_t next_part_ = 0, parts_ = 0;
    uint32_t elements_sent_ = 0;  // elements of the mesh sent, current_'s included
    std::shared_ptr<const Snapshot> pending_;  // the newest not yet started
    uint64_t newest_seen_ = 0;
    uint32_t events_sent_ = 0;
    std::deque<uint64_t> unacked_;  // sequences started and not yet acknowledged
    uint64_t last_started_ = 0;
    std::chrono::steady_clock::time_point last_start_;
    bool writing_ = false, cancelled_ = false, failed_ = false, finished_ = false;
    grpc::Status final_status_;
    pb::SolveUpdate message_;  // the write in flight
};

// WatchSolve and GetResult: a feed without credit on a server-streaming call.
class SnapshotStream : public grpc::ServerWriteReactor<pb::SolveUpdate>,
                       private SnapshotFeed::Port {
  public:
    // `once`: send one snapshot with per-patch values (or the final one), then finish.
    SnapshotStream(std::shared_ptr<Solve> solve, Selection selection, double min_interval,
                   bool once);
    void OnWriteDone(bool ok) override { feed_.OnWriteDone(ok); }
    void OnCancel() override { feed_.Cancel(); }
    void OnDone() override;

  private:
    void WriteUpdate(const pb::SolveUpdate* message) override { StartWrite(message); }
    void FinishCall(const grpc::Status& status) override { Finish(status); }

    SnapshotFeed feed_{this};
};

// The credit a WatchSolveWithCredit stream gets when its start message asks for 0, and
// the most it may ask for (README, "API overview").
inline constexpr int kDefaultWatchCredit = 2;
inline constexpr int kMaxWatchCredit = 4;

// WatchSolveWithCredit: the client's first message says what to watch and with how much
// credit, its later ones acknowledge the snapshots it has processed.
class CreditStream
    : public grpc::ServerBidiReactor<pb::WatchSolveWithCreditRequest, pb::SolveUpdate>,
      private SnapshotFeed::Port {
  public:
    // What a start message's WatchSolveRequest resolves to.
    struct Target {
        std::shared_ptr<Solve> solve;
        Selection selection;
        double min_interval = 0;
    };
    // Resolves a WatchSolveRequest as WatchSolve does; throws rad::Error when it cannot.
    using Opener = std::function<Target(const pb::WatchSolveRequest&)>;

    explicit CreditStream(Opener open);
    void OnReadDone(bool ok) override;
    void OnWriteDone(bool ok) override { feed_.OnWriteDone(ok); }
    void OnCancel() override { feed_.Cancel(); }
    void OnDone() override;

  private:
    void WriteUpdate(const pb::SolveUpdate* message) override { StartWrite(message); }
    void FinishCall(const grpc::Status& status) override { Finish(status); }
    void ReadNext() override { StartRead(&request_); }
    void Take(const pb::WatchSolveWithCreditRequest& request);

    const Opener open_;
    SnapshotFeed feed_{this};
    pb::WatchSolveWithCreditRequest request_;  // the read in flight
    bool started_ = false;  // only OnReadDone touches it, and reads come one at a time
};

class ExportStream : public grpc::ServerWriteReactor<pb::ExportChunk> {
  public:
    ExportStream(const ServiceContext* service, std::shared_ptr<Solve> solve,
                 const pb::ExportResultRequest& request);
    void OnWriteDone(bool ok) override;
    void OnCancel() override {}
    void OnDone() override { delete this; }

  private:
    void WriteNext();

    std::string data_;
    size_t offset_ = 0;
    bool started_ = false;
    pb::ExportChunk message_;
};

class UploadStream;

// The uploads in progress, for what concerns them all: a watchdog thread that ends one
// which has sent nothing for Limits::upload_idle_seconds, the count per connection, and
// the server's stop. An upload is here from its start until its OnDone; the count per
// connection leaves out those already answered, so that a client may start its next
// upload as soon as it has the status of the last one (gRPC runs OnDone a little later).
class OpenUploads {
  public:
    explicit OpenUploads(const Limits& limits);
    ~OpenUploads();  // stops the watchdog
    OpenUploads(const OpenUploads&) = delete;
    OpenUploads& operator=(const OpenUploads&) = delete;

    // Throws RESOURCE_EXHAUSTED when `peer` has Limits::max_uploads_per_connection open.
    void Add(UploadStream* upload, const std::string& peer);
    void Remove(UploadStream* upload);
    // The server stops: every upload still receiving ends UNAVAILABLE. Uploads already
    // building their scene finish on their own.
    void EndAll();
    size_t size() const;

  private:
    void Watch();

    const double idle_seconds_;
    const size_t max_per_connection_;
    mutable std::mutex mu_;  // held while an upload is ended, so that it cannot go
    std::condition_variable wake_;
    bool stopping_ = false;
    std::map<UploadStream*, std::string> open_;  // with their peers
    std::thread watchdog_;                       // last: it uses the members above
};

class UploadStream : public grpc::ServerReadReactor<pb::UploadSceneRequest> {
  public:
    UploadStream(const ServiceContext* service, OpenUploads* open,
                 grpc::CallbackServerContext* context, pb::SceneInfo* response);
    ~UploadStream() override;  // releases the bytes it reserved
    void OnReadDone(bool ok) override;
    void OnCancel() override {}
    void OnDone() override;

    // Ends the upload with `status` unless it has ended or is building its scene;
    // returns whether it did. From OpenUploads, on its thread or the server's stop.
    bool End(const grpc::Status& status);
    // Seconds since the last message arrived (or the call started); 0 once it no longer
    // receives.
    double IdleSeconds() const;
    // Whether the call's status has been sent (or is being sent): it no longer counts
    // towards its connection's limit.
    bool answered() const { return answered_.load(std::memory_order_acquire); }

  private:
    using Clock = std::chrono::steady_clock;
    void Take(pb::UploadSceneRequest& request);  // mu_ held
    void FinishLocked(const grpc::Status& status);  // mu_ held
    // Every end of the call goes through here: marks it answered, then Finish().
    void Answer(const grpc::Status& status);
    // Each file's bytes in one string, freeing the pieces as they are copied, so that
    // the copy never doubles what the upload holds.
    UploadedFiles TakeFiles();
    void ReleaseBytes();

    const ServiceContext* const service_;
    OpenUploads* const open_;
    grpc::CallbackServerContext* const context_;
    pb::SceneInfo* const response_;
    pb::UploadSceneRequest request_;

    mutable std::mutex mu_;
    // Set once the call is finished or handed to the job that builds the scene; after
    // that nothing but that job touches the upload's bytes.
    bool finished_ = false;
    Clock::time_point last_message_;
    std::string obj_file_;
    double max_edge_ = 0;
    bool has_header_ = false;
    // Each file's bytes in pieces of about kPieceBytes (chunks moved out of their
    // messages, small ones joined), so that growing never copies what came before.
    std::map<std::string, std::vector<std::string>> pieces_;
    uint64_t bytes_ = 0;
    uint64_t reserved_ = 0;  // of the store's bytes in flight (SceneStore::ReserveUpload)
    std::atomic<bool> answered_{false};
};

}  // namespace rad::service
