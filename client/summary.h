// File: summary.h
// The summary a finished solve prints on stdout, one printer for the local and the remote
// solve so that both say the same thing in the same bytes (the remote test compares
// them): the scene, the walk and policy, the counters, the error and the verdict on the
// variance, the times, then the warnings and the region of interest. It presents a
// rad::SolveProgress; where that came from (the local solver, a server's pb::Progress)
// is the caller's business.
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>

#include "engine/solve_options.h"

namespace rad::cli {

// The first line of the summary: what was solved.
struct SceneLine {
    std::string name;
    uint64_t patches = 0, faces = 0, emitters = 0;
};

// The verdict on the variance of the policy in force, e.g. "ok (rho 0.25, fourth-moment
// rho 0.0625, bounds)", "UNRELIABLE (...)", "INFINITE (reported variance meaningless)
// (...)", or "pending (the variance check has not finished)".
std::string VerdictText(const rad::VarianceVerdict& verdict);

// Prints the summary of `progress` on `out` and its warnings on stderr: the bias of a
// length cap (SolveProgress::biased), and an earlier epoch's variance warning when the
// policy in force is fine. `total_seconds`: the command's whole running time, loading
// and setting up included.
void PrintSummary(FILE* out, const SceneLine& scene, const rad::SolveProgress& progress,
                  double total_seconds);

}  // namespace rad::cli
