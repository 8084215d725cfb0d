// File: remote_solve.h
// `radiosity solve SCENE ... --server HOST:PORT`: the offline command's solve run on a
// radiosity-server with the same flags, the same paths played (so the same CSV, byte for
// byte) and the same summary (summary.h).
#pragma once

#include "client/solve_flags.h"

namespace rad::cli {

// Returns the exit status: 0 when the solve is done, 130 when it was cancelled with
// Ctrl-C, 1 when it failed; failed calls throw RemoteError, bad input rad::Error.
int RemoteSolve(const SolveArgs& args, const RemoteSolveArgs& remote);

}  // namespace rad::cli
