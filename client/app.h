// File: app.h
// The `radiosity` command line: one CLI11 app with every subcommand, and the structs and
// command objects its arguments are bound to. It is built here and only here, so that
// main() (radiosity_main.cc) and the CLI fuzz harness (tests/fuzz/cli_fuzz.cc) parse with
// exactly the same app. Building it is far dearer than parsing one argv (hundreds of
// options, each allocated), so the harness builds it once and calls Reset() between
// inputs.
#pragma once

#include <CLI/CLI.hpp>

#include "client/analysis_commands.h"
#include "client/local_commands.h"
#include "client/remote_commands.h"
#include "client/solve_flags.h"
#include "client/view_command.h"

namespace rad::cli {

struct RadiosityApp {
    RadiosityApp();
    // The options hold pointers into this object: it stays where it was built.
    RadiosityApp(const RadiosityApp&) = delete;
    RadiosityApp& operator=(const RadiosityApp&) = delete;

    // Puts every bound argument back to its default and clears CLI11's parse state
    // (which subcommands and options were seen), so that the next parse ends as a parse
    // of a freshly built app would.
    void Reset();

    CLI::App app;
    // `solve` (the offline and the remote solve share solve_args)
    SolveArgs solve_args;
    RemoteSolveArgs remote;
    CLI::App* solve = nullptr;
    BenchArgs bench_args;
    CLI::App* bench = nullptr;
    CompareArgs compare_args;
    CLI::App* compare = nullptr;
    AnalysisCommandsPtr analysis;   // reference, predict, chart, charts
    RemoteCommandsPtr remote_commands;  // health, upload, ..., delete-solve
    ViewArgs view_args;
    CLI::App* view = nullptr;
};

}  // namespace rad::cli
