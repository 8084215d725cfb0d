// The `radiosity` command: offline solves and benchmarks on the engine library.
//
//   radiosity solve SCENE [options]   solve and write per-patch CSV and/or a PNG picture
//   radiosity bench SCENE [options]   raw Embree vs walk throughput, 1 and 2 threads
//
// Exit status: 0 on success, 2 for bad arguments or scenes (one line on stderr), 1 for
// failures of the machine (out of memory, a library error).
#include <CLI/CLI.hpp>
#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/task_arena.h>

#include <iostream>
#include <string>

#include "client/local_commands.h"
#include "engine/error.h"


int main(int argc, char** argv) {
    using namespace rad::cli;
    CLI::App app{"Progressive radiosity by random walks with generalized survival probabilities"};
    app.require_subcommand(1);

    SolveArgs s;
    CLI::App* solve = app.add_subcommand("solve", "Solve a scene and write its radiosity");
    solve->add_option("SCENE", s.scene, "an .obj file, or builtin:cornell|furnace|box[:...]")
        ->required();
    solve->add_option("--estimator", s.estimator, "shooting or gathering")
        ->check(CLI::IsMember({"shooting", "gathering"}));
    solve->add_option("--starts", s.starts,
                      "gathering: paths per patch equal (uniform) or about proportional to area")
        ->check(CLI::IsMember({"uniform", "area"}));
    solve->add_option("--policy", s.policy,
                      "survival: reflectance, constant:C, infinite:L or file:PATH");
    solve->add_flag("--no-clamp", s.no_clamp, "do not raise alpha to R^2 + eps (experiments)");
    solve->add_option("--transition", s.transition, "discrete or continuous")
        ->check(CLI::IsMember({"discrete", "continuous"}));
    solve->add_option("--paths", s.paths, "number of paths")->check(CLI::Range(1.0, 1e13));
    solve->add_option("--seed", s.seed, "random seed");
    solve->add_option("--threads", s.threads, "worker threads (default: all cores)")
        ->check(CLI::Range(1, 1024));
    solve->add_option("--max-edge", s.max_edge, "subdivide faces to this edge length")
        ->check(CLI::PositiveNumber);
    solve->add_option("--csv", s.csv, "write per-patch results here");
    solve->add_option("--png", s.png, "write a picture of the solution here");

    BenchArgs b;
    CLI::App* bench = app.add_subcommand("bench", "Raw Embree vs walk throughput");
    bench->add_option("SCENE", b.scene, "an .obj file or builtin:NAME")->required();
    bench->add_option("--max-edge", b.max_edge, "subdivide faces to this edge length")
        ->check(CLI::PositiveNumber);
    bench->add_option("--rays", b.rays, "rays per measurement")->check(CLI::Range(1e4, 1e9));
    bench->add_option("--repetitions", b.repetitions, "best of this many runs")
        ->check(CLI::Range(1, 100));

    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        if (e.get_exit_code() == 0) return app.exit(e);
        std::cerr << "radiosity: error: " << e.what() << " (see radiosity --help)\n";
        return 2;
    }

    try {
        if (solve->parsed()) {
            // Solve-wide thread limit: the walks, the picture and Embree's own builder.
            int threads = s.threads > 0 ? s.threads : tbb::info::default_concurrency();
            tbb::global_control limit(tbb::global_control::max_allowed_parallelism,
                                      size_t(threads));
            tbb::task_arena arena(threads);
            int rc = 0;
            arena.execute([&] { rc = Solve(s); });
            return rc;
        }
        return Bench(b);
    } catch (const rad::Error& e) {
        std::cerr << "radiosity: error: " << e.what() << "\n";
        return e.code() == rad::ErrorCode::kInternal ? 1 : 2;
    } catch (const std::bad_alloc&) {
        std::cerr << "radiosity: error: out of memory\n";
        return 1;
    } catch (const std::exception& e) {
        std::cerr << "radiosity: error: " << e.what() << "\n";
        return 1;
    }
}
