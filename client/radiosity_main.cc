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

#include "client/analysis_commands.h"
#include "client/local_commands.h"
#include "client/remote_client.h"
#include "client/remote_commands.h"
#include "client/remote_solve.h"
#include "client/solve_flags.h"
#include "client/view_command.h"
#include "engine/error.h"

int main(int argc, char** argv) {
    using namespace rad::cli;
    CLI::App app{
        "Progressive radiosity by random walks with generalized survival probabilities"};
    app.require_subcommand(1);

    SolveArgs s;
    RemoteSolveArgs remote;
    CLI::App* solve =
        app.add_subcommand("solve", "Solve a scene and write its radiosity");
    solve
        ->add_option("SCENE", s.scene,
                     "an .obj file, or builtin:cornell|furnace|box[:...]")
        ->required();
    AddSolveFlags(solve, &s, /*with_outputs=*/true);
    AddRemoteSolveOptions(solve, &remote);

    BenchArgs b;
    CLI::App* bench = app.add_subcommand("bench", "Raw Embree vs walk throughput");
    bench->add_option("SCENE", b.scene, "an .obj file or builtin:NAME")->required();
    bench->add_option("--max-edge", b.max_edge, "subdivide faces to this edge length")
        ->check(CLI::PositiveNumber);
    AddCountOption(bench, "--rays", &b.rays, "rays per measurement", 10'000,
                   1'000'000'000);
    bench->add_option("--repetitions", b.repetitions, "best of this many runs")
        ->check(CLI::Range(1, 100));

    CompareArgs cmp;
    CLI::App* compare = app.add_subcommand(
        "compare", "Measured error of a result CSV against a reference CSV");
    compare->add_option("SCENE", cmp.scene, "the scene both CSV files are of")->required();
    compare->add_option("RESULT", cmp.result, "CSV of `radiosity solve --csv`")->required();
    compare->add_option("REFERENCE", cmp.reference, "CSV of `radiosity reference --csv`")
        ->required();
    compare->add_option("--max-edge", cmp.max_edge, "subdivide faces, as the solve did")
        ->check(CLI::PositiveNumber);
    compare->add_option("--region", cmp.region,
                        "measure on this region instead of the non-emitting patches");

    AnalysisCommandsPtr analysis_commands = AddAnalysisCommands(app);
    RemoteCommandsPtr remote_commands = AddRemoteCommands(app);
    ViewArgs view_args;
    const CLI::App* view = AddViewCommand(app, &view_args);

    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        if (e.get_exit_code() == 0) return app.exit(e);
        std::cerr << "radiosity: error: " << e.what() << " (see radiosity --help)\n";
        return 2;
    }

    try {
        int rc = 0;
        if (RunAnalysisCommand(*analysis_commands, &rc)) return rc;
        if (RunRemoteCommand(*remote_commands, &rc)) return rc;
        if (view->parsed()) return RunView(view_args);
        if (compare->parsed()) return Compare(cmp);
        if (solve->parsed() && !remote.server.empty()) return RemoteSolve(s, remote);
        if (solve->parsed()) {
            CheckLocalSolve(solve);
            // Solve-wide thread limit: the walks, the picture and Embree's own builder.
            int threads = s.threads > 0 ? s.threads : tbb::info::default_concurrency();
            tbb::global_control limit(tbb::global_control::max_allowed_parallelism,
                                      size_t(threads));
            tbb::task_arena arena(threads);
            arena.execute([&] { rc = Solve(s, remote); });
            return rc;
        }
        return Bench(b);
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
