#include "service/server.h"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <spdlog/spdlog.h>

#include <chrono>

#include "engine/error.h"

namespace rad::service {

RadiosityServer::RadiosityServer(const ServerOptions& options)
    : options_(options),
      service_(std::make_unique<RadiosityServiceImpl>(options.limits)) {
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
    builder.AddListeningPort(options.listen, grpc::InsecureServerCredentials(), &port_);
    builder.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
    builder.RegisterService(service_.get());
    server_ = builder.BuildAndStart();
    if (!server_ || port_ == 0) {
        ThrowInvalid("cannot listen on " + options.listen +
                     " (address in use, or not an address of this machine)");
    }
    address_ = options.listen.substr(0, colon) + ":" + std::to_string(port_);
    server_->GetHealthCheckService()->SetServingStatus(true);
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
    service_->BeginShutdown();
    server_->Shutdown(std::chrono::system_clock::now() +
                      std::chrono::milliseconds(int64_t(grace_seconds * 1000)));
    service_->Join();
    server_->Wait();
    spdlog::info("server stopped");
}

void RadiosityServer::Wait() { server_->Wait(); }

}  // namespace rad::service
