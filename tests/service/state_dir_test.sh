#!/bin/bash
# radiosity-server --state-dir (README.md, "Checkpoints") against real server processes:
# scenes (a built-in and an uploaded OBJ+MTL) and solves (one running with a fixed seed, a
# path budget and a policy change scheduled mid-run, one paused, one finished) survive a
# kill -9 and a restart on the same directory under the same ids; the running solve goes
# on from its last checkpoint and its CSV equals a never-stopped solve's, byte for byte;
# the paused one stays paused and the finished one keeps its results; a truncated solve
# file among good ones is logged as an error naming it, and the rest load.
#
#   state_dir_test.sh BIN_DIR DATA_DIR OUT_DIR [PATHS CHANGE_AT]
# PATHS is the running solve's budget (2e7), CHANGE_AT the path of its scheduled policy
# change (1.2e7), both whole numbers.
set -euo pipefail
bin=$1
data=$2
out=$3
budget=${4:-20000000}
change_at=${5:-12000000}
rm -rf "$out" && mkdir -p "$out"
state=$out/state
source "$(dirname "${BASH_SOURCE[0]}")/state_dir_common.sh"

start_server first
cornell=$(r upload builtin:cornell --max-edge 0.15 | head -n 1)
uploaded=$(r upload "$data/CornellBox-Original.obj" | head -n 1)
solve_flags=(--paths "$budget" --seed 9)
running=$(r start "$cornell" "${solve_flags[@]}")
r refine "$running" --policy constant:0.6 --at-paths "$change_at" >/dev/null
paused=$(r start "$uploaded" --paths 1e6 --seed 4 --paused)
finished=$(r start "$cornell" --paths 50000 --seed 5)
doomed=$(r start "$cornell" --paths 50000 --seed 6)
r watch "$finished" 2>/dev/null || fail "watch $finished"
r watch "$doomed" 2>/dev/null || fail "watch $doomed"
r result "$finished" --csv "$out/finished.before.csv"
# Past the first checkpoints with paths played, still running.
for _ in $(seq 1 600); do
    p=$(paths_of "$running")
    [[ $p == *M ]] && break
    sleep 0.05
done
sleep 2.5
r status "$running" >"$out/before_kill.txt"
grep -q "^$running on $cornell: running" "$out/before_kill.txt" ||
    fail "$running ended before it could be killed"
grep -q "^  policy .* (epoch [1-9]" "$out/before_kill.txt" &&
    fail "$running passed its change at $change_at paths before the kill: $(cat "$out/before_kill.txt")"
kill -KILL "$server"
wait "$server" 2>/dev/null || true
# Damage one solve's file among the good ones.
f=$state/solves/$doomed.solve
[ -s "$f" ] || fail "no file for $doomed"
head -c 60 "$f" >"$f.short" && mv "$f.short" "$f"

start_server second
r scenes | grep -q "^$cornell " || fail "scenes: $cornell is gone"
r scenes | grep -q "^$uploaded .*CornellBox-Original" || fail "scenes: $uploaded is gone"
r solves >"$out/solves.txt"
for s in "$running" "$paused" "$finished"; do
    grep -q "^$s " "$out/solves.txt" || fail "solves: $s is gone: $(cat "$out/solves.txt")"
done
grep -q "^$doomed " "$out/solves.txt" && fail "the damaged $doomed was listed"
grep -q "$doomed.solve not restored: checkpoint .*$doomed.solve is truncated" \
    "$out/second.log" || fail "no clear error for $doomed: $(cat "$out/second.log")"
[ -e "$f.corrupt" ] || fail "the damaged file was not set aside"
r status "$paused" | grep -q "^$paused on $uploaded: paused" || fail "$paused is not paused"
r status "$running" >"$out/running.txt"
grep -q "restored from the state directory at [1-9][0-9]* paths (RUNNING)" \
    "$out/running.txt" || fail "$running was not resumed: $(cat "$out/running.txt")"
r result "$finished" --csv "$out/finished.after.csv"
cmp "$out/finished.before.csv" "$out/finished.after.csv" ||
    fail "$finished: the results changed"
r watch "$running" 2>"$out/running.watch" || fail "watch $running"
grep -q "done: path budget reached ($budget paths)" "$out/running.watch" ||
    fail "$running did not finish: $(tail -n 3 "$out/running.watch")"
r result "$running" --csv "$out/resumed.csv"

# The same solve, never stopped.
again=$(r start "$cornell" "${solve_flags[@]}" --paused)
r refine "$again" --policy constant:0.6 --at-paths "$change_at" --resume >/dev/null
r watch "$again" 2>/dev/null || fail "watch $again"
r result "$again" --csv "$out/never_stopped.csv"
cmp "$out/never_stopped.csv" "$out/resumed.csv" ||
    fail "killed and resumed: the CSV differs from a never-stopped solve's"
# Killed before its scheduled change, which the checkpoint kept: it landed at its path.
grep -q "policy constant:0.6 from path $change_at (epoch 1" "$out/running.watch" ||
    fail "the scheduled change did not land: $(cat "$out/running.watch")"
# A damaged file's id is not given again.
[ "$again" != "$doomed" ] || fail "$doomed's id was given again"
kill -TERM "$server"
wait "$server"
echo "ok"
