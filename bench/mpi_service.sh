#!/usr/bin/env bash
# The service under mpirun against one process (README.md, "The service under mpirun"):
# the same solve, sent with `radiosity solve --server`, to a radiosity-server of 2 ranks x
# 1 thread and to one of 1 process x 2 threads, alternating, on the Cornell box at 1,093
# and 94,224 patches: the rays/s each reports and their ratio, and each pair's CSVs,
# which must be identical. The ranks run as bench/mpi_scaling.sh's do (bound one to a
# core, spinning while they wait: bench/mpi_bench_common.sh), which measures the offline
# command the same way.
#
#   bench/mpi_service.sh [BUILD_DIR]
#
# Environment: REPEATS (pairs per scene, default 3), SMALL_PATHS (default 5e7),
# LARGE_PATHS (default 2e7).
set -euo pipefail
build=${1:-build}
cli="$build/bin/radiosity"
server="$build/bin/radiosity-server"
here=$(cd "$(dirname "$0")/.." && pwd)
source "$here/bench/mpi_bench_common.sh"
repeats=${REPEATS:-3}
work=$(mktemp -d)
launcher= one=
trap 'mpi_stop; [ -n "$one" ] && kill -TERM "$one";
      wait; rm -rf "$work"' EXIT
address_of() {
  for _ in $(seq 300); do
    grep -q '^listening on ' "$1" 2>/dev/null && { sed -n 's/^listening on //p' "$1"; return; }
    sleep 0.1
  done
  echo "no server started ($1)" >&2
  exit 1
}

mpi_start 2 "$work/mpi.out" "$work/mpi.err" "$server" --listen 127.0.0.1:0 --threads 1
"$server" --listen 127.0.0.1:0 --threads 2 >"$work/one.out" 2>"$work/one.err" &
one=$!
mpi_address=$(address_of "$work/mpi.out")
one_address=$(address_of "$work/one.out")

for scene in "0.05|${SMALL_PATHS:-5e7}" "0.005|${LARGE_PATHS:-2e7}"; do
  edge=${scene%%|*}
  paths=${scene#*|}
  args=(solve builtin:cornell --max-edge "$edge" --paths "$paths" --seed 1)
  : >"$work/ratios"
  for r in $(seq "$repeats"); do
    "$cli" "${args[@]}" --server "$one_address" --csv "$work/one.csv" >"$work/a.out" 2>&1
    "$cli" "${args[@]}" --server "$mpi_address" --csv "$work/two.csv" >"$work/b.out" 2>&1
    cmp -s "$work/one.csv" "$work/two.csv" || { echo "the CSVs differ"; exit 1; }
    a=$(rate "$work/a.out")
    b=$(rate "$work/b.out")
    patches=$(sed -n 's/^scene .*: \([0-9]*\) patches from.*/\1/p' "$work/a.out")
    printf "%s patches, run %d: 1 process x 2 threads %.3g rays/s, 2 ranks x 1 thread %.3g rays/s, ratio %.3f\n" \
      "$patches" "$r" "$a" "$b" "$(echo "$b / $a" | bc -l)"
    echo "$b / $a" | bc -l >>"$work/ratios"
  done
  echo "$patches patches: median ratio (2 ranks x 1 thread) / (1 process x 2 threads) over $repeats pairs: $(median <"$work/ratios")"
done
