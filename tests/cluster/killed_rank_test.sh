#!/usr/bin/env bash
# A rank killed with SIGKILL mid-solve ends the job with a nonzero exit status and a
# message naming the rank that died, within seconds: the other ranks, waiting for its
# parts in a collective call, do not hang.
# Usage: killed_rank_test.sh RADIOSITY_BIN
set -uo pipefail
bin=$1
here=$(cd "$(dirname "$0")" && pwd)
source "$here/mpi_common.sh"
mpi_scratch

# A solve far longer than the test: a budget of 10^10 paths. Its ranks carry a mark in
# their environment (mpirun passes the environment on), by which rank 1 is found below.
mark="RADIOSITY_KILL_TEST=$$.$RANDOM"
export "${mark?}"
mpi_start 2 "$work/out" - "$bin" solve builtin:cornell --paths 1e10 --threads 1 \
  --csv "$work/k.csv"

rank1=
for _ in $(seq 100); do
  rank1=$(mpi_rank_pid "$mark" 1)
  [ -n "$rank1" ] && break
  sleep 0.1
done
if [ -z "$rank1" ]; then
  echo "FAIL: rank 1 of the job did not appear"
  cat "$work/out"
  exit 1
fi
sleep 1  # well into the solve: batches are being reduced
kill -9 "$rank1"
killed_at=$(date +%s.%N)

# The job must end by itself within 10 s.
if ! mpi_ended_within 10; then
  echo "FAIL: the job still runs 10 s after rank 1 was killed (a hang)"
  cat "$work/out"
  exit 1
fi
wait "$launcher"
rc=$?
launcher=
seconds=$(echo "$(date +%s.%N) - $killed_at" | bc)
echo "the job ended ${seconds} s after rank 1 was killed, exit status $rc"
cat "$work/out"
if [ $rc -eq 0 ]; then
  echo "FAIL: exit status 0 after a rank was killed"
  exit 1
fi
if ! grep -q "rank 1 .*signal 9 (Killed)" "$work/out"; then
  echo "FAIL: no message saying that a rank was killed"
  exit 1
fi
if [ -e "$work/k.csv" ]; then
  echo "FAIL: a CSV was written by a job that lost a rank"
  exit 1
fi
echo ok
