#!/bin/bash
# The main job through the service: start radiosity-server on a free port, run a streamed
# solve of the Cornell box through the client (the same flags as the offline main job),
# write the picture and the per-patch CSV, stop the server.
#
#   client/demo.sh [OUT_DIR]      (default: out; binaries from $RADIOSITY_BIN or build/bin)
set -euo pipefail
bin=${RADIOSITY_BIN:-build/bin}
out=${1:-out}
mkdir -p "$out"

"$bin/radiosity-server" --listen 127.0.0.1:0 >"$out/server.txt" 2>"$out/server.log" &
server=$!
trap 'kill -TERM "$server" 2>/dev/null || true' EXIT
# The server prints "listening on HOST:PORT" once it accepts calls.
until grep -q '^listening on ' "$out/server.txt"; do
    kill -0 "$server"  # fails, and so ends the script, if the server died
    sleep 0.05
done
address=$(sed -n 's/^listening on //p' "$out/server.txt")

"$bin/radiosity" solve builtin:cornell --max-edge 0.02 --paths 10000000 --server "$address" \
    --csv "$out/cornell.csv" --png "$out/cornell.png"

kill -TERM "$server"
wait "$server"
trap - EXIT
echo "wrote $out/cornell.png and $out/cornell.csv (server log: $out/server.log)"
