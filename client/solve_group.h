// File: solve_group.h
// The processes that play one offline solve together, as `radiosity solve` sees them:
// under an MPI launcher the ranks of the job (mpi_solve.cc, built with RADIOSITY_MPI),
// otherwise none, and the solve is this process's alone. No MPI here, so that the solve
// loop (local_commands.cc) reads the same with and without it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "client/solve_flags.h"
#include "engine/walk.h"

namespace rad::cli {

class SolveGroup {
  public:
    virtual ~SolveGroup() = default;
    // Rank 0 writes the outputs, the progress line, the notices and the summary.
    virtual int rank() const = 0;
    virtual int size() const = 0;
    // Refuses (on every rank, rad::Error) a launch whose ranks were given different
    // scenes or options, naming what differs.
    virtual void CheckSameLaunch(
        const std::vector<std::pair<std::string, std::string>>& fingerprint) = 0;
    // Throws, on every rank, what every rank finds wrong alike (the arguments).
    [[noreturn]] virtual void Refuse(const std::string& message) = 0;
    // Rank 0's copy of a file, on every rank: its bytes, or nullopt when rank 0 has no
    // such file (a checkpoint not yet written). A file rank 0 cannot read is refused
    // (Refuse) on every rank.
    virtual std::optional<std::string> ReadOnRankZero(const std::string& path) = 0;
    // Rank 0's verdict, on every rank, on what its clock decides: whether to stop (a
    // time budget), whether to write a checkpoint now.
    virtual bool RankZeroSays(bool yes) = 0;
    // Whether the share reduces by owner (walk.h, PathShare: partitioned) rather than
    // all-gathered; set before the solve plays its first batch.
    virtual void SetOwnerReduction(bool owner) = 0;
    // Whether the share times the link between batches (--mpi-probe); set with the above.
    virtual void SetProbing(bool on) = 0;
    virtual PathShare* share() = 0;
    // Every rank's timers to rank 0, for Report. Collective, after the solve.
    virtual void GatherReport() = 0;
    // One line on what the reductions cost, for rank 0 to print after the solve.
    virtual std::string Report() const = 0;
};

// The offline solve, played with `group` (null = alone).
int SolveWith(const SolveArgs& args, const RemoteSolveArgs& remote, SolveGroup* group);

// Built with RADIOSITY_MPI: whether this process is a rank of an MPI job, and the solve
// as one (MPI from start to end; a failure on one rank ends the job, mpi_solve.cc).
bool LaunchedAsMpiRank();
int MpiSolve(const SolveArgs& args, const RemoteSolveArgs& remote);

}  // namespace rad::cli
