// File: tests/fuzz/cli_fuzz.cc
// Fuzzes the `radiosity` command line through its parse step: the input is argv, words
// separated by NUL bytes, given to a CLI11 app built as client/radiosity_main.cc builds
// its own (every subcommand and its flags); then, for a parsed `solve`, the checks and
// the one mapping to the engine's options and the StartSolve request that run before any
// solve. Nothing is ever solved, loaded or sent. file:PATH policies are not mapped, since
// mapping one reads that file (the policy harness fuzzes what it reads).
#include <CLI/CLI.hpp>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "client/analysis_commands.h"
#include "client/local_commands.h"
#include "client/remote_commands.h"
#include "client/solve_flags.h"
#include "engine/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    using namespace rad::cli;
    std::vector<std::string> words = {"radiosity"};
    std::string word;
    for (size_t i = 0; i < size && words.size() < 64; ++i) {
        if (data[i] == 0) {
            words.push_back(word);
            word.clear();
        } else {
            word += char(data[i]);
        }
    }
    if (!word.empty() && words.size() < 64) words.push_back(word);
    std::vector<char*> argv;
    for (std::string& w : words) argv.push_back(w.data());

    // The same app as radiosity_main.cc's main().
    CLI::App app{"radiosity"};
    app.require_subcommand(1);
    SolveArgs s;
    RemoteSolveArgs remote;
    CLI::App* solve = app.add_subcommand("solve", "solve");
    solve->add_option("SCENE", s.scene, "scene")->required();
    AddSolveFlags(solve, &s, /*with_outputs=*/true);
    AddRemoteSolveOptions(solve, &remote);
    BenchArgs b;
    CLI::App* bench = app.add_subcommand("bench", "bench");
    bench->add_option("SCENE", b.scene, "scene")->required();
    bench->add_option("--max-edge", b.max_edge, "edge")->check(CLI::PositiveNumber);
    AddCountOption(bench, "--rays", &b.rays, "rays", 10'000, 1'000'000'000);
    bench->add_option("--repetitions", b.repetitions, "runs")->check(CLI::Range(1, 100));
    CompareArgs cmp;
    CLI::App* compare = app.add_subcommand("compare", "compare");
    compare->add_option("SCENE", cmp.scene, "scene")->required();
    compare->add_option("RESULT", cmp.result, "result")->required();
    compare->add_option("REFERENCE", cmp.reference, "reference")->required();
    compare->add_option("--max-edge", cmp.max_edge, "edge")->check(CLI::PositiveNumber);
    compare->add_option("--region", cmp.region, "region");
    AnalysisCommandsPtr analysis_commands = AddAnalysisCommands(app);
    RemoteCommandsPtr remote_commands = AddRemoteCommands(app);

    try {
        app.parse(int(argv.size()), argv.data());
    } catch (const CLI::Error&) {
        return 0;  // usage errors (exit status 2) and --help
    }
    if (!solve->parsed() || s.policy.rfind("file:", 0) == 0) return 0;
    try {
        if (remote.server.empty()) CheckLocalSolve(solve);
        const rad::SolveOptions options =
            ToSolveOptions(s, remote.server.empty() ? nullptr : &remote);
        ToStartRequest(options, "scene-1", s.threads, remote.predict);
    } catch (const rad::Error&) {
    }
    return 0;
}
