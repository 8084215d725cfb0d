// File: local_commands.h
// The offline subcommands of `radiosity`: `solve` on this machine and `bench`. Their
// arguments are plain structs so that other front ends (the remote client) share them.
#pragma once

#include <CLI/CLI.hpp>

#include <cstdint>
#include <string>

#include "engine/scene.h"

namespace rad::cli {

struct SolveArgs {
    std::string scene;
    std::string estimator = "shooting";
    std::string starts = "uniform";
    std::string policy = "reflectance";
    bool no_clamp = false;
    std::string transition = "discrete";
    uint64_t paths = 1'000'000;
    uint64_t seed = 1;
    int threads = 0;
    double max_edge = 0;
    std::string region;  // gathering starts only here; both estimators report on it
    std::string csv, png;
};

struct BenchArgs {
    std::string scene;
    double max_edge = 0;
    uint64_t rays = 1u << 21;
    int repetitions = 3;
};

// Adds the solve flags (all of `radiosity solve`'s but SCENE; --csv and --png only when
// `with_outputs`) to a subcommand, so that the local and remote solves take the same.
void AddSolveFlags(CLI::App* app, SolveArgs* args, bool with_outputs);

// Each returns the process exit status; rad::Error escapes for the caller to report.
int Solve(const SolveArgs& args);
int Bench(const BenchArgs& args);

// Helpers shared by the subcommands.
std::string Human(double v);  // 1234567 -> "1.23M"
void Warn(const std::string& message);
rad::Scene LoadWithWarnings(const std::string& spec, double max_edge);

}  // namespace rad::cli
