// File: remote_watch.h
// What the remote solve (`solve --server`) and the management commands share to follow a
// solve on a server and present it: a pb::Progress as the engine's rad::SolveProgress
// (so that the summary printer serves both the local and the remote solve), the live
// progress line, watching a solve to its end, Ctrl-C turned into a cancel, and the texts
// for states and predictions.
#pragma once

#include <signal.h>

#include <cstdint>
#include <string>

#include "client/remote_client.h"
#include "engine/solve_options.h"

namespace rad::cli {

// The engine's view of a server's progress report. pb::Progress names the estimator in
// force but carries its starts and transition only inside the `walk` text (walk_text):
// walk.starts and walk.transition are left at their defaults for the caller to fill
// when it knows them. The variance verdict is never pending (the server reports it once
// the check is done).
rad::SolveProgress FromProto(const pb::Progress& progress);

const char* StateName(pb::SolveState state);
// "paths 1.2M/10M  rays ...  rel.err ...  ETA ...  elapsed ..." (max_paths 0: no budget),
// with "leaves ... (... elements, ... passes)" for an adaptive solve.
std::string ProgressText(const pb::Progress& progress, uint64_t max_paths);
// The prediction and what was observed beside it, one or two lines of text ("" when no
// prediction was asked for).
std::string PredictionText(const pb::Progress& progress);

// Ctrl-C during a remote solve cancels the solve on the server instead of leaving it
// running; a second Ctrl-C quits at once. In force while the object lives.
class CancelOnInterrupt {
  public:
    CancelOnInterrupt();
    ~CancelOnInterrupt();
    CancelOnInterrupt(const CancelOnInterrupt&) = delete;
    CancelOnInterrupt& operator=(const CancelOnInterrupt&) = delete;
    bool interrupted() const;

  private:
    struct sigaction saved_ = {};
};

// Watches `id` to its end with a progress line on stderr (shown after `delay` seconds, at
// most one server update per `interval` seconds); returns the final update's head.
// `max_paths` is the path budget for the progress line (0 = none). `print_events`: show
// the solve's events as they come. `interrupt` (may be null): cancel the solve on Ctrl-C.
// With print_events, a variance warning is also shown each time it changes (and is no
// longer pending); without, `print_warnings` shows the warning events alone, as the local
// solve prints its warnings.
pb::SolveUpdate WatchToEnd(RemoteClient& client, const std::string& id,
                           uint64_t max_paths, double delay, double interval,
                           bool print_events, const CancelOnInterrupt* interrupt,
                           bool print_warnings = false);

// Writes `bytes` to `path` (an exported result); throws rad::Error when it cannot.
void WriteFile(const std::string& path, const std::string& bytes);

}  // namespace rad::cli
