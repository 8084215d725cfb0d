#!/bin/bash
# radiosity-server --metrics-listen as a process: the endpoint answers GET /metrics in the
# Prometheus text format and SIGTERM still stops the server with status 0; a bad value
# (no port, a port that is not a number, a port in use) exits 2 with a message naming the
# flag and what is wrong, before the server starts.
#
#   metrics_cli_test.sh BIN_DIR OUT_DIR
set -euo pipefail
bin=$1
out=$2
mkdir -p "$out"
rm -f "$out"/*
fail() { echo "FAIL: $*" >&2; exit 1; }

"$bin/radiosity-server" --listen 127.0.0.1:0 --metrics-listen 127.0.0.1:0 --threads 1 \
    --log-level warn >"$out/server.txt" 2>"$out/server.err" &
server=$!
trap 'kill -KILL "$server" 2>/dev/null || true' EXIT
until grep -q '^metrics on ' "$out/server.txt"; do kill -0 "$server"; sleep 0.05; done
[ "$(head -1 "$out/server.txt" | cut -d' ' -f1-2)" = "listening on" ] ||
    fail "the first line is no longer 'listening on'"
maddr=$(sed -n 's/^metrics on //p' "$out/server.txt")
mport=${maddr##*:}

# A scrape with bash's own TCP (no curl needed).
exec 3<>"/dev/tcp/127.0.0.1/$mport"
printf 'GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n' >&3
cat <&3 >"$out/scrape.txt"
exec 3<&-
head -1 "$out/scrape.txt" | grep -q '^HTTP/1.1 200' || fail "scrape: $(head -1 "$out/scrape.txt")"
grep -q '^# TYPE radiosity_active_solves gauge' "$out/scrape.txt" || fail "no active solves gauge"
grep -q '^radiosity_active_solves 0' "$out/scrape.txt" || fail "active solves not 0"

refused() {  # the value, then what the message must say
    local value=$1 want=$2 status=0
    "$bin/radiosity-server" --listen 127.0.0.1:0 --metrics-listen "$value" \
        >"$out/refused.txt" 2>"$out/refused.err" || status=$?
    [ "$status" -eq 2 ] || fail "--metrics-listen '$value' exited $status, not 2"
    grep -q -- "--metrics-listen '$value'" "$out/refused.err" ||
        fail "--metrics-listen '$value': message does not name the flag: $(cat "$out/refused.err")"
    grep -q -- "$want" "$out/refused.err" ||
        fail "--metrics-listen '$value': message lacks '$want': $(cat "$out/refused.err")"
    ! grep -q '^listening on' "$out/refused.txt" || fail "'$value': the server started"
}
refused 127.0.0.1 "expected HOST:PORT"
refused 127.0.0.1: "no port"
refused 127.0.0.1:metrics "not a number in 0..65535"
refused 127.0.0.1:65536 "not a number in 0..65535"
refused "127.0.0.1:$mport" "cannot listen there (address in use"

kill -TERM "$server"
status=0
wait "$server" || status=$?
trap - EXIT
[ "$status" -eq 0 ] || fail "SIGTERM: exit status $status"
echo "metrics CLI: ok"
