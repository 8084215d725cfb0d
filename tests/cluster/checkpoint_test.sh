#!/usr/bin/env bash
# Checkpoints under MPI (README.md, "Running on many processes (MPI)"): rank 0 writes
# them, and every rank resumes from rank 0's file, on any number of ranks or in one
# process, with the bytes of a solve that never stopped.
#   1. A job checkpointing after every batch loses rank 1 to SIGKILL: it ends with a
#      nonzero status and no CSV. Run again on 3 ranks with the same flags, it resumes
#      from the last checkpoint and writes the CSV of one uninterrupted process.
#   2. A 2-rank job stopped by its time budget resumes in one process, and one process's
#      checkpoint resumes on 2 ranks: the same CSV again.
#   3. A checkpoint of another seed, and a truncated one, are refused with exit status 2
#      and one message from rank 0 naming what is wrong.
# Usage: checkpoint_test.sh RADIOSITY_BIN
set -uo pipefail
bin=$1
here=$(cd "$(dirname "$0")" && pwd)
source "$here/mpi_common.sh"
mpi_scratch
fail() {
  echo "FAIL: $*"
  for f in "$work"/*.out; do [ -e "$f" ] && { echo "--- $f"; cat "$f"; }; done
  exit 1
}

flags=(solve builtin:cornell --max-edge 0.15 --paths 3e6 --seed 9)
"$bin" "${flags[@]}" --threads 2 --csv "$work/full.csv" >"$work/full.out" 2>&1 ||
  fail "the one-process solve failed"

# 1. Killed rank. The ranks carry a mark in their environment, by which rank 1 is found.
mark="RADIOSITY_CHECKPOINT_TEST=$$.$RANDOM"
export "${mark?}"
mpi_start 2 "$work/killed.out" - "$bin" "${flags[@]}" --threads 1 --csv "$work/killed.csv" \
  --checkpoint "$work/k.ckpt" --checkpoint-interval 0
rank1=
for _ in $(seq 300); do
  [ -n "$rank1" ] || rank1=$(mpi_rank_pid "$mark" 1)
  [ -n "$rank1" ] && [ -s "$work/k.ckpt" ] && break
  sleep 0.05
done
[ -n "$rank1" ] || fail "rank 1 of the job did not appear"
[ -s "$work/k.ckpt" ] || fail "rank 0 wrote no checkpoint"
sleep 0.3  # a few batches more
kill -0 "$launcher" 2>/dev/null || fail "the job ended before rank 1 could be killed"
kill -9 "$rank1"
mpi_ended_within 10 || fail "the job still runs 10 s after rank 1 was killed"
wait "$launcher"
rc=$?
launcher=
[ $rc -ne 0 ] || fail "exit status 0 after a rank was killed"
[ ! -e "$work/killed.csv" ] || fail "a job that lost a rank wrote its CSV"
mpi_run 3 "$bin" "${flags[@]}" --threads 1 --csv "$work/killed.csv" \
  --checkpoint "$work/k.ckpt" >"$work/resumed.out" 2>&1 || fail "the resumed job failed"
grep -q "note: resumed from a checkpoint at [1-9][0-9]* paths" "$work/resumed.out" ||
  fail "the second job did not resume"
[ "$(grep -c "note: resumed from a checkpoint" "$work/resumed.out")" -eq 1 ] ||
  fail "more than rank 0 said that it resumed"
cmp -s "$work/full.csv" "$work/killed.csv" ||
  fail "killed, then resumed on 3 ranks: the CSV differs from one process's"
echo "ok killed rank, resumed on 3 ranks"

# 2. From MPI to one process, and back.
mpi_run 2 "$bin" "${flags[@]}" --threads 1 --checkpoint "$work/t.ckpt" --time-budget 0.2 \
  >"$work/timed.out" 2>&1 || fail "the timed job failed"
"$bin" "${flags[@]}" --threads 2 --csv "$work/timed.csv" --checkpoint "$work/t.ckpt" \
  >"$work/timed1.out" 2>&1 || fail "resuming in one process failed"
grep -q "note: resumed from a checkpoint" "$work/timed1.out" || fail "one process did not resume"
cmp -s "$work/full.csv" "$work/timed.csv" ||
  fail "stopped on 2 ranks, resumed in one process: the CSV differs"
"$bin" "${flags[@]}" --threads 1 --checkpoint "$work/o.ckpt" --time-budget 0.2 \
  >"$work/one.out" 2>&1 || fail "the timed one-process solve failed"
mpi_run 2 "$bin" "${flags[@]}" --threads 1 --csv "$work/back.csv" --checkpoint "$work/o.ckpt" \
  >"$work/back.out" 2>&1 || fail "resuming on 2 ranks failed"
cmp -s "$work/full.csv" "$work/back.csv" ||
  fail "stopped in one process, resumed on 2 ranks: the CSV differs"
echo "ok from 2 ranks to one process and back"

# 3. Checkpoints that do not fit.
other=(solve builtin:cornell --max-edge 0.15 --paths 3e6 --seed 7)
head -c 100 "$work/t.ckpt" >"$work/short.ckpt"
check_refused() {  # NAME PATTERN CHECKPOINT SOLVE_ARGS...
  local name=$1 pattern=$2 ckpt=$3
  shift 3
  mpi_run 2 "$bin" "$@" --threads 1 --csv "$work/r.csv" --checkpoint "$ckpt" \
    >"$work/refused.out" 2>&1
  local rc=$?
  [ $rc -eq 2 ] || fail "$name: exit status $rc, not 2"
  [ "$(grep -c -- "$pattern" "$work/refused.out")" -eq 1 ] ||
    fail "$name: not one line matching: $pattern"
  [ ! -e "$work/r.csv" ] || fail "$name: a refused job wrote its CSV"
  echo "ok $name"
}
check_refused "another solve's checkpoint" \
  "radiosity: error: checkpoint $work/t.ckpt was written for another solve (seed is 9 there, 7 here)" \
  "$work/t.ckpt" "${other[@]}"
check_refused "a truncated checkpoint" "radiosity: error: checkpoint $work/short.ckpt is truncated" \
  "$work/short.ckpt" "${flags[@]}"
echo ok
