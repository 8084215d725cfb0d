#include "service/server.h"

#include <grpc/grpc.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <condition_variable>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <string_view>
#include <thread>
#include <vector>

#include "engine/error.h"
#include "service/metrics.h"

namespace rad::service {

namespace {

// The health service answers for the whole server ("") and for the API's service name,
// as grpc.health.v1 asks of a server that names its services.
constexpr const char* kServiceName = "radiosity.v1.RadiosityService";

std::shared_ptr<grpc::ServerCredentials> Credentials(const ServerOptions& o) {
    if (o.tls_cert_file.empty() != o.tls_key_file.empty()) {
        ThrowInvalid("--tls-cert and --tls-key go together: give both or neither");
    }
    if (o.tls_cert_file.empty()) return grpc::InsecureServerCredentials();
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back(
        {ReadSecretFile(o.tls_key_file, "--tls-key", false),
         ReadSecretFile(o.tls_cert_file, "--tls-cert", false)});
    return grpc::SslServerCredentials(ssl);
}

}  // namespace

// The calls that have not ended, seen through a server interceptor (one per call, created
// with it), so that the stop can cancel the API's calls that do not end by themselves and
// knows when only idle connections are left. A call leaves the set at POST_RECV_CLOSE,
// which gRPC runs once the call is over and before the reactor's OnDone, so a context in
// the set is always alive. The same interceptor, seeing each call's metadata, counts the
// calls that are a client's retry (Metrics::CountRetried).
class RadiosityServer::OpenCalls
    : public grpc::experimental::ServerInterceptorFactoryInterface {
  public:
    grpc::experimental::Interceptor* CreateServerInterceptor(
        grpc::experimental::ServerRpcInfo* info) override {
        // The API's own calls; health and reflection calls are gRPC's, under --grace.
        const bool ours = std::string_view(info->method()).rfind(kMethodPrefix, 0) == 0;
        grpc::ServerContextBase* context = info->server_context();
        {
            std::lock_guard lock(mu_);
            open_.emplace(context, ours);
            ours_ += ours;
        }
        return new Tracker(this, context);
    }

    // Waits until no call (with `ours_only`, no API call) is open, or `deadline` passes,
    // or StopWaiting; returns how many such calls are open.
    size_t WaitUntilNone(bool ours_only, std::chrono::steady_clock::time_point deadline) {
        std::unique_lock lock(mu_);
        auto count = [&] { return ours_only ? ours_ : open_.size(); };
        ended_.wait_until(lock, deadline, [&] { return count() == 0 || stop_waiting_; });
        return count();
    }
    void StopWaiting() {
        {
            std::lock_guard lock(mu_);
            stop_waiting_ = true;
        }
        ended_.notify_all();
    }
    bool stopped_waiting() {
        std::lock_guard lock(mu_);
        return stop_waiting_;
    }
    // Cancels every open API call (its client sees CANCELLED).
    void CancelOurs() {
        std::lock_guard lock(mu_);
        // A copy: were a call to end on this thread inside TryCancel, it would leave
        // `open_` while we go through it (the mutex is recursive for that case).
        const std::map<grpc::ServerContextBase*, bool> open = open_;
        for (const auto& [c, ours] : open) {
            if (ours && open_.count(c)) c->TryCancel();
        }
    }

  private:
    static constexpr const char* kMethodPrefix = "/radiosity.v1.RadiosityService/";

    class Tracker : public grpc::experimental::Interceptor {
      public:
        Tracker(OpenCalls* calls, grpc::ServerContextBase* context)
            : calls_(calls), context_(context) {}
        void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
            if (methods->QueryInterceptionHookPoint(
                    grpc::experimental::InterceptionHookPoints::
                        POST_RECV_INITIAL_METADATA)) {
                // gRPC's retry policy marks every attempt after the first.
                if (methods->GetRecvInitialMetadata()->count(
                        "grpc-previous-rpc-attempts") > 0) {
                    Metrics::Global().CountRetried();
                }
            }
            if (methods->QueryInterceptionHookPoint(
                    grpc::experimental::InterceptionHookPoints::POST_RECV_CLOSE)) {
                calls_->Ended(context_);
            }
            methods->Proceed();
        }
        ~Tracker() override { calls_->Ended(context_); }  // if POST_RECV_CLOSE never ran

      private:
        OpenCalls* const calls_;
        grpc::ServerContextBase* const context_;
    };

    void Ended(grpc::ServerContextBase* context) {
        {
            std::lock_guard lock(mu_);
            auto it = open_.find(context);
            if (it == open_.end()) return;
            ours_ -= it->second;
            open_.erase(it);
        }
        ended_.notify_all();
    }

    std::recursive_mutex mu_;
    std::condition_variable_any ended_;
    std::map<grpc::ServerContextBase*, bool> open_;  // whether each is an API call
    size_t ours_ = 0;                                // API calls in open_
    bool stop_waiting_ = false;
};

std::string ReadSecretFile(const std::string& path, const char* flag, bool trim) {
    std::ifstream in(path, std::ios::binary);
    if (!in) ThrowInvalid(std::string(flag) + " '" + path + "': cannot read the file");
    std::ostringstream s;
    s << in.rdbuf();
    std::string text = std::move(s).str();
    if (trim) {
        while (!text.empty() && std::isspace(static_cast<unsigned char>(text.back())))
            text.pop_back();
    }
    if (text.empty())
        ThrowInvalid(std::string(flag) + " '" + path + "': the file is empty");
    return text;
}

RadiosityServer::RadiosityServer(const ServerOptions& options)
    : options_(options),
      service_(std::make_unique<RadiosityServiceImpl>(options.limits, options.auth_token,
                                                      options.cluster)) {
    const size_t colon = options.listen.rfind(':');
    if (colon == std::string::npos || colon == 0 || colon + 1 == options.listen.size()) {
        ThrowInvalid("--listen '" + options.listen + "': expected HOST:PORT");
    }
    if (!options.state_dir.empty()) {
        service_->UseStateDir(std::make_shared<StateDir>(options.state_dir));
    }
    grpc::EnableDefaultHealthCheckService(true);
    grpc::reflection::InitProtoReflectionServerBuilderPlugin();
    grpc::ServerBuilder builder;
    builder.AddListeningPort(options.listen, Credentials(options), &port_);
    builder.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
    // The connection policy (ServerOptions documents each).
    builder.AddChannelArgument(GRPC_ARG_MAX_CONCURRENT_STREAMS,
                               options.max_streams_per_connection);
    if (options.max_connection_idle_ms > 0) {
        builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_IDLE_MS,
                                   options.max_connection_idle_ms);
    }
    builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, options.keepalive_time_ms);
    builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS,
                               options.keepalive_timeout_ms);
    builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
    builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS,
                               options.min_client_ping_interval_ms);
    builder.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PING_STRIKES, 2);
    // The server's own keepalive pings go out on a quiet watch stream too.
    builder.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
    builder.AddChannelArgument(GRPC_ARG_HTTP2_BDP_PROBE, 0);
    builder.AddChannelArgument(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES,
                               options.receive_window_bytes);
    builder.RegisterService(service_.get());
    calls_ = std::make_shared<OpenCalls>();
    {
        // The factory is owned by the builder, then the server; it forwards to calls_.
        struct Factory : grpc::experimental::ServerInterceptorFactoryInterface {
            explicit Factory(std::shared_ptr<OpenCalls> c) : calls(std::move(c)) {}
            grpc::experimental::Interceptor* CreateServerInterceptor(
                grpc::experimental::ServerRpcInfo* info) override {
                return calls->CreateServerInterceptor(info);
            }
            std::shared_ptr<OpenCalls> calls;
        };
        std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>>
            factories;
        factories.push_back(std::make_unique<Factory>(calls_));
        builder.experimental().SetInterceptorCreators(std::move(factories));
    }
    server_ = builder.BuildAndStart();
    if (!server_ || port_ == 0) {
        ThrowInvalid("cannot listen on " + options.listen +
                     " (address in use, or not an address of this machine)");
    }
    address_ = options.listen.substr(0, colon) + ":" + std::to_string(port_);
    server_->GetHealthCheckService()->SetServingStatus(true);
    server_->GetHealthCheckService()->SetServingStatus(kServiceName, true);
}

RadiosityServer::~RadiosityServer() { Shutdown(); }

std::shared_ptr<grpc::Channel> RadiosityServer::InProcessChannel() {
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(64 << 20);
    return server_->InProcessChannel(args);
}

void RadiosityServer::Shutdown(double grace_seconds) {
    if (shut_down_) return;
    shut_down_ = true;
    spdlog::info("server shutting down address={}", address_);
    server_->GetHealthCheckService()->SetServingStatus(false);
    server_->GetHealthCheckService()->SetServingStatus(kServiceName, false);
    const auto t0 = std::chrono::steady_clock::now();
    auto after = [t0](double seconds) {
        return t0 + std::chrono::microseconds(int64_t(seconds * 1e6));
    };
    // gRPC's Shutdown refuses new calls, sends every connection GOAWAY and returns once
    // all calls are over and all connections closed, or at its deadline, when it cancels
    // what is left and drops the connections. Two things made every stop wait for that
    // deadline: calls of the service that never end by themselves (an upload whose client
    // sends nothing; a watcher that stopped reading, its final update stuck in flow
    // control), and connections with no call, which a GOAWAY alone does not close until
    // a ping on them is answered, and gRPC can hold that ping back for seconds (in
    // tests/service/drain_test the stop took 8.4 s with only idle connections left,
    // about 10 s after they had opened, under --grace 10).
    // So: watch streams end with the final state as their solves are cancelled, uploads
    // in progress end UNAVAILABLE (BeginShutdown); the service's calls still open after
    // kDrainSeconds are cancelled; and once no call at all is left, the connections are
    // dropped at once. Other calls (health watches, reflection) keep up to `grace`.
    service_->BeginShutdown();
    const double drain = std::min(grace_seconds, kDrainSeconds);
    std::thread canceller([this, after, drain, grace_seconds] {
        const size_t left = calls_->WaitUntilNone(/*ours_only=*/true, after(drain));
        if (left > 0) {
            spdlog::info("cancelling {} calls that did not end within {} s", left, drain);
            calls_->CancelOurs();
        }
        if (calls_->WaitUntilNone(/*ours_only=*/false, after(grace_seconds)) == 0 &&
            !calls_->stopped_waiting()) {
            // No call is left: only connections, which this closes (it is what the
            // Shutdown deadline does).
            grpc_server_cancel_all_calls(server_->c_server());
        }
    });
    server_->Shutdown(std::chrono::system_clock::now() +
                      std::chrono::microseconds(int64_t(grace_seconds * 1e6)));
    calls_->StopWaiting();
    canceller.join();
    service_->Join();
    server_->Wait();
    spdlog::info("server stopped seconds={:.3f}",
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
                     .count());
}

void RadiosityServer::Wait() { server_->Wait(); }

}  // namespace rad::service
