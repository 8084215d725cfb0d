// Prometheus metrics (--metrics-listen) against a server in this process: every scrape,
// taken with cpp-httplib's client while a solve runs and after it ends, parses as the
// text exposition format under a strict reader written here (each sample in a declared
// family, TYPE before the samples, counters named _total, histogram buckets in order and
// cumulative with +Inf equal to _count, no series twice, label values escaped), and the
// figures follow the service: a running solve's rays and paths grow between scrapes and
// equal its reported totals once it ends, a refused request counts under its code, the
// watchers gauge follows a watch stream, a client's retried attempts are counted, the
// scenes' memory is the one their SceneInfo reports. The flag's bad values are
// metrics_cli_test.sh's.
#include "service/metrics.h"

#include <gtest/gtest.h>
#include <httplib.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <future>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>

#include "engine/error.h"
#include "service/metrics_http.h"
#include "service_test_util.h"

namespace rad::service::testing {
namespace {

// ---- A strict reader of the text format (version 0.0.4) ----

struct Family {
    std::string type;
    bool has_help = false;
};

// A series: the metric name and its labels, sorted by name.
using Labels = std::map<std::string, std::string>;
using SeriesKey = std::pair<std::string, Labels>;

struct Exposition {
    std::map<std::string, Family> families;
    std::map<SeriesKey, double> series;
    // The value of one series; fails the test when it is not there.
    double Value(const std::string& name, const Labels& labels = {}) const {
        auto it = series.find({name, labels});
        EXPECT_NE(it, series.end()) << "no series " << name;
        return it == series.end() ? NAN : it->second;
    }
    // Series of a name, by their labels.
    std::map<Labels, double> All(const std::string& name) const {
        std::map<Labels, double> out;
        for (const auto& [key, v] : series)
            if (key.first == name) out[key.second] = v;
        return out;
    }
};

bool IsMetricName(const std::string& s) {
    if (s.empty() || !(std::isalpha((unsigned char)s[0]) || s[0] == '_' || s[0] == ':'))
        return false;
    return std::all_of(s.begin(), s.end(), [](char c) {
        return std::isalnum((unsigned char)c) || c == '_' || c == ':';
    });
}

bool IsLabelName(const std::string& s) {
    return !s.empty() && (std::isalpha((unsigned char)s[0]) || s[0] == '_') &&
           std::all_of(s.begin(), s.end(),
                       [](char c) { return std::isalnum((unsigned char)c) || c == '_'; });
}

double ParseValue(const std::string& s) {
    if (s == "+Inf") return INFINITY;
    if (s == "-Inf") return -INFINITY;
    if (s == "NaN") return NAN;
    size_t used = 0;
    const double v = std::stod(s, &used);
    if (used != s.size()) throw std::runtime_error("bad value '" + s + "'");
    return v;
}

// Throws std::runtime_error naming the line for anything the format does not allow.
Exposition Parse(const std::string& text) {
    Exposition e;
    std::string current;           // the family whose samples may follow
    std::set<std::string> closed;  // families whose samples have ended
    std::istringstream in(text);
    std::string line;
    int n = 0;
    if (text.empty() || text.back() != '\n') throw std::runtime_error("no final newline");
    auto fail = [&](const std::string& what) {
        throw std::runtime_error("line " + std::to_string(n) + " '" + line +
                                 "': " + what);
    };
    while (std::getline(in, line)) {
        ++n;
        if (line.empty()) fail("empty line");
        if (line[0] == '#') {
            std::istringstream words(line);
            std::string hash, kind, name;
            words >> hash >> kind >> name;
            if (hash != "#" || (kind != "HELP" && kind != "TYPE")) continue;  // a comment
            if (!IsMetricName(name)) fail("bad metric name");
            if (closed.count(name)) fail("a family's lines are not together");
            if (current != name && !current.empty()) closed.insert(current);
            current = name;
            Family& f = e.families[name];
            if (kind == "HELP") {
                if (f.has_help) fail("second HELP");
                if (!f.type.empty()) fail("HELP after TYPE");  // ours come first
                f.has_help = true;
            } else {
                std::string type, extra;
                words >> type;
                if (words >> extra) fail("words after the type");
                if (!f.type.empty()) fail("second TYPE");
                if (type != "counter" && type != "gauge" && type != "histogram" &&
                    type != "summary" && type != "untyped")
                    fail("unknown type");
                if (type == "counter" && !name.ends_with("_total"))
                    fail("a counter not named _total");
                f.type = type;
            }
            continue;
        }
        // name{label="value",...} value
        size_t i = 0;
        while (i < line.size() && line[i] != '{' && line[i] != ' ') ++i;
        const std::string name = line.substr(0, i);
        if (!IsMetricName(name)) fail("bad sample name");
        Labels labels;
        if (i < line.size() && line[i] == '{') {
            ++i;
            while (true) {
                if (i < line.size() && line[i] == '}') {
                    ++i;
                    break;
                }
                size_t eq = line.find('=', i);
                if (eq == std::string::npos) fail("label without '='");
                const std::string label = line.substr(i, eq - i);
                if (!IsLabelName(label)) fail("bad label name '" + label + "'");
                i = eq + 1;
                if (i >= line.size() || line[i] != '"') fail("label value not quoted");
                ++i;
                std::string value;
                while (true) {
                    if (i >= line.size()) fail("unterminated label value");
                    const char c = line[i++];
                    if (c == '"') break;
                    if (c == '\\') {
                        if (i >= line.size()) fail("dangling backslash");
                        const char d = line[i++];
                        if (d == '\\') {
                            value += '\\';
                        } else if (d == '"') {
                            value += '"';
                        } else if (d == 'n') {
                            value += '\n';
                        } else {
                            fail("bad escape");
                        }
                    } else {
                        value += c;
                    }
                }
                if (!labels.emplace(label, value).second) fail("label twice");
                if (i < line.size() && line[i] == ',') ++i;
            }
        }
        if (i >= line.size() || line[i] != ' ') fail("no space before the value");
        const std::string value_text = line.substr(i + 1);
        if (value_text.find(' ') != std::string::npos) fail("a timestamp or extra text");
        double value = 0;
        try {
            value = ParseValue(value_text);
        } catch (const std::exception&) {
            fail("bad value");
        }
        // The sample's family: the name itself, or a histogram's name and suffix.
        std::string family = name;
        for (const char* suffix : {"_bucket", "_sum", "_count"}) {
            const std::string s = suffix;
            if (name.ends_with(s)) {
                const std::string base = name.substr(0, name.size() - s.size());
                auto it = e.families.find(base);
                if (it != e.families.end() && it->second.type == "histogram")
                    family = base;
            }
        }
        auto f = e.families.find(family);
        if (f == e.families.end() || f->second.type.empty())
            fail("a sample before its family's TYPE");
        if (family != current) fail("a sample outside its family's lines");
        if (f->second.type == "histogram" && family == name)
            fail("a histogram sample without _bucket, _sum or _count");
        if (name.ends_with("_bucket") && family != name && !labels.count("le"))
            fail("a bucket without le");
        if (!e.series.emplace(SeriesKey{name, labels}, value).second)
            fail("a series twice");
        if (f->second.type == "counter" && !(value >= 0)) fail("a negative counter");
    }
    // Histograms: per label set (le aside), buckets cumulative in le order, +Inf equal to
    // _count, a _sum.
    for (const auto& [family, f] : e.families) {
        if (f.type != "histogram") continue;
        std::map<Labels, std::vector<std::pair<double, double>>> buckets;
        for (const auto& [key, v] : e.series) {
            if (key.first != family + "_bucket") continue;
            Labels rest = key.second;
            const double le = ParseValue(rest.at("le"));
            rest.erase("le");
            buckets[rest].push_back({le, v});
        }
        if (buckets.empty()) throw std::runtime_error(family + ": no buckets");
        for (auto& [rest, b] : buckets) {
            std::sort(b.begin(), b.end());
            for (size_t k = 1; k < b.size(); ++k) {
                if (b[k].second < b[k - 1].second)
                    throw std::runtime_error(family + ": buckets not cumulative");
            }
            if (!std::isinf(b.back().first))
                throw std::runtime_error(family + ": no +Inf bucket");
            auto count = e.series.find({family + "_count", rest});
            auto sum = e.series.find({family + "_sum", rest});
            if (count == e.series.end() || sum == e.series.end())
                throw std::runtime_error(family + ": no _count or _sum");
            if (count->second != b.back().second)
                throw std::runtime_error(family + ": +Inf bucket is not _count");
        }
    }
    return e;
}

// ---- The server under test ----

// A server in this process with its metrics on a free loopback port.
class MetricsServer {
  public:
    MetricsServer() : http_("127.0.0.1:0") {
        http_.Start([this] {
            ServiceSample sample;
            server_.server().service().SampleMetrics(&sample);
            return RenderMetrics(Metrics::Global(), sample);
        });
    }
    ~MetricsServer() { http_.Stop(); }  // before the service it reads goes
    RemoteClient Client() { return server_.InProcess(); }
    const std::string& address() const { return server_.address(); }

    // GET /metrics, parsed (the test fails on a parse error).
    Exposition Scrape() {
        httplib::Client client("127.0.0.1", http_.port());
        auto res = client.Get("/metrics");
        EXPECT_TRUE(res) << "no answer from " << http_.address();
        if (!res) return {};
        EXPECT_EQ(res->status, 200);
        EXPECT_EQ(res->get_header_value("Content-Type"),
                  "text/plain; version=0.0.4; charset=utf-8");
        try {
            return Parse(res->body);
        } catch (const std::exception& e) {
            ADD_FAILURE() << "not the text format: " << e.what() << "\n" << res->body;
            return {};
        }
    }
    int port() const { return http_.port(); }

  private:
    TestServer server_;
    MetricsHttpServer http_;
};

// A solve that runs until it is cancelled: no budget to speak of, small batches.
pb::StartSolveRequest EndlessSolve(const std::string& scene_id) {
    return SolveRequest(scene_id, 7, uint64_t(1) << 50, 2000);
}

TEST(MetricsFormat, ReaderRefusesWhatTheFormatForbids) {
    // The reader has to fail for the checks above to mean anything.
    const std::pair<const char*, const char*> bad[] = {
        {"x_total 1\n", "no TYPE"},
        {"# TYPE x counter\nx 1\n", "a counter not named _total"},
        {"# TYPE x_total counter\nx_total 1\nx_total 2\n", "a series twice"},
        {"# TYPE x gauge\nx{a=\"b} 1\n", "an unterminated label value"},
        {"# TYPE x gauge\nx{a=\"\\q\"} 1\n", "a bad escape"},
        {"# TYPE h histogram\nh_bucket{le=\"1\"} 2\nh_bucket{le=\"+Inf\"} 1\n"
         "h_sum 1\nh_count 1\n",
         "buckets not cumulative"},
        {"# TYPE h histogram\nh_bucket{le=\"+Inf\"} 2\nh_sum 1\nh_count 1\n",
         "+Inf not _count"},
        {"# TYPE a gauge\n# TYPE b gauge\na 1\n", "a sample outside its family"},
        {"# TYPE a gauge\na 1", "no final newline"}};
    for (const auto& [text, why] : bad) {
        EXPECT_THROW(Parse(text), std::runtime_error) << why;
    }
    const Exposition ok = Parse(
        "# HELP a_total An \\\\ help.\n# TYPE a_total counter\n"
        "a_total{l=\"q\\\"b\\\\s\\nn\"} 3\n");
    EXPECT_EQ(ok.Value("a_total", {{"l", "q\"b\\s\nn"}}), 3);
}

TEST(MetricsFormat, LabelValuesAreEscaped) {
    EXPECT_EQ(EscapeLabelValue("solve-1"), "solve-1");
    EXPECT_EQ(EscapeLabelValue("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
    // What RenderMetrics writes with such an id reads back as the id.
    ServiceSample sample;
    sample.solves.push_back({"odd \"id\"\\\n", 5, 9, true});
    const Exposition e = Parse(RenderMetrics(Metrics::Global(), sample));
    EXPECT_EQ(e.Value("radiosity_solve_paths_total", {{"solve", "odd \"id\"\\\n"}}), 5);
    EXPECT_EQ(e.Value("radiosity_solve_rays_total", {{"solve", "odd \"id\"\\\n"}}), 9);
    EXPECT_EQ(e.Value("radiosity_active_solves"), 1);
}

TEST(MetricsFormat, HistogramBucketsCountEachBatchOnce) {
    DurationHistogram h;
    h.Observe(0.001);  // first bucket
    h.Observe(0.2);    // on a bound: that bucket (le is "less than or equal")
    h.Observe(100);    // past the last bound: +Inf only
    EXPECT_EQ(h.bucket(0), 1u);
    EXPECT_EQ(h.bucket(5), 1u);
    EXPECT_EQ(DurationHistogram::kBounds[5], 0.2);
    EXPECT_EQ(h.bucket(DurationHistogram::kBounds.size()), 1u);
    EXPECT_NEAR(h.sum_seconds(), 100.201, 1e-9);
}

TEST(Metrics, CountersFollowARunningSolveAndEqualItsTotalsAfter) {
    MetricsServer server;
    RemoteClient client = server.Client();
    const Exposition before = server.Scrape();
    const double paths0 = before.Value("radiosity_paths_total");
    const double rays0 = before.Value("radiosity_rays_total");
    const double batches0 = before.Value("radiosity_batch_duration_seconds_count");

    const pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0.2);
    const std::string id = client.StartSolve(EndlessSolve(scene.scene_id())).solve_id();
    const Labels of_solve = {{"solve", id}};
    ASSERT_TRUE(WaitFor([&] { return client.GetSolve(id).progress().paths() > 0; }));

    const Exposition first = server.Scrape();
    EXPECT_EQ(first.Value("radiosity_active_solves"), 1);
    EXPECT_EQ(first.Value("radiosity_kept_solves"), 1);
    const double paths1 = first.Value("radiosity_solve_paths_total", of_solve);
    const double rays1 = first.Value("radiosity_solve_rays_total", of_solve);
    EXPECT_GT(paths1, 0);
    EXPECT_GT(rays1, 0);
    // The next scrape once the solve has reported more paths than the first one saw.
    ASSERT_TRUE(WaitFor([&] { return client.GetSolve(id).progress().paths() > paths1; }));
    const Exposition second = server.Scrape();
    EXPECT_GT(second.Value("radiosity_solve_paths_total", of_solve), paths1);
    EXPECT_GT(second.Value("radiosity_solve_rays_total", of_solve), rays1);
    EXPECT_GT(second.Value("radiosity_paths_total"),
              first.Value("radiosity_paths_total"));

    client.CancelSolve(id);
    WatchToEnd(client, id, {}, /*patches=*/false);
    const pb::SolveStatus end = client.GetSolve(id);
    ASSERT_EQ(end.state(), pb::SOLVE_STATE_CANCELLED);
    const Exposition after = server.Scrape();
    const double paths = double(end.progress().paths());
    const double rays = double(end.progress().rays() + end.progress().shadow_rays());
    EXPECT_EQ(after.Value("radiosity_solve_paths_total", of_solve), paths);
    EXPECT_EQ(after.Value("radiosity_solve_rays_total", of_solve), rays);
    // The process's totals and the batch histogram saw this solve's batches, and only
    // those (no other solve ran in this process meanwhile).
    EXPECT_EQ(after.Value("radiosity_paths_total") - paths0, paths);
    EXPECT_EQ(after.Value("radiosity_rays_total") - rays0, rays);
    EXPECT_EQ(after.Value("radiosity_batch_duration_seconds_count") - batches0,
              double(end.progress().batch_index()));
    EXPECT_GT(after.Value("radiosity_batch_duration_seconds_sum"), 0);
    EXPECT_EQ(after.Value("radiosity_active_solves"), 0);
    EXPECT_EQ(after.Value("radiosity_kept_solves"), 1);
    // A solve the server no longer keeps has no series left.
    client.DeleteSolve(id);
    EXPECT_TRUE(server.Scrape().All("radiosity_solve_paths_total").empty());
}

TEST(Metrics, RefusedRequestsCountUnderTheirCode) {
    MetricsServer server;
    RemoteClient client = server.Client();
    const Exposition before = server.Scrape();
    EXPECT_EQ(CodeOf([&] { client.GetScene("scene-999"); }), grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(CodeOf([&] { client.GetSolve("solve-999"); }), grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(CodeOf([&] { client.LoadBuiltin("builtin:cornell", -1); }),
              grpc::StatusCode::INVALID_ARGUMENT);
    const Exposition after = server.Scrape();
    const auto was = before.All("radiosity_rejected_requests_total");
    const auto now = after.All("radiosity_rejected_requests_total");
    ASSERT_EQ(was.size(), 16u);  // every code's series, from zero
    ASSERT_EQ(now.size(), 16u);
    for (const auto& [labels, value] : now) {
        const std::string& code = labels.at("code");
        const double expected = code == "NOT_FOUND"          ? 2
                                : code == "INVALID_ARGUMENT" ? 1
                                                             : 0;
        EXPECT_EQ(value - was.at(labels), expected) << code;
    }
    // The metrics port answers nothing but /metrics.
    httplib::Client http("127.0.0.1", server.port());
    auto res = http.Get("/");
    ASSERT_TRUE(res);
    EXPECT_EQ(res->status, 404);
}

// A client whose retry policy (gRPC's service config) retries GetSolve on NOT_FOUND, so
// that every call of it is 3 attempts: the server counts the second and the third as
// retries, and nothing for a call of another method.
TEST(Metrics, RetriedCallsAreCounted) {
    MetricsServer server;
    grpc::ChannelArguments args;
    args.SetServiceConfigJSON(R"({"methodConfig": [{
        "name": [{"service": "radiosity.v1.RadiosityService", "method": "GetSolve"}],
        "retryPolicy": {"maxAttempts": 3, "initialBackoff": "0.01s", "maxBackoff": "0.01s",
                        "backoffMultiplier": 1, "retryableStatusCodes": ["NOT_FOUND"]}}]})");
    RemoteClient client(grpc::CreateCustomChannel(
        server.address(), grpc::InsecureChannelCredentials(), args));
    const double before = server.Scrape().Value("radiosity_retried_calls_total");
    EXPECT_EQ(CodeOf([&] { client.GetScene("scene-999"); }), grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(server.Scrape().Value("radiosity_retried_calls_total") - before, 0);
    EXPECT_EQ(CodeOf([&] { client.GetSolve("solve-999"); }), grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(CodeOf([&] { client.GetSolve("solve-998"); }), grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(server.Scrape().Value("radiosity_retried_calls_total") - before, 4);
}

TEST(Metrics, WatchersGaugeFollowsAWatchStream) {
    MetricsServer server;
    RemoteClient client = server.Client();
    const pb::SceneInfo scene = client.LoadBuiltin("builtin:cornell", 0.2);
    const std::string id = client.StartSolve(EndlessSolve(scene.scene_id())).solve_id();
    const Exposition before = server.Scrape();
    const double watchers0 = before.Value("radiosity_watchers");
    // RemoteClient::Watch watches over the credit stream, so its bytes count under it.
    const double bytes0 = before.Value("radiosity_streamed_bytes_total",
                                       {{"rpc", "WatchSolveWithCredit"}});

    std::promise<void> first_update, release;
    std::shared_future<void> released = release.get_future().share();
    std::thread watcher([&] {
        RemoteClient own = server.Client();
        pb::WatchSolveRequest request;
        request.set_solve_id(id);
        bool first = true;
        own.Watch(request, [&](const RemoteSnapshot&) {
            if (first) first_update.set_value();
            first = false;
            released.wait();
            return false;  // stop watching: the client ends the call
        });
    });
    first_update.get_future().wait();
    const Exposition during = server.Scrape();
    EXPECT_EQ(during.Value("radiosity_watchers"), watchers0 + 1);
    EXPECT_GT(during.Value("radiosity_streamed_bytes_total",
                           {{"rpc", "WatchSolveWithCredit"}}),
              bytes0);
    release.set_value();
    watcher.join();
    // The server hears of the stream's end asynchronously.
    EXPECT_TRUE(WaitFor(
        [&] { return server.Scrape().Value("radiosity_watchers") == watchers0; }));
    client.CancelSolve(id);
}

TEST(Metrics, SceneMemoryIsTheLoadedScenesOwn) {
    MetricsServer server;
    RemoteClient client = server.Client();
    const pb::SceneInfo a = client.LoadBuiltin("builtin:cornell", 0.2);
    const pb::SceneInfo b = client.LoadBuiltin("builtin:cornell", 0.1);
    Exposition e = server.Scrape();
    EXPECT_EQ(e.Value("radiosity_scenes"), 2);
    EXPECT_EQ(e.Value("radiosity_scene_memory_bytes"),
              double(a.memory_bytes() + b.memory_bytes()));
    client.DeleteScene(a.scene_id());
    e = server.Scrape();
    EXPECT_EQ(e.Value("radiosity_scenes"), 1);
    EXPECT_EQ(e.Value("radiosity_scene_memory_bytes"), double(b.memory_bytes()));
    EXPECT_GT(e.Value("radiosity_uptime_seconds"), 0);
    EXPECT_GT(e.Value("process_resident_memory_bytes"), 0);
}

TEST(Metrics, BadListenAddressesAreRefusedByName) {
    auto message = [](const std::string& listen) {
        try {
            MetricsHttpServer http(listen);
        } catch (const rad::Error& e) {
            EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
            return std::string(e.what());
        }
        return std::string("accepted");
    };
    EXPECT_NE(message("127.0.0.1").find("expected HOST:PORT"), std::string::npos);
    EXPECT_NE(message("127.0.0.1:").find("no port"), std::string::npos);
    EXPECT_NE(message("127.0.0.1:http").find("not a number in 0..65535"),
              std::string::npos);
    EXPECT_NE(message("127.0.0.1:70000").find("not a number in 0..65535"),
              std::string::npos);
    MetricsHttpServer taken("127.0.0.1:0");
    const std::string in_use = message("127.0.0.1:" + std::to_string(taken.port()));
    EXPECT_NE(in_use.find("cannot listen"), std::string::npos) << in_use;
    EXPECT_NE(in_use.find("--metrics-listen"), std::string::npos) << in_use;
}

}  // namespace
}  // namespace rad::service::testing
