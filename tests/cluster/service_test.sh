#!/usr/bin/env bash
# radiosity-server under `mpirun -n 2` streams the numbers of one process
# (README.md, "The service under mpirun"):
#   - `radiosity solve --server` against the 2-rank server writes the CSV of an offline
#     solve with the same seed and budget: a built-in scene, an uploaded OBJ, adaptive
#     elements, and gathering with the radiosity-driven policy;
#   - service_compare.py sends the same requests to the 2-rank server and to a one-process
#     server: a solve that changes policy, pauses, is given a walk change while paused and
#     resumes streams the same per-patch numbers at every boundary both streamed, with the
#     same epochs; two solves at once on the 2 ranks each equal their one-process solve;
#     a cancel, a scene's deletion and an unknown id leave the 2-rank server serving;
#   - SIGTERM to rank 0 stops the job gracefully: every rank exits, status 0, and no rank
#     logged an error;
#   - with rank 1 killed (SIGKILL) the job ends, and started again on its state directory
#     the server goes on from the solve's last checkpoint to the one-process CSV.
# Usage: service_test.sh SERVER_BIN RADIOSITY_BIN PYTHONPATH
set -uo pipefail
server=$1 cli=$2 pythonpath=$3
here=$(cd "$(dirname "$0")" && pwd)
source "$here/mpi_common.sh"
mpi_scratch
one=
marks=()
# At exit, whatever still runs: every rank of the jobs started (found by their marks; a
# launcher killed outright leaves its ranks behind), the launcher, the one-process server.
cleanup() {
  local m r p
  for m in "${marks[@]}"; do
    for r in 0 1; do
      p=$(mpi_rank_pid "$m" "$r" radiosity-server)
      [ -n "$p" ] && kill -9 "$p" 2>/dev/null
    done
  done
  mpi_stop
  [ -n "$one" ] && kill -9 "$one" 2>/dev/null
  rm -rf "$work"
}
trap cleanup EXIT

if ! /usr/bin/python3 -c 'import grpc, numpy' 2>/dev/null ||
   [ ! -d "$pythonpath/radiosity_client" ]; then
  if [ "${RADIOSITY_REQUIRE_PYTHON:-0}" = 1 ]; then
    echo "FAIL: the test needs python3-grpcio, python3-numpy and the built Python client"
    exit 1
  fi
  echo "SKIPPED: no Python client (python3-grpcio, python3-numpy, $pythonpath)"
  exit 77
fi

# Waits for "listening on HOST:PORT" in file $1 from process $2; prints HOST:PORT.
address_of() {
  for _ in $(seq 300); do
    if grep -q '^listening on ' "$1" 2>/dev/null; then
      sed -n 's/^listening on //p' "$1" | head -1
      return 0
    fi
    kill -0 "$2" 2>/dev/null || return 1
    sleep 0.1
  done
  return 1
}

mark="RADIOSITY_SERVICE_TEST=$$.$RANDOM"
export "${mark?}"
marks+=("$mark")
mpi_start 2 "$work/mpi.out" "$work/mpi.err" "$server" --listen 127.0.0.1:0 --threads 1
"$server" --listen 127.0.0.1:0 --threads 2 >"$work/one.out" 2>"$work/one.err" &
one=$!
if ! mpi_address=$(address_of "$work/mpi.out" "$launcher"); then
  echo "FAIL: the 2-rank server did not start"
  cat "$work/mpi.out" "$work/mpi.err"
  exit 1
fi
if ! one_address=$(address_of "$work/one.out" "$one"); then
  echo "FAIL: the one-process server did not start"
  cat "$work/one.err"
  exit 1
fi
echo "2 ranks on $mpi_address, one process on $one_address"
status=0

# 1. The offline command's CSV, from the 2 ranks.
flags=(--max-edge 0.1 --paths 300000 --seed 7)
"$cli" solve builtin:cornell "${flags[@]}" --threads 2 --csv "$work/offline.csv" >/dev/null 2>&1
"$cli" solve builtin:cornell "${flags[@]}" --server "$mpi_address" --csv "$work/mpi.csv" \
  >/dev/null 2>"$work/remote.err"
# An uploaded OBJ and its MTL too: the other rank builds it from the files rank 0 got.
obj="$here/../data/cornell8.obj"
obj_flags=(--paths 200000 --seed 3)
"$cli" solve "$obj" "${obj_flags[@]}" --threads 2 --csv "$work/offline_obj.csv" >/dev/null 2>&1
"$cli" solve "$obj" "${obj_flags[@]}" --server "$mpi_address" --csv "$work/mpi_obj.csv" \
  >/dev/null 2>>"$work/remote.err"
# Adaptive elements (refined at fixed path counts, on the scene's grouped version), and
# gathering with the radiosity-driven policy (a shooting pilot, then a change of policy
# and estimator).
more=("adaptive|--adaptive --paths 300000 --seed 2"
      "radiosity-driven|--estimator gathering --policy radiosity-driven --paths 300000 --seed 4")
for case in "${more[@]}"; do
  name=${case%%|*}
  read -r -a case_flags <<<"${case#*|}"
  "$cli" solve builtin:cornell "${case_flags[@]}" --threads 2 --csv "$work/offline_$name.csv" \
    >/dev/null 2>&1
  "$cli" solve builtin:cornell "${case_flags[@]}" --server "$mpi_address" \
    --csv "$work/mpi_$name.csv" >/dev/null 2>>"$work/remote.err"
done
same=1
for name in "" _obj _adaptive _radiosity-driven; do
  [ -s "$work/offline$name.csv" ] && cmp -s "$work/offline$name.csv" "$work/mpi$name.csv" ||
    { same=0; echo "FAIL: solve --server on 2 ranks differs from the offline CSV (${name:-builtin})"; }
done
if [ "$same" = 1 ]; then
  echo "solve --server on 2 ranks: the offline CSVs, byte for byte, for a built-in scene," \
       "an uploaded OBJ, adaptive elements and the radiosity-driven policy ($SECONDS s in)"
else
  cat "$work/remote.err"
  status=1
fi

# 2. The same requests to both servers.
if ! PYTHONPATH="$pythonpath" /usr/bin/python3 "$here/service_compare.py" \
     "$mpi_address" "$one_address"; then
  status=1
fi
echo "($SECONDS s in)"

# 3. A graceful stop: SIGTERM to rank 0 ends every rank.
rank0=$(mpi_rank_pid "$mark" 0 radiosity-server)
rank1=$(mpi_rank_pid "$mark" 1 radiosity-server)
if [ -z "$rank0" ] || [ -z "$rank1" ]; then
  echo "FAIL: the ranks of the 2-rank server were not found"
  status=1
else
  kill -TERM "$rank0"
  if ! mpi_ended_within 15; then
    echo "FAIL: the 2-rank server still runs 15 s after SIGTERM to rank 0"
    status=1
  else
    wait "$launcher"
    rc=$?
    launcher=
    if [ "$rc" != 0 ] || kill -0 "$rank1" 2>/dev/null; then
      echo "FAIL: after SIGTERM to rank 0 the job ended with status $rc"
      status=1
    else
      echo "SIGTERM to rank 0: both ranks ended, status 0 ($SECONDS s in)"
    fi
  fi
fi
# 4. A rank killed: the job ends; the server started again on its state directory goes
#    on from the solve's last checkpoint and ends with the one-process result.
restart_flags=(--listen 127.0.0.1:0 --threads 1 --state-dir "$work/state")
mark2="RADIOSITY_SERVICE_KILL_TEST=$$.$RANDOM"
export "${mark2?}"
marks+=("$mark2")
mpi_start 2 "$work/kill.out" "$work/kill.err" "$server" "${restart_flags[@]}"
start_flags=(--max-edge 0.1 --paths 2500000 --seed 13 --batch-paths 16384)
if ! kill_address=$(address_of "$work/kill.out" "$launcher"); then
  echo "FAIL: the 2-rank server with a state directory did not start"
  cat "$work/kill.err"
  exit 1
fi
killed_id=$("$cli" start builtin:cornell "${start_flags[@]}" --server "$kill_address" | head -1)
alone_id=$("$cli" start builtin:cornell "${start_flags[@]}" --server "$one_address" | head -1)
# Well into the solve, after a checkpoint with paths in it (one every 2 s while it runs).
for _ in $(seq 100); do
  "$cli" status "$killed_id" --server "$kill_address" 2>/dev/null |
    grep -qE 'paths [1-9]' && break
  sleep 0.1
done
sleep 2.5
kill -9 "$(mpi_rank_pid "$mark2" 1 radiosity-server)"
if ! mpi_ended_within 10; then
  echo "FAIL: the 2-rank server still runs 10 s after rank 1 was killed"
  status=1
else
  wait "$launcher"
  echo "rank 1 killed: the job ended (status $?, $SECONDS s in)"
fi
mpi_start 2 "$work/again.out" "$work/again.err" "$server" "${restart_flags[@]}"
if ! again_address=$(address_of "$work/again.out" "$launcher"); then
  echo "FAIL: the 2-rank server did not start again on its state directory"
  cat "$work/again.err"
  exit 1
fi
"$cli" watch "$killed_id" --server "$again_address" >/dev/null 2>&1
"$cli" watch "$alone_id" --server "$one_address" >/dev/null 2>&1
"$cli" result "$killed_id" --server "$again_address" --csv "$work/resumed.csv" >/dev/null
"$cli" result "$alone_id" --server "$one_address" --csv "$work/alone.csv" >/dev/null
resumed_at=$("$cli" status "$killed_id" --server "$again_address" |
             grep -o 'restored from the state directory at [0-9]* paths' | grep -o '[0-9]* paths')
if [ -n "$resumed_at" ] && [ "$resumed_at" != "0 paths" ] && [ -s "$work/alone.csv" ] &&
   cmp -s "$work/resumed.csv" "$work/alone.csv"; then
  echo "started again after the kill: resumed at $resumed_at, the one-process CSV" \
       "($SECONDS s in)"
else
  echo "FAIL: the solve started again after the kill (resumed at '${resumed_at}') does" \
       "not end with the one-process CSV"
  status=1
fi
# SIGTERM to the launcher: it passes it on, and every rank ends (the launcher's own status
# is 1 after a signal).
kill -TERM "$launcher"
wait "$launcher"
launcher=
for r in 0 1; do
  if [ -n "$(mpi_rank_pid "$mark2" "$r" radiosity-server)" ]; then
    echo "FAIL: rank $r still runs after SIGTERM to the launcher"
    status=1
  fi
done
kill -TERM "$one" 2>/dev/null && wait "$one"
one=
if grep -E ' (error|critical) ' "$work/mpi.err" "$work/again.err"; then
  echo "FAIL: the 2-rank server logged errors"
  status=1
fi
if [ "$status" != 0 ]; then
  echo "--- the 2-rank server's log"
  cat "$work/mpi.err"
fi
exit "$status"
