// radiosity-server: keeps scenes loaded and runs progressive radiosity solves for remote
// clients (the radiosity.v1 gRPC API in proto/radiosity/v1/radiosity.proto).
//
//   radiosity-server --listen HOST:PORT [--threads T] [limits] [--state-dir DIR]
//                    [--log-level L] [--auth-token-file FILE] [--tls-cert PEM --tls-key PEM]
//                    [--metrics-listen HOST:PORT]
//
// It listens on loopback (127.0.0.1) unless --listen names another address.
// With port 0 the system picks a free port. Once the server accepts calls it prints one
// line on stdout, "listening on HOST:PORT", and flushes it, so that scripts can read the
// port. Logs go to stderr. SIGINT or SIGTERM stop it gracefully: running solves are
// cancelled, watch streams end with the final state, calls get --grace seconds to finish.
// With --metrics-listen a second line follows, "metrics on HOST:PORT": GET /metrics there
// answers in the Prometheus text format (no authentication: keep it on loopback or behind
// a proxy).
// Exit status: 0 after a graceful stop, 2 for bad flags or an address it cannot use.
#include <signal.h>
#if defined(__GLIBC__)
#include <malloc.h>
#endif
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <tbb/global_control.h>
#include <tbb/info.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>
#include <memory>

#include "engine/error.h"
#ifdef RADIOSITY_WITH_MPI
#include "cluster/service_cluster.h"
#endif
#include "service/metrics.h"
#include "service/metrics_http.h"
#include "service/server.h"

int main(int argc, char** argv) {
#if defined(__GLIBC__)
    // Buffers of 256 KiB and more (upload chunks and files, gRPC's message buffers, a
    // large scene's arrays) get pages of their own, given back when freed. glibc's
    // default raises this threshold to the size of each mmapped buffer freed (up to
    // 32 MiB), after which such buffers come from the arenas and their memory stays
    // resident: 12 rounds of a 15 MiB upload and delete grew RSS by 51 MiB with that,
    // by 0.1 MiB with this (tests/service/upload_memory_test), and one 60 MiB upload
    // peaked at 1.68 x its size against 1.40 x.
    mallopt(M_MMAP_THRESHOLD, 256 << 10);
#endif
    rad::service::ServerOptions options;
    rad::service::Limits& limits = options.limits;
    std::string log_level = "info";
    std::string token_file;
    double grace = 5;
    std::string metrics_listen;

    CLI::App app{"radiosity-server: progressive radiosity solves over gRPC"};
    app.add_option("--listen", options.listen,
                   "HOST:PORT to listen on; port 0 picks a free one")
        ->capture_default_str();
    app.add_option("--threads", limits.threads,
                   "worker threads shared by all solves (default: all cores)")
        ->check(CLI::Range(1, 1024));
    app.add_option("--max-scene-bytes", limits.max_scene_bytes,
                   "largest upload, OBJ and MTL files together, in bytes")
        ->capture_default_str()
        ->check(CLI::Range(uint64_t(1), uint64_t(1) << 40));
    app.add_option("--max-upload-bytes", limits.max_upload_bytes_in_flight,
                   "bytes all uploads in progress may hold together")
        ->capture_default_str()
        ->check(CLI::Range(uint64_t(1), uint64_t(1) << 42));
    app.add_option("--upload-idle-timeout", limits.upload_idle_seconds,
                   "seconds an upload may send nothing before it is dropped "
                   "(DEADLINE_EXCEEDED)")
        ->capture_default_str()
        ->check(CLI::Range(0.01, 86400.0));
    app.add_option("--max-uploads-per-connection", limits.max_uploads_per_connection,
                   "uploads one connection may have open at once")
        ->capture_default_str()
        ->check(CLI::Range(size_t(1), size_t(1) << 20));
    app.add_option("--max-patches", limits.max_patches,
                   "most patches of one scene, after subdivision")
        ->capture_default_str()
        ->check(CLI::Range(size_t(1), size_t(1) << 32));
    app.add_option("--max-scenes", limits.max_scenes, "most scenes loaded at once")
        ->capture_default_str()
        ->check(CLI::Range(size_t(1), size_t(1) << 20));
    app.add_option("--max-solves", limits.max_active_solves,
                   "most solves running or paused at once")
        ->capture_default_str()
        ->check(CLI::Range(size_t(1), size_t(1) << 20));
    app.add_option("--max-finished-solves", limits.max_finished_solves,
                   "finished solves kept for their results (the oldest are forgotten)")
        ->capture_default_str()
        ->check(CLI::Range(size_t(0), size_t(1) << 20));
    app.add_option("--max-form-factor-bytes", limits.max_form_factor_bytes,
                   "memory one scene's sparse form factors may take (importance-driven "
                   "policies, predictions)")
        ->capture_default_str()
        ->check(CLI::Range(size_t(1) << 20, size_t(1) << 40));
    app.add_option("--max-predict-patches", limits.max_predict_patches,
                   "most patches of a scene whose solves may ask for predicted variances")
        ->capture_default_str()
        ->check(CLI::Range(size_t(0), size_t(1) << 32));
    app.add_option(
        "--state-dir", options.state_dir,
        "keep scenes and solves in this directory, written atomically at batch "
        "boundaries; on start, make again what it holds (running solves go on "
        "from their last checkpoint)");
    app.add_option("--auth-token-file", token_file,
                   "require every call but health checks to carry 'authorization: Bearer "
                   "TOKEN', TOKEN being this file's text (trailing whitespace dropped)");
    app.add_option("--tls-cert", options.tls_cert_file,
                   "serve TLS with this PEM certificate (chain); needs --tls-key");
    app.add_option("--tls-key", options.tls_key_file,
                   "the PEM private key of --tls-cert");
    app.add_option("--max-streams-per-connection", options.max_streams_per_connection,
                   "calls one connection may have open at once (more wait in the client)")
        ->capture_default_str()
        ->check(CLI::Range(1, 1 << 20));
    app.add_option("--log-level", log_level, "trace, debug, info, warn, error or off")
        ->capture_default_str()
        ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "off"}));
    app.add_option("--grace", grace, "seconds calls get to finish when stopping")
        ->capture_default_str()
        ->check(CLI::Range(0.0, 3600.0));
    app.add_option("--metrics-listen", metrics_listen,
                   "serve Prometheus metrics on http://HOST:PORT/metrics (off unless "
                   "given; no authentication, so keep it on loopback, e.g. "
                   "127.0.0.1:9464)");
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        if (e.get_exit_code() == 0) return app.exit(e);
        std::cerr << "radiosity-server: error: " << e.what() << " (see --help)\n";
        return 2;
    }

    auto logger = spdlog::stderr_color_mt("radiosity-server");
    logger->set_pattern("%Y-%m-%dT%H:%M:%S.%e %^%l%$ %v");
    spdlog::set_default_logger(logger);
    spdlog::set_level(spdlog::level::from_str(log_level));

    const int threads =
        limits.threads > 0 ? limits.threads : tbb::info::default_concurrency();
    limits.threads = threads;
    tbb::global_control parallelism(tbb::global_control::max_allowed_parallelism,
                                    size_t(threads));

    // Signals are taken by sigwait below, so every thread the server starts inherits a
    // mask that blocks them.
    sigset_t stop_signals;
    sigemptyset(&stop_signals);
    sigaddset(&stop_signals, SIGINT);
    sigaddset(&stop_signals, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

#ifdef RADIOSITY_WITH_MPI
    // Under mpirun (README.md, "The service under mpirun"): rank 0 serves and the other
    // ranks play its solves with it; they keep SIGINT and SIGTERM blocked and end when
    // rank 0 does. Declared before the server, so that the link outlives it.
    std::unique_ptr<rad::cluster::Cluster> cluster;
    std::unique_ptr<rad::service::ClusterLink> link;
    if (rad::cluster::LaunchedByMpiLauncher()) {
        cluster = std::make_unique<rad::cluster::Cluster>();
        try {
            // What decides a scene's patches and a solve's policies must be alike.
            cluster->CheckSameLaunch(
                {{"--max-patches", std::to_string(limits.max_patches)},
                 {"--max-form-factor-bytes",
                  std::to_string(limits.max_form_factor_bytes)}});
        } catch (const rad::cluster::LaunchRefused& e) {
            if (cluster->rank() == 0)
                std::cerr << "radiosity-server: error: " << e.what() << "\n";
            return 2;
        }
        if (cluster->rank() != 0) return rad::cluster::ServeAsReplica(*cluster, limits);
        link = rad::cluster::MakeServiceLink(*cluster);
        options.cluster = link.get();
        spdlog::info("serving on rank 0 of {} MPI ranks ({})", cluster->size(),
                     cluster->host());
    }
#endif

    try {
        if (!token_file.empty()) {
            options.auth_token =
                rad::service::ReadSecretFile(token_file, "--auth-token-file", true);
        }
        // Bound before the gRPC server starts, so that a bad address fails first.
        std::unique_ptr<rad::service::MetricsHttpServer> metrics;
        if (!metrics_listen.empty()) {
            metrics = std::make_unique<rad::service::MetricsHttpServer>(metrics_listen);
        }
        rad::service::RadiosityServer server(options);
        spdlog::info(
            "server started address={} threads={} max_scene_bytes={} max_patches={} "
            "max_scenes={} max_solves={} tls={} auth_token={}",
            server.address(), threads, limits.max_scene_bytes, limits.max_patches,
            limits.max_scenes, limits.max_active_solves, !options.tls_cert_file.empty(),
            !options.auth_token.empty());
        std::printf("listening on %s\n", server.address().c_str());
        if (metrics) {
            metrics->Start([&server] {
                rad::service::ServiceSample sample;
                server.service().SampleMetrics(&sample);
                return rad::service::RenderMetrics(rad::service::Metrics::Global(),
                                                   sample);
            });
            std::printf("metrics on %s\n", metrics->address().c_str());
        }
        std::fflush(stdout);
        int signal = 0;
        sigwait(&stop_signals, &signal);
        spdlog::info("signal={} stopping", signal == SIGINT ? "SIGINT" : "SIGTERM");
        server.Shutdown(grace);
        if (metrics) metrics->Stop();  // before the service it reads goes
    } catch (const rad::Error& e) {
        std::cerr << "radiosity-server: error: " << e.what() << "\n";
        return 2;
    } catch (const std::exception& e) {
        std::cerr << "radiosity-server: error: " << e.what() << "\n";
        return 1;
    }
    return 0;
}
