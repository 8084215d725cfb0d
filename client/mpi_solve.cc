// `radiosity solve` as one rank of an MPI job (solve_group.h): the group is the job's
// ranks on radiosity_cluster (server/cluster/cluster.h).
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <new>

#include "client/remote_commands.h"
#include "client/solve_group.h"
#include "cluster/cluster.h"
#include "engine/checkpoint.h"
#include "engine/error.h"

namespace rad::cli {
namespace {

class MpiGroup : public SolveGroup {
  public:
    explicit MpiGroup(rad::cluster::Cluster& cluster) : cluster_(cluster), share_(cluster) {}
    int rank() const override { return cluster_.rank(); }
    int size() const override { return cluster_.size(); }
    void CheckSameLaunch(
        const std::vector<std::pair<std::string, std::string>>& fingerprint) override {
        cluster_.CheckSameLaunch(fingerprint);
    }
    [[noreturn]] void Refuse(const std::string& message) override {
        throw rad::cluster::LaunchRefused(message);
    }
    std::optional<std::string> ReadOnRankZero(const std::string& path) override {
        // Rank 0 reads; the others learn whether it could (0 no file, 1 read, 2 failed),
        // then get the bytes or the reason.
        uint64_t state = 0;
        std::string bytes;
        if (cluster_.rank() == 0 && std::filesystem::exists(path)) {
            try {
                bytes = rad::ReadWholeFile(path);
                state = 1;
            } catch (const std::exception& e) {
                bytes = e.what();
                state = 2;
            }
        }
        state = cluster_.Broadcast(state);
        if (state == 0) return std::nullopt;
        bytes = cluster_.BroadcastBytes(std::move(bytes));
        if (state == 2) Refuse(bytes + " (read on rank 0)");
        return bytes;
    }
    bool RankZeroSays(bool yes) override { return cluster_.Broadcast(yes ? 1 : 0) != 0; }
    void SetOwnerReduction(bool owner) override { share_.SetPartitioned(owner); }
    void SetProbing(bool on) override { share_.SetProbing(on); }
    PathShare* share() override { return &share_; }
    std::string Report() const override {
        const uint64_t n = share_.exchanges();
        char line[400];
        std::snprintf(
            line, sizeof line,
            "%d ranks; %llu reductions (%s) of the batches' parts, %.4g MB received "
            "per rank per reduction, %.3g ms per reduction (%.3g ms of it in "
            "the transfer, after a barrier; median %.3g GB/s from the other "
            "ranks), then %.3g ms merging and at the boundary",
            size(), static_cast<unsigned long long>(n),
            share_.partitioned() ? "by owner" : "all-gathered",
            n ? double(share_.bytes_received()) / n / 1e6 : 0.0,
            n ? share_.exchange_seconds() / n * 1e3 : 0.0,
            n ? share_.transfer_seconds() / n * 1e3 : 0.0,
            share_.median_transfer_rate() / 1e9,
            n > 1 ? share_.boundary_seconds() / (n - 1) * 1e3 : 0.0);
        std::string text = line;
        if (share_.partitioned()) {
            std::snprintf(line, sizeof line,
                          "; %.4g MB received in %.3g ms gathering the estimate and the "
                          "open blocks' sums",
                          double(share_.gather_bytes()) / 1e6,
                          share_.gather_seconds() * 1e3);
            text += line;
            if (const int cuts = share_.cuts(); cuts > 0) {
                std::snprintf(
                    line, sizeof line,
                    "; the owners' ranges cut by load %d time%s (after 4 "
                    "reductions, and 4 after each change of the walks) in %.3g "
                    "ms, %.4g MB of the estimate moved to rank 0: the largest "
                    "owner's share of the last counted entries %.3g, was %.3g",
                    cuts, cuts == 1 ? "" : "s", share_.rebalance_seconds() * 1e3,
                    double(share_.moved_bytes()) / 1e6, share_.largest_share_after(),
                    share_.largest_share_before());
                text += line;
            }
        }
        if (share_.probing()) {
            // Rank 0's probes against rank 0's transfers.
            const auto p = share_.link_probe();
            std::snprintf(
                line, sizeof line,
                "; probes of the link (%d of %zu bytes from each other rank, %d "
                "of %zu MiB from all, %.3g ms in all)",
                p.small, share_.kProbeSmallBytes, p.large, share_.kProbeLargeBytes >> 20,
                p.seconds * 1e3);
            text += line;
            if (p.bandwidth > 0) {
                std::snprintf(line, sizeof line,
                              ": alpha %.3g ms, B %.3g GB/s; transfers measured / "
                              "predicted by alpha + S / B: median %.3g, %zu of %zu "
                              "within 25%%",
                              p.alpha * 1e3, p.bandwidth / 1e9, p.median_ratio, p.within,
                              p.compared);
            } else {
                std::snprintf(line, sizeof line,
                              ": no fit, which needs a large probe: %llu reductions",
                              static_cast<unsigned long long>(2 * share_.kProbeEvery));
            }
            text += line;
        }
        // Per rank, what being one of several cost it: work one process does not do.
        for (size_t r = 0; r < times_.size(); ++r) {
            const auto& t = times_[r];
            std::snprintf(
                line, sizeof line,
                "; rank %zu per reduction: %.3g ms packing its parts, %.3g ms waiting "
                "for rank 0's answers, %.3g ms of the exchange waiting for the run's "
                "end; packing, waits and exchange %.3g%% of its %.3g s",
                r, n ? t.packing / n * 1e3 : 0.0, n ? t.answer_waits / n * 1e3 : 0.0,
                n ? t.end_waits / n * 1e3 : 0.0,
                t.solve > 0 ? (t.packing + t.answer_waits + t.exchange) / t.solve * 100
                            : 0.0,
                t.solve);
            text += line;
        }
        return text;
    }
    void GatherReport() override { times_ = share_.GatherTimes(); }

  private:
    rad::cluster::Cluster& cluster_;
    rad::cluster::MpiPathShare share_;
    std::vector<rad::cluster::MpiPathShare::RankTimes> times_;  // rank 0's: every rank's
};

}  // namespace

bool LaunchedAsMpiRank() { return rad::cluster::LaunchedByMpiLauncher(); }

int MpiSolve(const SolveArgs& args, const RemoteSolveArgs& remote) {
    rad::cluster::Cluster cluster;
    MpiGroup group(cluster);
    // A refusal every rank reached together ends every rank normally; any other failure
    // is one rank's, and the others wait for it in a collective: it ends the job.
    const std::string who = "rank " + std::to_string(cluster.rank()) + " (" +
                            cluster.host() + ")";
    try {
        return SolveWith(args, remote, &group);
    } catch (const rad::cluster::LaunchRefused& e) {
        if (cluster.rank() == 0) std::cerr << "radiosity: error: " << e.what() << "\n";
        return 2;
    } catch (const std::bad_alloc&) {
        std::cerr << "radiosity: error: " << who << ": out of memory; ending the job\n";
        cluster.Abort(1);
    } catch (const std::exception& e) {
        std::cerr << "radiosity: error: " << who << ": " << e.what() << "; ending the job\n";
        cluster.Abort(ExitStatusFor(e));
    }
}

}  // namespace rad::cli
