#include "client/app.h"

namespace rad::cli {

RadiosityApp::RadiosityApp()
    : app("Progressive radiosity by random walks with generalized survival probabilities") {
    app.require_subcommand(1);

    solve = app.add_subcommand("solve", "Solve a scene and write its radiosity");
    solve
        ->add_option("SCENE", solve_args.scene,
                     "an .obj file, or builtin:cornell|furnace|box[:...]")
        ->required();
    AddSolveFlags(solve, &solve_args, /*with_outputs=*/true);
    AddRemoteSolveOptions(solve, &remote);

    bench = app.add_subcommand("bench", "Raw Embree vs walk throughput");
    bench->add_option("SCENE", bench_args.scene, "an .obj file or builtin:NAME")->required();
    bench->add_option("--max-edge", bench_args.max_edge, "subdivide faces to this edge length")
        ->check(CLI::PositiveNumber);
    AddCountOption(bench, "--rays", &bench_args.rays, "rays per measurement", 10'000,
                   1'000'000'000);
    bench->add_option("--repetitions", bench_args.repetitions, "best of this many runs")
        ->check(CLI::Range(1, 100));

    compare = app.add_subcommand("compare",
                                 "Measured error of a result CSV against a reference CSV");
    compare->add_option("SCENE", compare_args.scene, "the scene both CSV files are of")
        ->required();
    compare->add_option("RESULT", compare_args.result, "CSV of `radiosity solve --csv`")
        ->required();
    compare
        ->add_option("REFERENCE", compare_args.reference,
                     "CSV of `radiosity reference --csv`")
        ->required();
    compare->add_option("--max-edge", compare_args.max_edge, "subdivide faces, as the solve did")
        ->check(CLI::PositiveNumber);
    compare->add_option("--region", compare_args.region,
                        "measure on this region instead of the non-emitting patches");

    analysis = AddAnalysisCommands(app);
    remote_commands = AddRemoteCommands(app);
    view = AddViewCommand(app, &view_args);
}

void RadiosityApp::Reset() {
    // CLI11 forgets what it saw (App::clear() recurses into every subcommand and
    // option) but not what its callbacks wrote: the bound values are ours to restore.
    app.clear();
    solve_args = SolveArgs{};
    remote = RemoteSolveArgs{};
    bench_args = BenchArgs{};
    compare_args = CompareArgs{};
    ResetAnalysisCommands(*analysis);
    ResetRemoteCommands(*remote_commands);
    view_args = ViewArgs{};
}

}  // namespace rad::cli
