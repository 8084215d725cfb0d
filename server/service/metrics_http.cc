#include "service/metrics_http.h"

#include <httplib.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>

#include <chrono>

#include "engine/error.h"

namespace rad::service {
namespace {

// Threads answering scrapes: one scraper at a time is the normal case, a second (a person
// with curl) should not wait for the first one's keep-alive.
constexpr size_t kHttpThreads = 2;

void ThrowListen(const std::string& listen, const std::string& what) {
    ThrowInvalid("--metrics-listen '" + listen + "': " + what);
}

}  // namespace

MetricsHttpServer::MetricsHttpServer(const std::string& listen)
    : http_(std::make_unique<httplib::Server>()) {
    const size_t colon = listen.rfind(':');
    if (colon == std::string::npos || colon == 0) {
        ThrowListen(listen, "expected HOST:PORT, e.g. 127.0.0.1:9464");
    }
    std::string host = listen.substr(0, colon);
    const std::string port_text = listen.substr(colon + 1);
    if (port_text.empty()) ThrowListen(listen, "no port after the ':'");
    if (port_text.size() > 5 ||
        port_text.find_first_not_of("0123456789") != std::string::npos ||
        std::stoi(port_text) > 65535) {
        ThrowListen(listen, "the port '" + port_text + "' is not a number in 0..65535");
    }
    // An IPv6 address is written in brackets, [::1]:9464; getaddrinfo wants it bare.
    if (host.size() > 2 && host.front() == '[' && host.back() == ']') {
        host = host.substr(1, host.size() - 2);
    }
    // SO_REUSEADDR only: httplib's default adds SO_REUSEPORT, which would let a second
    // server share the port (and split the scrapes) instead of being refused.
    http_->set_socket_options([](socket_t sock) {
        int yes = 1;
        setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    });
    http_->new_task_queue = [] { return new httplib::ThreadPool(kHttpThreads); };
    // Short keep-alive and timeouts, so that Stop never waits long for an idle scraper.
    http_->set_keep_alive_timeout(1);
    http_->set_read_timeout(2);
    http_->set_write_timeout(5);
    const int port = std::stoi(port_text);
    if (port == 0) {
        port_ = http_->bind_to_any_port(host);
    } else if (http_->bind_to_port(host, port)) {
        port_ = port;
    } else {
        port_ = -1;
    }
    if (port_ <= 0) {
        ThrowListen(listen,
                    "cannot listen there (address in use, or not an address of this "
                    "machine)");
    }
    address_ = listen.substr(0, colon) + ":" + std::to_string(port_);
}

MetricsHttpServer::~MetricsHttpServer() { Stop(); }

void MetricsHttpServer::Start(std::function<std::string()> render) {
    render_ = std::move(render);
    http_->Get("/metrics", [this](const httplib::Request&, httplib::Response& res) {
        res.set_content(render_(), "text/plain; version=0.0.4; charset=utf-8");
    });
    http_->set_exception_handler(
        [](const httplib::Request& req, httplib::Response& res, std::exception_ptr ep) {
            std::string what = "unknown error";
            try {
                std::rethrow_exception(ep);
            } catch (const std::exception& e) {
                what = e.what();
            } catch (...) {
            }
            spdlog::error("metrics path={} error=\"{}\"", req.path, what);
            res.status = 500;
            res.set_content("metrics failed: " + what + "\n", "text/plain");
        });
    thread_ = std::thread([this] {
        if (!http_->listen_after_bind()) {
            spdlog::error("metrics address={} stopped listening", address_);
        }
        listening_done_ = true;
    });
    // httplib's stop() does nothing before its loop has begun, so Stop could not end a
    // thread that had not reached it yet: wait for the loop (a few microseconds).
    while (!http_->is_running() && !listening_done_) {
        std::this_thread::sleep_for(std::chrono::microseconds(100));
    }
    spdlog::info("metrics listening address={} path=/metrics", address_);
}

void MetricsHttpServer::Stop() {
    if (!thread_.joinable()) return;
    http_->stop();
    thread_.join();
}

}  // namespace rad::service
