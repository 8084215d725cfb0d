// File: tests/fuzz/cli_fuzz.cc
// Fuzzes the `radiosity` command line through its parse step: the input is argv, words
// separated by NUL bytes, given to the very app radiosity_main.cc parses with
// (client/app.h: every subcommand and its flags); then, for a parsed `solve`, the checks
// and the one mapping to the engine's options and the StartSolve request that run before
// any solve. Nothing is ever solved, loaded or sent. file:PATH policies are not mapped,
// since mapping one reads that file (the policy harness fuzzes what it reads).
//
// The app is built once: building it allocates every option of every subcommand, and
// under ASan a harness that built it per input ran 36 inputs a second against 700 now.
// RadiosityApp::Reset() puts every bound value back between inputs
// (tests/client/app_test.cc shows a parse after it ends as on a new app).
#include <CLI/CLI.hpp>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "client/app.h"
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

    // Never destroyed: LeakSanitizer scans it as a global's, and libFuzzer's leak check
    // compares memory before and after each input, which a kept app does not change.
    static RadiosityApp* const cli = new RadiosityApp;
    cli->Reset();
    try {
        cli->app.parse(int(argv.size()), argv.data());
    } catch (const CLI::Error&) {
        return 0;  // usage errors (exit status 2) and --help
    }
    const SolveArgs& s = cli->solve_args;
    const RemoteSolveArgs& remote = cli->remote;
    if (!cli->solve->parsed() || s.policy.rfind("file:", 0) == 0) return 0;
    try {
        if (remote.server.empty()) CheckLocalSolve(cli->solve);
        const rad::SolveOptions options =
            ToSolveOptions(s, remote.server.empty() ? nullptr : &remote);
        ToStartRequest(options, "scene-1", s.threads, remote.predict);
    } catch (const rad::Error&) {
    }
    return 0;
}
