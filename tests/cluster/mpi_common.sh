# Sourced by the MPI tests and the benchmark: how they start an MPI job on this one host.
#   mpi_run K ARGS...   runs ARGS as K ranks
# Open MPI refuses to run as root (CI's containers run as root) unless told it is meant;
# --oversubscribe lets a 2-core machine hold 3 or 4 ranks; the shared-memory and self
# transports only, so that no network interface (a container's may be odd) is probed.
# MPIEXEC may name the launcher (CMake's MPIEXEC_EXECUTABLE); mpirun by default. Ranks are
# not bound to cores unless MPI_BIND says so (MPI_BIND=core: one rank per core, for
# ranks of one thread; unbound, two ranks that wait for each other may share one core,
# and each collective call then took about 8 ms here, a time slice of the spinning one).
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
# Open MPI 4 probes for an InfiniBand card and warns when none is found.
export OMPI_MCA_btl=self,vader OMPI_MCA_pml=ob1
# Under ASan (CI's sanitizer stage sets ASAN_OPTIONS), LeakSanitizer's check at the exit
# of an MPI process took 7 s here (against 2 s for the whole run without it), so the
# ranks skip it, but for leak_check_test.sh, which sets MPI_LEAK_CHECK=1: its ranks also
# unwind malloc's stacks fully, so that Open MPI's leaks reach a frame in one of its
# libraries that tests/sanitizers/lsan.supp names (the fast unwinder stops in the first
# library built without frame pointers, often an unloaded MCA component).
if [ -n "${ASAN_OPTIONS:-}" ]; then
  if [ "${MPI_LEAK_CHECK:-0}" = 1 ]; then
    export ASAN_OPTIONS="$ASAN_OPTIONS:fast_unwind_on_malloc=0"
  else
    export ASAN_OPTIONS="$ASAN_OPTIONS:detect_leaks=0"
  fi
fi
mpi_run() {
  local ranks=$1
  shift
  "${MPIEXEC:-mpirun}" -n "$ranks" --oversubscribe --bind-to "${MPI_BIND:-none}" "$@"
}
# Starts ARGS as K ranks in the background, stdout to OUT and stderr to ERR (- for OUT
# too), and sets $launcher to the launcher's own pid (`mpi_run ... &` would give a
# subshell's, and a signal sent there would never reach mpirun, which passes SIGTERM on
# to the ranks).
mpi_start() {
  local ranks=$1 out=$2 err=$3
  shift 3
  [ "$err" = - ] && err=$out
  if [ "$err" = "$out" ]; then
    "${MPIEXEC:-mpirun}" -n "$ranks" --oversubscribe --bind-to "${MPI_BIND:-none}" "$@" \
      >"$out" 2>&1 &
  else
    "${MPIEXEC:-mpirun}" -n "$ranks" --oversubscribe --bind-to "${MPI_BIND:-none}" "$@" \
      >"$out" 2>"$err" &
  fi
  launcher=$!
}
# Waits up to S seconds for the job $launcher started to end; whether it did.
mpi_ended_within() {
  local tenths=$(($1 * 10))
  for _ in $(seq "$tenths"); do
    kill -0 "$launcher" 2>/dev/null || return 0
    sleep 0.1
  done
  ! kill -0 "$launcher" 2>/dev/null
}
# Ends the job $launcher started, if it still runs: SIGTERM, which mpirun passes on to
# the ranks, then SIGKILL to mpirun after 5 s (killed outright, it would leave its ranks
# running).
mpi_stop() {
  [ -n "${launcher:-}" ] || return 0
  kill -TERM "$launcher" 2>/dev/null || { launcher=; return 0; }
  mpi_ended_within 5 || kill -9 "$launcher" 2>/dev/null
  launcher=
}
# For a test that starts a job in the background: a scratch directory $work, removed at
# exit, and the job's launcher, $launcher once started (mpi_start), stopped then if it
# still runs.
mpi_scratch() {
  work=$(mktemp -d)
  launcher=
  trap 'mpi_stop; rm -rf "$work"' EXIT
}
# The pid of rank R of the job whose ranks carry MARK (NAME=VALUE) in their environment
# (mpirun passes its environment on to the ranks), or nothing while there is none. The
# ranks run `radiosity` unless PROGRAM names another.
mpi_rank_pid() {
  local mark=$1 rank=$2 program=${3:-radiosity} p env
  # The kernel keeps 15 characters of a program's name.
  for p in $(pgrep -x "${program:0:15}"); do
    env=$({ tr '\0' '\n' </proc/"$p"/environ; } 2>/dev/null)
    if grep -qx "$mark" <<<"$env" && grep -qx "OMPI_COMM_WORLD_RANK=$rank" <<<"$env"; then
      echo "$p"
      return
    fi
  done
}
