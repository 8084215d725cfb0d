#!/usr/bin/env bash
# Bad launches are refused with exit status 2 and a message naming what differs: ranks
# given another seed, another scene (rank 1 subdivided differently), another path budget,
# or one rank alone probing the link (mpirun's MPMD form, one command per rank). No CSV
# is written. (Checkpoints that do not fit are refused in checkpoint_test.sh.)
# Usage: refusal_test.sh RADIOSITY_BIN
set -uo pipefail
bin=$1
here=$(cd "$(dirname "$0")" && pwd)
source "$here/mpi_common.sh"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failed=0

# expect NAME PATTERN -- mpirun arguments...
expect() {
  local name=$1 pattern=$2
  shift 3
  "${MPIEXEC:-mpirun}" --oversubscribe --bind-to none "$@" >"$work/out" 2>&1
  local rc=$?
  if [ $rc -ne 2 ]; then
    echo "FAIL $name: exit status $rc, not 2"
    cat "$work/out"
    failed=1
  elif ! grep -q -- "$pattern" "$work/out"; then
    echo "FAIL $name: no line matching: $pattern"
    cat "$work/out"
    failed=1
  elif [ -e "$work/r.csv" ]; then
    echo "FAIL $name: a refused launch wrote its CSV"
    failed=1
  else
    echo "ok $name"
  fi
  rm -f "$work/r.csv"
}

solve=(solve builtin:cornell --csv "$work/r.csv")
expect seed "refused: seed is 8 on rank 1 (.*), 7 on rank 0" -- \
  -n 1 "$bin" "${solve[@]}" --paths 5000 --seed 7 : \
  -n 1 "$bin" "${solve[@]}" --paths 5000 --seed 8
expect scene "refused: scene is [0-9a-f]* (300 patches) on rank 2 (.*), [0-9a-f]* (19 patches) on rank 0" -- \
  -n 2 "$bin" "${solve[@]}" --paths 5000 : \
  -n 1 "$bin" "${solve[@]}" --paths 5000 --max-edge 0.1
expect budget "refused: path budget is 6000 on rank 1 (.*), 5000 on rank 0" -- \
  -n 1 "$bin" "${solve[@]}" --paths 5000 : -n 1 "$bin" "${solve[@]}" --paths 6000
# The link's probes are collective: a rank that would play them alone would wait forever.
expect probe "refused: --mpi-probe is given on rank 1 (.*), not given on rank 0" -- \
  -n 1 "$bin" "${solve[@]}" --paths 5000 : -n 1 "$bin" "${solve[@]}" --paths 5000 --mpi-probe
exit $failed
