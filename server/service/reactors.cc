#include "service/reactors.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>

#include "engine/error.h"
#include "service/error_status.h"
#include "service/exporters.h"
#include "service/metrics.h"

namespace rad::service {
namespace {

constexpr size_t kExportChunkBytes = 1 << 20;

}  // namespace

// The hub's handle on a feed. The hub may hold it after the call is over, so it forwards
// only while its owner is attached; Stop detaches it before the owner goes.
class SnapshotFeed::Sink : public SnapshotListener {
  public:
    Sink(SnapshotFeed* owner, bool wants_patches)
        : owner_(owner), wants_patches_(wants_patches) {}
    bool WantsPatches() const override { return wants_patches_; }
    void OnSnapshot(const std::shared_ptr<const Snapshot>& snapshot) override {
        SnapshotFeed* owner;
        Action action;
        {
            std::lock_guard lock(mu_);
            if (!owner_) return;
            owner = owner_;
            action = owner->Offer(snapshot);
        }
        // Safe without the lock: a write or finish decided above keeps the call alive
        // until it is performed (OnDone needs Finish, and Finish waits for writes).
        owner->Perform(action);
    }
    void Detach() {
        std::lock_guard lock(mu_);
        owner_ = nullptr;
    }

  private:
    std::mutex mu_;
    SnapshotFeed* owner_;
    const bool wants_patches_;
};

void SnapshotFeed::Start(std::shared_ptr<Solve> solve, Selection selection,
                         double min_interval, bool once, uint32_t credit) {
    {
        // Before the hub knows the feed nothing else reads these, but a cancel may
        // already be pumping.
        std::lock_guard lock(mu_);
        solve_ = std::move(solve);
        selection_ = std::move(selection);
        min_interval_ = std::chrono::duration<double>(min_interval);
        once_ = once;
        credit_ = credit;
    }
    if (!once_) {
        Metrics::Global().watchers().Add(1);  // before a Finish can reach Stop
        counted_ = true;
    }
    const bool wants = !selection_.none;
    sink_ = std::make_shared<Sink>(this, wants);
    std::shared_ptr<const Snapshot> latest = solve_->hub().Subscribe(sink_);
    // A late joiner gets the current state at once; if the solve did not compute
    // per-patch values at its latest batch, the next batch will.
    if (wants && latest && !latest->results) solve_->hub().RequestPatches();
    if (latest) Perform(Offer(latest));
}

bool SnapshotFeed::Due(const Snapshot& s) const {
    if (!current_ || IsFinal(s.state) || s.state != current_->state) return true;
    return std::chrono::steady_clock::now() - last_start_ >= min_interval_;
}

SnapshotFeed::Action SnapshotFeed::Offer(const std::shared_ptr<const Snapshot>& s) {
    std::lock_guard lock(mu_);
    if (s->sequence <= newest_seen_) return Action::kNone;  // the hub may repeat one
    // A one-shot result waits for a snapshot with per-patch values (or the last one).
    if (once_ && !selection_.none && !s->results && !IsFinal(s->state))
        return Action::kNone;
    newest_seen_ = s->sequence;
    pending_ = s;
    return Pump();
}

SnapshotFeed::Action SnapshotFeed::Pump() {
    if (writing_ || finished_) return Action::kNone;
    if (cancelled_ || failed_) {
        finished_ = true;
        if (!failed_) {
            final_status_ =
                grpc::Status(grpc::StatusCode::CANCELLED, "the watch was cancelled");
        }
        return Action::kFinish;
    }
    const bool current_sent = !current_ || next_part_ >= parts_;
    if (current_sent && current_ && (IsFinal(current_->state) || once_)) {
        finished_ = true;
        final_status_ = grpc::Status::OK;
        return Action::kFinish;
    }
    if (current_sent) {
        if (!pending_ || !Due(*pending_)) return Action::kNone;
        // Out of credit: the newest stays pending until the client acknowledges one.
        if (credit_ > 0 && unacked_.size() >= credit_ && !IsFinal(pending_->state))
            return Action::kNone;
        current_ = std::move(pending_);
        next_part_ = 0;
        plan_ = PlanUpdate(*current_, selection_, elements_sent_);
        parts_ = plan_.parts();
        if (!plan_.element_ends.empty()) elements_sent_ = plan_.element_ends.back();
        last_start_ = std::chrono::steady_clock::now();
        last_started_ = current_->sequence;
        if (credit_ > 0) unacked_.push_back(current_->sequence);
    }
    FillUpdate(solve_->id(), *current_, selection_, plan_, next_part_, events_sent_,
               &message_);
    if (next_part_ == 0 && current_->events && !current_->events->empty()) {
        events_sent_ = std::max(events_sent_, current_->events->back().sequence);
    }
    ++next_part_;
    writing_ = true;
    return Action::kWrite;
}

void SnapshotFeed::Perform(Action action) {
    if (action == Action::kWrite) {
        Metrics::Global().AddStreamed(once_             ? StreamRpc::kGetResult
                                      : credit_ > 0 ? StreamRpc::kWatchSolveWithCredit
                                                    : StreamRpc::kWatchSolve,
                                      message_.ByteSizeLong());
        port_->WriteUpdate(&message_);
    }
    if (action == Action::kFinish) port_->FinishCall(final_status_);
}

void SnapshotFeed::OnWriteDone(bool ok) {
    Action action;
    {
        std::lock_guard lock(mu_);
        writing_ = false;
        if (!ok) cancelled_ = true;  // the client went away
        action = Pump();
    }
    Perform(action);
}

void SnapshotFeed::Cancel() {
    Action action;
    {
        std::lock_guard lock(mu_);
        cancelled_ = true;
        action = Pump();
    }
    Perform(action);
}

void SnapshotFeed::Fail(const grpc::Status& status) {
    Action action;
    {
        std::lock_guard lock(mu_);
        if (!failed_ && !finished_) {
            failed_ = true;
            final_status_ = status;
        }
        action = Pump();
    }
    Perform(action);
}

void SnapshotFeed::Ack(uint64_t snapshot) {
    Action action;
    {
        std::lock_guard lock(mu_);
        if (snapshot > last_started_) {
            if (!failed_ && !finished_) {
                failed_ = true;
                final_status_ = grpc::Status(
                    grpc::StatusCode::INVALID_ARGUMENT,
                    "ack.snapshot " + std::to_string(snapshot) +
                        " is not a snapshot this stream has sent (the newest sent is " +
                        std::to_string(last_started_) + ")");
            }
        } else {
            while (!unacked_.empty() && unacked_.front() <= snapshot)
                unacked_.pop_front();
        }
        action = Pump();
    }
    Perform(action);
}

void SnapshotFeed::ReadNext() {
    // Under the lock, so that the read starts before any Finish (which is decided under
    // it); gRPC never runs OnReadDone on the thread that starts the read, so this cannot
    // deadlock.
    std::lock_guard lock(mu_);
    if (!finished_ && !failed_ && !cancelled_) port_->ReadNext();
}

void SnapshotFeed::Stop() {
    if (counted_) Metrics::Global().watchers().Add(-1);
    counted_ = false;
    if (!sink_) return;
    sink_->Detach();
    solve_->hub().Unsubscribe(sink_.get());
}

SnapshotStream::SnapshotStream(std::shared_ptr<Solve> solve, Selection selection,
                               double min_interval, bool once) {
    feed_.Start(std::move(solve), std::move(selection), min_interval, once,
                /*credit=*/0);
}

void SnapshotStream::OnDone() {
    feed_.Stop();
    delete this;
}

CreditStream::CreditStream(Opener open) : open_(std::move(open)) {
    StartRead(&request_);  // the start message
}

void CreditStream::OnReadDone(bool ok) {
    if (!ok) {
        // The client closed its side (or the call ended): no more acknowledgements. A
        // started feed goes on to the final snapshot, which needs no credit.
        if (!started_) {
            feed_.Fail(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                                    "WatchSolveWithCredit: the client closed the "
                                    "stream before its `start` message"));
        }
        return;
    }
    Take(request_);
    feed_.ReadNext();
}

void CreditStream::Take(const pb::WatchSolveWithCreditRequest& request) {
    auto invalid = [](const std::string& what) {
        return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                            "WatchSolveWithCredit: " + what);
    };
    switch (request.kind_case()) {
        case pb::WatchSolveWithCreditRequest::kStart: {
            if (started_) {
                feed_.Fail(
                    invalid("`start` is sent once, as the first message; the "
                            "later ones are `ack`s"));
                return;
            }
            started_ = true;
            const int credit = request.start().credit();
            if (credit < 0 || credit > kMaxWatchCredit) {
                feed_.Fail(invalid("start.credit must be in [0, " +
                                   std::to_string(kMaxWatchCredit) +
                                   "] (0 = " + std::to_string(kDefaultWatchCredit) +
                                   "), not " + std::to_string(credit)));
                return;
            }
            try {
                Target target = open_(request.start().watch());
                feed_.Start(std::move(target.solve), std::move(target.selection),
                            target.min_interval, /*once=*/false,
                            uint32_t(credit > 0 ? credit : kDefaultWatchCredit));
            } catch (...) {
                feed_.Fail(
                    ToGrpcStatus(std::current_exception(), "WatchSolveWithCredit"));
            }
            return;
        }
        case pb::WatchSolveWithCreditRequest::kAck:
            if (!started_) {
                feed_.Fail(invalid("the first message must be `start`, not `ack`"));
                return;
            }
            feed_.Ack(request.ack().snapshot());
            return;
        case pb::WatchSolveWithCreditRequest::KIND_NOT_SET:
            feed_.Fail(invalid("a message must set `start` or `ack`"));
            return;
    }
}

void CreditStream::OnDone() {
    feed_.Stop();
    delete this;
}

ExportStream::ExportStream(const ServiceContext* service, std::shared_ptr<Solve> solve,
                           const pb::ExportResultRequest& request) {
    const pb::ExportFormat format = request.format();
    int width = int(request.width() ? request.width() : 512);
    int height = int(request.height() ? request.height() : 512);
    service->jobs().Run([this, solve = std::move(solve), format, width, height] {
        try {
            if (format != pb::EXPORT_FORMAT_CSV && format != pb::EXPORT_FORMAT_PNG &&
                format != pb::EXPORT_FORMAT_PLY && format != pb::EXPORT_FORMAT_GLTF &&
                format != pb::EXPORT_FORMAT_EXR) {
                ThrowInvalid("format: give EXPORT_FORMAT_CSV, _PNG, _PLY, _GLTF or _EXR");
            }
            if (width < 1 || width > 8192 || height < 1 || height > 8192) {
                ThrowInvalid("width and height must be in 1..8192 pixels (0 = 512)");
            }
            std::shared_ptr<const Snapshot> snap = solve->hub().WaitForPatches();
            if (!snap || !snap->results) {
                throw rad::Error(ErrorCode::kFailedPrecondition,
                                 solve->id() + " has no estimate to export");
            }
            const rad::Scene& scene = solve->solve_scene();
            if (snap->element_results) {
                // An adaptive solve: its files are of the mesh at the snapshot.
                const rad::ElementMesh& mesh = *snap->mesh->mesh;
                const std::vector<rad::PatchResult>& r = *snap->element_results;
                if (format == pb::EXPORT_FORMAT_GLTF) {
                    data_ = ExportElementGltf(mesh, r);
                } else if (format == pb::EXPORT_FORMAT_EXR) {
                    data_ =
                        ExportElementExr(solve->solve_caster(), mesh, r, width, height);
                } else if (format == pb::EXPORT_FORMAT_CSV) {
                    data_ = ExportElementCsv(mesh, r);
                } else if (format == pb::EXPORT_FORMAT_PNG) {
                    data_ =
                        ExportElementPng(solve->solve_caster(), mesh, r, width, height);
                } else {
                    data_ = ExportElementPly(mesh, r);
                }
            } else if (format == pb::EXPORT_FORMAT_GLTF) {
                data_ = ExportGltf(scene, *snap->results);
            } else if (format == pb::EXPORT_FORMAT_EXR) {
                data_ = ExportExr(scene, solve->solve_caster(), *snap->results, width, height);
            } else if (format == pb::EXPORT_FORMAT_CSV) {
                data_ = ExportCsv(scene, *snap->results);
            } else if (format == pb::EXPORT_FORMAT_PNG) {
                data_ = ExportPng(scene, solve->solve_caster(), *snap->results, width,
                                  height);
            } else {
                data_ =
                    ExportPly(scene, *snap->results,
                              solve->id() + " of " + scene.name() + ", " +
                                  std::to_string(snap->progress.solve.paths) + " paths");
            }
        } catch (...) {
            Finish(ToGrpcStatus(std::current_exception(), "ExportResult"));
            return;
        }
        WriteNext();
    });
}

void ExportStream::WriteNext() {
    if (started_ && offset_ >= data_.size()) {
        Finish(grpc::Status::OK);
        return;
    }
    started_ = true;  // an empty file still gets one (empty) chunk
    const size_t n = std::min(kExportChunkBytes, data_.size() - offset_);
    message_.set_data(data_.substr(offset_, n));
    message_.set_total_bytes(data_.size());
    offset_ += n;
    Metrics::Global().AddStreamed(StreamRpc::kExportResult, message_.ByteSizeLong());
    StartWrite(&message_);
}

void ExportStream::OnWriteDone(bool ok) {
    if (!ok) {
        Finish(grpc::Status(grpc::StatusCode::CANCELLED, "the export was cancelled"));
        return;
    }
    WriteNext();
}

namespace {

// An upload's files are kept in pieces of about this many bytes: chunks this large are
// moved in whole, smaller ones are joined, so that a client sending tiny chunks cannot
// make the server hold a string header per byte.
constexpr size_t kPieceBytes = 1 << 20;
// An upload that held this much gives its memory back to the system when it fails
// (TrimFreedMemory); a successful one does in LoadUpload.
constexpr uint64_t kTrimBytes = 8 << 20;

grpc::Status ShuttingDown() {
    return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                        "upload: the server is shutting down; upload again once it is "
                        "back");
}

}  // namespace

OpenUploads::OpenUploads(const Limits& limits)
    : idle_seconds_(limits.upload_idle_seconds),
      max_per_connection_(limits.max_uploads_per_connection),
      watchdog_([this] { Watch(); }) {}

OpenUploads::~OpenUploads() {
    {
        std::lock_guard lock(mu_);
        stopping_ = true;
    }
    wake_.notify_all();
    watchdog_.join();
}

void OpenUploads::Add(UploadStream* upload, const std::string& peer) {
    std::lock_guard lock(mu_);
    size_t same = 0;
    for (const auto& [u, p] : open_) same += p == peer && !u->answered();
    if (same >= max_per_connection_) {
        throw rad::Error(ErrorCode::kResourceExhausted,
                         "upload: this connection has " + std::to_string(same) +
                             " uploads open, the server's limit "
                             "(--max-uploads-per-connection); finish one first");
    }
    open_.emplace(upload, peer);
}

void OpenUploads::Remove(UploadStream* upload) {
    std::lock_guard lock(mu_);
    open_.erase(upload);
}

size_t OpenUploads::size() const {
    std::lock_guard lock(mu_);
    return open_.size();
}

void OpenUploads::EndAll() {
    std::lock_guard lock(mu_);
    for (const auto& [upload, peer] : open_) {
        if (upload->End(ShuttingDown())) {
            spdlog::info("upload ended: the server is shutting down peer={}", peer);
        }
    }
}

void OpenUploads::Watch() {
    // Checked a few times per timeout, so that an upload ends at most a quarter of it
    // late (and at least every second, however long the timeout).
    const auto period = std::chrono::duration<double>(
        std::clamp(idle_seconds_ / 4, 0.01, 1.0));
    std::unique_lock lock(mu_);
    while (!stopping_) {
        wake_.wait_for(lock, period);
        for (const auto& [upload, peer] : open_) {
            const double idle = upload->IdleSeconds();
            if (idle < idle_seconds_) continue;
            char why[160];
            std::snprintf(why, sizeof why,
                          "upload: nothing arrived for %.3g s, the server's limit "
                          "(--upload-idle-timeout); the upload was dropped",
                          idle_seconds_);
            if (upload->End(grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED, why))) {
                spdlog::warn("upload ended idle_seconds={:.3f} peer={}", idle, peer);
            }
        }
    }
}

UploadStream::UploadStream(const ServiceContext* service, OpenUploads* open,
                           grpc::CallbackServerContext* context, pb::SceneInfo* response)
    : service_(service),
      open_(open),
      context_(context),
      response_(response),
      last_message_(Clock::now()) {
    // Added before mu_ is taken: OpenUploads locks its own mutex, then an upload's.
    std::exception_ptr refused;
    try {
        open_->Add(this, context_->peer());
    } catch (...) {
        refused = std::current_exception();
    }
    std::lock_guard lock(mu_);
    if (refused) {
        FinishLocked(ToGrpcStatus(refused, "UploadScene"));
    } else if (!finished_) {  // the server's stop may have ended it already
        StartRead(&request_);
    }
}

void UploadStream::Take(pb::UploadSceneRequest& r) {
    if (r.has_header()) {
        if (has_header_) ThrowInvalid("upload: a second header; send exactly one, first");
        if (r.header().obj_file().empty())
            ThrowInvalid("upload: header.obj_file is empty");
        has_header_ = true;
        obj_file_ = r.header().obj_file();
        max_edge_ = r.header().max_edge();
        return;
    }
    if (!has_header_) ThrowInvalid("upload: the first message must be the header");
    if (!r.has_chunk()) ThrowInvalid("upload: a message with neither header nor chunk");
    pb::FileChunk& c = *r.mutable_chunk();
    if (c.file().empty()) ThrowInvalid("upload: a chunk without a file name");
    const uint64_t n = c.data().size();
    if (bytes_ + n > service_->limits().max_scene_bytes) {
        throw rad::Error(ErrorCode::kResourceExhausted,
                         "upload: the scene's files exceed the server's limit of " +
                             std::to_string(service_->limits().max_scene_bytes) +
                             " bytes (--max-scene-bytes)");
    }
    service_->scenes().ReserveUpload(n);
    reserved_ += n;
    bytes_ += n;
    // The chunk's string is moved, not copied, out of the message.
    std::vector<std::string>& pieces = pieces_[c.file()];
    if (!pieces.empty() && pieces.back().size() + n <= kPieceBytes) {
        pieces.back() += c.data();
    } else {
        pieces.push_back(std::move(*c.mutable_data()));
    }
}

void UploadStream::FinishLocked(const grpc::Status& status) {
    finished_ = true;
    // What the upload holds goes before the client hears why (it may retry).
    pieces_.clear();
    if (bytes_ >= kTrimBytes) TrimFreedMemory();
    ReleaseBytes();
    Answer(status);
}

UploadedFiles UploadStream::TakeFiles() {
    UploadedFiles files;
    files.obj_file = obj_file_;
    files.max_edge = max_edge_;
    for (auto& [name, pieces] : pieces_) {
        std::string& text = files.files[name];
        if (pieces.size() == 1) {
            text = std::move(pieces.front());
        } else {
            size_t total = 0;
            for (const std::string& p : pieces) total += p.size();
            text.reserve(total);
            for (std::string& p : pieces) {
                text += p;
                std::string().swap(p);
            }
        }
        pieces.clear();
    }
    pieces_.clear();
    return files;
}

void UploadStream::ReleaseBytes() {
    service_->scenes().ReleaseUpload(reserved_);
    reserved_ = 0;
}

UploadStream::~UploadStream() { ReleaseBytes(); }

void UploadStream::Answer(const grpc::Status& status) {
    answered_.store(true, std::memory_order_release);
    Finish(status);
}

void UploadStream::OnDone() {
    open_->Remove(this);
    delete this;
}

bool UploadStream::End(const grpc::Status& status) {
    std::lock_guard lock(mu_);
    if (finished_) return false;
    FinishLocked(status);
    return true;
}

double UploadStream::IdleSeconds() const {
    std::lock_guard lock(mu_);
    if (finished_) return 0;
    return std::chrono::duration<double>(Clock::now() - last_message_).count();
}

void UploadStream::OnReadDone(bool ok) {
    std::lock_guard lock(mu_);
    if (finished_) return;  // ended by the idle timeout or the server's stop
    if (ok) {
        last_message_ = Clock::now();
        try {
            Take(request_);
        } catch (...) {
            FinishLocked(ToGrpcStatus(std::current_exception(), "UploadScene"));
            return;
        }
        StartRead(&request_);
        return;
    }
    if (context_->IsCancelled()) {
        FinishLocked(grpc::Status(grpc::StatusCode::CANCELLED, "upload cancelled"));
        return;
    }
    if (!has_header_) {
        FinishLocked(
            ToGrpcStatus(std::make_exception_ptr(rad::Error(
                             ErrorCode::kInvalidArgument, "upload: no header was sent")),
                         "UploadScene"));
        return;
    }
    // The job owns the upload from here: neither the watchdog nor the stop ends it.
    finished_ = true;
    service_->jobs().Run([this] {
        try {
            service_->CheckServing();
        } catch (const rad::Error&) {
            pieces_.clear();
            ReleaseBytes();
            Answer(ShuttingDown());
            return;
        }
        try {
            // The files' text is freed inside LoadUpload once parsed, before the ray
            // caster is built.
            std::shared_ptr<const LoadedScene> scene =
                service_->scenes().LoadUpload(TakeFiles());
            ReleaseBytes();
            ToProto(*scene, response_);
        } catch (...) {
            pieces_.clear();  // the files themselves went with the failed load
            if (bytes_ >= kTrimBytes) TrimFreedMemory();
            ReleaseBytes();
            Answer(ToGrpcStatus(std::current_exception(), "UploadScene"));
            return;
        }
        Answer(grpc::Status::OK);
    });
}

}  // namespace rad::service
