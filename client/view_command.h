// File: view_command.h
// `radiosity view --server HOST:PORT SOLVE [--listen 127.0.0.1:8080]`: a live view of a
// converging solve in the browser. The command is a bridge: it watches the solve over the
// gRPC API (RemoteClient) and serves, over HTTP on --listen, a page (web/view, three.js
// copied next to the binary at build time, so nothing is fetched from the internet), the
// scene's patch polygons (an adaptive solve's current leaves, which change as it refines),
// the latest per-patch (per-leaf) colours under the same tone map as `--png`, with the
// solve's progress, and POST endpoints that the page's controls call
// and the bridge turns into UpdateSolve requests (survival policy, pause, resume).
#pragma once

#include <CLI/CLI.hpp>
#include <string>

namespace rad::cli {

struct ViewArgs {
    std::string server;
    std::string tls_ca, token_file;
    std::string solve_id;
    std::string listen = "127.0.0.1:8080";  // port 0: a free one (printed)
    // The page's files (index.html, view.js, three.js); empty: `view/` beside the binary.
    std::string web_root;
};

// Registers the `view` subcommand on `app`; the arguments land in *args.
CLI::App* AddViewCommand(CLI::App& app, ViewArgs* args);
// Serves the view until SIGINT or SIGTERM; returns the exit status. Throws rad::Error or
// RemoteError for what stops it from starting (an unknown solve, a port in use, the
// page's files missing).
int RunView(const ViewArgs& args);

}  // namespace rad::cli
