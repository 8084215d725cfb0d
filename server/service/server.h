// File: server.h
// A running radiosity server: the gRPC server with the RadiosityService, gRPC's standard
// health service and server reflection, listening on one TCP address. radiosity-server's
// main and the service tests both use it.
#pragma once

#include <grpcpp/grpcpp.h>

#include <memory>
#include <string>

#include "service/limits.h"
#include "service/radiosity_service.h"

namespace rad::service {

struct ServerOptions {
    std::string listen = "127.0.0.1:50051";  // HOST:PORT; port 0 picks a free one
    Limits limits;
    // Largest request the server accepts, bytes. Raised from gRPC's 4 MiB on purpose: a
    // per-patch alpha array for a million patches is 4 MB (uploads and results are
    // chunked and need no more than the default).
    int max_receive_message_bytes = 64 << 20;
    // --state-dir: keep scenes and solves here across restarts (state_dir.h); empty =
    // none.
    std::string state_dir;
};

class RadiosityServer {
  public:
    // Starts serving; throws rad::Error (kInvalidArgument) if it cannot listen.
    explicit RadiosityServer(const ServerOptions& options);
    ~RadiosityServer();  // Shutdown()

    // The TCP port it listens on (the chosen one when the address asked for port 0).
    int port() const { return port_; }
    // The address with the port filled in, e.g. "127.0.0.1:43567".
    const std::string& address() const { return address_; }
    // A channel to this server that bypasses TCP (for tests).
    std::shared_ptr<grpc::Channel> InProcessChannel();

    // Graceful stop: reports NOT_SERVING, cancels running solves so that their watch
    // streams end with the final state, gives calls `grace_seconds` to finish, then
    // cancels the rest and waits for the solves' workers. Idempotent.
    void Shutdown(double grace_seconds = 5);
    // Blocks until Shutdown has run (from another thread).
    void Wait();

  private:
    ServerOptions options_;
    std::unique_ptr<RadiosityServiceImpl> service_;
    std::unique_ptr<grpc::Server> server_;
    int port_ = 0;
    std::string address_;
    bool shut_down_ = false;
};

}  // namespace rad::service
