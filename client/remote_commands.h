// File: remote_commands.h
// The `radiosity` subcommands that manage scenes and solves on a radiosity-server one at
// a time (`--server HOST:PORT`, or the RADIOSITY_SERVER environment variable): health,
// upload, scenes, scene, delete-scene, start, solves, status, watch, refine, cancel,
// result, delete-solve. (`solve --server` is remote_solve.h.)
#pragma once

#include <CLI/CLI.hpp>
#include <exception>
#include <memory>

namespace rad::cli {

class RemoteCommands;
struct RemoteCommandsDeleter {
    void operator()(RemoteCommands* commands) const;
};
using RemoteCommandsPtr = std::unique_ptr<RemoteCommands, RemoteCommandsDeleter>;
// Registers the remote subcommands on `app`; the object keeps their parsed arguments.
RemoteCommandsPtr AddRemoteCommands(CLI::App& app);
// Runs the remote subcommand that was parsed; returns false if none was.
bool RunRemoteCommand(RemoteCommands& commands, int* exit_status);
// Puts every argument the subcommands bind back to its default (for a second parse of
// the same app, client/app.h).
void ResetRemoteCommands(RemoteCommands& commands);

// Exit status for a failed call: 2 when the request was refused (bad input, unknown id,
// a limit, an illegal state change), 1 when the server could not be reached or failed.
int ExitStatusFor(const std::exception& error);

}  // namespace rad::cli
