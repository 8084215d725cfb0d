#!/usr/bin/env bash
# Quasi-random against pseudo-random shooting (README, "Quasi-random paths"): per path on
# the 993-patch box the peer was measured on, to a target error on the 1,093-patch
# Cornell box, the long run on the 19-patch box, and light-sampling gathering against
# shooting on a small light. Prints one line per run; takes about 15 minutes on 2 cores.
#
#   bench/rqmc.sh [BUILD_DIR] [OUT_DIR]
#
# Environment: SEEDS (default "1 2 3"), REF_RAYS (rays per patch of the cornell8
# reference, default 1000000), PATHS (default "1e6 1e7 3e7"), THREADS (default 2).
set -euo pipefail
build=${1:-build}
out=${2:-bench/out}
bin="$build/bin/radiosity"
seeds=${SEEDS:-1 2 3}
ref_rays=${REF_RAYS:-1000000}
paths=${PATHS:-1e6 1e7 3e7}
threads=${THREADS:-2}
here=$(cd "$(dirname "$0")/.." && pwd)
c8="$here/tests/data/cornell8.obj"
mkdir -p "$out"

echo "== per path on cornell8.obj (993 patches), reference $ref_rays rays per patch"
if [[ ! -s "$out/c8_ref.csv" ]]; then
    "$bin" reference "$c8" --rays-per-patch "$ref_rays" --check --csv "$out/c8_ref.csv"
fi
for n in $paths; do
    for sampler in random rqmc; do
        for seed in $seeds; do
            "$bin" solve "$c8" --paths "$n" --seed "$seed" --sampler "$sampler" \
                --threads "$threads" --csv "$out/c8.csv" > "$out/c8.log" 2>&1
            printf 'cornell8 paths %s sampler %-6s seed %s: ' "$n" "$sampler" "$seed"
            "$bin" compare "$c8" "$out/c8.csv" "$out/c8_ref.csv" | sed 's/.*: //'
        done
    done
done

echo "== to a target error on builtin:cornell --max-edge 0.05 (1,093 patches), $threads threads"
if [[ ! -s "$out/c1093_ref.csv" ]]; then
    "$bin" reference builtin:cornell --max-edge 0.05 --csv "$out/c1093_ref.csv" > /dev/null
fi
for target in 0.01 0.005; do
    for sampler in random rqmc; do
        for seed in $seeds; do
            "$bin" solve builtin:cornell --max-edge 0.05 --target-error "$target" \
                --sampler "$sampler" --seed "$seed" --threads "$threads" \
                --csv "$out/c1093.csv" > "$out/c1093.log" 2>&1
            printf 'cornell1093 target %s sampler %-6s seed %s: %s; ' "$target" "$sampler" \
                "$seed" "$(grep -o 'wall time [0-9.]* s (walks)' "$out/c1093.log")"
            "$bin" compare builtin:cornell "$out/c1093.csv" "$out/c1093_ref.csv" \
                --max-edge 0.05 | sed 's/.*: //'
        done
    done
done

echo "== no stall: builtin:cornell (19 patches), rqmc to 0.03%"
if [[ ! -s "$out/c19_ref.csv" ]]; then
    "$bin" reference builtin:cornell --rays-per-patch 2000000 --csv "$out/c19_ref.csv" \
        > /dev/null
fi
for n in 1e6 1e7 1e8; do
    "$bin" solve builtin:cornell --paths "$n" --threads "$threads" --csv "$out/c19.csv" \
        > "$out/c19.log" 2>&1
    printf 'cornell19 rqmc paths %s: ' "$n"
    "$bin" compare builtin:cornell "$out/c19.csv" "$out/c19_ref.csv" | sed 's/.*: //'
done

echo "== small light: builtin:cornell:light=0.05, 2 s each"
scene=builtin:cornell:light=0.05
if [[ ! -s "$out/small_ref.csv" ]]; then
    "$bin" reference "$scene" --rays-per-patch 2000000 --csv "$out/small_ref.csv" > /dev/null
fi
for m in "--estimator shooting" "--estimator gathering" \
         "--estimator gathering --light-sampling"; do
    # shellcheck disable=SC2086
    "$bin" solve "$scene" $m --time-budget 2 --threads "$threads" \
        --csv "$out/small.csv" > "$out/small.log" 2>&1
    printf 'small light %-40s: ' "$m"
    "$bin" compare "$scene" "$out/small.csv" "$out/small_ref.csv" | sed 's/.*: //'
done
