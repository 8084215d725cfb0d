#!/bin/bash
# radiosity solve --checkpoint (README.md, "Checkpoints"): a solve killed with kill -9
# while it writes checkpoints, then run again with the same flags, writes the same CSV
# bytes as one that never stopped; so does one stopped by its time budget and resumed on
# another thread count. A checkpoint of other options, or a damaged one, is refused with
# exit status 2 and a line naming what is wrong.
#
#   checkpoint_resume.sh RADIOSITY_BIN OUT_DIR
set -euo pipefail
bin=$1
out=$2
rm -rf "$out" && mkdir -p "$out"
flags=(solve builtin:cornell --max-edge 0.15 --paths 3e6 --seed 9)
fail() { echo "FAIL: $*" >&2; exit 1; }

"$bin" "${flags[@]}" --threads 2 --csv "$out/full.csv" >/dev/null 2>&1

# Killed mid-run: checkpoints after every batch, kill -9 once one exists.
"$bin" "${flags[@]}" --threads 1 --csv "$out/killed.csv" --checkpoint "$out/k.ckpt" \
    --checkpoint-interval 0 >/dev/null 2>&1 &
pid=$!
for _ in $(seq 1 300); do
    [ -s "$out/k.ckpt" ] && break
    sleep 0.05
done
[ -s "$out/k.ckpt" ] || fail "no checkpoint was written"
sleep 0.3
kill -0 "$pid" 2>/dev/null || fail "the solve ended before it could be killed"
kill -9 "$pid"
wait "$pid" 2>/dev/null || true
[ ! -e "$out/killed.csv" ] || fail "the killed solve wrote its CSV"
"$bin" "${flags[@]}" --threads 2 --csv "$out/killed.csv" --checkpoint "$out/k.ckpt" \
    >"$out/resumed.txt" 2>&1
grep -q "note: resumed from a checkpoint at [1-9][0-9]* paths" "$out/resumed.txt" ||
    fail "the second run did not resume: $(cat "$out/resumed.txt")"
cmp "$out/full.csv" "$out/killed.csv" || fail "killed and resumed: the CSV differs"

# Stopped by its time budget, resumed on 3 threads.
"$bin" "${flags[@]}" --threads 1 --checkpoint "$out/t.ckpt" --time-budget 0.2 >/dev/null 2>&1
"$bin" "${flags[@]}" --threads 3 --csv "$out/timed.csv" --checkpoint "$out/t.ckpt" \
    >/dev/null 2>&1
cmp "$out/full.csv" "$out/timed.csv" || fail "stopped and resumed: the CSV differs"

# Other options: refused by name.
set +e
msg=$("$bin" solve builtin:cornell --max-edge 0.15 --paths 3e6 --seed 10 \
    --checkpoint "$out/t.ckpt" 2>&1)
rc=$?
set -e
[ "$rc" -eq 2 ] || fail "a checkpoint of another seed: exit status $rc"
echo "$msg" | grep -q "checkpoint $out/t.ckpt was written for another solve (seed is 9 there, 10 here)" ||
    fail "another seed: $msg"

# Damaged: truncated, and one byte changed.
head -c 100 "$out/t.ckpt" >"$out/short.ckpt"
cp "$out/t.ckpt" "$out/flipped.ckpt"
printf '\x55' | dd of="$out/flipped.ckpt" bs=1 seek=200 conv=notrunc status=none
for f in short flipped; do
    set +e
    msg=$("$bin" "${flags[@]}" --checkpoint "$out/$f.ckpt" 2>&1)
    rc=$?
    set -e
    [ "$rc" -eq 2 ] || fail "$f checkpoint: exit status $rc"
    echo "$msg" | grep -qE "radiosity: error: checkpoint $out/$f.ckpt is (truncated|corrupt)" ||
        fail "$f checkpoint: $msg"
done
echo "ok"
