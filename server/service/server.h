// File: server.h
// A running radiosity server: the gRPC server with the RadiosityService, gRPC's standard
// health service and server reflection, listening on one TCP address. radiosity-server's
// main and the service tests both use it. Access control lives here too: TLS on the
// listening port, the bearer token the service checks, and the transport's policy for
// connections (streams per connection, keepalive pings, idle connections).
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
    // Under mpirun: the other ranks, which play every solve (cluster_link.h); it
    // outlives the server. Null: this process alone.
    ClusterLink* cluster = nullptr;
    // Calls must carry "authorization: Bearer TOKEN" when set (health checks need not).
    std::string auth_token;
    // PEM files; both set: the port speaks TLS only.
    std::string tls_cert_file, tls_key_file;
    // Concurrent calls one connection may have open (HTTP/2 SETTINGS_MAX_CONCURRENT_
    // STREAMS); more wait in the client until one ends.
    int max_streams_per_connection = 100;
    // A connection with no call open for this long is closed (GOAWAY); 0 = never.
    int max_connection_idle_ms = 30 * 60 * 1000;
    // Keepalive: the server pings a connection after this long without traffic and drops
    // it if no answer comes within keepalive_timeout_ms (a dead peer's watch streams
    // end).
    int keepalive_time_ms = 60 * 1000;
    int keepalive_timeout_ms = 20 * 1000;
    // Client pings are accepted, with or without calls open and with or without data,
    // down to this interval; a client pinging faster is told too_many_pings after 2
    // strikes. 500 ms lets a client that pings every second keep a quiet watch open.
    int min_client_ping_interval_ms = 500;
    // HTTP/2 window of each call the server receives on (and of its connection), fixed:
    // gRPC's bandwidth-delay probing grew it to tens of MiB, which an upload's client
    // filled with chunks the server then held beside the upload's own bytes (an
    // endless upload on a 64 MiB limit peaked at 1.6-1.9 x the limit; 1.1 x with this;
    // tests/service/upload_memory_test). 4 MiB per round trip is 80 MB/s at 50 ms.
    int receive_window_bytes = 4 << 20;
};

// Reads a whole file (token, PEM); throws rad::Error (kInvalidArgument) naming the flag
// and the file when it cannot. A token file's trailing whitespace is dropped.
std::string ReadSecretFile(const std::string& path, const char* flag, bool trim);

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
    // streams end with the final state, ends uploads in progress (UNAVAILABLE), gives
    // the service's calls up to kDrainSeconds to end by themselves and cancels those
    // that have not (a watcher that stopped reading cannot take its final update), gives
    // every other call `grace_seconds` to finish, then cancels the rest and waits for
    // the solves' workers. Returns as soon as all that is done. Idempotent.
    void Shutdown(double grace_seconds = 5);
    // How long the service's own calls get, at most, once told to end.
    static constexpr double kDrainSeconds = 1.0;
    // Blocks until Shutdown has run (from another thread).
    void Wait();

    RadiosityServiceImpl& service() { return *service_; }

  private:
    class OpenCalls;
    ServerOptions options_;
    std::shared_ptr<OpenCalls> calls_;  // the RadiosityService's calls not yet ended
    std::unique_ptr<RadiosityServiceImpl> service_;
    std::unique_ptr<grpc::Server> server_;
    int port_ = 0;
    std::string address_;
    bool shut_down_ = false;
};

}  // namespace rad::service
