#!/usr/bin/env bash
# `mpirun -n K radiosity solve` writes the CSV one process writes, byte for byte, for
# K = 1..4 and 8 ranks (3 to 8 oversubscribed on CI's 2 cores) and 1 or 2 threads per rank:
#   shooting with quasi-random paths (rqmc: blocks carry their randomization), with a
#     budget that ends inside a block;
#   gathering with pseudo-random paths, area starts;
#   radiosity-driven survival for gathering, where the pilot (shooting) ends at a tenth of
#     the budget and the policy and the estimator change there, mid-run;
#   fixed batches of 1,500 paths, so that each batch ends inside a block and the next one
#     continues it (on whichever rank plays that chunk).
# Usage: identical_test.sh RADIOSITY_BIN [K...]   (the rank counts, 1 2 3 4 8 by default)
set -euo pipefail
bin=$1
shift
ranks=("$@")
[ ${#ranks[@]} -gt 0 ] || ranks=(1 2 3 4 8)
here=$(cd "$(dirname "$0")" && pwd)
source "$here/mpi_common.sh"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

cases=(
  "shooting-rqmc|--max-edge 0.1 --paths 30001 --sampler rqmc --seed 11"
  "gathering|--max-edge 0.1 --paths 20000 --estimator gathering --starts area --seed 5"
  "policy-change|--max-edge 0.1 --paths 30000 --estimator gathering --policy radiosity-driven --seed 2"
  "open-blocks|--max-edge 0.1 --paths 12345 --batch-paths 1500 --sampler random --seed 9"
)
failed=0
for c in "${cases[@]}"; do
  name=${c%%|*}
  read -r -a args <<<"${c#*|}"
  "$bin" solve builtin:cornell "${args[@]}" --threads 2 --csv "$work/$name.one.csv" \
    >"$work/$name.one.out" 2>&1
  for k in "${ranks[@]}"; do
    threads=$(( k == 2 ? 2 : 1 ))
    out="$work/$name.$k.csv"
    if ! mpi_run "$k" "$bin" solve builtin:cornell "${args[@]}" --threads "$threads" \
        --csv "$out" >"$work/$name.$k.out" 2>&1; then
      echo "FAIL $name: $k ranks x $threads threads exited nonzero:"
      cat "$work/$name.$k.out"
      failed=1
    elif ! cmp -s "$work/$name.one.csv" "$out"; then
      echo "FAIL $name: $k ranks x $threads threads wrote another CSV than one process"
      failed=1
    elif ! grep -q "MPI: .*$k ranks; [0-9]* reductions\|^$k ranks; [0-9]* reductions" "$work/$name.$k.out"; then
      echo "FAIL $name: $k ranks did not report their reductions"
      cat "$work/$name.$k.out"
      failed=1
    else
      echo "ok $name: $k ranks x $threads threads"
    fi
  done
done
# Rank 0 alone speaks: one summary, whatever the rank count. (mpirun passes on stdout and
# stderr apart, so a line of one may land inside a line of the other.)
most=${ranks[-1]}
summaries=$(grep -c "^scene builtin:cornell" "$work/gathering.$most.out" || true)
if [ "$summaries" != 1 ]; then
  echo "FAIL: $most ranks printed $summaries summaries, not 1"
  failed=1
fi
exit $failed
