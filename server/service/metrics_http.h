// File: metrics_http.h
// The HTTP side of the metrics (--metrics-listen): GET /metrics answers with the text a
// render function gives (metrics.h), on a thread of its own, with cpp-httplib kept out of
// this header so that only metrics_http.cc sees it. The port has no authentication and
// no TLS: it is meant for loopback or a network behind a proxy (README.md, "Metrics").
#pragma once

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>

namespace httplib {
class Server;
}

namespace rad::service {

class MetricsHttpServer {
  public:
    // Binds HOST:PORT (port 0 picks a free one) at once, so that a bad address fails
    // before the gRPC server starts; throws rad::Error (kInvalidArgument) naming
    // --metrics-listen and what is wrong: no port, a port that is not a number in
    // 0..65535, an address it cannot bind (in use, or not of this machine).
    explicit MetricsHttpServer(const std::string& listen);
    ~MetricsHttpServer();  // Stop()
    MetricsHttpServer(const MetricsHttpServer&) = delete;
    MetricsHttpServer& operator=(const MetricsHttpServer&) = delete;

    // Starts answering on its thread; each GET /metrics calls `render` (on that thread).
    void Start(std::function<std::string()> render);
    // Stops answering and joins the thread. Idempotent.
    void Stop();

    int port() const { return port_; }
    // HOST:PORT with the port filled in, e.g. "127.0.0.1:9464".
    const std::string& address() const { return address_; }

  private:
    std::unique_ptr<httplib::Server> http_;
    std::function<std::string()> render_;
    std::thread thread_;
    std::atomic<bool> listening_done_{false};
    int port_ = 0;
    std::string address_;
};

}  // namespace rad::service
