// File: analysis_commands.h
// The subcommands that put speed against accuracy: `reference` (a deterministic solution
// from ray-cast sparse form factors), `predict` (closed-form variance, cost and spectral
// radii of a policy), `chart` (a matrix of estimators x policies for a fixed time each,
// error against the reference as time goes on) and `charts` (everything the README shows,
// the paper's Figure 3 and the stability cases included, regenerated in one run).
#pragma once

#include <CLI/CLI.hpp>
#include <memory>

namespace rad::cli {

struct AnalysisCommands;
using AnalysisCommandsPtr = std::shared_ptr<AnalysisCommands>;

// Registers the subcommands on `app`.
AnalysisCommandsPtr AddAnalysisCommands(CLI::App& app);
// Runs the one that was parsed, if any: returns false when none was, else sets *rc.
bool RunAnalysisCommand(const AnalysisCommands& commands, int* rc);
// Puts every argument the subcommands bind back to its default (for a second parse of
// the same app, client/app.h).
void ResetAnalysisCommands(AnalysisCommands& commands);

}  // namespace rad::cli
