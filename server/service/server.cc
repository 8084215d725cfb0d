#include "service/server.h"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <spdlog/spdlog.h>

#include <cctype>
#include <chrono>
#include <fstream>
#include <sstream>

#include "engine/error.h"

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
      service_(
          std::make_unique<RadiosityServiceImpl>(options.limits, options.auth_token)) {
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
    service_->BeginShutdown();
    server_->Shutdown(std::chrono::system_clock::now() +
                      std::chrono::milliseconds(int64_t(grace_seconds * 1000)));
    service_->Join();
    server_->Wait();
    spdlog::info("server stopped");
}

void RadiosityServer::Wait() { server_->Wait(); }

}  // namespace rad::service
