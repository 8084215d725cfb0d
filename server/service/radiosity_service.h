// File: radiosity_service.h
// The radiosity.v1.RadiosityService implementation on gRPC's callback API. Handlers only
// validate, look things up and hand work on: scene builds and solve set-up run on
// JobRunner threads, solves on their own workers, and streams are reactors that keep at
// most one write in flight and always send the newest snapshot (see reactors.h).
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "radiosity/v1/radiosity.grpc.pb.h"
#include "service/cluster_link.h"
#include "service/jobs.h"
#include "service/limits.h"
#include "service/reactors.h"
#include "service/scene_store.h"
#include "service/service_context.h"
#include "service/solve.h"
#include "service/state_dir.h"

namespace rad::service {

namespace pb = ::radiosity::v1;
struct ServiceSample;

// The settings of a solve started with `request` on `scene`, as StartSolve made them (an
// adaptive solve's on the scene's grouped version, which this builds); throws rad::Error
// for what the scene cannot take. For a solve made again: from a state directory, or as
// a replica on another rank under mpirun (cluster_link.h). Defined in state_restore.cc.
SolveSettings SettingsForRequest(const pb::StartSolveRequest& request,
                                 const LoadedScene& scene, const Limits& limits);

class RadiosityServiceImpl final : public pb::RadiosityService::CallbackService {
  public:
    // `auth_token`: when not empty, every call must carry the metadata
    // "authorization: Bearer <auth_token>", or it fails UNAUTHENTICATED.
    // `cluster`: under mpirun, the other ranks that play every solve (cluster_link.h),
    // or null; it outlives the service.
    explicit RadiosityServiceImpl(const Limits& limits, std::string auth_token = {},
                                  ClusterLink* cluster = nullptr);
    ~RadiosityServiceImpl() override;

    // Keeps scenes and solves in `dir` (state_dir.h): first makes again what it holds
    // (scenes, then solves under their ids: running ones go on from their last
    // checkpoint), then saves every change. Before serving. Defined in
    // state_restore.cc.
    void UseStateDir(std::shared_ptr<StateDir> dir);

    // Refuses new work, cancels every active solve, so that their watch streams end with
    // the final state, and ends every upload still receiving (UNAVAILABLE); the gRPC
    // server's own Shutdown then waits for the streams.
    void BeginShutdown();
    // Waits for background jobs and solve workers (after the gRPC server has shut down).
    void Join();

    grpc::ServerReadReactor<pb::UploadSceneRequest>* UploadScene(
        grpc::CallbackServerContext* context, pb::SceneInfo* response) override;
    grpc::ServerUnaryReactor* LoadBuiltinScene(grpc::CallbackServerContext* context,
                                               const pb::LoadBuiltinSceneRequest* request,
                                               pb::SceneInfo* response) override;
    grpc::ServerUnaryReactor* ListScenes(grpc::CallbackServerContext* context,
                                         const pb::ListScenesRequest* request,
                                         pb::ListScenesResponse* response) override;
    grpc::ServerUnaryReactor* GetScene(grpc::CallbackServerContext* context,
                                       const pb::GetSceneRequest* request,
                                       pb::SceneInfo* response) override;
    grpc::ServerUnaryReactor* DeleteScene(grpc::CallbackServerContext* context,
                                          const pb::DeleteSceneRequest* request,
                                          pb::DeleteSceneResponse* response) override;
    grpc::ServerUnaryReactor* StartSolve(grpc::CallbackServerContext* context,
                                         const pb::StartSolveRequest* request,
                                         pb::SolveStatus* response) override;
    grpc::ServerUnaryReactor* GetSolve(grpc::CallbackServerContext* context,
                                       const pb::GetSolveRequest* request,
                                       pb::SolveStatus* response) override;
    grpc::ServerUnaryReactor* ListSolves(grpc::CallbackServerContext* context,
                                         const pb::ListSolvesRequest* request,
                                         pb::ListSolvesResponse* response) override;
    grpc::ServerUnaryReactor* UpdateSolve(grpc::CallbackServerContext* context,
                                          const pb::UpdateSolveRequest* request,
                                          pb::SolveStatus* response) override;
    grpc::ServerUnaryReactor* CancelSolve(grpc::CallbackServerContext* context,
                                          const pb::CancelSolveRequest* request,
                                          pb::SolveStatus* response) override;
    grpc::ServerUnaryReactor* DeleteSolve(grpc::CallbackServerContext* context,
                                          const pb::DeleteSolveRequest* request,
                                          pb::DeleteSolveResponse* response) override;
    grpc::ServerWriteReactor<pb::SolveUpdate>* WatchSolve(
        grpc::CallbackServerContext* context,
        const pb::WatchSolveRequest* request) override;
    grpc::ServerWriteReactor<pb::SolveUpdate>* GetResult(
        grpc::CallbackServerContext* context,
        const pb::GetResultRequest* request) override;
    grpc::ServerBidiReactor<pb::WatchSolveWithCreditRequest, pb::SolveUpdate>*
    WatchSolveWithCredit(grpc::CallbackServerContext* context) override;
    grpc::ServerWriteReactor<pb::ExportChunk>* ExportResult(
        grpc::CallbackServerContext* context,
        const pb::ExportResultRequest* request) override;

    // For tests: the server's worker threads as the solves share them.
    const ThreadShares& thread_shares() const { return shares_; }
    // For tests: bytes held by uploads in progress.
    uint64_t upload_bytes_in_flight() const { return scenes_.upload_bytes_in_flight(); }
    // For tests: uploads whose calls have not ended.
    size_t open_uploads() const { return uploads_.size(); }
    // What a metrics scrape reads of the solves and scenes now (defined in
    // metrics_sample.cc).
    void SampleMetrics(ServiceSample* sample) const;

  private:
    void CheckServing() const { context_.CheckServing(); }
    // Whether the call carries the bearer token (always, with no token set).
    bool Authorized(const grpc::CallbackServerContext* context) const;
    // What a WatchSolveRequest asks to watch; throws rad::Error naming a bad field.
    CreditStream::Target WatchTarget(const pb::WatchSolveRequest& request);
    // Throws NOT_FOUND; prunes finished solves first (PruneFinishedLocked).
    std::shared_ptr<Solve> FindSolve(const std::string& id);
    // Forgets the oldest finished solves past --max-finished-solves; returns them, to be
    // freed once mu_ is released (mu_ held).
    std::vector<std::shared_ptr<Solve>> PruneFinishedLocked();
    // A solve from its record in the state directory (state_restore.cc).
    void RestoreSolve(const SolveRecord& record);

    const Limits limits_;
    const std::string auth_token_;
    ClusterLink* const cluster_;
    SceneStore scenes_;
    ThreadShares shares_;
    std::atomic<bool> shutting_down_{false};
    // What the reactors see of this service (jobs_ is bound by reference, not used,
    // before it is constructed).
    ServiceContext context_;

    mutable std::mutex mu_;
    uint64_t next_solve_ = 1;
    size_t starting_ = 0;  // StartSolve calls past the limit check, not yet registered
    std::map<uint64_t, std::shared_ptr<Solve>> solves_;  // by number, in order

    std::shared_ptr<StateDir> state_dir_;  // --state-dir, or null

    OpenUploads uploads_;  // after what uploads use, before jobs_ (an upload's job uses it)

    JobRunner jobs_;  // last: its destructor joins jobs that use the members above
};

}  // namespace rad::service
