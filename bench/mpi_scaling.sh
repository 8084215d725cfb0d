#!/usr/bin/env bash
# One solve on one process against the same solve on two MPI ranks (README.md, "Running
# on many processes (MPI)"): rays/s of 1 rank x 2 threads and of 2 ranks x 1 thread,
# side by side, alternating, on the Cornell box at 1,093 and 94,224 patches, and what the
# 2-rank runs' reductions cost (bytes received per rank, milliseconds per reduction and
# of it in the transfer), for both reductions (--mpi-reduce owner, the default, and all),
# each run beside the same one-process run. Each pair's CSVs are compared too: they must
# be identical. Last, the bytes each rank receives per reduction at 2, 3 and 4 ranks,
# both ways.
#
#   bench/mpi_scaling.sh [BUILD_DIR]
#
# Environment: REPEATS (pairs per scene, default 3), SMALL_PATHS (default 5e7, about 15 s
# a run here), LARGE_PATHS (default 2e7, about 13 s), SCENES ("small large", or one of
# them), MODES ("owner all", or one), BYTES (1: the bytes at 2, 3 and 4 ranks; 0 skips
# them). In every other pair the 2-rank runs come first, so that a machine slowing or
# speeding up through the script favours neither side of the ratios. Runs this long weigh
# a job's one-time costs little: its first batches are short (automatic batches grow
# 8-fold per batch to 0.2 s), and its exchange buffers grow to a batch's parts there,
# touching pages for the first time, which on this VM cost about 11 us a 4 KiB page (2.9 ms
# per MB, against 0.05 ms to write it again; the buffers now ask for 2 MiB pages,
# cluster.h). With 1e7 paths (3.5 s) the ratio was 0.80. The 2
# ranks are bound one to a core, and Open MPI's waiting ranks spin rather than yield
# (mpi_yield_when_idle 0: 2 ranks on 2 cores are not oversubscribed): unbound, or yielding
# as under --oversubscribe, every collective call took about 8 ms here. Large messages go
# through Open MPI's shared-memory buffers, not the single copy of CMA
# (btl_vader_single_copy_mechanism none; set SINGLE_COPY=cma for Open MPI's default): on
# this VM an all-gather of 16 MB per rank took 3.6 ms that way against 5.6 ms.
set -euo pipefail
build=${1:-build}
bin="$build/bin/radiosity"
here=$(cd "$(dirname "$0")/.." && pwd)
source "$here/bench/mpi_bench_common.sh"
repeats=${REPEATS:-3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# The model's latency and bandwidth for each of the two exchanges (mpi_exchange_bench:
# MPI_Allgatherv for --mpi-reduce all, point-to-point messages for owner), measured just
# before each 2-rank run, to predict that run's transfer time from its bytes: t = alpha +
# (S / 2) / B for S bytes received per rank, about half of them the other rank's. Measured
# once at the start instead, B was up to a third off the runs' own rates minutes later:
# this VM's memory bandwidth wanders as much (5.8 to 7.7 GB/s at 16 MB per rank). It is
# also run once first, so that the log shows every size's time. The 2-rank runs also
# probe the link themselves (--mpi-probe: a plain exchange of 8 bytes or 8 MiB after every
# 4th reduction, from buffers the walks leave cold), and the same model with the probes'
# alpha and B is checked against every one of their reductions.
model() { # EXCHANGE FIELD: alpha (ms) or B (GB/s) of the exchange's fit
  sed -n "s/^model ($1): alpha \([0-9.e+-]*\) ms, B \([0-9.e+-]*\) GB.*/\\$2/p" "$work/model.$mode"
}
mpi_run 2 "$build/bin/mpi_exchange_bench" 15

modes=(${MODES:-owner all})
# The one-process run of the scene in args: its rays/s and patch count.
one_run() {
  "$bin" "${args[@]}" --threads 2 --csv "$work/one.csv" >"$work/one.out" 2>&1
  one=$(rate "$work/one.out")
  patches=$(sed -n 's/^scene .*: \([0-9]*\) patches from.*/\1/p' "$work/one.out")
}
for scene in ${SCENES:-small large}; do
  case $scene in
    small) edge=0.05 paths=${SMALL_PATHS:-5e7} ;;
    large) edge=0.005 paths=${LARGE_PATHS:-2e7} ;;
    *) echo "SCENES: small or large, not $scene" >&2; exit 2 ;;
  esac
  args=(solve builtin:cornell --max-edge "$edge" --paths "$paths" --seed 1)
  : >"$work/ratios.owner"
  : >"$work/ratios.all"
  : >"$work/shares"
  : >"$work/model_ratios.owner"
  : >"$work/model_ratios.all"
  : >"$work/probe_ratios.owner"
  : >"$work/probe_ratios.all"
  for r in $(seq "$repeats"); do
    # The two reductions, by owner (the default) and all-gathered, each beside the same
    # one-process run, played before them in odd pairs and after them in even ones.
    ((r % 2 == 1)) && one_run
    for mode in "${modes[@]}"; do
      mpi_run 2 "$build/bin/mpi_exchange_bench" 15 >"$work/model.$mode"
      mpi_run 2 "$bin" "${args[@]}" --threads 1 --mpi-reduce "$mode" --mpi-probe \
        --csv "$work/two.$mode.csv" >"$work/two.$mode.out" 2>&1
    done
    ((r % 2 == 0)) && one_run
    for mode in "${modes[@]}"; do
      cp "$work/two.$mode.out" "$work/two.out"
      cmp -s "$work/one.csv" "$work/two.$mode.csv" || { echo "the CSVs differ ($mode)"; exit 1; }
      two=$(rate "$work/two.out")
      exchange=$([ "$mode" = owner ] && echo point-to-point || echo allgatherv)
      alpha_ms=$(model "$exchange" 1)
      gbps=$(model "$exchange" 2)
      note=$(grep -o "[0-9]* reductions.*" "$work/two.out")
      mb=$(sed -n 's/.* reductions ([a-z -]*) of the batches. parts, \([0-9.e+-]*\) MB received.*/\1/p' "$work/two.out")
      transfer=$(sed -n 's/.*ms per reduction (\([0-9.e+-]*\) ms of it in the transfer.*/\1/p' "$work/two.out")
      rate_gbps=$(sed -n 's/.*; median \([0-9.e+-]*\) GB\/s from the other ranks.*/\1/p' "$work/two.out")
      predicted=$(awk -v a="$alpha_ms" -v b="$gbps" -v mb="$mb" 'BEGIN {printf "%.3g", a + mb / 2 / b}')
      # A reduction's transfer of S bytes from the other rank takes S / rate; the model
      # says alpha + S / B, and alpha is microseconds against milliseconds: measured /
      # predicted is B / rate for the median reduction.
      median_ratio=$(awk -v b="$gbps" -v r="$rate_gbps" 'BEGIN {printf "%.2f", b / r}')
      # The same model with alpha and B from the solve's own probes (--mpi-probe): the
      # median over its reductions of measured / (alpha + S / B), as the report gives it.
      probe_ratio=$(sed -n 's/.*transfers measured \/ predicted by alpha + S \/ B: median \([0-9.e+-]*\),.*/\1/p' "$work/two.out")
      printf "%s patches, run %d, --mpi-reduce %s: 1 rank x 2 threads %.3g rays/s, 2 ranks x 1 thread %.3g rays/s, ratio %.3f; %s; model (alpha %s ms, B %s GB/s just before): mean transfer %s ms predicted, %s ms measured; median reduction measured / predicted %s (by the micro-benchmark), %s (by the solve's probes)\n" \
        "$patches" "$r" "$mode" "$one" "$two" "$(echo "$two / $one" | bc -l)" "$note" "$alpha_ms" "$gbps" "$predicted" "$transfer" "$median_ratio" "${probe_ratio:-none}"
      echo "$median_ratio" >>"$work/model_ratios.$mode"
      [ -z "$probe_ratio" ] || echo "$probe_ratio" >>"$work/probe_ratios.$mode"
      echo "$two / $one" | bc -l >>"$work/ratios.$mode"
      # What being one of two cost each rank beyond one process's work, from its timers
      # (the report's "packing, waits and exchange" per rank), and the largest of the two.
      sed -n 's/.*packing, waits and exchange \([0-9.e+-]*\)% of its.*packing, waits and exchange \([0-9.e+-]*\)% of its.*/\1 \2/p' \
        "$work/two.out" | awk -v m="$mode" '{print m, ($1 > $2 ? $1 : $2)}' >>"$work/shares"
    done
  done
  # The range of the ratios in FILE and how many are within 25%.
  spread() { sort -g "$1" | awk 'NR == 1 {lo = $1} {hi = $1; if ($1 >= 0.75 && $1 <= 1.25) ++n} END {printf "%s-%s, %d of %d within 25%%", lo, hi, n, NR}'; }
  for mode in "${modes[@]}"; do
    echo "$patches patches, --mpi-reduce $mode: median ratio (2 ranks x 1 thread) / (1 rank x 2 threads) over $repeats pairs: $(median <"$work/ratios.$mode" | xargs printf %.3f); the busier rank's packing, waits and exchange, median: $(awk -v m="$mode" '$1 == m {print $2}' "$work/shares" | median)% of its solve; transfer measured / predicted $(spread "$work/model_ratios.$mode") by the micro-benchmark, $(spread "$work/probe_ratios.$mode") by the solves' probes"
  done
done
[ "${BYTES:-1}" = 1 ] || exit 0

# What each rank receives per reduction as the ranks grow (fixed batches, so the bytes do
# not depend on the clock; 3 and 4 ranks are oversubscribed here, so only the bytes
# count): all-gathered, every rank receives every part; by owner, its share of the
# entries and every part's header, and the largest owner's share of the entries before
# and after the owners' ranges were cut by load (after the first 4 reductions).
args=(solve builtin:cornell --max-edge 0.005 --paths 2e6 --batch-paths 2e5 --seed 1 --threads 1)
for k in 2 3 4; do
  for mode in all owner; do
    MPI_BIND=none OMPI_MCA_mpi_yield_when_idle=1 mpi_run "$k" "$bin" "${args[@]}" --mpi-reduce "$mode" \
      >"$work/k.out" 2>&1
    mb=$(sed -n 's/.* reductions ([a-z -]*) of the batches. parts, \([0-9.e+-]*\) MB received.*/\1/p' "$work/k.out")
    share=$(grep -o "the largest owner's share of the last counted entries [0-9.e+-]*, was [0-9.e+-]*" "$work/k.out" || true)
    echo "$k ranks, --mpi-reduce $mode, batches of 2e5 paths at 94k patches: $mb MB received by rank 0 per reduction${share:+; $share}"
  done
done
