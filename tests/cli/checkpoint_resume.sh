#!/bin/bash
# radiosity solve --checkpoint (README.md, "Checkpoints"): a solve killed with kill -9
# while it writes checkpoints, then run again with the same flags, writes the same CSV
# bytes as one that never stopped; so does one stopped by its time budget and resumed on
# another thread count. A checkpoint of other options, or a damaged one, is refused with
# exit status 2 and a line naming what is wrong. With --adaptive the same for a solve on
# adaptive elements, whose checkpoints hold the mesh: the element CSV and the leaf mesh's
# PLY are compared, and another element budget is refused by name.
#
#   checkpoint_resume.sh RADIOSITY_BIN OUT_DIR [--adaptive]
set -euo pipefail
bin=$1
out=$2
adaptive=${3:-}
rm -rf "$out" && mkdir -p "$out"
if [ "$adaptive" = --adaptive ]; then
    flags=(solve builtin:cornell --adaptive --max-patches 2000 --paths 3e6 --seed 9)
    other=(solve builtin:cornell --adaptive --max-patches 3000 --paths 3e6 --seed 9)
    differs="element budget is 2000 there, 3000 here"
    kill_after=1.5  # past several refinement passes
else
    flags=(solve builtin:cornell --max-edge 0.15 --paths 3e6 --seed 9)
    other=(solve builtin:cornell --max-edge 0.15 --paths 3e6 --seed 10)
    differs="seed is 9 there, 10 here"
    kill_after=0.3
fi
fail() { echo "FAIL: $*" >&2; exit 1; }
# The files a run writes (NAME.csv, and with --adaptive NAME.ply), and their comparison.
outputs() {
    echo --csv "$out/$1.csv"
    [ -z "$adaptive" ] || echo --ply "$out/$1.ply"
}
same() {  # NAME NAME WHAT
    cmp "$out/$1.csv" "$out/$2.csv" || fail "$3: the CSV differs"
    [ -z "$adaptive" ] || cmp "$out/$1.ply" "$out/$2.ply" || fail "$3: the PLY differs"
}

"$bin" "${flags[@]}" --threads 2 $(outputs full) >/dev/null 2>&1

# Killed mid-run: checkpoints after every batch, kill -9 once one exists.
"$bin" "${flags[@]}" --threads 1 $(outputs killed) --checkpoint "$out/k.ckpt" \
    --checkpoint-interval 0 >/dev/null 2>&1 &
pid=$!
for _ in $(seq 1 300); do
    [ -s "$out/k.ckpt" ] && break
    sleep 0.05
done
[ -s "$out/k.ckpt" ] || fail "no checkpoint was written"
sleep "$kill_after"
kill -0 "$pid" 2>/dev/null || fail "the solve ended before it could be killed"
kill -9 "$pid"
wait "$pid" 2>/dev/null || true
[ ! -e "$out/killed.csv" ] || fail "the killed solve wrote its CSV"
"$bin" "${flags[@]}" --threads 2 $(outputs killed) --checkpoint "$out/k.ckpt" \
    >"$out/resumed.txt" 2>&1
grep -q "note: resumed from a checkpoint at [1-9][0-9]* paths" "$out/resumed.txt" ||
    fail "the second run did not resume: $(cat "$out/resumed.txt")"
same full killed "killed and resumed"

# Stopped by its time budget, resumed on 3 threads.
"$bin" "${flags[@]}" --threads 1 --checkpoint "$out/t.ckpt" --time-budget 0.2 >/dev/null 2>&1
"$bin" "${flags[@]}" --threads 3 $(outputs timed) --checkpoint "$out/t.ckpt" \
    >/dev/null 2>&1
same full timed "stopped and resumed"

# Other options: refused by name.
set +e
msg=$("$bin" "${other[@]}" --checkpoint "$out/t.ckpt" 2>&1)
rc=$?
set -e
[ "$rc" -eq 2 ] || fail "a checkpoint of other options: exit status $rc"
echo "$msg" | grep -q "checkpoint $out/t.ckpt was written for another solve ($differs)" ||
    fail "other options: $msg"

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
