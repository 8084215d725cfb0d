#!/bin/bash
# The client's contract against a real radiosity-server process: `radiosity solve ...
# --server` writes the same CSV bytes as the local run (built-in scene, uploaded OBJ+MTL
# with subdivision and gathering, a file: policy read on the client, every other policy
# kind, and gathering with light sampling), the same summary apart from the times; an
# adaptive solve writes the same CSV, PNG and PLY bytes and summary; the remote
# subcommands work, walk switches and predictions included, watching an adaptive solve
# shows its element counts, and an infinite variance is shown loudly; refused requests
# exit 2 and an unreachable server 1; SIGTERM stops the server with status 0.
#
#   cli_remote_test.sh BIN_DIR DATA_DIR OUT_DIR
set -euo pipefail
bin=$1
data=$2
out=$3
mkdir -p "$out"
rm -f "$out"/*

"$bin/radiosity-server" --listen 127.0.0.1:0 --threads 2 --log-level warn >"$out/server.txt" &
server=$!
trap 'kill -KILL "$server" 2>/dev/null || true' EXIT
until grep -q '^listening on ' "$out/server.txt"; do kill -0 "$server"; sleep 0.05; done
addr=$(sed -n 's/^listening on //p' "$out/server.txt")
r() { "$bin/radiosity" "$@"; }
fail() { echo "FAIL: $*" >&2; exit 1; }

same_solve() {  # name, then the solve arguments
    local name=$1
    shift
    r solve "$@" --csv "$out/$name.local.csv" >"$out/$name.local.txt"
    r solve "$@" --csv "$out/$name.remote.csv" --server "$addr" >"$out/$name.remote.txt"
    cmp "$out/$name.local.csv" "$out/$name.remote.csv" || fail "$name: CSVs differ"
    # The summary is the same but for the wall times on its last line.
    diff <(head -n 4 "$out/$name.local.txt") <(head -n 4 "$out/$name.remote.txt") ||
        fail "$name: summaries differ"
    echo "ok: $name"
}
same_solve cornell builtin:cornell --paths 300000 --seed 3
same_solve room "$data/room.obj" --max-edge 0.5 --estimator gathering --paths 48000 --seed 4 --threads 1
same_solve alpha_file builtin:cornell --policy "file:$data/alpha_cornell.txt" --paths 100000 --seed 5
# Every policy kind: the solve core is the same on both sides, so importance-driven
# survival solves on the same form factors and radiosity-driven survival follows the same
# pilot (shooting, alpha = R, a tenth of the paths), with gathering and with shooting.
same_solve radiosity_driven builtin:cornell --policy radiosity-driven --estimator gathering \
    --paths 200000 --seed 6
same_solve radiosity_driven_shooting builtin:box --policy radiosity-driven --paths 60000 \
    --seed 10
same_solve importance_driven builtin:rooms --max-edge 0.5 --region material:far_wall \
    --policy importance-driven:material:far_wall --paths 50000 --seed 7
same_solve constant builtin:cornell --policy constant:0.6 --paths 100000 --seed 8
same_solve infinite builtin:furnace --policy infinite:6 --paths 50000 --seed 9
same_solve unclamped builtin:furnace --policy constant:0.3 --no-clamp --paths 50000 --seed 11
# Gathering with light sampling: SolveOptions.light_sampling carries the flag.
same_solve light_sampling builtin:cornell:light=0.05 --estimator gathering --light-sampling \
    --paths 60000 --seed 12
grep -q "estimator gathering with light sampling" "$out/light_sampling.remote.txt" ||
    fail "light_sampling: the remote summary does not name it"
grep -q "^shadow rays [1-9]" "$out/light_sampling.remote.txt" ||
    fail "light_sampling: the remote summary counts no shadow rays"

# Adaptive elements on the grouped scene: the elements' CSV, the smooth PNG and the leaf
# mesh's PLY are the same bytes, and so is the whole summary but for the wall times.
adaptive=(builtin:cornell:split=2 --max-edge 0.1 --adaptive --max-patches 3000 --paths 200000 --seed 13)
for side in local remote; do
    server_flag=()
    [ $side = remote ] && server_flag=(--server "$addr")
    r solve "${adaptive[@]}" --csv "$out/adaptive.$side.csv" --png "$out/adaptive.$side.png" \
        --ply "$out/adaptive.$side.ply" "${server_flag[@]}" >"$out/adaptive.$side.txt" \
        2>"$out/adaptive.$side.err"
done
for f in csv png ply; do
    cmp "$out/adaptive.local.$f" "$out/adaptive.remote.$f" || fail "adaptive: ${f}s differ"
done
diff <(grep -v '^wall time' "$out/adaptive.local.txt") \
    <(grep -v '^wall time' "$out/adaptive.remote.txt") || fail "adaptive: summaries differ"
grep -q "^adaptive elements: [0-9]* leaves" "$out/adaptive.remote.txt" ||
    fail "adaptive: the remote summary has no elements line"
grep -q "152 patches grouped into" "$out/adaptive.remote.err" ||
    fail "adaptive: the remote solve does not say the scene was grouped"
echo "ok: adaptive"

# The management subcommands.
scene=$(r upload builtin:box --server "$addr" | head -n 1)
[[ $scene == scene-* ]] || fail "upload printed '$scene'"
r scenes --server "$addr" | grep -q "$scene" || fail "scenes does not list $scene"
r scene "$scene" --server "$addr" | grep -q "patches 6 from 6 faces" || fail "scene"
solve=$(r start "$scene" --paths 100000000 --batch-paths 65536 --paused --server "$addr")
[[ $solve == solve-* ]] || fail "start printed '$solve'"
# While paused: a switch to the policy that follows the solve's own estimate, at a fixed
# path, and a path budget; then off it goes.
r refine "$solve" --policy radiosity-driven --at-paths 131072 --server "$addr" >/dev/null
r refine "$solve" --paths 2000000 --resume --server "$addr" >/dev/null
r watch "$solve" --server "$addr" 2>"$out/watch.txt" || fail "watch"
grep -q "policy radiosity-driven from path 131072 (epoch 1" "$out/watch.txt" ||
    fail "watch shows no policy change"
grep -q "done: path budget reached (2000000 paths)" "$out/watch.txt" || fail "watch end"
r solves --server "$addr" | grep -q "$solve" || fail "solves"
r result "$solve" --csv "$out/box.csv" --png "$out/box.png" --ply "$out/box.ply" --server "$addr"
[ "$(wc -l <"$out/box.csv")" -eq 7 ] || fail "result CSV rows"
head -c 3 "$out/box.ply" | grep -q ply || fail "PLY header"
r delete-solve "$solve" --server "$addr"
r delete-scene "$scene" --server "$addr"
RADIOSITY_SERVER=$addr r health >/dev/null || fail "health"
echo "ok: subcommands"

# A walk switch with predictions, and the variance flags, as users see them.
scene=$(r upload builtin:box:w=1.0,h=0.8,d=1.3 --server "$addr" | head -n 1)
solve=$(r start "$scene" --paths 100000000 --batch-paths 65536 --paused --predict \
    --server "$addr")
r refine "$solve" --policy radiosity-driven --estimator gathering --region patches:0-1 \
    --at-paths 131072 --server "$addr" >/dev/null
r refine "$solve" --paths 400000 --resume --server "$addr" >/dev/null
r watch "$solve" --server "$addr" 2>"$out/walk.txt" || fail "watch walk switch"
grep -q "walk gathering, uniform starts, discrete transitions, from region patches:0-1" \
    "$out/walk.txt" || fail "watch shows no walk change"
grep -q "prediction for epoch 1: rho" "$out/walk.txt" || fail "watch shows no prediction"
r status "$solve" --server "$addr" >"$out/walk_status.txt"
grep -q "observed/predicted variance" "$out/walk_status.txt" || fail "status: prediction"
r delete-solve "$solve" --server "$addr"
# Light sampling switched on by a walk change (with gathering) at a fixed path.
solve=$(r start "$scene" --paths 300000 --batch-paths 65536 --paused --server "$addr")
r refine "$solve" --estimator gathering --light-sampling on --at-paths 65536 \
    --server "$addr" >/dev/null
r refine "$solve" --resume --server "$addr" >/dev/null
r watch "$solve" --server "$addr" 2>"$out/light_walk.txt" || fail "watch light sampling"
grep -q "walk gathering, uniform starts, light sampling, discrete transitions" \
    "$out/light_walk.txt" || fail "watch shows no switch to light sampling"
r delete-solve "$solve" --server "$addr"
r delete-scene "$scene" --server "$addr"
r solve builtin:furnace --policy constant:0.2 --no-clamp --paths 100000 --server "$addr" \
    >"$out/furnace.txt" 2>"$out/furnace_err.txt"
grep -q "variance INFINITE" "$out/furnace.txt" || fail "summary: no INFINITE variance"
grep -q "radiosity: warning: .*INFINITE" "$out/furnace_err.txt" || fail "no warning line"
r start builtin:furnace --policy constant:0.2 --no-clamp --paths 300000 --watch \
    --server "$addr" >/dev/null 2>"$out/furnace_watch.txt"
grep -q "INFINITE VARIANCE" "$out/furnace_watch.txt" || fail "progress line: no flag"
echo "ok: walk switch, predictions, variance flags"

# Watching an adaptive solve shows its mesh's counts.
solve=$(r start builtin:cornell --adaptive --paths 200000 --server "$addr")
r watch "$solve" --server "$addr" 2>"$out/adaptive_watch.txt" || fail "watch adaptive"
grep -q "leaves [0-9.k]* ([0-9.k]* elements, [0-9]* passes)" "$out/adaptive_watch.txt" ||
    fail "watch shows no element counts"
r status "$solve" --server "$addr" | grep -q "leaves" || fail "status shows no leaves"
r result "$solve" --csv "$out/adaptive_result.csv" --server "$addr"
head -n 1 "$out/adaptive_result.csv" | grep -q "^element,parent,patch" ||
    fail "result: not the elements' CSV"
r delete-solve "$solve" --server "$addr"
echo "ok: adaptive watch"

# Exit statuses.
set +e
r solve builtin:cornell --policy constant:7 --paths 1000 --server "$addr" 2>"$out/err.txt"
[ $? -eq 2 ] || fail "bad policy: exit status"
grep -q "radiosity: error: .*constant:7" "$out/err.txt" || fail "bad policy: message"
r status solve-999 --server "$addr" 2>/dev/null
[ $? -eq 2 ] || fail "unknown id: exit status"
r health --server 127.0.0.1:1 --timeout 1 >/dev/null
[ $? -eq 1 ] || fail "unreachable: exit status"
r solve builtin:cornell --predict 2>/dev/null
[ $? -eq 2 ] || fail "--predict without --server"
r solve builtin:cornell --adaptive --png "$out/flat.png" --flat --server "$addr" 2>"$out/err.txt"
[ $? -eq 2 ] || fail "--flat with --adaptive --server: exit status"
grep -q -- "--flat" "$out/err.txt" || fail "--flat with --server: message"
set -e
echo "ok: exit statuses"

kill -TERM "$server"
wait "$server" || fail "server exit status $?"
trap - EXIT
echo "ok: graceful stop"
