// File: tests/soak/radiosity_soak.cc
// radiosity-soak: a load generator that leaves a real radiosity-server running under a
// fixed load for a fixed time and checks what an operator would check afterwards.
//
//   radiosity-soak [--duration S] [--solves N] [--watchers M] [--server HOST:PORT]...
//
// It starts build/bin/radiosity-server on a free loopback port (or uses --server) and
// for --duration seconds keeps N solves running (a new one starts as each finishes, with
// small time budgets, shooting and gathering, policy and walk changes, pauses), each
// followed by M watchers of four kinds: fast (read everything), stalled (stop reading
// for --stall seconds, then read again), reconnecting (drop the call and open it again)
// and cancelled (a client-side cancel in the middle of the stream); beside them, uploads
// and deletes of scenes and bad requests with the status codes they must get.
//
// What it measures (README, "Soak and load"): the server's RSS after the warm-up, at the
// end and its peak; every call's status code (an unexpected one is a failure); every
// stream's final state against the solve's (a stream that ends without it, or hangs, lost
// it); the fast watchers' update rate in phases with and without stalled watchers,
// interleaved A B B A so that a linear drift cancels; what a stalled watcher gets on
// waking. It prints a summary and one line "soak-json {...}", and exits 1 when a check
// fails, 2 for bad flags.
#include <grpcpp/grpcpp.h>
#include <httplib.h>
#include <signal.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "client/remote_client.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "server_process.h"

namespace rad::soak {
namespace {

namespace pb = ::radiosity::v1;
using Clock = std::chrono::steady_clock;
using grpc::StatusCode;

// ---------------------------------------------------------------------------------------
// Options and the run's clock
// ---------------------------------------------------------------------------------------

struct Options {
    std::string server;      // empty: start one
    int server_pid = 0;      // for RSS with --server
    std::string server_bin;  // default: beside this binary
    std::vector<std::string> server_args;
    std::string server_log = "soak-server.log";
    std::string data_dir = RADIOSITY_SOAK_DATA;
    double duration = 60;
    double warmup = -1;  // -1: a sixth of the duration, at most 60 s
    double phase = 10;
    double stall = 4;
    int solves = 2;
    int watchers = 8;
    std::vector<int> mix = {4, 2, 1, 1};  // fast, stalled, reconnecting, cancelled
    double cornell_edge = 0.1;
    double upload_interval = 2;
    double bad_interval = 0.5;
    double drain = 30;
    double max_rss_growth = 5;  // percent
    double min_rate_ratio = 0;  // 0: reported, not checked
    int max_stale = -1;         // -1: reported, not checked
    uint64_t seed = 1;
    std::string json_file;
};

// The run's schedule: a warm-up, then measured phases in blocks A B B A, where A has no
// stalled watchers and B has them; the same solves run through both.
class Schedule {
  public:
    explicit Schedule(const Options& o)
        : start_(Clock::now()), warmup_(o.warmup), end_(o.duration) {
        const double measured = std::max(0.0, o.duration - o.warmup);
        blocks_ = std::max(1, int(measured / (4 * o.phase)));
        phase_ = measured / (4 * blocks_);
    }
    // The run's time 0: when the load starts, after the scenes are loaded.
    void Start() { start_ = Clock::now(); }
    double Now() const {
        return std::chrono::duration<double>(Clock::now() - start_).count();
    }
    double warmup() const { return warmup_; }
    double phase() const { return phase_; }
    int phases() const { return 4 * blocks_; }
    // The phase at time t: -1 during the warm-up, 0 .. phases() - 1, phases() after.
    int PhaseAt(double t) const {
        if (t < warmup_) return -1;
        return std::min(phases(), int((t - warmup_) / phase_));
    }
    // Whether stalled watchers run in phase p: during the warm-up (so that it sees every
    // kind of load) and in the B phases of each A B B A block.
    static bool Stalled(int p) { return p < 0 || p % 4 == 1 || p % 4 == 2; }
    double PhaseEnd(int p) const { return warmup_ + (p + 1) * phase_; }
    double end() const { return end_; }

  private:
    Clock::time_point start_;
    double warmup_, end_;
    int blocks_;
    double phase_;
};

// ---------------------------------------------------------------------------------------
// Status codes of every call
// ---------------------------------------------------------------------------------------

const char* CodeName(StatusCode c) {
    switch (c) {
        case StatusCode::OK:
            return "OK";
        case StatusCode::CANCELLED:
            return "CANCELLED";
        case StatusCode::UNKNOWN:
            return "UNKNOWN";
        case StatusCode::INVALID_ARGUMENT:
            return "INVALID_ARGUMENT";
        case StatusCode::DEADLINE_EXCEEDED:
            return "DEADLINE_EXCEEDED";
        case StatusCode::NOT_FOUND:
            return "NOT_FOUND";
        case StatusCode::ALREADY_EXISTS:
            return "ALREADY_EXISTS";
        case StatusCode::PERMISSION_DENIED:
            return "PERMISSION_DENIED";
        case StatusCode::RESOURCE_EXHAUSTED:
            return "RESOURCE_EXHAUSTED";
        case StatusCode::FAILED_PRECONDITION:
            return "FAILED_PRECONDITION";
        case StatusCode::ABORTED:
            return "ABORTED";
        case StatusCode::OUT_OF_RANGE:
            return "OUT_OF_RANGE";
        case StatusCode::UNIMPLEMENTED:
            return "UNIMPLEMENTED";
        case StatusCode::INTERNAL:
            return "INTERNAL";
        case StatusCode::UNAVAILABLE:
            return "UNAVAILABLE";
        case StatusCode::DATA_LOSS:
            return "DATA_LOSS";
        case StatusCode::UNAUTHENTICATED:
            return "UNAUTHENTICATED";
        default:
            return "?";
    }
}

// Every call's outcome by operation and code, and the failures: codes the operation must
// not get, and broken checks, each with what happened (the first few kept in full).
class Ledger {
  public:
    // Counts `status` for `op`; returns whether it was one of `expected`.
    bool Call(const std::string& op, const grpc::Status& status,
              std::initializer_list<StatusCode> expected) {
        const bool ok = std::find(expected.begin(), expected.end(),
                                  status.error_code()) != expected.end();
        std::lock_guard lock(m_);
        calls_[op][CodeName(status.error_code())]++;
        if (!ok) {
            unexpected_++;
            Note(op + ": " + CodeName(status.error_code()) + " " +
                 status.error_message());
        }
        return ok;
    }
    // A broken check that is not a status code (lost final state, a stream going back).
    void Failure(const std::string& kind, const std::string& what) {
        std::lock_guard lock(m_);
        failures_[kind]++;
        Note(kind + ": " + what);
    }
    uint64_t unexpected() const {
        std::lock_guard lock(m_);
        return unexpected_;
    }
    uint64_t Failures(const std::string& kind) const {
        std::lock_guard lock(m_);
        auto it = failures_.find(kind);
        return it == failures_.end() ? 0 : it->second;
    }
    std::map<std::string, std::map<std::string, uint64_t>> calls() const {
        std::lock_guard lock(m_);
        return calls_;
    }
    std::map<std::string, uint64_t> failures() const {
        std::lock_guard lock(m_);
        return failures_;
    }
    std::vector<std::string> notes() const {
        std::lock_guard lock(m_);
        return notes_;
    }

  private:
    void Note(const std::string& text) {
        if (notes_.size() < 40) notes_.push_back(text);
    }
    mutable std::mutex m_;
    std::map<std::string, std::map<std::string, uint64_t>> calls_;
    std::map<std::string, uint64_t> failures_;
    std::vector<std::string> notes_;
    uint64_t unexpected_ = 0;
};

// A deadline for unary calls: a server that stops answering shows as DEADLINE_EXCEEDED,
// which no operation expects.
void SetDeadline(grpc::ClientContext* context, double seconds = 30) {
    context->set_deadline(std::chrono::system_clock::now() +
                          std::chrono::milliseconds(int64_t(seconds * 1000)));
}

// The soak's clients retry what only reads, as a long-running client should: a call that
// fails UNAVAILABLE before the server answered (its connection could not be made, or
// went) is tried again up to 4 times, after waits drawn from [0, 1], [0, 2], [0, 4] and
// [0, 5] s (gRPC's retry policy). Together they outlast the 1 s gRPC waits before it
// connects again, but for 0.5% of draws (under 1.5 s in all), so a lone failed connect
// on a loaded machine no longer fails the run, while a server that stays unreachable
// still does. Calls that change state are not retried: a retry of one the server did
// receive would do it twice. The server counts the retries it sees
// (radiosity_retried_calls_total), and the summary prints them.
constexpr const char* kRetryReads = R"({"methodConfig": [{
  "name": [{"service": "radiosity.v1.RadiosityService", "method": "WatchSolve"},
           {"service": "radiosity.v1.RadiosityService", "method": "WatchSolveWithCredit"},
           {"service": "radiosity.v1.RadiosityService", "method": "GetSolve"},
           {"service": "radiosity.v1.RadiosityService", "method": "ListSolves"},
           {"service": "radiosity.v1.RadiosityService", "method": "GetScene"},
           {"service": "radiosity.v1.RadiosityService", "method": "ListScenes"},
           {"service": "radiosity.v1.RadiosityService", "method": "GetResult"},
           {"service": "radiosity.v1.RadiosityService", "method": "ExportResult"},
           {"service": "grpc.health.v1.Health"}],
  "retryPolicy": {"maxAttempts": 5, "initialBackoff": "1s", "maxBackoff": "5s",
                  "backoffMultiplier": 2, "retryableStatusCodes": ["UNAVAILABLE"]}}]})";

// A channel with a TCP connection of its own (gRPC otherwise shares one connection
// between channels to the same address), as separate clients have.
std::shared_ptr<grpc::Channel> OwnChannel(const std::string& address) {
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(64 << 20);
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    args.SetServiceConfigJSON(kRetryReads);
    return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
}

// The server's count of retried calls, read from its metrics endpoint; nothing when it
// does not answer or has no such line.
std::optional<uint64_t> RetriedCalls(const std::string& metrics_address) {
    const size_t colon = metrics_address.rfind(':');
    if (colon == std::string::npos) return std::nullopt;
    try {
        httplib::Client http(metrics_address.substr(0, colon),
                             std::stoi(metrics_address.substr(colon + 1)));
        http.set_connection_timeout(5);
        http.set_read_timeout(5);
        auto res = http.Get("/metrics");
        if (!res || res->status != 200) return std::nullopt;
        const std::string name = "\nradiosity_retried_calls_total ";
        const size_t at = res->body.find(name);
        if (at == std::string::npos) return std::nullopt;
        return std::stoull(res->body.substr(at + name.size()));
    } catch (const std::exception&) {  // a port or a count that is not a number
        return std::nullopt;
    }
}

// ---------------------------------------------------------------------------------------
// Solves and the streams that watch them
// ---------------------------------------------------------------------------------------

enum Kind { kFast, kStalled, kReconnecting, kCancelled, kKinds };
const char* KindName(int k) {
    static const char* names[] = {"fast", "stalled", "reconnecting", "cancelled"};
    return names[k];
}

bool Final(pb::SolveState s) {
    return s == pb::SOLVE_STATE_DONE || s == pb::SOLVE_STATE_CANCELLED ||
           s == pb::SOLVE_STATE_FAILED;
}

// How one stream that the server ended with OK ended: its last complete snapshot.
struct StreamEnd {
    int kind = kFast;
    bool complete = false;  // it had a complete snapshot at all
    pb::SolveState state = pb::SOLVE_STATE_UNSPECIFIED;
    uint64_t paths = 0, batch = 0;
};

struct SolveRecord {
    std::string id;
    std::string description;
    // Watchers on it; it is deleted only when none are left (a reconnecting watcher
    // must find it again).
    std::atomic<int> holders{0};
    // The newest snapshot a watcher of it has received.
    std::atomic<uint64_t> newest{0};
    std::atomic<bool> finished{false};
    // The solve's final status from GetSolve, once finished.
    pb::SolveState final_state = pb::SOLVE_STATE_UNSPECIFIED;
    uint64_t final_paths = 0, final_batch = 0;
    std::mutex m;
    std::vector<StreamEnd> ends;
    void SeeSnapshot(uint64_t s) {
        uint64_t n = newest.load();
        while (s > n && !newest.compare_exchange_weak(n, s)) {
        }
    }
};

// One solve slot: the solve running in it now; its controller replaces it when it ends.
struct Slot {
    std::mutex m;
    std::condition_variable cv;
    std::shared_ptr<SolveRecord> current;
    bool closed = false;  // no solve will start in it any more

    // The current solve unless it is `exclude`, held for a watcher; waits for a new one;
    // nothing once the slot is closed and its last solve is `exclude`.
    std::shared_ptr<SolveRecord> Acquire(const SolveRecord* exclude) {
        std::unique_lock lock(m);
        cv.wait(lock, [&] { return (current && current.get() != exclude) || closed; });
        if (!current || current.get() == exclude) return nullptr;
        current->holders++;
        return current;
    }
    void Publish(std::shared_ptr<SolveRecord> r) {
        {
            std::lock_guard lock(m);
            current = std::move(r);
        }
        cv.notify_all();
    }
    void Close() {
        {
            std::lock_guard lock(m);
            closed = true;
        }
        cv.notify_all();
    }
};

// What the fast watchers received in each phase: complete snapshots, and their latency
// from the end of the batch to the watcher holding the whole snapshot.
// `elapsed` counts the snapshots the solve published between a stream's consecutive ones
// and `followed` those a stream received after its first, so that followed / elapsed is
// the share of published snapshots the fast watchers kept up with, whatever the solves'
// batch rates.
struct PhaseCounters {
    std::vector<std::atomic<uint64_t>> snapshots, latency_us, followed, elapsed;
    explicit PhaseCounters(int phases)
        : snapshots(phases + 2),
          latency_us(phases + 2),
          followed(phases + 2),
          elapsed(phases + 2) {}
    // Index of phase p (-1 warm-up, phases() after the end).
    size_t At(int p) const { return size_t(p + 1); }
};

// What a stalled watcher got on waking.
struct Wake {
    int stale = 0;         // complete snapshots older than the newest at waking
    double first_age = 0;  // age of the first snapshot it completed, seconds
    double to_newest = 0;  // seconds until it held the newest (or the final one)
    uint64_t stale_bytes = 0;
    bool reached = false;  // it got there before the stream ended
    bool credit = false;   // over WatchSolveWithCredit (else WatchSolve)
};

class Soak;

// A watch stream, read message by message; a watcher's open call is registered here so
// that the end of the run can cancel a stream that never ends. With `credit` it is a
// WatchSolveWithCredit call (at the server's default credit) that acknowledges each
// snapshot as it completes, as our client does; else a WatchSolve call.
class Stream {
  public:
    Stream(pb::RadiosityService::Stub& stub, const std::string& id, std::mutex* m,
           grpc::ClientContext** open, bool credit = false)
        : m_(m), open_(open) {
        pb::WatchSolveRequest request;
        request.set_solve_id(id);
        {
            std::lock_guard lock(*m_);
            *open_ = &context_;
        }
        if (!credit) {
            reader_ = stub.WatchSolve(&context_, request);
            return;
        }
        stream_ = stub.WatchSolveWithCredit(&context_);
        pb::WatchSolveWithCreditRequest start;
        *start.mutable_start()->mutable_watch() = request;
        stream_->Write(start);  // a failure shows in Read and Finish
    }
    ~Stream() {
        std::lock_guard lock(*m_);
        *open_ = nullptr;
    }
    // Reads the next message; false at the end of the stream. *completed: it completed a
    // snapshot, which is then in snapshot().
    bool Read(bool* completed) {
        if (!(stream_ ? stream_->Read(&update_) : reader_->Read(&update_))) return false;
        bytes_ += update_.ByteSizeLong();
        try {
            *completed = assembler_.Add(update_);
        } catch (const rad::cli::RemoteError& e) {
            broken_ = e.what();
            *completed = false;
        }
        if (*completed) {
            have_ = true;
            head_ = assembler_.snapshot().head;
            if (stream_) {
                pb::WatchSolveWithCreditRequest ack;
                ack.mutable_ack()->set_snapshot(update_.snapshot());
                stream_->Write(ack);
            }
        }
        return true;
    }
    void Cancel() { context_.TryCancel(); }
    grpc::Status Finish() { return stream_ ? stream_->Finish() : reader_->Finish(); }
    bool have() const { return have_; }
    const pb::SolveUpdate& head() const { return head_; }
    uint64_t bytes() const { return bytes_; }
    const std::string& broken() const { return broken_; }

  private:
    std::mutex* m_;
    grpc::ClientContext** open_;
    grpc::ClientContext context_;
    std::unique_ptr<grpc::ClientReader<pb::SolveUpdate>> reader_;
    std::unique_ptr<
        grpc::ClientReaderWriter<pb::WatchSolveWithCreditRequest, pb::SolveUpdate>>
        stream_;
    pb::SolveUpdate update_, head_;
    rad::cli::SnapshotAssembler assembler_;
    bool have_ = false;
    uint64_t bytes_ = 0;
    std::string broken_;
};

// Per watcher: its open call (for the end of the run) and what it did.
struct WatcherState {
    std::shared_ptr<grpc::Channel> channel;  // its own connection
    std::unique_ptr<pb::RadiosityService::Stub> stub;
    std::mutex m;
    grpc::ClientContext* open = nullptr;
    std::atomic<bool> hung{false};
    std::atomic<bool> done{false};
    int of_kind = 0;  // its number among its slot's watchers of its kind
    uint64_t streams = 0, finals = 0, drops = 0, cancels = 0, snapshots = 0;
};

struct SceneChoice {
    std::string id, name;
    uint64_t patches = 0;
};

// ---------------------------------------------------------------------------------------
// The soak
// ---------------------------------------------------------------------------------------

class Soak {
  public:
    Soak(const Options& o, const std::string& address)
        : o_(o),
          address_(address),
          schedule_(o),
          fast_(schedule_.phases()),
          control_(OwnChannel(address)),
          stub_(pb::RadiosityService::NewStub(control_)) {}

    Ledger& ledger() { return ledger_; }
    const Schedule& schedule() const { return schedule_; }
    const PhaseCounters& fast() const { return fast_; }
    bool stopping() const { return stop_.load(); }

    // Loads the scenes the solves run on; false when the server refuses them.
    bool LoadScenes() {
        auto builtin = [&](const std::string& spec, double edge) {
            grpc::ClientContext c;
            SetDeadline(&c);
            pb::LoadBuiltinSceneRequest r;
            r.set_spec(spec);
            r.set_max_edge(edge);
            pb::SceneInfo info;
            if (!ledger_.Call("LoadBuiltinScene", stub_->LoadBuiltinScene(&c, r, &info),
                              {StatusCode::OK}))
                return false;
            scenes_.push_back({info.scene_id(), spec, info.patch_count()});
            return true;
        };
        if (!builtin("builtin:cornell", o_.cornell_edge)) return false;
        pb::SceneInfo info;
        if (!Upload("CornellBox-Original.obj", ReadData("CornellBox-Original.obj"),
                    {{"CornellBox-Original.mtl", ReadData("CornellBox-Original.mtl")}}, 0,
                    &info, "UploadScene(CornellBox-Original)", {StatusCode::OK}))
            return false;
        scenes_.push_back(
            {info.scene_id(), "CornellBox-Original.obj", info.patch_count()});
        if (!builtin("builtin:box:w=2,h=1,d=1.5", 0.25)) return false;
        return true;
    }
    const std::vector<SceneChoice>& scenes() const { return scenes_; }

    void Run();

    // Results, after Run.
    struct KindTotals {
        uint64_t watchers = 0, streams = 0, finals = 0, drops = 0, cancels = 0,
                 snapshots = 0, hung = 0;
    };
    KindTotals totals[kKinds];
    uint64_t solves_started = 0, solves_done = 0, solves_cancelled = 0, solves_failed = 0;
    uint64_t checked_ends = 0, lost_final = 0;
    uint64_t uploads = 0, deletes = 0, bad_requests = 0;
    std::vector<Wake> wakes;
    std::vector<std::pair<double, size_t>> rss_trace;    // (seconds, bytes), for people
    std::vector<std::pair<double, size_t>> rss_samples;  // every half second
    std::optional<Memory> rss_warm, rss_end, rss_after_cleanup;
    size_t rss_peak = 0;
    std::string server_death;  // how the server ended, if it did during the run

    void SetServer(ServerProcess* s) { server_ = s; }

  private:
    std::string ReadData(const std::string& name) const {
        std::ifstream in(o_.data_dir + "/" + name, std::ios::binary);
        std::ostringstream s;
        s << in.rdbuf();
        return std::move(s).str();
    }

    bool Upload(const std::string& obj_name, const std::string& obj,
                const std::vector<std::pair<std::string, std::string>>& mtls,
                double max_edge, pb::SceneInfo* info, const std::string& op,
                std::initializer_list<StatusCode> expected, bool header = true) {
        grpc::ClientContext c;
        SetDeadline(&c, 60);
        auto writer = stub_->UploadScene(&c, info);
        pb::UploadSceneRequest r;
        bool open = true;
        if (header) {
            r.mutable_header()->set_obj_file(obj_name);
            r.mutable_header()->set_max_edge(max_edge);
            open = writer->Write(r);
        }
        // In chunks of 4 KiB, so that an upload is a stream of several messages.
        auto send = [&](const std::string& file, const std::string& bytes) {
            for (size_t at = 0; open && at < bytes.size(); at += 4096) {
                r.mutable_chunk()->set_file(file);
                r.mutable_chunk()->set_data(bytes.substr(at, 4096));
                open = writer->Write(r);
            }
        };
        send(obj_name, obj);
        for (const auto& [name, text] : mtls) send(name, text);
        if (open) writer->WritesDone();
        return ledger_.Call(op, writer->Finish(), expected);
    }

    // The threads of the run.
    void Controller(int slot);
    void Watcher(int slot, int kind, int index, WatcherState* state);
    void FastLoop(Slot& slot, int kind, WatcherState* state, std::mt19937_64& rng);
    void StalledLoop(Slot& slot, WatcherState* state, bool credit);
    void ReconnectingLoop(Slot& slot, WatcherState* state, std::mt19937_64& rng);
    void CancelledLoop(Slot& slot, WatcherState* state, std::mt19937_64& rng);
    void Uploader();
    void BadRequests();
    void Monitor();

    // What a stream that the server ended says about the solve it watched.
    void StreamEnded(SolveRecord& rec, Stream& s, const grpc::Status& status, int kind,
                     WatcherState* state, const char* op);
    void Release(std::shared_ptr<SolveRecord>& rec) {
        if (rec) rec->holders--;
    }
    void SleepFor(double seconds) {
        const auto until = Clock::now() + std::chrono::duration<double>(seconds);
        while (!stop_ && Clock::now() < until)
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    pb::StartSolveRequest SolveFor(
        int slot, uint64_t k, std::string* description,
        std::vector<std::pair<double, pb::UpdateSolveRequest>>* actions);

    const Options& o_;
    std::string address_;
    Schedule schedule_;
    PhaseCounters fast_;
    Ledger ledger_;
    std::shared_ptr<grpc::Channel> control_;
    std::unique_ptr<pb::RadiosityService::Stub> stub_;
    std::vector<SceneChoice> scenes_;
    std::vector<std::unique_ptr<Slot>> slots_;
    std::atomic<bool> stop_{false};
    ServerProcess* server_ = nullptr;

    std::mutex records_m_;
    std::vector<std::shared_ptr<SolveRecord>> records_;
    std::mutex wakes_m_;
    // The newest generated scene that solves may use, and the lock that keeps the
    // uploader from deleting it while a solve starts on it.
    std::mutex upload_m_;
    std::string uploaded_scene_;
    std::vector<std::shared_ptr<SolveRecord>> leftover_;  // finished, not yet deleted
    std::vector<std::unique_ptr<WatcherState>> watcher_states_;
    std::vector<int> watcher_kinds_;
};

// The solve mix: six kinds in turn, shifted per slot, on the three loaded scenes in turn
// (and every fifth on the newest upload of the Cornell box). Time budgets of 2 to 4 s of
// running time, so that solves start and end all through the run whatever the machine's
// speed.
pb::StartSolveRequest Soak::SolveFor(
    int slot, uint64_t k, std::string* description,
    std::vector<std::pair<double, pb::UpdateSolveRequest>>* actions) {
    pb::StartSolveRequest r;
    const SceneChoice& scene = scenes_[(k + slot) % scenes_.size()];
    r.set_scene_id(scene.id);
    *description = scene.name;
    r.mutable_options()->set_seed(1 + k * 100 + slot);
    auto update = [&](double at) -> pb::UpdateSolveRequest& {
        actions->push_back({at, pb::UpdateSolveRequest()});
        return actions->back().second;
    };
    switch ((k + 2 * slot) % 6) {
        case 0:
            *description += ", shooting, reflectance, 3 s";
            r.mutable_stopping()->set_max_seconds(3);
            break;
        case 1:
            *description += ", gathering, area starts, 3 s";
            r.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
            r.mutable_options()->set_starts(pb::STARTS_AREA);
            r.mutable_stopping()->set_max_seconds(3);
            break;
        case 2: {
            *description += ", shooting, constant:0.8 then reflectance at 1 s, 4 s";
            r.mutable_options()->mutable_policy()->set_spec("constant:0.8");
            r.mutable_stopping()->set_max_seconds(4);
            update(1).mutable_policy()->set_spec("reflectance");
            break;
        }
        case 3: {
            *description += ", shooting, paused at 1 s for 0.5 s, 3 s";
            r.mutable_stopping()->set_max_seconds(3);
            update(1).set_action(pb::UpdateSolveRequest::ACTION_PAUSE);
            update(1.5).set_action(pb::UpdateSolveRequest::ACTION_RESUME);
            break;
        }
        case 4: {
            *description += ", gathering with light sampling, then shooting at 1 s, 3 s";
            r.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
            r.mutable_options()->set_light_sampling(true);
            r.mutable_stopping()->set_max_seconds(3);
            update(1).mutable_walk()->set_estimator(pb::ESTIMATOR_SHOOTING);
            break;
        }
        default: {
            *description +=
                ", shooting, rqmc, 16384-path batches, budget 2 s raised to 3 s";
            r.mutable_options()->set_sampler(pb::SAMPLER_RQMC);
            r.mutable_options()->set_batch_paths(16384);
            r.mutable_stopping()->set_max_seconds(2);
            update(1).set_max_seconds(3);
            break;
        }
    }
    return r;
}

void Soak::Controller(int slot_index) {
    Slot& slot = *slots_[slot_index];
    std::vector<std::shared_ptr<SolveRecord>> finished;  // not yet deleted
    auto delete_released = [&] {
        for (auto it = finished.begin(); it != finished.end();) {
            // The current solve stays: watchers may still come to it, until the next
            // one replaces it.
            bool current;
            {
                std::lock_guard lock(slot.m);
                current = slot.current == *it;
            }
            if (current || (*it)->holders.load() > 0) {
                ++it;
                continue;
            }
            grpc::ClientContext c;
            SetDeadline(&c);
            pb::DeleteSolveRequest r;
            r.set_solve_id((*it)->id);
            pb::DeleteSolveResponse response;
            ledger_.Call("DeleteSolve", stub_->DeleteSolve(&c, r, &response),
                         {StatusCode::OK});
            it = finished.erase(it);
        }
    };
    // Each phase runs the same sequence of solves from its start (the one running when a
    // phase ends is cancelled), so that phases with and without stalled watchers see the
    // same solves, seeds and budgets in the same order.
    int sequence_phase = -2;
    uint64_t k = 0;  // the solve's place in its phase's sequence
    while (!stop_) {
        const int phase = schedule_.PhaseAt(schedule_.Now());
        if (phase != sequence_phase) {
            sequence_phase = phase;
            k = 0;
        } else {
            k++;
        }
        std::string description;
        std::vector<std::pair<double, pb::UpdateSolveRequest>> actions;
        pb::StartSolveRequest request = SolveFor(slot_index, k, &description, &actions);
        pb::SolveStatus status;
        {
            // Every fifth solve on the newest upload of the Cornell box's OBJ, which the
            // uploader deletes when the next one comes, while solves may hold it.
            std::unique_lock lock(upload_m_);
            if (k % 5 == 4 && !uploaded_scene_.empty()) {
                request.set_scene_id(uploaded_scene_);
                description = "uploaded " + uploaded_scene_ +
                              description.substr(description.find(','));
            }
            grpc::ClientContext c;
            SetDeadline(&c);
            if (!ledger_.Call("StartSolve", stub_->StartSolve(&c, request, &status),
                              {StatusCode::OK})) {
                lock.unlock();
                SleepFor(1);
                continue;
            }
        }
        auto rec = std::make_shared<SolveRecord>();
        rec->id = status.solve_id();
        rec->description = description;
        {
            std::lock_guard lock(records_m_);
            records_.push_back(rec);
            solves_started++;
        }
        slot.Publish(rec);

        const auto t0 = Clock::now();
        size_t next_action = 0;
        bool cancel_sent = false;
        while (true) {
            std::this_thread::sleep_for(std::chrono::milliseconds(250));
            grpc::ClientContext c;
            SetDeadline(&c);
            pb::GetSolveRequest g;
            g.set_solve_id(rec->id);
            if (!ledger_.Call("GetSolve", stub_->GetSolve(&c, g, &status),
                              {StatusCode::OK})) {
                if (stop_) break;
                continue;
            }
            if (Final(status.state())) break;
            const double t = std::chrono::duration<double>(Clock::now() - t0).count();
            while (next_action < actions.size() && actions[next_action].first <= t) {
                pb::UpdateSolveRequest u = actions[next_action++].second;
                u.set_solve_id(rec->id);
                grpc::ClientContext uc;
                SetDeadline(&uc);
                pb::SolveStatus ignored;
                // The solve may have finished since the GetSolve.
                ledger_.Call("UpdateSolve", stub_->UpdateSolve(&uc, u, &ignored),
                             {StatusCode::OK, StatusCode::FAILED_PRECONDITION});
            }
            if ((stop_ || schedule_.PhaseAt(schedule_.Now()) != phase) && !cancel_sent) {
                // The end of the phase or the run: every watcher must then get the
                // cancelled state.
                grpc::ClientContext cc;
                SetDeadline(&cc);
                pb::CancelSolveRequest cr;
                cr.set_solve_id(rec->id);
                pb::SolveStatus ignored;
                ledger_.Call("CancelSolve", stub_->CancelSolve(&cc, cr, &ignored),
                             {StatusCode::OK, StatusCode::FAILED_PRECONDITION});
                cancel_sent = true;
            }
        }
        rec->final_state = status.state();
        rec->final_paths = status.progress().paths();
        rec->final_batch = status.progress().batch_index();
        // Unless the server stopped answering, this is the final state.
        rec->finished = Final(status.state());
        {
            std::lock_guard lock(records_m_);
            if (status.state() == pb::SOLVE_STATE_DONE) solves_done++;
            if (status.state() == pb::SOLVE_STATE_CANCELLED) solves_cancelled++;
            if (status.state() == pb::SOLVE_STATE_FAILED) {
                solves_failed++;
                ledger_.Failure("solve failed", rec->id + " (" + rec->description +
                                                    "): " + status.stop_reason());
            }
        }
        if (Final(status.state())) {
            // Changes a finished solve does not allow, and its results.
            grpc::ClientContext cc;
            SetDeadline(&cc);
            pb::CancelSolveRequest cr;
            cr.set_solve_id(rec->id);
            pb::SolveStatus ignored;
            ledger_.Call("bad: CancelSolve(finished)",
                         stub_->CancelSolve(&cc, cr, &ignored),
                         {StatusCode::FAILED_PRECONDITION});
            grpc::ClientContext uc;
            SetDeadline(&uc);
            pb::UpdateSolveRequest u;
            u.set_solve_id(rec->id);
            u.mutable_policy()->set_spec("constant:0.7");
            ledger_.Call("bad: UpdateSolve(finished)",
                         stub_->UpdateSolve(&uc, u, &ignored),
                         {StatusCode::FAILED_PRECONDITION});
            if (k % 3 == 0) {
                grpc::ClientContext ec;
                SetDeadline(&ec);
                pb::ExportResultRequest er;
                er.set_solve_id(rec->id);
                er.set_format(pb::EXPORT_FORMAT_CSV);
                auto reader = stub_->ExportResult(&ec, er);
                pb::ExportChunk chunk;
                while (reader->Read(&chunk)) {
                }
                ledger_.Call("ExportResult(CSV)", reader->Finish(), {StatusCode::OK});
            }
        }
        finished.push_back(rec);
        delete_released();
    }
    slot.Close();
    // Watchers may still hold these; the run deletes them once the watchers are gone.
    std::lock_guard lock(records_m_);
    leftover_.insert(leftover_.end(), finished.begin(), finished.end());
}

void Soak::StreamEnded(SolveRecord& rec, Stream& s, const grpc::Status& status, int kind,
                       WatcherState* state, const char* op) {
    if (!s.broken().empty()) ledger_.Failure("broken stream", rec.id + ": " + s.broken());
    if (state->hung && !status.ok()) {
        ledger_.Failure("lost final state",
                        rec.id + ": a " + std::string(KindName(kind)) +
                            " stream was still open " + std::to_string(int(o_.drain)) +
                            " s after the run ended (" + rec.description + ")");
        ledger_.Call(std::string(op) + " hung", status, {StatusCode::CANCELLED});
        return;
    }
    if (!ledger_.Call(op, status, {StatusCode::OK})) return;
    StreamEnd end;
    end.kind = kind;
    end.complete = s.have();
    end.state = s.head().state();
    end.paths = s.head().progress().paths();
    end.batch = s.head().progress().batch_index();
    std::lock_guard lock(rec.m);
    rec.ends.push_back(end);
    state->finals++;
}

void Soak::FastLoop(Slot& slot, int kind, WatcherState* st, std::mt19937_64&) {
    std::shared_ptr<SolveRecord> prev;
    while (auto rec = slot.Acquire(prev.get())) {
        Stream s(*st->stub, rec->id, &st->m, &st->open);
        st->streams++;
        bool completed;
        uint64_t previous = 0;
        while (s.Read(&completed)) {
            if (!completed) continue;
            st->snapshots++;
            const uint64_t snapshot = s.head().snapshot();
            rec->SeeSnapshot(snapshot);
            if (kind != kFast) continue;
            const size_t p = fast_.At(schedule_.PhaseAt(schedule_.Now()));
            fast_.snapshots[p]++;
            if (previous > 0 && snapshot > previous) {
                fast_.followed[p]++;
                fast_.elapsed[p] += snapshot - previous;
            }
            previous = snapshot;
            const int64_t now = std::chrono::duration_cast<std::chrono::nanoseconds>(
                                    std::chrono::system_clock::now().time_since_epoch())
                                    .count();
            fast_.latency_us[p] += uint64_t(
                std::max<int64_t>(0, now - s.head().progress().snapshot_unix_nanos()) /
                1000);
        }
        StreamEnded(*rec, s, s.Finish(), kind, st, "WatchSolve(fast)");
        rec->holders--;
        prev = rec;
        if (st->hung) break;
    }
}

// A stalled watcher watches only in the warm-up and the B phases, and mostly does not
// read: it reads for a second, stops reading for --stall seconds (the server must then
// hold at most the newest snapshot for it, not a queue), wakes and reads up to the newest
// snapshot, and again while the phase has time for another round; then it stays stalled
// to the phase's end and drops the call. Half of them (`credit`) watch over
// WatchSolveWithCredit, the others over WatchSolve, so that the summary compares the two.
void Soak::StalledLoop(Slot& slot, WatcherState* st, bool credit) {
    std::shared_ptr<SolveRecord> prev;  // its final state received
    while (!stop_) {
        const int p = schedule_.PhaseAt(schedule_.Now());
        if (p >= schedule_.phases() || !Schedule::Stalled(p)) {
            SleepFor(0.05);
            continue;
        }
        std::shared_ptr<SolveRecord> rec = slot.Acquire(prev.get());
        if (!rec) break;
        Stream s(*st->stub, rec->id, &st->m, &st->open, credit);
        st->streams++;
        const double phase_end = p < 0 ? schedule_.warmup() : schedule_.PhaseEnd(p);
        bool completed = false;
        // Reads until `until` (or the run's end); false when the stream ended.
        auto read_until = [&](double until) {
            while (!stop_ && schedule_.Now() < until) {
                if (!s.Read(&completed)) return false;
                if (completed) {
                    st->snapshots++;
                    rec->SeeSnapshot(s.head().snapshot());
                }
            }
            return true;
        };
        // Waking: counts what comes before the newest snapshot a watcher of this solve
        // had received when it woke (or the final one); false when the stream ended.
        auto wake = [&] {
            const uint64_t newest = rec->newest.load();
            const double woke = schedule_.Now();
            const uint64_t bytes0 = s.bytes();
            Wake w;
            w.credit = credit;
            bool first = true, open = true;
            while (true) {
                if (!s.Read(&completed)) {
                    // It may have held the final state before it stalled.
                    w.reached = s.have() && Final(s.head().state());
                    open = false;
                    break;
                }
                if (!completed) continue;
                st->snapshots++;
                const pb::SolveUpdate& h = s.head();
                rec->SeeSnapshot(h.snapshot());
                if (first) {
                    const double now_unix =
                        std::chrono::duration<double>(
                            std::chrono::system_clock::now().time_since_epoch())
                            .count();
                    w.first_age = now_unix - h.progress().snapshot_unix_nanos() * 1e-9;
                    first = false;
                }
                if (h.snapshot() >= newest || Final(h.state())) {
                    w.reached = true;
                    w.to_newest = schedule_.Now() - woke;
                    break;
                }
                w.stale++;
                w.stale_bytes = s.bytes() - bytes0;
            }
            std::lock_guard lock(wakes_m_);
            wakes.push_back(w);
            return open;
        };
        bool open = true;
        while (open && !stop_ && phase_end - schedule_.Now() >= o_.stall + 2) {
            open = read_until(schedule_.Now() + 1);
            if (!open || stop_) break;
            SleepFor(o_.stall);
            open = wake();
        }
        if (open && !stop_) SleepFor(phase_end - schedule_.Now());
        if (open && stop_) {
            // The run's end: read on to the final state.
            while (s.Read(&completed)) {
                if (completed) st->snapshots++;
            }
            open = false;
        }
        if (!open) {
            StreamEnded(*rec, s, s.Finish(), kStalled, st, "WatchSolve(stalled)");
            prev = rec;
        } else {
            s.Cancel();
            ledger_.Call("WatchSolve(stalled, dropped at the phase's end)", s.Finish(),
                         {StatusCode::CANCELLED, StatusCode::OK});
            st->drops++;
            prev = nullptr;
        }
        rec->holders--;
        if (st->hung) break;
    }
}

// A reconnecting watcher drops its call after 0.3 to 2 s and opens it again on the same
// solve; the first snapshot of the new call must not be older than the last one seen.
void Soak::ReconnectingLoop(Slot& slot, WatcherState* st, std::mt19937_64& rng) {
    std::uniform_real_distribution<double> life(0.3, 2.0);
    std::shared_ptr<SolveRecord> prev;
    while (auto rec = slot.Acquire(prev.get())) {
        uint64_t last_seen = 0;
        while (true) {
            Stream s(*st->stub, rec->id, &st->m, &st->open);
            st->streams++;
            const double drop_at = schedule_.Now() + life(rng);
            bool first = true, ended = false, completed;
            while (stop_ || schedule_.Now() < drop_at) {
                if (!s.Read(&completed)) {
                    ended = true;
                    break;
                }
                if (!completed) continue;
                st->snapshots++;
                const uint64_t snapshot = s.head().snapshot();
                rec->SeeSnapshot(snapshot);
                if (first && snapshot < last_seen) {
                    ledger_.Failure("reconnect went back",
                                    rec->id + ": snapshot " + std::to_string(snapshot) +
                                        " after " + std::to_string(last_seen));
                }
                first = false;
                last_seen = snapshot;
            }
            if (ended) {
                StreamEnded(*rec, s, s.Finish(), kReconnecting, st,
                            "WatchSolve(reconnecting)");
                break;
            }
            s.Cancel();
            ledger_.Call("WatchSolve(reconnecting, dropped)", s.Finish(),
                         {StatusCode::CANCELLED, StatusCode::OK});
            st->drops++;
        }
        rec->holders--;
        prev = rec;
        if (st->hung) break;
    }
}

// A cancelled watcher cancels its call after 1 to 12 messages (often in the middle of a
// snapshot's parts), waits up to 0.3 s and watches the slot's solve again.
void Soak::CancelledLoop(Slot& slot, WatcherState* st, std::mt19937_64& rng) {
    std::uniform_int_distribution<int> messages(1, 12);
    std::uniform_real_distribution<double> pause(0, 0.3);
    std::shared_ptr<SolveRecord> prev;  // its final state received
    while (auto rec = slot.Acquire(prev.get())) {
        Stream s(*st->stub, rec->id, &st->m, &st->open);
        st->streams++;
        const int n = messages(rng);
        bool ended = false, completed;
        for (int read = 0; stop_ || read < n; read++) {
            if (!s.Read(&completed)) {
                ended = true;
                break;
            }
            if (completed) {
                st->snapshots++;
                rec->SeeSnapshot(s.head().snapshot());
            }
        }
        if (ended) {
            StreamEnded(*rec, s, s.Finish(), kCancelled, st, "WatchSolve(cancelled)");
            prev = rec;
        } else {
            s.Cancel();
            ledger_.Call("WatchSolve(cancelled mid-stream)", s.Finish(),
                         {StatusCode::CANCELLED, StatusCode::OK});
            st->cancels++;
            prev = nullptr;
        }
        rec->holders--;
        if (st->hung) break;
        if (!ended) SleepFor(pause(rng));
    }
}

void Soak::Watcher(int slot, int kind, int index, WatcherState* st) {
    std::mt19937_64 rng(o_.seed * 1000003 + uint64_t(slot) * 1009 + uint64_t(index));
    switch (kind) {
        case kFast:
            FastLoop(*slots_[slot], kind, st, rng);
            break;
        case kStalled:
            // Alternately over the two RPCs, the first over the credit one.
            StalledLoop(*slots_[slot], st, st->of_kind % 2 == 0);
            break;
        case kReconnecting:
            ReconnectingLoop(*slots_[slot], st, rng);
            break;
        default:
            CancelledLoop(*slots_[slot], st, rng);
            break;
    }
    std::lock_guard lock(st->m);
    st->done = true;
}

// A closed box of w x h x d with a light under its ceiling, every face facing inwards.
std::pair<std::string, std::string> GeneratedBox(double w, double h, double d) {
    std::ostringstream obj, mtl;
    obj << "# radiosity-soak: generated box " << w << " x " << h << " x " << d << "\n"
        << "mtllib box.mtl\n";
    int v = 0;
    auto quad = [&](const char* material,
                    std::initializer_list<std::array<double, 3>> ps) {
        obj << "usemtl " << material << "\n";
        for (const auto& p : ps)
            obj << "v " << p[0] << " " << p[1] << " " << p[2] << "\n";
        obj << "f " << v + 1 << " " << v + 2 << " " << v + 3 << " " << v + 4 << "\n";
        v += 4;
    };
    quad("white", {{0, 0, 0}, {0, 0, d}, {w, 0, d}, {w, 0, 0}});  // floor, +y
    quad("white", {{0, h, 0}, {w, h, 0}, {w, h, d}, {0, h, d}});  // ceiling, -y
    quad("red", {{0, 0, 0}, {0, h, 0}, {0, h, d}, {0, 0, d}});    // x = 0, +x
    quad("green", {{w, 0, 0}, {w, 0, d}, {w, h, d}, {w, h, 0}});  // x = w, -x
    quad("white", {{0, 0, 0}, {w, 0, 0}, {w, h, 0}, {0, h, 0}});  // z = 0, +z
    quad("white", {{0, 0, d}, {0, h, d}, {w, h, d}, {w, 0, d}});  // z = d, -z
    const double y = h * 0.99, x0 = w * 0.4, x1 = w * 0.6, z0 = d * 0.4, z1 = d * 0.6;
    quad("light", {{x0, y, z0}, {x1, y, z0}, {x1, y, z1}, {x0, y, z1}});  // -y
    mtl << "newmtl white\nKd 0.7 0.7 0.7\nnewmtl red\nKd 0.6 0.1 0.1\n"
        << "newmtl green\nKd 0.1 0.6 0.1\nnewmtl light\nKd 0.5 0.5 0.5\nKe 12 12 12\n";
    return {obj.str(), mtl.str()};
}

// Uploads (the Cornell box's OBJ and MTL, and generated boxes), looks them up and deletes
// them, keeping the newest of each; every fourth round a malformed upload instead.
void Soak::Uploader() {
    std::mt19937_64 rng(o_.seed * 7919 + 1);
    std::uniform_real_distribution<double> size(1, 3), edge(0.3, 0.6);
    std::vector<std::string> mine;  // the newest generated box
    const std::string cornell_obj = ReadData("CornellBox-Original.obj");
    const std::string cornell_mtl = ReadData("CornellBox-Original.mtl");
    auto remove = [&](const std::string& id) {
        grpc::ClientContext c;
        SetDeadline(&c);
        pb::DeleteSceneRequest r;
        r.set_scene_id(id);
        pb::DeleteSceneResponse response;
        if (ledger_.Call("DeleteScene", stub_->DeleteScene(&c, r, &response),
                         {StatusCode::OK})) {
            std::lock_guard lock(records_m_);
            deletes++;
        }
    };
    for (uint64_t k = 0; !stop_; k++) {
        SleepFor(o_.upload_interval);
        if (stop_) break;
        pb::SceneInfo info;
        bool generated = false, ok = false;
        if (k % 4 == 3) {
            const auto [obj, mtl] = GeneratedBox(1, 1, 1);
            switch ((k / 4) % 3) {
                case 0:  // a face that names a vertex the file does not have
                    Upload("bad.obj", obj + "f 1 2 999\n", {{"box.mtl", mtl}}, 0, &info,
                           "bad: UploadScene(vertex out of range)",
                           {StatusCode::INVALID_ARGUMENT});
                    break;
                case 1:
                    Upload("box.obj", obj, {}, 0, &info,
                           "bad: UploadScene(MTL not uploaded)",
                           {StatusCode::INVALID_ARGUMENT});
                    break;
                default:
                    Upload("box.obj", obj, {{"box.mtl", mtl}}, 0, &info,
                           "bad: UploadScene(no header)", {StatusCode::INVALID_ARGUMENT},
                           false);
                    break;
            }
            std::lock_guard lock(records_m_);
            bad_requests++;
            continue;
        }
        if (k % 4 == 1) {
            ok = Upload("CornellBox-Original.obj", cornell_obj,
                        {{"CornellBox-Original.mtl", cornell_mtl}}, 0, &info,
                        "UploadScene(CornellBox-Original)", {StatusCode::OK});
        } else {
            const auto [obj, mtl] = GeneratedBox(size(rng), size(rng), size(rng));
            ok = Upload("box.obj", obj, {{"box.mtl", mtl}}, edge(rng), &info,
                        "UploadScene(generated)", {StatusCode::OK});
            generated = true;
        }
        if (!ok) continue;
        {
            std::lock_guard lock(records_m_);
            uploads++;
        }
        grpc::ClientContext c;
        SetDeadline(&c);
        pb::GetSceneRequest g;
        g.set_scene_id(info.scene_id());
        pb::SceneInfo described;
        ledger_.Call("GetScene", stub_->GetScene(&c, g, &described), {StatusCode::OK});
        grpc::ClientContext lc;
        SetDeadline(&lc);
        pb::ListScenesResponse listed;
        ledger_.Call("ListScenes",
                     stub_->ListScenes(&lc, pb::ListScenesRequest(), &listed),
                     {StatusCode::OK});
        std::lock_guard lock(upload_m_);
        // Kept: the newest Cornell box (solves start on it) and the newest upload.
        if (!generated) {
            if (!uploaded_scene_.empty()) remove(uploaded_scene_);
            uploaded_scene_ = info.scene_id();
        } else {
            if (!mine.empty()) remove(mine.front());
            mine.assign(1, info.scene_id());
        }
    }
    std::lock_guard lock(upload_m_);
    if (!uploaded_scene_.empty()) mine.push_back(uploaded_scene_);
    uploaded_scene_.clear();
    for (const std::string& id : mine) remove(id);
}

// Bad requests in turn, each with the status code the API promises for it, and the
// health check.
void Soak::BadRequests() {
    const std::string scene = scenes_.front().id;
    auto start = [&](const char* op, StatusCode expected, auto&& edit) {
        pb::StartSolveRequest r;
        r.set_scene_id(scene);
        // A stopping rule, so that a solve the server wrongly starts ends by itself.
        r.mutable_stopping()->set_max_seconds(1);
        edit(r);
        grpc::ClientContext c;
        SetDeadline(&c);
        pb::SolveStatus status;
        ledger_.Call(op, stub_->StartSolve(&c, r, &status), {expected});
    };
    auto health = grpc::health::v1::Health::NewStub(control_);
    for (uint64_t k = 0; !stop_; k++) {
        SleepFor(o_.bad_interval);
        if (stop_) break;
        grpc::ClientContext c;
        SetDeadline(&c);
        switch (k % 15) {
            case 0: {
                pb::GetSolveRequest r;
                r.set_solve_id("solve-999999");
                pb::SolveStatus s;
                ledger_.Call("bad: GetSolve(unknown id)", stub_->GetSolve(&c, r, &s),
                             {StatusCode::NOT_FOUND});
                break;
            }
            case 1: {
                pb::GetSceneRequest r;
                r.set_scene_id("scene-999999");
                pb::SceneInfo s;
                ledger_.Call("bad: GetScene(unknown id)", stub_->GetScene(&c, r, &s),
                             {StatusCode::NOT_FOUND});
                break;
            }
            case 2: {
                pb::WatchSolveRequest r;
                r.set_solve_id("solve-999999");
                auto reader = stub_->WatchSolve(&c, r);
                pb::SolveUpdate u;
                while (reader->Read(&u)) {
                }
                ledger_.Call("bad: WatchSolve(unknown id)", reader->Finish(),
                             {StatusCode::NOT_FOUND});
                break;
            }
            case 3:
                start("bad: StartSolve(unknown scene)", StatusCode::NOT_FOUND,
                      [](auto& r) { r.set_scene_id("scene-999999"); });
                break;
            case 4:
                start("bad: StartSolve(constant:2)", StatusCode::INVALID_ARGUMENT,
                      [](auto& r) {
                          r.mutable_options()->mutable_policy()->set_spec("constant:2");
                      });
                break;
            case 5:
                start("bad: StartSolve(light sampling with shooting)",
                      StatusCode::INVALID_ARGUMENT,
                      [](auto& r) { r.mutable_options()->set_light_sampling(true); });
                break;
            case 6:
                start("bad: StartSolve(rqmc with gathering)",
                      StatusCode::INVALID_ARGUMENT, [](auto& r) {
                          r.mutable_options()->set_estimator(pb::ESTIMATOR_GATHERING);
                          r.mutable_options()->set_sampler(pb::SAMPLER_RQMC);
                      });
                break;
            case 7:
                start("bad: StartSolve(max_seconds -1)", StatusCode::INVALID_ARGUMENT,
                      [](auto& r) { r.mutable_stopping()->set_max_seconds(-1); });
                break;
            case 8:
                start("bad: StartSolve(unknown policy)", StatusCode::INVALID_ARGUMENT,
                      [](auto& r) {
                          r.mutable_options()->mutable_policy()->set_spec("nonsense:3");
                      });
                break;
            case 9: {
                pb::LoadBuiltinSceneRequest r;
                r.set_spec("builtin:teapot");
                pb::SceneInfo s;
                ledger_.Call("bad: LoadBuiltinScene(unknown)",
                             stub_->LoadBuiltinScene(&c, r, &s), {StatusCode::NOT_FOUND});
                break;
            }
            case 10: {
                pb::LoadBuiltinSceneRequest r;
                r.set_spec("builtin:cornell");
                r.set_max_edge(-1);
                pb::SceneInfo s;
                ledger_.Call("bad: LoadBuiltinScene(max_edge -1)",
                             stub_->LoadBuiltinScene(&c, r, &s),
                             {StatusCode::INVALID_ARGUMENT});
                break;
            }
            case 11: {
                pb::ExportResultRequest r;
                r.set_solve_id("solve-999999");
                r.set_format(pb::EXPORT_FORMAT_CSV);
                auto reader = stub_->ExportResult(&c, r);
                pb::ExportChunk chunk;
                while (reader->Read(&chunk)) {
                }
                ledger_.Call("bad: ExportResult(unknown id)", reader->Finish(),
                             {StatusCode::NOT_FOUND});
                break;
            }
            case 12: {
                pb::DeleteSceneRequest r;
                r.set_scene_id("nonsense");
                pb::DeleteSceneResponse s;
                ledger_.Call("bad: DeleteScene(unknown id)",
                             stub_->DeleteScene(&c, r, &s), {StatusCode::NOT_FOUND});
                break;
            }
            case 13: {
                pb::CancelSolveRequest r;
                r.set_solve_id("solve-999999");
                pb::SolveStatus s;
                ledger_.Call("bad: CancelSolve(unknown id)",
                             stub_->CancelSolve(&c, r, &s), {StatusCode::NOT_FOUND});
                break;
            }
            default: {
                grpc::health::v1::HealthCheckRequest r;
                grpc::health::v1::HealthCheckResponse s;
                const grpc::Status status = health->Check(&c, r, &s);
                ledger_.Call("Health.Check", status, {StatusCode::OK});
                if (status.ok() &&
                    s.status() != grpc::health::v1::HealthCheckResponse::SERVING)
                    ledger_.Failure("not serving",
                                    "health check: " + std::to_string(s.status()));
                continue;
            }
        }
        std::lock_guard lock(records_m_);
        bad_requests++;
    }
}

// Polls the server: a crash ends the run; memory is sampled every half second.
void Soak::Monitor() {
    const pid_t pid = server_ ? server_->pid() : pid_t(o_.server_pid);
    double next_trace = 0;
    while (!stop_) {
        std::string how;
        if (server_ && !server_->Running(&how)) {
            server_death = how;
            ledger_.Failure("server crashed",
                            "radiosity-server ended during the run: " + how);
            stop_ = true;
            break;
        }
        const double t = schedule_.Now();
        if (pid > 0) {
            if (std::optional<Memory> m = ReadMemory(pid)) {
                std::lock_guard lock(records_m_);
                rss_peak = std::max(rss_peak, m->peak);
                if (!rss_warm && t >= schedule_.warmup()) rss_warm = m;
                rss_samples.push_back({t, m->rss});
                if (t >= next_trace) {
                    rss_trace.push_back({t, m->rss});
                    next_trace = t + std::max(1.0, o_.duration / 60);
                }
            }
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(500));
    }
}

void Soak::Run() {
    schedule_.Start();
    for (int i = 0; i < o_.solves; i++) slots_.push_back(std::make_unique<Slot>());
    // Each slot's watchers by kind, in proportion to --mix (the remainder to the fast).
    const int mix_total = o_.mix[0] + o_.mix[1] + o_.mix[2] + o_.mix[3];
    std::vector<int> per_kind(kKinds);
    int assigned = 0;
    for (int k = 1; k < kKinds; k++) {
        per_kind[k] = o_.watchers * o_.mix[k] / mix_total;
        assigned += per_kind[k];
    }
    per_kind[kFast] = o_.watchers - assigned;

    std::vector<std::thread> controllers, watchers, others;
    others.emplace_back([this] { Monitor(); });
    for (int s = 0; s < o_.solves; s++)
        controllers.emplace_back([this, s] { Controller(s); });
    for (int s = 0; s < o_.solves; s++) {
        int index = 0;
        for (int k = 0; k < kKinds; k++) {
            for (int i = 0; i < per_kind[k]; i++, index++) {
                auto st = std::make_unique<WatcherState>();
                st->of_kind = i;
                st->channel = OwnChannel(address_);
                st->stub = pb::RadiosityService::NewStub(st->channel);
                WatcherState* p = st.get();
                watcher_states_.push_back(std::move(st));
                watcher_kinds_.push_back(k);
                watchers.emplace_back(
                    [this, s, k, index, p] { Watcher(s, k, index, p); });
            }
        }
    }
    others.emplace_back([this] { Uploader(); });
    others.emplace_back([this] { BadRequests(); });

    while (!stop_ && schedule_.Now() < schedule_.end())
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    const pid_t pid = server_ ? server_->pid() : pid_t(o_.server_pid);
    if (pid > 0 && server_death.empty()) rss_end = ReadMemory(pid);
    stop_ = true;

    // Every watcher now reads on to its solve's final state (the controllers cancel the
    // running solves); one still open after --drain seconds lost it.
    const double drain_end = schedule_.Now() + o_.drain;
    while (schedule_.Now() < drain_end) {
        bool all = true;
        for (auto& st : watcher_states_) all = all && st->done.load();
        if (all) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    for (auto& st : watcher_states_) {
        std::lock_guard lock(st->m);
        if (st->done) continue;
        st->hung = true;
        if (st->open) st->open->TryCancel();
    }
    // A watcher waiting for a solve that will never come: the controllers close the
    // slots when they end.
    for (auto& t : controllers) t.join();
    for (auto& t : watchers) t.join();
    for (auto& t : others) t.join();

    for (auto& rec : leftover_) {
        grpc::ClientContext c;
        SetDeadline(&c);
        pb::DeleteSolveRequest r;
        r.set_solve_id(rec->id);
        pb::DeleteSolveResponse response;
        ledger_.Call("DeleteSolve", stub_->DeleteSolve(&c, r, &response),
                     {rec->finished ? StatusCode::OK : StatusCode::FAILED_PRECONDITION});
    }
    if (pid > 0 && server_death.empty()) {
        // What the server gives back once every solve and upload is deleted.
        std::this_thread::sleep_for(std::chrono::seconds(1));
        rss_after_cleanup = ReadMemory(pid);
    }

    // Every stream the server ended must have ended with its solve's final state.
    for (const auto& rec : records_) {
        std::lock_guard lock(rec->m);
        for (const StreamEnd& e : rec->ends) {
            checked_ends++;
            const bool same = rec->finished && e.complete && Final(e.state) &&
                              e.state == rec->final_state &&
                              e.paths == rec->final_paths && e.batch == rec->final_batch;
            if (same) continue;
            lost_final++;
            ledger_.Failure(
                "lost final state",
                rec->id + " (" + rec->description + "): a " + KindName(e.kind) +
                    " stream ended with " + pb::SolveState_Name(e.state) + " at batch " +
                    std::to_string(e.batch) + ", path " + std::to_string(e.paths) +
                    "; the solve ended " + pb::SolveState_Name(rec->final_state) +
                    " at batch " + std::to_string(rec->final_batch) + ", path " +
                    std::to_string(rec->final_paths));
        }
    }
    for (size_t i = 0; i < watcher_states_.size(); i++) {
        const WatcherState& st = *watcher_states_[i];
        KindTotals& t = totals[watcher_kinds_[i]];
        t.watchers++;
        t.streams += st.streams;
        t.finals += st.finals;
        t.drops += st.drops;
        t.cancels += st.cancels;
        t.snapshots += st.snapshots;
        if (st.hung) {
            t.hung++;
            lost_final++;
        }
    }
}

// ---------------------------------------------------------------------------------------
// The report
// ---------------------------------------------------------------------------------------

std::string JsonString(const std::string& s) {
    std::string out = "\"";
    for (char c : s) {
        if (c == '"' || c == '\\') out += '\\';
        if (static_cast<unsigned char>(c) < 0x20) {
            char buffer[8];
            std::snprintf(buffer, sizeof buffer, "\\u%04x", c);
            out += buffer;
            continue;
        }
        out += c;
    }
    return out + "\"";
}

std::string Number(double v, int digits = 4) {
    if (!std::isfinite(v)) return "null";
    char buffer[64];
    std::snprintf(buffer, sizeof buffer, "%.*g", digits, v);
    return buffer;
}

double Mib(size_t bytes) { return double(bytes) / (1 << 20); }

int Main(int argc, char** argv) {
    Options o;
    std::string mix_text = "4,2,1,1";
    CLI::App app{
        "radiosity-soak: a fixed load of solves, watchers, uploads and bad requests "
        "against "
        "a real radiosity-server, and the checks an operator would make afterwards"};
    app.add_option("--server", o.server,
                   "HOST:PORT of a running server (default: start radiosity-server on a "
                   "free loopback port)");
    app.add_option("--server-pid", o.server_pid,
                   "with --server: its process id, for RSS");
    app.add_option("--server-bin", o.server_bin,
                   "the radiosity-server to start (default: beside this binary)");
    app.add_option("--server-arg", o.server_args,
                   "an argument for the started server (repeat for several)")
        ->allow_extra_args(false);
    app.add_option("--server-log", o.server_log, "the started server's stderr")
        ->capture_default_str();
    app.add_option("--data", o.data_dir,
                   "directory with CornellBox-Original.obj and .mtl")
        ->capture_default_str();
    app.add_option("--duration", o.duration, "seconds of load")
        ->capture_default_str()
        ->check(CLI::Range(5.0, 86400.0));
    app.add_option(
           "--warmup", o.warmup,
           "seconds before the measured phases (default: a sixth of the duration, at "
           "most 60)")
        ->check(CLI::Range(0.0, 86400.0));
    app.add_option("--phase", o.phase,
                   "seconds per measured phase, about (A B B A blocks)")
        ->capture_default_str()
        ->check(CLI::Range(1.0, 3600.0));
    app.add_option("--stall", o.stall, "seconds a stalled watcher stops reading")
        ->capture_default_str()
        ->check(CLI::Range(0.0, 3600.0));
    app.add_option("--solves", o.solves, "concurrent solves")
        ->capture_default_str()
        ->check(CLI::Range(1, 64));
    app.add_option("--watchers", o.watchers, "watchers per solve")
        ->capture_default_str()
        ->check(CLI::Range(1, 1024));
    app.add_option("--mix", mix_text,
                   "fast,stalled,reconnecting,cancelled: the watchers' shares")
        ->capture_default_str();
    app.add_option("--cornell-edge", o.cornell_edge,
                   "max edge of builtin:cornell's patches (sets the snapshots' size)")
        ->capture_default_str()
        ->check(CLI::Range(0.005, 10.0));
    app.add_option("--upload-interval", o.upload_interval, "seconds between uploads")
        ->capture_default_str()
        ->check(CLI::Range(0.05, 3600.0));
    app.add_option("--bad-interval", o.bad_interval, "seconds between bad requests")
        ->capture_default_str()
        ->check(CLI::Range(0.01, 3600.0));
    app.add_option("--drain", o.drain,
                   "seconds the streams get to end after the load stops (then they lost "
                   "their final state)")
        ->capture_default_str()
        ->check(CLI::Range(1.0, 3600.0));
    app.add_option(
           "--max-rss-growth", o.max_rss_growth,
           "fail when RSS at the end exceeds RSS after the warm-up by more than this "
           "many percent; negative: not checked")
        ->capture_default_str();
    app.add_option("--min-rate-ratio", o.min_rate_ratio,
                   "fail when the fast watchers' update rate with stalled watchers over "
                   "without is below this (0: not checked)")
        ->capture_default_str();
    app.add_option("--max-stale", o.max_stale,
                   "fail when a stalled watcher gets more than this many snapshots older "
                   "than the newest on waking (-1: not checked)")
        ->capture_default_str();
    app.add_option("--seed", o.seed, "seed of the load's choices")->capture_default_str();
    app.add_option("--json", o.json_file, "also write the soak-json line's object here");
    try {
        app.parse(argc, argv);
        std::vector<int> mix;
        std::istringstream in(mix_text);
        for (std::string part; std::getline(in, part, ',');)
            mix.push_back(std::stoi(part));
        if (mix.size() != 4 || *std::min_element(mix.begin(), mix.end()) < 0 ||
            mix[0] + mix[1] + mix[2] + mix[3] == 0)
            throw CLI::ValidationError("--mix",
                                       "four shares >= 0, not all 0: " + mix_text);
        o.mix = mix;
    } catch (const CLI::ParseError& e) {
        if (e.get_exit_code() == 0) return app.exit(e);
        std::cerr << "radiosity-soak: error: " << e.what() << " (see --help)\n";
        return 2;
    } catch (const std::exception& e) {
        std::cerr << "radiosity-soak: error: --mix: " << e.what() << "\n";
        return 2;
    }
    if (o.warmup < 0) o.warmup = std::min(60.0, o.duration / 6);
    if (o.warmup >= o.duration) {
        std::cerr << "radiosity-soak: error: --warmup " << o.warmup
                  << " leaves no measured time in --duration " << o.duration << "\n";
        return 2;
    }
    if (o.server_bin.empty()) {
        o.server_bin = (std::filesystem::read_symlink("/proc/self/exe").parent_path() /
                        "radiosity-server")
                           .string();
    }

    std::unique_ptr<ServerProcess> server;
    std::string address = o.server;
    if (address.empty()) {
        std::vector<std::string> args = {"--log-level", "warn"};
        // Adds `flag value` unless --server-arg gave the flag.
        auto unless_given = [&](const char* flag, const std::string& value) {
            if (std::find(o.server_args.begin(), o.server_args.end(), flag) !=
                o.server_args.end())
                return;
            args.push_back(flag);
            args.push_back(value);
        };
        // Its metrics on a free port, for the count of the calls the clients retried.
        unless_given("--metrics-listen", "127.0.0.1:0");
        // One solve above the load's, so that a bad StartSolve gets its own code: at
        // the limit the server answers some of them RESOURCE_EXHAUSTED first.
        unless_given("--max-solves", std::to_string(o.solves + 1));
        args.insert(args.end(), o.server_args.begin(), o.server_args.end());
        try {
            server =
                std::make_unique<ServerProcess>(o.server_bin, args, o.server_log, 60);
        } catch (const std::exception& e) {
            std::cerr << "radiosity-soak: error: " << e.what() << "\n";
            return 1;
        }
        address = server->address();
    }
    std::printf(
        "radiosity-soak: server %s%s, %d solves x %d watchers, %.0f s (warm-up %.0f s)\n",
        address.c_str(),
        server ? (" (pid " + std::to_string(server->pid()) + ")").c_str() : "", o.solves,
        o.watchers, o.duration, o.warmup);
    std::fflush(stdout);

    Soak soak(o, address);
    soak.SetServer(server.get());
    if (!soak.LoadScenes()) {
        std::cerr << "radiosity-soak: error: the server refused the soak's scenes:\n";
        for (const std::string& n : soak.ledger().notes()) std::cerr << "  " << n << "\n";
        return 1;
    }
    for (const SceneChoice& s : soak.scenes())
        std::printf("  scene %s: %s, %llu patches\n", s.id.c_str(), s.name.c_str(),
                    (unsigned long long)s.patches);
    const Schedule& schedule = soak.schedule();
    std::printf(
        "  %d measured phases of %.2f s (A B B A blocks; B with stalled watchers)\n",
        schedule.phases(), schedule.phase());
    std::fflush(stdout);
    soak.Run();

    std::string stop_how = soak.server_death;
    double stop_seconds = 0;
    bool stopped_clean = true;
    std::optional<uint64_t> retried;
    if (server && soak.server_death.empty()) {
        retried = RetriedCalls(server->metrics_address());
        stopped_clean = server->Stop(10, &stop_how, &stop_seconds);
    }

    // The fast watchers' rate per phase, per watcher.
    int fast_watchers = 0;
    fast_watchers = int(soak.totals[kFast].watchers);
    const PhaseCounters& fast = soak.fast();
    double sum_a = 0, sum_b = 0, lat_a = 0, lat_b = 0, n_a = 0, n_b = 0;
    double followed_a = 0, followed_b = 0, elapsed_a = 0, elapsed_b = 0;
    double block_min = INFINITY, block_max = -INFINITY;
    std::vector<double> block_ratios;
    for (int b = 0; b < schedule.phases() / 4; b++) {
        double a = 0, s = 0;
        for (int i = 0; i < 4; i++) {
            const int p = 4 * b + i;
            const double n = double(fast.snapshots[fast.At(p)].load());
            const double lat = double(fast.latency_us[fast.At(p)].load());
            (Schedule::Stalled(p) ? s : a) += n;
            (Schedule::Stalled(p) ? n_b : n_a) += n;
            (Schedule::Stalled(p) ? lat_b : lat_a) += lat;
            (Schedule::Stalled(p) ? followed_b : followed_a) +=
                double(fast.followed[fast.At(p)].load());
            (Schedule::Stalled(p) ? elapsed_b : elapsed_a) +=
                double(fast.elapsed[fast.At(p)].load());
        }
        sum_a += a;
        sum_b += s;
        if (a > 0) {
            block_min = std::min(block_min, s / a);
            block_max = std::max(block_max, s / a);
            block_ratios.push_back(s / a);
        }
    }
    // The standard error of the blocks' mean ratio: how far the machine's load alone
    // moves the ratio.
    double block_se = NAN;
    if (block_ratios.size() >= 2) {
        double mean = 0, sq = 0;
        for (double r : block_ratios) mean += r / block_ratios.size();
        for (double r : block_ratios) sq += (r - mean) * (r - mean);
        block_se = std::sqrt(sq / (block_ratios.size() - 1) / block_ratios.size());
    }
    const double phase_time = schedule.phase() * schedule.phases() / 2;
    const double rate_a = fast_watchers > 0 ? sum_a / phase_time / fast_watchers : 0;
    const double rate_b = fast_watchers > 0 ? sum_b / phase_time / fast_watchers : 0;
    const double ratio = rate_a > 0 ? rate_b / rate_a : NAN;
    const double latency_a = n_a > 0 ? lat_a / n_a * 1e-3 : NAN;  // ms
    const double latency_b = n_b > 0 ? lat_b / n_b * 1e-3 : NAN;
    const double kept_a = elapsed_a > 0 ? followed_a / elapsed_a : NAN;
    const double kept_b = elapsed_b > 0 ? followed_b / elapsed_b : NAN;

    // What the stalled watchers got on waking, over each RPC ([1]: the credit one).
    struct WakeSummary {
        size_t wakes = 0;
        int stale_max = 0;
        double stale_sum = 0, stale_mib_sum = 0, age_max = 0, to_newest_max = 0;
        uint64_t stale_bytes_max = 0;
        double stale_mean() const { return wakes ? stale_sum / wakes : 0; }
        double stale_mib_mean() const { return wakes ? stale_mib_sum / wakes : 0; }
    };
    std::array<WakeSummary, 2> by_rpc;
    int unreached = 0;
    for (const Wake& w : soak.wakes) {
        WakeSummary& t = by_rpc[w.credit ? 1 : 0];
        t.wakes++;
        t.stale_max = std::max(t.stale_max, w.stale);
        t.stale_sum += w.stale;
        t.stale_mib_sum += Mib(w.stale_bytes);
        t.age_max = std::max(t.age_max, w.first_age);
        t.to_newest_max = std::max(t.to_newest_max, w.to_newest);
        t.stale_bytes_max = std::max(t.stale_bytes_max, w.stale_bytes);
        if (!w.reached) unreached++;
    }
    // --max-stale bounds the credit stream, whose bound it is; WatchSolve's is reported.
    const int stale_max = by_rpc[1].stale_max;
    const double stale_mean = by_rpc[1].stale_mean();
    const double age_max = by_rpc[1].age_max;

    // RSS after the warm-up and at the end: the means of the half-second samples over the
    // first and the last A B B A block (a quarter of the measured time at most), since
    // single readings move by a few percent with the snapshots and uploads in flight.
    auto window_mean = [&](double from, double to) {
        double sum = 0, n = 0;
        for (const auto& [t, rss] : soak.rss_samples) {
            if (t < from || t >= to) continue;
            sum += double(rss);
            n++;
        }
        return n > 0 ? sum / n : NAN;
    };
    const double block = std::min(4 * schedule.phase(), (o.duration - o.warmup) / 4);
    const double rss_warm = window_mean(schedule.warmup(), schedule.warmup() + block);
    const double rss_end = window_mean(o.duration - block, o.duration);
    const bool have_rss = soak.rss_warm && soak.rss_end && std::isfinite(rss_warm) &&
                          std::isfinite(rss_end);
    const double growth = have_rss ? 100.0 * (rss_end - rss_warm) / rss_warm : NAN;

    // The checks.
    std::vector<std::string> failed;
    const Ledger& ledger = soak.ledger();
    if (!soak.server_death.empty())
        failed.push_back("server crashed (" + soak.server_death + ")");
    if (ledger.unexpected() > 0)
        failed.push_back(std::to_string(ledger.unexpected()) +
                         " unexpected status codes");
    if (soak.lost_final > 0)
        failed.push_back(std::to_string(soak.lost_final) +
                         " streams lost their final state");
    for (const auto& [kind, n] : ledger.failures()) {
        if (kind == "lost final state" || kind == "server crashed") continue;
        failed.push_back(std::to_string(n) + " x " + kind);
    }
    if (unreached > 0)
        failed.push_back(std::to_string(unreached) +
                         " stalled watchers never got the newest snapshot after waking");
    if (o.max_rss_growth >= 0 && have_rss && growth > o.max_rss_growth)
        failed.push_back("RSS grew " + Number(growth, 3) + "% after the warm-up (limit " +
                         Number(o.max_rss_growth, 3) + "%)");
    if (o.max_rss_growth >= 0 && !have_rss && soak.server_death.empty())
        failed.push_back("no RSS readings (use --server-pid with --server)");
    if (o.min_rate_ratio > 0 && !(ratio >= o.min_rate_ratio))
        failed.push_back("fast watchers' rate ratio " + Number(ratio) + " below " +
                         Number(o.min_rate_ratio));
    if (o.max_stale >= 0 && stale_max > o.max_stale)
        failed.push_back("a stalled watcher got " + std::to_string(stale_max) +
                         " stale snapshots on waking (limit " +
                         std::to_string(o.max_stale) + ")");
    if (server && !stopped_clean && soak.server_death.empty())
        failed.push_back("server did not stop cleanly on SIGTERM: " + stop_how);

    // The human summary.
    std::printf("\nsolves: %llu started, %llu done, %llu cancelled, %llu failed\n",
                (unsigned long long)soak.solves_started,
                (unsigned long long)soak.solves_done,
                (unsigned long long)soak.solves_cancelled,
                (unsigned long long)soak.solves_failed);
    std::printf("uploads %llu, scene deletes %llu, bad requests %llu\n",
                (unsigned long long)soak.uploads, (unsigned long long)soak.deletes,
                (unsigned long long)soak.bad_requests);
    std::printf(
        "watchers (kind: watchers, streams, ended with the final state, dropped, "
        "cancelled, snapshots, hung):\n");
    for (int k = 0; k < kKinds; k++) {
        const auto& t = soak.totals[k];
        std::printf("  %-12s %5llu %7llu %7llu %7llu %7llu %9llu %4llu\n", KindName(k),
                    (unsigned long long)t.watchers, (unsigned long long)t.streams,
                    (unsigned long long)t.finals, (unsigned long long)t.drops,
                    (unsigned long long)t.cancels, (unsigned long long)t.snapshots,
                    (unsigned long long)t.hung);
    }
    std::printf("final states: %llu streams checked against their solve's, %llu lost\n",
                (unsigned long long)soak.checked_ends,
                (unsigned long long)soak.lost_final);
    std::printf("calls by status code:\n");
    for (const auto& [op, codes] : ledger.calls()) {
        std::printf("  %-52s", op.c_str());
        for (const auto& [code, n] : codes)
            std::printf(" %s %llu", code.c_str(), (unsigned long long)n);
        std::printf("\n");
    }
    if (have_rss) {
        std::printf(
            "server RSS (means over the first and the last %.0f s): %.1f MiB after "
            "the warm-up, %.1f MiB at the end (%+.2f%%); single readings %.1f and %.1f "
            "MiB; "
            "peak %.1f MiB",
            block, Mib(size_t(rss_warm)), Mib(size_t(rss_end)), growth,
            Mib(soak.rss_warm->rss), Mib(soak.rss_end->rss), Mib(soak.rss_peak));
        if (soak.rss_after_cleanup)
            std::printf(", %.1f MiB with every solve and upload deleted",
                        Mib(soak.rss_after_cleanup->rss));
        std::printf("\n");
    }
    std::printf(
        "fast watchers' updates per second each: %.3f without stalled watchers, "
        "%.3f with (ratio %.4f; per A B B A block %.4f .. %.4f, standard error of "
        "their mean %.4f); latency %.1f ms and %.1f ms\n",
        rate_a, rate_b, ratio, block_min, block_max, block_se, latency_a, latency_b);
    std::printf(
        "fast watchers kept up with %.2f%% of the published snapshots without "
        "stalled watchers, %.2f%% with\n",
        100 * kept_a, 100 * kept_b);
    for (int c : {1, 0}) {
        const WakeSummary& t = by_rpc[c];
        std::printf(
            "stalled watchers waking over %s (%zu): stale snapshots before the newest: "
            "mean %.2f, max %d (mean %.2f MiB, max %.2f MiB); first snapshot's age at "
            "most %.2f s; newest after at most %.2f s\n",
            c ? "WatchSolveWithCredit" : "WatchSolve", t.wakes, t.stale_mean(),
            t.stale_max, t.stale_mib_mean(), Mib(t.stale_bytes_max), t.age_max,
            t.to_newest_max);
    }
    if (retried)
        std::printf(
            "calls the clients retried after UNAVAILABLE (the server's count): %llu\n",
            (unsigned long long)*retried);
    if (server)
        std::printf("server stop: %s after %.2f s\n", stop_how.c_str(), stop_seconds);
    const auto notes = ledger.notes();
    if (!notes.empty()) {
        std::printf("first failures:\n");
        for (const std::string& n : notes) std::printf("  %s\n", n.c_str());
    }
    std::printf("%s\n", failed.empty() ? "PASS" : "FAIL");
    for (const std::string& f : failed) std::printf("  %s\n", f.c_str());

    // The machine-readable line.
    std::ostringstream j;
    j << "{\"pass\":" << (failed.empty() ? "true" : "false")
      << ",\"duration_s\":" << Number(o.duration) << ",\"warmup_s\":" << Number(o.warmup)
      << ",\"phases\":" << schedule.phases()
      << ",\"phase_s\":" << Number(schedule.phase()) << ",\"solves\":" << o.solves
      << ",\"watchers_per_solve\":" << o.watchers
      << ",\"solves_started\":" << soak.solves_started
      << ",\"solves_failed\":" << soak.solves_failed << ",\"uploads\":" << soak.uploads
      << ",\"bad_requests\":" << soak.bad_requests
      << ",\"unexpected_codes\":" << ledger.unexpected()
      << ",\"retried_calls\":" << (retried ? std::to_string(*retried) : "null")
      << ",\"streams_checked\":" << soak.checked_ends
      << ",\"lost_final\":" << soak.lost_final
      << ",\"rss_warm_mib\":" << (have_rss ? Number(Mib(size_t(rss_warm))) : "null")
      << ",\"rss_end_mib\":" << (have_rss ? Number(Mib(size_t(rss_end))) : "null")
      << ",\"rss_warm_reading_mib\":"
      << (have_rss ? Number(Mib(soak.rss_warm->rss)) : "null")
      << ",\"rss_end_reading_mib\":"
      << (have_rss ? Number(Mib(soak.rss_end->rss)) : "null")
      << ",\"rss_peak_mib\":" << (have_rss ? Number(Mib(soak.rss_peak)) : "null")
      << ",\"rss_after_cleanup_mib\":"
      << (soak.rss_after_cleanup ? Number(Mib(soak.rss_after_cleanup->rss)) : "null")
      << ",\"rss_growth_pct\":" << Number(growth)
      << ",\"fast_rate_without_stalled\":" << Number(rate_a)
      << ",\"fast_rate_with_stalled\":" << Number(rate_b)
      << ",\"rate_ratio\":" << Number(ratio)
      << ",\"rate_ratio_block_min\":" << Number(block_min)
      << ",\"rate_ratio_block_max\":" << Number(block_max)
      << ",\"rate_ratio_block_se\":" << Number(block_se)
      << ",\"kept_up_without_stalled\":" << Number(kept_a)
      << ",\"kept_up_with_stalled\":" << Number(kept_b)
      << ",\"latency_ms_without_stalled\":" << Number(latency_a)
      << ",\"latency_ms_with_stalled\":" << Number(latency_b)
      << ",\"wakes\":" << by_rpc[1].wakes << ",\"stale_mean\":" << Number(stale_mean)
      << ",\"stale_max\":" << stale_max
      << ",\"stale_first_age_max_s\":" << Number(age_max)
      << ",\"plain_wakes\":" << by_rpc[0].wakes
      << ",\"plain_stale_mean\":" << Number(by_rpc[0].stale_mean())
      << ",\"plain_stale_max\":" << by_rpc[0].stale_max
      << ",\"plain_stale_mib_mean\":" << Number(by_rpc[0].stale_mib_mean())
      << ",\"credit_stale_mib_mean\":" << Number(by_rpc[1].stale_mib_mean())
      << ",\"server_stop\":" << JsonString(stop_how)
      << ",\"server_stop_s\":" << Number(stop_seconds) << ",\"kinds\":{";
    for (int k = 0; k < kKinds; k++) {
        const auto& t = soak.totals[k];
        j << (k ? "," : "") << JsonString(KindName(k)) << ":{\"watchers\":" << t.watchers
          << ",\"streams\":" << t.streams << ",\"finals\":" << t.finals
          << ",\"dropped\":" << t.drops << ",\"cancelled\":" << t.cancels
          << ",\"snapshots\":" << t.snapshots << ",\"hung\":" << t.hung << "}";
    }
    j << "},\"codes\":{";
    bool first = true;
    for (const auto& [op, codes] : ledger.calls()) {
        j << (first ? "" : ",") << JsonString(op) << ":{";
        first = false;
        bool f2 = true;
        for (const auto& [code, n] : codes) {
            j << (f2 ? "" : ",") << JsonString(code) << ":" << n;
            f2 = false;
        }
        j << "}";
    }
    j << "},\"rss_trace\":[";
    for (size_t i = 0; i < soak.rss_trace.size(); i++)
        j << (i ? "," : "") << "[" << Number(soak.rss_trace[i].first) << ","
          << Number(Mib(soak.rss_trace[i].second)) << "]";
    j << "],\"failed\":[";
    for (size_t i = 0; i < failed.size(); i++)
        j << (i ? "," : "") << JsonString(failed[i]);
    j << "]}";
    std::printf("soak-json %s\n", j.str().c_str());
    if (!o.json_file.empty()) std::ofstream(o.json_file) << j.str() << "\n";
    return failed.empty() ? 0 : 1;
}

}  // namespace
}  // namespace rad::soak

int main(int argc, char** argv) { return rad::soak::Main(argc, argv); }
