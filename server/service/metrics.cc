#include "service/metrics.h"

#include <unistd.h>

#include <charconv>
#include <cmath>
#include <fstream>


namespace rad::service {
namespace {

// gRPC's canonical code names by number, as a `code` label shows them.
constexpr std::array<const char*, Metrics::kMaxCode + 1> kCodeNames = {
    "OK",
    "CANCELLED",
    "UNKNOWN",
    "INVALID_ARGUMENT",
    "DEADLINE_EXCEEDED",
    "NOT_FOUND",
    "ALREADY_EXISTS",
    "PERMISSION_DENIED",
    "RESOURCE_EXHAUSTED",
    "FAILED_PRECONDITION",
    "ABORTED",
    "OUT_OF_RANGE",
    "UNIMPLEMENTED",
    "INTERNAL",
    "UNAVAILABLE",
    "DATA_LOSS",
    "UNAUTHENTICATED"};

constexpr std::array<const char*, size_t(StreamRpc::kCount)> kStreamRpcNames = {
    "WatchSolve", "WatchSolveWithCredit", "GetResult", "ExportResult"};

double UnixSeconds() {
    return std::chrono::duration<double>(
               std::chrono::system_clock::now().time_since_epoch())
        .count();
}

// Resident memory from /proc/self/statm (its second field, in pages); 0 if unreadable.
uint64_t ResidentBytes() {
    std::ifstream in("/proc/self/statm");
    uint64_t size = 0, resident = 0;
    if (!(in >> size >> resident)) return 0;
    return resident * uint64_t(sysconf(_SC_PAGESIZE));
}

// A number as the text format writes it: the shortest text that reads back as the same
// double (0.005, not 0.0050000000000000001), infinities as +Inf/-Inf.
std::string FormatValue(double v) {
    if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
    if (std::isnan(v)) return "NaN";
    char buf[32];
    const auto end = std::to_chars(buf, buf + sizeof buf, v).ptr;
    return std::string(buf, end);
}

// Writes families one after another: the # HELP and # TYPE lines, then the samples.
class Exposition {
  public:
    void Family(const char* name, const char* type, const char* help) {
        family_ = name;
        out_ += "# HELP ";
        out_ += name;
        out_ += ' ';
        // HELP text escapes backslash and line feed (no help here has either, but the
        // format asks for it).
        for (const char* c = help; *c; ++c) {
            if (*c == '\\') {
                out_ += "\\\\";
            } else if (*c == '\n') {
                out_ += "\\n";
            } else {
                out_ += *c;
            }
        }
        out_ += "\n# TYPE ";
        out_ += name;
        out_ += ' ';
        out_ += type;
        out_ += '\n';
    }
    // A sample of the current family; `suffix` is "" or "_bucket", "_sum", "_count";
    // `labels` is already written (name="escaped value",...) or empty.
    void Sample(const char* suffix, const std::string& labels, const std::string& value) {
        out_ += family_;
        out_ += suffix;
        if (!labels.empty()) {
            out_ += '{';
            out_ += labels;
            out_ += '}';
        }
        out_ += ' ';
        out_ += value;
        out_ += '\n';
    }
    void Sample(const std::string& labels, uint64_t value) {
        Sample("", labels, std::to_string(value));
    }
    std::string Take() { return std::move(out_); }

  private:
    std::string out_;
    const char* family_ = "";
};

std::string Label(const char* name, const std::string& value) {
    return std::string(name) + "=\"" + EscapeLabelValue(value) + "\"";
}

}  // namespace

void DurationHistogram::Observe(double seconds) {
    size_t i = 0;
    while (i < kBounds.size() && seconds > kBounds[i]) ++i;
    counts_[i].Add();
    sum_nanos_.Add(seconds > 0 ? uint64_t(std::llround(seconds * 1e9)) : 0);
}

Metrics::Metrics()
    : start_(std::chrono::steady_clock::now()), start_unix_seconds_(UnixSeconds()) {}

Metrics& Metrics::Global() {
    static Metrics metrics;
    return metrics;
}

namespace {
// Made while the process starts, not at the first scrape, so that uptime is the
// process's.
[[maybe_unused]] const Metrics& kStarted = Metrics::Global();
}  // namespace

void Metrics::AddBatch(double seconds, uint64_t paths, uint64_t rays) {
    paths_.Add(paths);
    rays_.Add(rays);
    batch_seconds_.Observe(seconds);
}

void Metrics::CountRejected(int grpc_code) {
    if (grpc_code > 0 && grpc_code <= kMaxCode) rejected_[size_t(grpc_code)].Add();
}

uint64_t Metrics::rejected(int grpc_code) const {
    return grpc_code > 0 && grpc_code <= kMaxCode ? rejected_[size_t(grpc_code)].value()
                                                  : 0;
}

double Metrics::uptime_seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_)
        .count();
}

void BatchMeter::End(uint64_t paths, const rad::WalkStats& stats) const {
    const uint64_t rays = stats.rays + stats.shadow_rays;
    Metrics::Global().AddBatch(
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(),
        paths >= paths_ ? paths - paths_ : 0, rays >= rays_ ? rays - rays_ : 0);
}

std::string EscapeLabelValue(const std::string& value) {
    std::string out;
    out.reserve(value.size());
    for (char c : value) {
        if (c == '\\') {
            out += "\\\\";
        } else if (c == '"') {
            out += "\\\"";
        } else if (c == '\n') {
            out += "\\n";
        } else {
            out += c;
        }
    }
    return out;
}

std::string RenderMetrics(const Metrics& m, const ServiceSample& sample) {
    Exposition e;
    e.Family("radiosity_paths_total", "counter",
             "Paths played by every solve of this process, counted at batch ends.");
    e.Sample("", m.paths());
    e.Family(
        "radiosity_rays_total", "counter",
        "Rays cast by every solve of this process (walk and shadow rays), counted at "
        "batch ends.");
    e.Sample("", m.rays());

    // Per solve: only the solves the server keeps (--max-finished-solves bounds them),
    // read from each one's latest snapshot, so the figures are the ones it reports.
    e.Family("radiosity_solve_paths_total", "counter",
             "Paths a solve the server keeps has played, as its latest update reports.");
    for (const auto& s : sample.solves) e.Sample(Label("solve", s.id), s.paths);
    e.Family(
        "radiosity_solve_rays_total", "counter",
        "Rays a solve the server keeps has cast (walk and shadow rays), as its latest "
        "update reports.");
    for (const auto& s : sample.solves) e.Sample(Label("solve", s.id), s.rays);

    size_t active = 0;
    for (const auto& s : sample.solves) active += s.active;
    e.Family("radiosity_active_solves", "gauge", "Solves running or paused.");
    e.Sample("", active);
    e.Family("radiosity_kept_solves", "gauge",
             "Solves the server keeps: active ones and finished ones kept for their "
             "results.");
    e.Sample("", sample.solves.size());
    e.Family("radiosity_watchers", "gauge", "WatchSolve streams open.");
    e.Sample("", "", std::to_string(m.watcher_count()));

    e.Family("radiosity_streamed_bytes_total", "counter",
             "Bytes of the messages the server's streams have sent (serialized "
             "protobuf), by RPC.");
    for (size_t i = 0; i < kStreamRpcNames.size(); ++i) {
        e.Sample(Label("rpc", kStreamRpcNames[i]), m.streamed_bytes(StreamRpc(i)));
    }

    const DurationHistogram& h = m.batch_seconds();
    e.Family("radiosity_batch_duration_seconds", "histogram",
             "Wall time of the solves' batches.");
    uint64_t cumulative = 0;
    for (size_t i = 0; i <= DurationHistogram::kBounds.size(); ++i) {
        cumulative += h.bucket(i);
        const double le = i < DurationHistogram::kBounds.size()
                              ? DurationHistogram::kBounds[i]
                              : INFINITY;
        e.Sample("_bucket", Label("le", FormatValue(le)), std::to_string(cumulative));
    }
    e.Sample("_sum", "", FormatValue(h.sum_seconds()));
    e.Sample("_count", "", std::to_string(cumulative));

    e.Family("radiosity_scenes", "gauge", "Scenes loaded.");
    e.Sample("", sample.scenes);
    e.Family("radiosity_scene_memory_bytes", "gauge",
             "Memory of the loaded scenes: their arrays, ray casters, analyses and "
             "grouped versions.");
    e.Sample("", sample.scene_bytes);

    e.Family("radiosity_rejected_requests_total", "counter",
             "Calls the server ended with an error status, by gRPC code (client "
             "cancellations are not counted).");
    for (int code = 1; code <= Metrics::kMaxCode; ++code) {
        e.Sample(Label("code", kCodeNames[size_t(code)]), m.rejected(code));
    }

    e.Family("radiosity_retried_calls_total", "counter",
             "Calls that were a client's retry of an earlier attempt "
             "(grpc-previous-rpc-attempts): the server was unreachable or answered "
             "UNAVAILABLE.");
    e.Sample("", m.retried());

    e.Family("radiosity_uptime_seconds", "gauge", "Seconds since the process started.");
    e.Sample("", "", FormatValue(m.uptime_seconds()));
    e.Family("process_start_time_seconds", "gauge",
             "Start time of the process since the Unix epoch, seconds.");
    e.Sample("", "", FormatValue(m.start_unix_seconds()));
    e.Family("process_resident_memory_bytes", "gauge", "Resident memory, bytes.");
    e.Sample("", ResidentBytes());
    return e.Take();
}

}  // namespace rad::service
