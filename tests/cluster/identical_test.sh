#!/usr/bin/env bash
# `mpirun -n K radiosity solve` writes the CSV one process writes, byte for byte, for
# K = 1..4 and 8 ranks (3 to 8 oversubscribed on CI's 2 cores) and 1 or 2 threads per rank:
#   shooting with quasi-random paths (rqmc: blocks carry their randomization), with a
#     budget that ends inside a block;
#   gathering with pseudo-random paths, area starts;
#   radiosity-driven survival for gathering, where the pilot (shooting) ends at a tenth of
#     the budget and the policy and the estimator change there, mid-run;
#   fixed batches of 1,500 paths, so that each batch ends inside a block and the next one
#     continues it (on whichever rank plays that chunk);
#   the same with fixed batches of 600 paths, so that the owners' ranges are cut by load
#     after the pilot's 4th batch and again 4 batches after the walks change;
#   a target error that stops the solve: the ranks' error, summed owner after owner,
#     must be one process's to the bit for the solve to stop at the same batch;
#   the same open blocks all-gathered (--mpi-reduce all), and adaptive elements, which
#     auto reduces all-gathered too.
# Both open-block cases probe the link too (--mpi-probe): its messages between the
# batches must change no byte, and on K > 1 ranks their 9 reductions make one small and
# one large probe, which the report counts.
# The other cases reduce by owner (auto): each rank merges only its patches' entries, the
# owners' ranges are cut by load after the 4th reduction, and the outputs come from the
# estimate gathered to rank 0. The report line names the reduction used and, on K > 1
# ranks, the last rank's own costs (gathered to rank 0).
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
  "recut|--max-edge 0.1 --paths 30000 --estimator gathering --policy radiosity-driven --batch-paths 600 --seed 2"
  "open-blocks|--max-edge 0.1 --paths 12345 --batch-paths 1500 --sampler random --seed 9 --mpi-probe"
  "target-error|--max-edge 0.1 --paths 1e6 --target-error 0.03 --batch-paths 2000 --seed 4"
  "all-gathered|--max-edge 0.1 --paths 12345 --batch-paths 1500 --sampler random --seed 9 --mpi-reduce all --mpi-probe"
  "adaptive|--paths 20000 --adaptive --seed 3"
)
# The summary's reported error, as printed (to its 4 significant digits).
reported_error() { grep -o "relative standard error [0-9.e+-]*" "$1" || echo "none"; }
failed=0
for c in "${cases[@]}"; do
  name=${c%%|*}
  read -r -a args <<<"${c#*|}"
  "$bin" solve builtin:cornell "${args[@]}" --threads 2 --csv "$work/$name.one.csv" \
    >"$work/$name.one.out" 2>&1
  case "$name" in
    all-gathered|adaptive) reduction="all-gathered" ;;
    *) reduction="by owner" ;;
  esac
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
    elif [ "$(reported_error "$work/$name.$k.out")" != "$(reported_error "$work/$name.one.out")" ]; then
      echo "FAIL $name: $k ranks reported the error $(reported_error "$work/$name.$k.out"), one process $(reported_error "$work/$name.one.out")"
      failed=1
    elif [ "$k" -gt 1 ] && ! grep -q "; rank $((k - 1)) per reduction: [0-9.e+-]* ms packing its parts, [0-9.e+-]* ms waiting" "$work/$name.$k.out"; then
      # Every rank's own costs, gathered to rank 0 for the report.
      echo "FAIL $name: $k ranks did not report the last rank's packing and waits"
      cat "$work/$name.$k.out"
      failed=1
    elif [ "$k" -gt 1 ] && [[ " ${args[*]} " == *" --mpi-probe "* ]] &&
        ! grep -q "; probes of the link (1 of 8 bytes from each other rank, 1 of 8 MiB from all, [0-9.e+-]* ms in all): \(alpha [0-9.e+-]* ms, B [0-9.e+-]* GB/s; transfers measured / predicted by alpha + S / B: median [0-9.e+-]*, [0-9]* of [0-9]* within 25%\|no fit\)" "$work/$name.$k.out"; then
      # The fit may be missing only where the large probe's median was not above the small
      # one's, which an oversubscribed rank's wait can make so.
      echo "FAIL $name: $k ranks did not report one small and one large probe"
      cat "$work/$name.$k.out"
      failed=1
    elif ! grep -q "reductions ($reduction)" "$work/$name.$k.out"; then
      echo "FAIL $name: $k ranks did not reduce $reduction"
      cat "$work/$name.$k.out"
      failed=1
    elif [ "$name" = open-blocks ] && [ "$k" -gt 1 ] &&
        ! grep -q "ranges cut by load 1 time (" "$work/$name.$k.out"; then
      # Its 9 batches cut the owners' ranges by load after the 4th, mid-solve.
      echo "FAIL $name: $k ranks did not cut the owners' ranges by load once"
      cat "$work/$name.$k.out"
      failed=1
    elif [ "$name" = recut ] && [ "$k" -gt 1 ] &&
        ! grep -q "ranges cut by load 2 times (" "$work/$name.$k.out"; then
      echo "FAIL $name: $k ranks did not cut the owners' ranges again after the walks changed"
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
