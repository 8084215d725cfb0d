// The `radiosity` command: offline solves and benchmarks on the engine library, and the
// client of radiosity-server.
//
//   radiosity solve SCENE [options]   solve and write per-patch CSV and/or a PNG picture;
//                                     with --server HOST:PORT the same solve runs
//                                     remotely
//   radiosity bench SCENE [options]   raw Embree vs walk throughput, 1 and 2 threads
//   radiosity reference|predict|chart|charts ...
//                                     speed against accuracy (analysis_commands.h)
//   radiosity health|upload|scenes|scene|delete-scene|start|solves|status|watch|refine|
//             cancel|result|delete-solve ... --server HOST:PORT
//                                     manage scenes and solves on a server
//   radiosity view SOLVE --server HOST:PORT [--listen HOST:PORT]
//                                     a live view of a solve in the browser
//
// Exit status: 0 on success, 2 for bad arguments or scenes or a refused request (one line
// on stderr), 1 for failures of the machine or the connection (out of memory, a library
// error, an unreachable server), 130 when a remote solve was cancelled with Ctrl-C.
#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/task_arena.h>

#include <CLI/CLI.hpp>
#include <iostream>
#include <string>

#include "client/app.h"
#include "client/local_commands.h"
#include "client/remote_client.h"
#include "client/remote_commands.h"
#include "client/remote_solve.h"
#include "client/view_command.h"
#include "engine/error.h"

int main(int argc, char** argv) {
    using namespace rad::cli;
    // Every subcommand and its flags (app.h; the CLI fuzz harness parses the same app).
    RadiosityApp cli;
    CLI::App& app = cli.app;
    const SolveArgs& s = cli.solve_args;
    const RemoteSolveArgs& remote = cli.remote;

    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        if (e.get_exit_code() == 0) return app.exit(e);
        std::cerr << "radiosity: error: " << e.what() << " (see radiosity --help)\n";
        return 2;
    }

    try {
        int rc = 0;
        if (RunAnalysisCommand(*cli.analysis, &rc)) return rc;
        if (RunRemoteCommand(*cli.remote_commands, &rc)) return rc;
        if (cli.view->parsed()) return RunView(cli.view_args);
        if (cli.compare->parsed()) return Compare(cli.compare_args);
        if (cli.solve->parsed() && !remote.server.empty()) return RemoteSolve(s, remote);
        if (cli.solve->parsed()) {
            CheckLocalSolve(cli.solve);
            // Solve-wide thread limit: the walks, the picture and Embree's own builder.
            int threads = s.threads > 0 ? s.threads : tbb::info::default_concurrency();
            tbb::global_control limit(tbb::global_control::max_allowed_parallelism,
                                      size_t(threads));
            tbb::task_arena arena(threads);
            arena.execute([&] { rc = Solve(s, remote); });
            return rc;
        }
        return Bench(cli.bench_args);
    } catch (const RemoteError& e) {
        if (e.code() == grpc::StatusCode::UNAVAILABLE) {
            std::cerr << "radiosity: error: cannot reach the server: " << e.what()
                      << "\n";
        } else {
            std::cerr << "radiosity: error: " << e.what() << "\n";
        }
        return ExitStatusFor(e);
    } catch (const rad::Error& e) {
        std::cerr << "radiosity: error: " << e.what() << "\n";
        return ExitStatusFor(e);
    } catch (const std::bad_alloc&) {
        std::cerr << "radiosity: error: out of memory\n";
        return 1;
    } catch (const std::exception& e) {
        std::cerr << "radiosity: error: " << e.what() << "\n";
        return 1;
    }
}
