#!/usr/bin/env bash
# One solve on one process against the same solve on two MPI ranks (README.md, "Running
# on many processes (MPI)"): rays/s of 1 rank x 2 threads and of 2 ranks x 1 thread,
# side by side, alternating, on the Cornell box at 1,093 and 94,224 patches, and what the
# 2-rank runs' reductions cost (bytes received per rank, milliseconds per reduction and
# of it in the transfer). Each pair's CSVs are compared too: they must be identical.
#
#   bench/mpi_scaling.sh [BUILD_DIR]
#
# Environment: REPEATS (pairs per scene, default 3), SMALL_PATHS (default 1e7),
# LARGE_PATHS (default 4e6).
set -euo pipefail
build=${1:-build}
bin="$build/bin/radiosity"
here=$(cd "$(dirname "$0")/.." && pwd)
source "$here/tests/cluster/mpi_common.sh"
repeats=${REPEATS:-3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# rays/s from the summary's "wall time ... (walks), ..., R rays/s" (R as 6.55M or 912k).
rate() {
  sed -n 's/^wall time .* \([0-9.]*\)\([kMG]\)\{0,1\} rays\/s$/\1 \2/p' "$1" |
    awk '{m = $2 == "k" ? 1e3 : $2 == "M" ? 1e6 : $2 == "G" ? 1e9 : 1; printf "%.0f", $1 * m}'
}

median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }

for scene in "0.05|${SMALL_PATHS:-1e7}" "0.005|${LARGE_PATHS:-4e6}"; do
  edge=${scene%%|*}
  paths=${scene#*|}
  args=(solve builtin:cornell --max-edge "$edge" --paths "$paths" --seed 1)
  : >"$work/ratios"
  : >"$work/notes"
  for r in $(seq "$repeats"); do
    "$bin" "${args[@]}" --threads 2 --csv "$work/one.csv" >"$work/one.out" 2>&1
    mpi_run 2 "$bin" "${args[@]}" --threads 1 --csv "$work/two.csv" >"$work/two.out" 2>&1
    cmp -s "$work/one.csv" "$work/two.csv" || { echo "the CSVs differ"; exit 1; }
    one=$(rate "$work/one.out")
    two=$(rate "$work/two.out")
    patches=$(sed -n 's/^scene .*: \([0-9]*\) patches from.*/\1/p' "$work/one.out")
    note=$(grep -o "[0-9]* reductions.*" "$work/two.out")
    printf "%s patches, run %d: 1 rank x 2 threads %.3g rays/s, 2 ranks x 1 thread %.3g rays/s, ratio %.3f; %s\n" \
      "$patches" "$r" "$one" "$two" "$(echo "$two / $one" | bc -l)" "$note"
    echo "$two / $one" | bc -l >>"$work/ratios"
  done
  echo "$patches patches: median ratio (2 ranks x 1 thread) / (1 rank x 2 threads) over $repeats pairs: $(median <"$work/ratios")"
done
