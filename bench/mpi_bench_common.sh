# Sourced by the MPI benchmarks (mpi_scaling.sh, mpi_service.sh): how their jobs run on
# this host (tests/cluster/mpi_common.sh, and below) and how they read their figures.
# The ranks are bound one to a core and spin rather than yield while they wait
# (mpi_yield_when_idle 0: 2 ranks on 2 cores are not oversubscribed); large messages go
# through Open MPI's shared-memory buffers rather than CMA's single copy (SINGLE_COPY=cma
# for Open MPI's default). mpi_scaling.sh's header says what each costs otherwise.
source "$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/tests/cluster/mpi_common.sh"
export OMPI_MCA_mpi_yield_when_idle=0 MPI_BIND=core
export OMPI_MCA_btl_vader_single_copy_mechanism=${SINGLE_COPY:-none}

# rays/s from a summary's "wall time ... (walks), ..., R rays/s" (R as 6.55M or 912k).
rate() {
  sed -n 's/^wall time .* \([0-9.]*\)\([kMG]\)\{0,1\} rays\/s$/\1 \2/p' "$1" |
    awk '{m = $2 == "k" ? 1e3 : $2 == "M" ? 1e6 : $2 == "G" ? 1e9 : 1; printf "%.0f", $1 * m}'
}

# The median of the numbers on stdin, one a line.
median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
