// File: local_commands.h
// The offline subcommands of `radiosity`: `solve` on this machine and `bench`. Their
// arguments are plain structs (SolveArgs in solve_flags.h, shared with the remote solve).
#pragma once

#include <cstdint>
#include <string>

#include "client/console.h"
#include "client/solve_flags.h"

namespace rad::cli {

struct BenchArgs {
    std::string scene;
    double max_edge = 0;
    uint64_t rays = 1u << 21;
    int repetitions = 3;
};

struct CompareArgs {
    std::string scene;
    double max_edge = 0;
    std::string result, reference;  // CSV files as `solve --csv` and `reference --csv` write
    std::string region;             // measure on it instead of the non-emitting patches
};

// Each returns the process exit status; rad::Error escapes for the caller to report.
// `remote` carries the stopping rules and batch size, which the local solve takes too.
// Under an MPI launcher (a build with RADIOSITY_MPI), the solve is played by the job's
// ranks together (solve_group.h).
int Solve(const SolveArgs& args, const RemoteSolveArgs& remote);
int Bench(const BenchArgs& args);
// Prints the measured error of a result against a reference and the error the result
// reported (README, "The reported error").
int Compare(const CompareArgs& args);

}  // namespace rad::cli
