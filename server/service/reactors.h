// File: reactors.h
// The streaming calls, one reactor object per call.
//
// SnapshotStream (WatchSolve, GetResult) keeps exactly one write in flight. Snapshots
// reach it from the solve's hub; while a write is in flight only the newest one is kept
// (`pending_`), so a slow client coalesces to the latest estimate and never makes the
// solve, the hub or other watchers wait. A snapshot is sent whole, part after part,
// before the next one starts, so a client always assembles a consistent estimate. Of an
// adaptive solve's mesh a stream sends what it has not sent yet: all of it first, then
// the elements each refinement pass made (the mesh only grows).
//
// ExportStream (ExportResult) waits on a background job for an estimate with per-patch
// values, writes the file into memory there, then streams it in 1 MiB chunks.
//
// UploadStream (UploadScene) collects the files' chunks, checking the byte limits as they
// come, and builds the scene on a background job when the client closes its side.
// OpenUploads ends the uploads that go quiet, and all of them when the server stops.
#pragma once

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <condition_variable>
#include <map>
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

class SnapshotStream : public grpc::ServerWriteReactor<pb::SolveUpdate> {
  public:
    // `once`: send one snapshot with per-patch values (or the final one), then finish.
    SnapshotStream(std::shared_ptr<Solve> solve, Selection selection, double min_interval,
                   bool once);
    void OnWriteDone(bool ok) override;
    void OnCancel() override;
    void OnDone() override;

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

    const std::shared_ptr<Solve> solve_;
    const Selection selection_;
    const std::chrono::duration<double> min_interval_;
    const bool once_;
    std::shared_ptr<Sink> sink_;

    std::mutex mu_;
    std::shared_ptr<const Snapshot> current_;  // being sent, part by part
    UpdatePlan plan_;                          // its parts
    uint32_t next_part_ = 0, parts_ = 0;
    uint32_t elements_sent_ = 0;  // elements of the mesh sent, current_'s included
    std::shared_ptr<const Snapshot> pending_;  // the newest not yet started
    uint64_t newest_seen_ = 0;
    uint32_t events_sent_ = 0;
    std::chrono::steady_clock::time_point last_start_;
    bool writing_ = false, cancelled_ = false, finished_ = false;
    grpc::Status final_status_;
    pb::SolveUpdate message_;  // the write in flight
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
// the server's stop. An upload is here from its start until its OnDone.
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

  private:
    using Clock = std::chrono::steady_clock;
    void Take(pb::UploadSceneRequest& request);  // mu_ held
    void FinishLocked(const grpc::Status& status);  // mu_ held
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
};

}  // namespace rad::service
