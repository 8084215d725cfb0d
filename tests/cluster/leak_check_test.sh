#!/usr/bin/env bash
# The one MPI test whose ranks LeakSanitizer checks in a sanitizer build (the others skip
# the check for time: mpi_common.sh): a 2-rank solve with a mid-run policy change, which
# must exit 0 with Open MPI's own leaks suppressed (tests/sanitizers/lsan.supp) and none of
# ours. In other builds it is one more 2-rank solve.
# Usage: leak_check_test.sh RADIOSITY_BIN
set -euo pipefail
bin=$1
here=$(cd "$(dirname "$0")" && pwd)
export MPI_LEAK_CHECK=1
source "$here/mpi_common.sh"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
if ! mpi_run 2 "$bin" solve builtin:cornell --max-edge 0.1 --paths 12000 \
    --estimator gathering --policy radiosity-driven --csv "$work/l.csv" >"$work/out" 2>&1; then
  echo "FAIL: the 2-rank solve exited nonzero:"
  cat "$work/out"
  exit 1
fi
echo ok
