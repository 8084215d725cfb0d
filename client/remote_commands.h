// File: remote_commands.h
// The `radiosity` subcommands that talk to a radiosity-server (`--server HOST:PORT`, or
// the RADIOSITY_SERVER environment variable): `solve --server`, which runs the offline
// command's solve remotely with the same flags and outputs, and the commands that manage
// scenes and solves on a server one at a time.
#pragma once

#include <CLI/CLI.hpp>
#include <cstdint>
#include <memory>
#include <string>

#include "client/local_commands.h"

namespace rad::cli {

// What `solve` takes beyond the offline flags when it runs on a server.
struct RemoteSolveArgs {
    std::string server;        // empty: solve locally
    uint64_t batch_paths = 0;  // 0 = the server's automatic batches
    double time_budget = 0;    // seconds of running time; 0 = none
    double target_error = 0;   // target relative standard error; 0 = none
    bool predict = false;      // StartSolveRequest.predict
};

// Adds --server and the remote-only solve options to the `solve` subcommand.
void AddRemoteSolveOptions(CLI::App* solve, RemoteSolveArgs* remote);
// Checks the remote-only options were not given without --server; throws rad::Error.
void CheckLocalSolve(const CLI::App* solve);
// `radiosity solve SCENE ... --server HOST:PORT`. Returns the exit status.
int RemoteSolve(const SolveArgs& args, const RemoteSolveArgs& remote,
                const CLI::App* solve);

class RemoteCommands;
struct RemoteCommandsDeleter {
    void operator()(RemoteCommands* commands) const;
};
using RemoteCommandsPtr = std::unique_ptr<RemoteCommands, RemoteCommandsDeleter>;
// Registers the remote subcommands on `app`; the object keeps their parsed arguments.
RemoteCommandsPtr AddRemoteCommands(CLI::App& app);
// Runs the remote subcommand that was parsed; returns false if none was.
bool RunRemoteCommand(RemoteCommands& commands, int* exit_status);

// Exit status for a failed call: 2 when the request was refused (bad input, unknown id,
// a limit, an illegal state change), 1 when the server could not be reached or failed.
int ExitStatusFor(const std::exception& error);

}  // namespace rad::cli
