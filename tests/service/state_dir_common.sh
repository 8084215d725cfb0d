# Sourced by the --state-dir scripts (state_dir_test.sh, state_dir_adaptive_test.sh): a
# server on a free loopback port over "$state", killed at exit, and the client calls
# against it. The sourcing script sets bin, out and state first.
server=
trap '[ -n "$server" ] && kill -KILL "$server" 2>/dev/null || true' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
r() { "$bin/radiosity" "$@" --server "$addr"; }
start_server() {  # log name
    "$bin/radiosity-server" --listen 127.0.0.1:0 --threads 1 --state-dir "$state" \
        >"$out/$1.out" 2>"$out/$1.log" &
    server=$!
    until grep -q '^listening on ' "$out/$1.out"; do kill -0 "$server"; sleep 0.05; done
    addr=$(sed -n 's/^listening on //p' "$out/$1.out")
}
paths_of() { r status "$1" | sed -n 's/^  paths \([^/ ]*\).*/\1/p'; }
