// File: metrics.h
// The server's Prometheus metrics: the registry the service bumps and the text exposition
// format (version 0.0.4) a scrape reads. Nothing here knows about HTTP (metrics_http.h
// serves it) or gRPC.
//
// What moves on the hot path is counted with relaxed atomic adds, no lock: a batch's rays
// and paths and its duration (one BatchMeter per batch), the bytes of each streamed
// message, the watch streams open, every non-OK status the server makes and every call
// that is a client's retry. What a scrape can read from the service's own state at that
// moment is not counted at all: the solves it keeps with their rays and paths, the
// active ones, the scenes' memory (ServiceSample, filled by
// RadiosityServiceImpl::SampleMetrics).
//
// The registry is one per process (Metrics::Global()), as radiosity-server runs one
// service; tests that start several servers in one process compare differences.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/walk.h"

namespace rad::service {

// A count that only goes up.
class Counter {
  public:
    void Add(uint64_t n = 1) { value_.fetch_add(n, std::memory_order_relaxed); }
    uint64_t value() const { return value_.load(std::memory_order_relaxed); }

  private:
    std::atomic<uint64_t> value_{0};
};

// A level that goes up and down.
class Gauge {
  public:
    void Add(int64_t n) { value_.fetch_add(n, std::memory_order_relaxed); }
    int64_t value() const { return value_.load(std::memory_order_relaxed); }

  private:
    std::atomic<int64_t> value_{0};
};

// Durations in seconds over fixed buckets. Each bucket counts its own observations (not
// the cumulative ones), so that Observe is two adds; the writer sums them, and a scrape's
// +Inf bucket always equals its _count even while batches end.
class DurationHistogram {
  public:
    // Upper bounds, seconds: automatic batches aim at 0.2 s (kAutoBatchSeconds) or 20
    // times the service's overhead, the first ones and short budgets are shorter, and a
    // fixed --batch-paths can run for seconds.
    static constexpr std::array<double, 12> kBounds = {0.005, 0.01, 0.025, 0.05, 0.1, 0.2,
                                                       0.3,   0.5,  1,     2.5,  5,   10};

    void Observe(double seconds);
    // Observations in bucket i (kBounds.size() is the one past the last bound).
    uint64_t bucket(size_t i) const { return counts_[i].value(); }
    double sum_seconds() const { return double(sum_nanos_.value()) * 1e-9; }

  private:
    std::array<Counter, kBounds.size() + 1> counts_;
    Counter sum_nanos_;  // integer nanoseconds: exact, and no atomic<double>
};

// The streaming RPCs whose bytes are counted.
enum class StreamRpc { kWatchSolve, kWatchSolveWithCredit, kGetResult, kExportResult, kCount };

class Metrics {
  public:
    static Metrics& Global();

    // Counts what one batch played (the paths and rays of the walk, shadow rays
    // included) and how long it took.
    void AddBatch(double seconds, uint64_t paths, uint64_t rays);
    void AddStreamed(StreamRpc rpc, uint64_t bytes) {
        streamed_bytes_[size_t(rpc)].Add(bytes);
    }
    // A call ended with this gRPC status code (its number); OK and unknown numbers are
    // not counted.
    void CountRejected(int grpc_code);
    // A call arrived as a client's retry of an earlier attempt: gRPC's retry policy
    // marks each such attempt with `grpc-previous-rpc-attempts`. Clients retry after the
    // server was unreachable or answered UNAVAILABLE, so a rising count tells an
    // operator of connection trouble that the clients themselves hid.
    void CountRetried() { retried_.Add(); }
    // Watch streams open (WatchSolve and WatchSolveWithCredit).
    Gauge& watchers() { return watchers_; }

    uint64_t paths() const { return paths_.value(); }
    uint64_t rays() const { return rays_.value(); }
    const DurationHistogram& batch_seconds() const { return batch_seconds_; }
    uint64_t streamed_bytes(StreamRpc rpc) const {
        return streamed_bytes_[size_t(rpc)].value();
    }
    uint64_t rejected(int grpc_code) const;
    uint64_t retried() const { return retried_.value(); }
    int64_t watcher_count() const { return watchers_.value(); }
    double uptime_seconds() const;
    double start_unix_seconds() const { return start_unix_seconds_; }

    // gRPC's code numbers 1..16 (CANCELLED .. UNAUTHENTICATED).
    static constexpr int kMaxCode = 16;

  private:
    Metrics();

    Counter paths_, rays_;
    DurationHistogram batch_seconds_;
    std::array<Counter, size_t(StreamRpc::kCount)> streamed_bytes_;
    std::array<Counter, kMaxCode + 1> rejected_;
    Counter retried_;
    Gauge watchers_;
    const std::chrono::steady_clock::time_point start_;
    const double start_unix_seconds_;
};

// Counts one batch into Metrics::Global(): made from the solve's figures before the
// batch, End with those after it (a solve's walk statistics only grow).
class BatchMeter {
  public:
    BatchMeter(uint64_t paths, const rad::WalkStats& stats)
        : start_(std::chrono::steady_clock::now()),
          paths_(paths),
          rays_(stats.rays + stats.shadow_rays) {}
    void End(uint64_t paths, const rad::WalkStats& stats) const;

  private:
    const std::chrono::steady_clock::time_point start_;
    const uint64_t paths_, rays_;
};

// What a scrape reads from the service itself at that moment.
struct ServiceSample {
    struct SolveFigures {
        std::string id;
        uint64_t paths = 0;
        uint64_t rays = 0;    // the walk's and the shadow rays
        bool active = false;  // running or paused
    };
    std::vector<SolveFigures> solves;  // every solve the server keeps
    size_t scenes = 0;
    uint64_t scene_bytes = 0;  // LoadedScene::MemoryBytes over the loaded scenes
};

// The exposition text of `metrics` and `sample`.
std::string RenderMetrics(const Metrics& metrics, const ServiceSample& sample);

// A label value as the text format writes it between quotes: backslash, double quote and
// line feed escaped.
std::string EscapeLabelValue(const std::string& value);

}  // namespace rad::service
