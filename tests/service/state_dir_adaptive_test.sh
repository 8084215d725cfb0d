#!/bin/bash
# radiosity-server --state-dir (README.md, "Checkpoints") with adaptive solves, against
# real server processes: on an over-tessellated scene (which an adaptive solve runs on
# grouped), one adaptive solve running with a fixed seed and path budget and one finished
# survive a kill -9 and a restart on the same directory. The restart builds the scene's
# grouped version again; the running solve goes on from its last checkpoint (its mesh and
# sums) and its element CSV and leaf-mesh PLY equal a never-stopped solve's, byte for byte;
# the finished one serves the same results.
#
#   state_dir_adaptive_test.sh BIN_DIR OUT_DIR [PATHS]
set -euo pipefail
bin=$1
out=$2
# Long enough (about 15 s at 2e7 on an idle 2-core machine) that a checkpoint after the
# solve's first refinement passes comes well before its end however fast the machine;
# sanitizer builds, several times slower, pass a smaller budget.
paths=$(printf '%.0f' "${3:-2e7}")
rm -rf "$out" && mkdir -p "$out"
state=$out/state
source "$(dirname "${BASH_SOURCE[0]}")/state_dir_common.sh"
results() {  # ID NAME
    r result "$1" --csv "$out/$2.csv" --ply "$out/$2.ply"
}

start_server first
scene=$(r upload builtin:cornell:split=2 | head -n 1)
solve_flags=(--adaptive --max-patches 1500 --paths "$paths" --seed 9)
running=$(r start "$scene" "${solve_flags[@]}")
finished=$(r start "$scene" --adaptive --paths 100000 --seed 5)
r watch "$finished" 2>/dev/null || fail "watch $finished"
results "$finished" finished.before
# Past its first refinement passes (a million paths) and a checkpoint after them (its
# file changes), still running.
for _ in $(seq 1 600); do
    p=$(paths_of "$running")
    [[ $p == *M ]] && break
    sleep 0.05
done
file=$state/solves/$running.solve
before=$(md5sum <"$file")
for _ in $(seq 1 600); do
    [ "$(md5sum <"$file")" != "$before" ] && break
    sleep 0.05
done
[ "$(md5sum <"$file")" != "$before" ] || fail "$running wrote no checkpoint in 30 s"
r status "$running" | grep -q "^$running on $scene: running" ||
    fail "$running ended before it could be killed"
kill -KILL "$server"
wait "$server" 2>/dev/null || true
[ -s "$state/solves/$running.solve" ] || fail "no file for $running"

start_server second
r solves >"$out/solves.txt"
for s in "$running" "$finished"; do
    grep -q "^$s " "$out/solves.txt" || fail "solves: $s is gone: $(cat "$out/solves.txt")"
done
grep -q "not restored" "$out/second.log" && fail "a solve was not restored: $(cat "$out/second.log")"
r status "$running" >"$out/running.txt"
grep -q "restored from the state directory at [1-9][0-9]* paths (RUNNING)" \
    "$out/running.txt" || fail "$running was not resumed: $(cat "$out/running.txt")"
results "$finished" finished.after
cmp "$out/finished.before.csv" "$out/finished.after.csv" ||
    fail "$finished: the element CSV changed"
cmp "$out/finished.before.ply" "$out/finished.after.ply" || fail "$finished: the PLY changed"
r watch "$running" 2>"$out/running.watch" || fail "watch $running"
grep -q "done: path budget reached ($paths paths)" "$out/running.watch" ||
    fail "$running did not finish: $(tail -n 3 "$out/running.watch")"
results "$running" resumed

# The same solve, never stopped.
again=$(r start "$scene" "${solve_flags[@]}")
r watch "$again" 2>/dev/null || fail "watch $again"
results "$again" never_stopped
cmp "$out/never_stopped.csv" "$out/resumed.csv" ||
    fail "killed and resumed: the element CSV differs from a never-stopped solve's"
cmp "$out/never_stopped.ply" "$out/resumed.ply" ||
    fail "killed and resumed: the PLY differs from a never-stopped solve's"
kill -TERM "$server"
wait "$server"
echo "ok"
