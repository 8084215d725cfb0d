#include "cluster/service_cluster.h"

#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <future>
#include <limits>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "engine/checkpoint.h"
#include "engine/error.h"
#include "engine/solve_checkpoint.h"
#include "radiosity/v1/radiosity.pb.h"
#include "service/radiosity_service.h"
#include "service/scene_store.h"
#include "service/solve.h"
#include "service/state_dir.h"

namespace rad::cluster {
namespace {

using rad::service::ClusterLink;
using rad::service::ClusterSolve;
using rad::service::SceneSource;
using rad::service::StoppingRule;

// What rank 0 tells the others, first byte of every command.
enum class Command : uint8_t {
    kScene = 1,  // id, source: make the scene
    kDropScene,  // id
    kReplicate,  // solve id, scene id, request, core state, stopping rule
    kChange,     // solve id, change: the replica schedules it
    kStopping,   // solve id, stopping rule
    kBatch,      // solve id, rank 0's running seconds: play the next batch
    kDropSolve,  // solve id
    kEnd,        // the job ends
};

void WriteStopping(CheckpointWriter& out, const StoppingRule& r) {
    out.U64(r.max_paths);
    out.F64(r.max_seconds);
    out.F64(r.target_relative_error);
}

StoppingRule ReadStopping(CheckpointReader& in) {
    StoppingRule r;
    r.max_paths = in.U64();
    r.max_seconds = in.F64();
    r.target_relative_error = in.F64();
    return r;
}

CheckpointWriter Begin(Command command, const std::string& id = {}) {
    CheckpointWriter out;
    out.U8(uint8_t(command));
    if (command != Command::kEnd) out.Str(id);
    return out;
}

class ServiceLink;

class ReplicaHandle final : public ClusterSolve {
  public:
    ReplicaHandle(ServiceLink& link, Cluster& cluster, std::string id)
        : link_(link), share_(cluster), id_(std::move(id)) {}
    ~ReplicaHandle() override;
    PathShare* share() override { return &share_; }
    void ScheduleChange(const rad::SolveChange& change) override;
    void SetStopping(const StoppingRule& stopping) override;
    std::unique_lock<std::mutex> BeginBatch(double running_seconds) override;

  private:
    ServiceLink& link_;
    MpiPathShare share_;
    const std::string id_;
};

class ServiceLink final : public ClusterLink {
  public:
    explicit ServiceLink(Cluster& cluster) : cluster_(cluster) {}
    ~ServiceLink() override { Send(Begin(Command::kEnd)); }

    int ranks() const override { return cluster_.size(); }

    void SceneAdded(const std::string& id, const SceneSource& source) override {
        CheckpointWriter out = Begin(Command::kScene, id);
        rad::service::WriteSceneSource(out, source);
        Send(std::move(out));
    }

    void SceneFreed(const std::string& id) noexcept override {
        // Wherever the scene's last holder let it go (a gRPC thread, a solve's worker):
        // rather than wait for a batch to end, it is left to whoever sends next. A send
        // that fails ends the job, as in a batch.
        try {
            std::unique_lock lock(mu_, std::try_to_lock);
            if (!lock) {
                std::lock_guard q(dropped_mu_);
                dropped_.push_back(id);
                return;
            }
            SendLocked(Begin(Command::kDropScene, id));
        } catch (const std::exception& e) {
            Abort(std::string("dropping scene ") + id + " on the other ranks: " + e.what());
        }
    }

    std::unique_ptr<ClusterSolve> Replicate(const std::string& solve_id,
                                            const std::string& scene_id,
                                            const std::string& request,
                                            const std::string& core_state,
                                            const StoppingRule& stopping) override {
        CheckpointWriter out = Begin(Command::kReplicate, solve_id);
        out.Str(scene_id);
        out.Str(request);
        out.Str(core_state);
        WriteStopping(out, stopping);
        Send(std::move(out));
        return std::make_unique<ReplicaHandle>(*this, cluster_, solve_id);
    }

    [[noreturn]] void Abort(const std::string& why) override {
        spdlog::critical("rank 0 ({}): {}; ending the job", cluster_.host(), why);
        spdlog::default_logger()->flush();
        cluster_.Abort(1);
    }

    void Send(CheckpointWriter out) {
        std::lock_guard lock(mu_);
        SendLocked(std::move(out));
    }
    // mu_ held: the scenes dropped meanwhile, then this.
    void SendLocked(CheckpointWriter out) {
        std::vector<std::string> dropped;
        {
            std::lock_guard q(dropped_mu_);
            dropped.swap(dropped_);
        }
        for (const std::string& id : dropped) {
            cluster_.SendToOthers(Begin(Command::kDropScene, id).bytes());
        }
        cluster_.SendToOthers(out.bytes());
    }
    std::mutex& mutex() { return mu_; }

  private:
    Cluster& cluster_;
    // Held for every command and through every batch: the ranks do one thing at a time,
    // in the order rank 0 sent them.
    std::mutex mu_;
    std::mutex dropped_mu_;
    std::vector<std::string> dropped_;  // scenes freed while mu_ was taken
};

ReplicaHandle::~ReplicaHandle() { link_.Send(Begin(Command::kDropSolve, id_)); }

void ReplicaHandle::ScheduleChange(const rad::SolveChange& change) {
    CheckpointWriter out = Begin(Command::kChange, id_);
    rad::WriteSolveChange(out, change);
    link_.Send(std::move(out));
}

void ReplicaHandle::SetStopping(const StoppingRule& stopping) {
    CheckpointWriter out = Begin(Command::kStopping, id_);
    WriteStopping(out, stopping);
    link_.Send(std::move(out));
}

std::unique_lock<std::mutex> ReplicaHandle::BeginBatch(double running_seconds) {
    std::unique_lock lock(link_.mutex());
    CheckpointWriter out = Begin(Command::kBatch, id_);
    out.F64(running_seconds);
    link_.SendLocked(std::move(out));
    return lock;
}

// A rank's copy of one of rank 0's solves.
struct Replica {
    std::shared_ptr<const rad::service::LoadedScene> scene;
    std::shared_ptr<const rad::service::GroupedScene> grouped;  // adaptive solves
    std::unique_ptr<MpiPathShare> share;
    std::unique_ptr<rad::ProgressiveSolve> core;
};

}  // namespace

std::unique_ptr<ClusterLink> MakeServiceLink(Cluster& cluster) {
    return std::make_unique<ServiceLink>(cluster);
}

int ServeAsReplica(Cluster& cluster, const rad::service::Limits& rank0_limits) {
    // Rank 0 holds to the scene limit; a drop sent after a later scene must not fail
    // here.
    rad::service::Limits limits = rank0_limits;
    limits.max_scenes = std::numeric_limits<size_t>::max();
    rad::service::SceneStore scenes(limits);
    using SceneFuture =
        std::shared_future<std::shared_ptr<const rad::service::LoadedScene>>;
    std::map<std::string, SceneFuture> built;
    std::map<std::string, Replica> replicas;
    tbb::task_arena arena(limits.threads > 0 ? limits.threads
                                             : tbb::task_arena::automatic);
    spdlog::info("rank {} ({}) plays the solves of rank 0", cluster.rank(),
                 cluster.host());
    auto replica = [&](const std::string& id) -> Replica& {
        auto it = replicas.find(id);
        if (it == replicas.end()) {
            throw Error(ErrorCode::kInternal, "rank 0 named solve " + id +
                                                  ", of which this rank has no replica");
        }
        return it->second;
    };
    try {
        for (;;) {
            const std::string bytes = cluster.ReceiveFromRankZero();
            CheckpointReader in(bytes, "a command from rank 0");
            const auto command = Command(in.U8());
            if (command == Command::kEnd) break;
            const std::string id = in.Str();
            switch (command) {
                case Command::kScene: {
                    SceneSource source = rad::service::ReadSceneSource(in);
                    built[id] =
                        std::async(std::launch::async, [&scenes, id,
                                                        source = std::move(source)] {
                            return scenes.Restore(id, source);
                        }).share();
                    break;
                }
                case Command::kDropScene: {
                    auto it = built.find(id);
                    if (it == built.end()) break;
                    it->second.wait();
                    try {
                        scenes.Delete(id);
                    } catch (const rad::Error&) {
                        // It failed to build here, which only a replica on it would say.
                    }
                    built.erase(it);
                    break;
                }
                case Command::kReplicate: {
                    const std::string scene_id = in.Str();
                    rad::service::pb::StartSolveRequest request;
                    if (!request.ParseFromString(in.Str())) {
                        in.Fail("its StartSolveRequest does not parse");
                    }
                    const std::string core_state = in.Str();
                    const StoppingRule stopping = ReadStopping(in);
                    auto it = built.find(scene_id);
                    if (it == built.end()) {
                        throw Error(ErrorCode::kInternal,
                                    "solve " + id + " is on scene " + scene_id +
                                        ", which this rank was never sent");
                    }
                    Replica r;
                    r.scene = it->second.get();  // waits for its build; throws its error
                    const rad::service::SolveSettings settings =
                        rad::service::SettingsForRequest(request, *r.scene, limits);
                    rad::SolveOptions options = rad::service::CoreOptionsFor(settings);
                    options.stopping = stopping;
                    options.variance_checks = false;  // rank 0 reports; these only walk
                    if (settings.adaptive.enabled) r.grouped = r.scene->Grouped();
                    const rad::Scene& solved =
                        r.grouped ? r.grouped->grouping.scene : r.scene->scene;
                    r.core = rad::RestoreSolveState(
                        core_state, id, solved,
                        r.grouped ? *r.grouped->caster : *r.scene->caster,
                        r.grouped ? *r.grouped->analysis : *r.scene->analysis, options);
                    r.share = std::make_unique<MpiPathShare>(cluster);
                    r.core->SetShare(r.share.get());
                    replicas[id] = std::move(r);
                    break;
                }
                case Command::kChange: {
                    Replica& r = replica(id);
                    r.core->ScheduleChange(rad::ReadSolveChange(in));
                    r.core->TakeNotices();  // rank 0 says what happened
                    break;
                }
                case Command::kStopping:
                    replica(id).core->SetStopping(ReadStopping(in));
                    break;
                case Command::kBatch: {
                    Replica& r = replica(id);
                    const double running_seconds = in.F64();
                    arena.execute([&] { r.core->RunBatch({}, running_seconds); });
                    r.core->TakeNotices();
                    break;
                }
                case Command::kDropSolve:
                    replicas.erase(id);
                    break;
                default:
                    in.Fail("it is command " + std::to_string(int(command)) +
                            ", which this build does not know");
            }
        }
    } catch (const std::exception& e) {
        spdlog::critical("rank {} ({}): {}; ending the job", cluster.rank(),
                         cluster.host(), e.what());
        spdlog::default_logger()->flush();
        cluster.Abort(1);
    }
    replicas.clear();
    for (auto& [id, future] : built) future.wait();
    return 0;
}

}  // namespace rad::cluster
