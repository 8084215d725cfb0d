#include "service/radiosity_service.h"

#include <spdlog/spdlog.h>

#include <cmath>
#include <string_view>
#include <thread>

#include "engine/error.h"
#include "service/error_status.h"
#include "service/metrics.h"
#include "service/proto_convert.h"
#include "service/reactors.h"
#include "service/resource_id.h"

namespace rad::service {
namespace {

// Runs `fn` and finishes the call with OK, or with the status its exception maps to.
template <typename Fn>
void FinishWith(grpc::ServerUnaryReactor* reactor, const char* rpc, Fn&& fn) {
    grpc::Status status;
    try {
        fn();
    } catch (...) {
        status = ToGrpcStatus(std::current_exception(), rpc);
    }
    reactor->Finish(status);
}

template <typename Message>
grpc::ServerWriteReactor<Message>* FailStream(const char* rpc) {
    return new FailedStream<Message>(ToGrpcStatus(std::current_exception(), rpc));
}

grpc::Status Unauthenticated(const char* rpc,
                             const grpc::CallbackServerContext* context) {
    spdlog::warn("rpc={} refused: no valid bearer token peer={}", rpc, context->peer());
    Metrics::Global().CountRejected(int(grpc::StatusCode::UNAUTHENTICATED));
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "this server needs a bearer token: send the metadata "
                        "'authorization: Bearer TOKEN' with the token of its "
                        "--auth-token-file");
}

// Compares in time that depends only on the expected token's length, so that the time a
// refusal takes says nothing about how much of a guess was right.
bool SameToken(std::string_view given, std::string_view expected) {
    unsigned diff = given.size() != expected.size();
    for (size_t i = 0; i < expected.size(); ++i) {
        const char g = i < given.size() ? given[i] : 0;
        diff |= unsigned(static_cast<unsigned char>(g ^ expected[i]));
    }
    return diff == 0;
}

// Runs `fn`, which reads a request's patches, regions or per-patch values on the scene an
// adaptive solve runs on (`grouped`, null for other solves); a refusal then says which
// scene that is, as a client may have counted the loaded scene's patches.
template <typename Fn>
auto OnSolvedScene(const GroupedScene* grouped, const LoadedScene& loaded, Fn&& fn) {
    try {
        return fn();
    } catch (const rad::Error& e) {
        if (!grouped || e.code() != ErrorCode::kInvalidArgument) throw;
        throw rad::Error(e.code(),
                         std::string(e.what()) +
                             " (an adaptive solve runs on the grouped scene: " +
                             std::to_string(grouped->grouping.scene.num_patches()) +
                             " patches from the loaded scene's " +
                             std::to_string(loaded.scene.num_patches()) + ")");
    }
}

int DefaultThreads(int threads) {
    return threads > 0 ? threads : int(std::max(1u, std::thread::hardware_concurrency()));
}

}  // namespace

RadiosityServiceImpl::RadiosityServiceImpl(const Limits& limits, std::string auth_token,
                                           ClusterLink* cluster)
    : limits_(limits),
      auth_token_(std::move(auth_token)),
      cluster_(cluster),
      scenes_(limits),
      shares_(DefaultThreads(limits.threads), /*whole=*/cluster != nullptr),
      context_(limits_, scenes_, jobs_, shutting_down_),
      uploads_(limits_) {
    scenes_.ReplicateOn(cluster_);
}

RadiosityServiceImpl::~RadiosityServiceImpl() {
    BeginShutdown();
    Join();
}

void RadiosityServiceImpl::BeginShutdown() {
    if (shutting_down_.exchange(true)) return;
    if (state_dir_) state_dir_->Close();  // the solves cancelled below go on next time
    std::vector<std::shared_ptr<Solve>> active;
    {
        std::lock_guard lock(mu_);
        for (const auto& [n, s] : solves_) active.push_back(s);
    }
    for (const auto& s : active) {
        try {
            s->Cancel("the server is shutting down");
        } catch (const rad::Error&) {
            // already final
        }
    }
    uploads_.EndAll();
}

void RadiosityServiceImpl::Join() {
    jobs_.Join();
    std::vector<std::shared_ptr<Solve>> all;
    {
        std::lock_guard lock(mu_);
        for (const auto& [n, s] : solves_) all.push_back(s);
    }
    for (const auto& s : all) s->Join();
}

bool RadiosityServiceImpl::Authorized(const grpc::CallbackServerContext* context) const {
    if (auth_token_.empty()) return true;
    constexpr std::string_view kBearer = "Bearer ";
    bool ok = false;
    const auto range = context->client_metadata().equal_range("authorization");
    for (auto it = range.first; it != range.second; ++it) {
        const std::string_view value(it->second.data(), it->second.size());
        if (value.substr(0, kBearer.size()) == kBearer &&
            SameToken(value.substr(kBearer.size()), auth_token_)) {
            ok = true;
        }
    }
    return ok;
}

std::shared_ptr<Solve> RadiosityServiceImpl::FindSolve(const std::string& id) {
    std::vector<std::shared_ptr<Solve>> dropped;  // freed after the lock is released
    std::lock_guard lock(mu_);
    dropped = PruneFinishedLocked();
    auto it = solves_.find(ResourceNumber("solve-", id));
    if (it == solves_.end()) {
        throw rad::Error(ErrorCode::kNotFound, "no solve '" + id + "' on this server");
    }
    return it->second;
}

std::vector<std::shared_ptr<Solve>> RadiosityServiceImpl::PruneFinishedLocked() {
    std::vector<std::shared_ptr<Solve>> dropped;
    size_t finished = 0;
    for (const auto& [n, s] : solves_) finished += s->IsFinal();
    for (auto it = solves_.begin();
         it != solves_.end() && finished > limits_.max_finished_solves;) {
        if (it->second->IsFinal()) {
            spdlog::info("solve forgotten id={} (--max-finished-solves)",
                         it->second->id());
            it->second->Forget();
            dropped.push_back(std::move(it->second));
            it = solves_.erase(it);
            --finished;
        } else {
            ++it;
        }
    }
    return dropped;
}

grpc::ServerReadReactor<pb::UploadSceneRequest>* RadiosityServiceImpl::UploadScene(
    grpc::CallbackServerContext* context, pb::SceneInfo* response) {
    if (!Authorized(context)) {
        return new FailedUpload(Unauthenticated("UploadScene", context));
    }
    return new UploadStream(&context_, &uploads_, context, response);
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::LoadBuiltinScene(
    grpc::CallbackServerContext* context, const pb::LoadBuiltinSceneRequest* request,
    pb::SceneInfo* response) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("LoadBuiltinScene", context));
        return reactor;
    }
    jobs_.Run([this, reactor, request, response] {
        FinishWith(reactor, "LoadBuiltinScene", [&] {
            CheckServing();
            ToProto(*scenes_.LoadBuiltin(request->spec(), request->max_edge()), response);
        });
    });
    return reactor;
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::ListScenes(
    grpc::CallbackServerContext* context, const pb::ListScenesRequest*,
    pb::ListScenesResponse* response) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("ListScenes", context));
        return reactor;
    }
    FinishWith(reactor, "ListScenes", [&] {
        for (const auto& s : scenes_.List()) ToProto(*s, response->add_scenes());
    });
    return reactor;
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::GetScene(
    grpc::CallbackServerContext* context, const pb::GetSceneRequest* request,
    pb::SceneInfo* response) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("GetScene", context));
        return reactor;
    }
    FinishWith(reactor, "GetScene",
               [&] { ToProto(*scenes_.Get(request->scene_id()), response); });
    return reactor;
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::DeleteScene(
    grpc::CallbackServerContext* context, const pb::DeleteSceneRequest* request,
    pb::DeleteSceneResponse*) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("DeleteScene", context));
        return reactor;
    }
    FinishWith(reactor, "DeleteScene", [&] { scenes_.Delete(request->scene_id()); });
    return reactor;
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::StartSolve(
    grpc::CallbackServerContext* context, const pb::StartSolveRequest* request,
    pb::SolveStatus* response) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("StartSolve", context));
        return reactor;
    }
    std::shared_ptr<const LoadedScene> scene;
    SolveSettings settings;
    std::vector<std::shared_ptr<Solve>> dropped;  // freed after the lock is released
    try {
        CheckServing();
        scene = scenes_.Get(request->scene_id());
        settings = SettingsFromProto(request->options(), request->stopping(),
                                     request->start_paused(), limits_.max_patches);
        settings.predict = request->predict();
        settings.max_predict_patches = limits_.max_predict_patches;
        std::lock_guard lock(mu_);
        dropped = PruneFinishedLocked();
        size_t active = starting_;
        for (const auto& [n, s] : solves_) active += !s->IsFinal();
        if (active >= limits_.max_active_solves) {
            throw rad::Error(ErrorCode::kResourceExhausted,
                             std::to_string(active) +
                                 " solves are active, the server's limit "
                                 "(--max-solves); cancel one or wait for one to finish");
        }
        ++starting_;
    } catch (...) {
        reactor->Finish(ToGrpcStatus(std::current_exception(), "StartSolve"));
        return reactor;
    }
    // Evaluating the policy and allocating the accumulators is O(patches): off the
    // gRPC thread.
    jobs_.Run([this, reactor, request, response, scene, settings]() mutable {
        std::shared_ptr<Solve> solve;
        FinishWith(reactor, "StartSolve", [&] {
            struct Release {
                RadiosityServiceImpl* self;
                ~Release() {
                    std::lock_guard lock(self->mu_);
                    --self->starting_;
                }
            } release{this};
            // An adaptive solve runs on the grouped scene (built here on the first one),
            // and whatever names patches is read on it, as offline.
            std::shared_ptr<const GroupedScene> grouped;
            if (settings.adaptive.enabled) grouped = scene->Grouped();
            const rad::Scene& solved = grouped ? grouped->grouping.scene : scene->scene;
            OnSolvedScene(grouped.get(), *scene, [&] {
                SetRegion(request->options().region(), solved, &settings);
                settings.policy =
                    *PolicyFromProto(request->options().policy(), solved).spec;
            });
            std::vector<std::string> warnings;
            for (const std::string& w : scene->scene.warnings()) {
                warnings.push_back(scene->scene.name() + ": " + w);
            }
            uint64_t number;
            {
                std::lock_guard lock(mu_);
                number = next_solve_++;
            }
            solve = std::make_shared<Solve>("solve-" + std::to_string(number), scene,
                                            settings, std::move(warnings), &shares_);
            if (state_dir_) solve->KeepIn(state_dir_, request->SerializeAsString());
            if (cluster_) solve->ReplicateOn(cluster_, request->SerializeAsString());
            {
                std::lock_guard lock(mu_);
                solves_.emplace(number, solve);
            }
            solve->Start();
            if (shutting_down_) {  // BeginShutdown ran while this one was being set up
                solve->Cancel("the server is shutting down");
            }
            ToProto(*solve, /*with_events=*/true, response);
        });
    });
    return reactor;
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::GetSolve(
    grpc::CallbackServerContext* context, const pb::GetSolveRequest* request,
    pb::SolveStatus* response) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("GetSolve", context));
        return reactor;
    }
    FinishWith(reactor, "GetSolve", [&] {
        ToProto(*FindSolve(request->solve_id()), /*with_events=*/true, response);
    });
    return reactor;
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::ListSolves(
    grpc::CallbackServerContext* context, const pb::ListSolvesRequest*,
    pb::ListSolvesResponse* response) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("ListSolves", context));
        return reactor;
    }
    FinishWith(reactor, "ListSolves", [&] {
        std::vector<std::shared_ptr<Solve>> all, dropped;
        {
            std::lock_guard lock(mu_);
            // Finished solves past --max-finished-solves go as soon as anyone could see
            // them, not only when the next solve starts.
            dropped = PruneFinishedLocked();
            for (const auto& [n, s] : solves_) all.push_back(s);
        }
        for (const auto& s : all)
            ToProto(*s, /*with_events=*/false, response->add_solves());
    });
    return reactor;
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::UpdateSolve(
    grpc::CallbackServerContext* context, const pb::UpdateSolveRequest* request,
    pb::SolveStatus* response) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("UpdateSolve", context));
        return reactor;
    }
    std::shared_ptr<Solve> solve;
    try {
        solve = FindSolve(request->solve_id());
        const pb::UpdateSolveRequest& r = *request;
        if (!r.has_policy() && !r.has_walk() && !r.has_max_paths() &&
            !r.has_max_seconds() && !r.has_target_relative_error() &&
            r.action() == pb::UpdateSolveRequest::ACTION_UNSPECIFIED) {
            ThrowInvalid(
                "UpdateSolve: nothing to change (give a policy, a walk, a stopping rule "
                "field or an action)");
        }
        if (r.action() != pb::UpdateSolveRequest::ACTION_UNSPECIFIED &&
            r.action() != pb::UpdateSolveRequest::ACTION_PAUSE &&
            r.action() != pb::UpdateSolveRequest::ACTION_RESUME) {
            ThrowInvalid("action: unknown value " + std::to_string(r.action()));
        }
        if (r.has_policy_at_paths() && !r.has_policy() && !r.has_walk()) {
            ThrowInvalid("policy_at_paths needs a policy or a walk");
        }
        if (r.has_walk() && solve->adaptive()) CheckAdaptiveWalk(r.walk());
        if (r.has_max_seconds()) CheckStoppingValue("max_seconds", r.max_seconds());
        if (r.has_target_relative_error()) {
            CheckStoppingValue("target_relative_error", r.target_relative_error());
        }
    } catch (...) {
        reactor->Finish(ToGrpcStatus(std::current_exception(), "UpdateSolve"));
        return reactor;
    }
    // A new policy is evaluated over all patches: off the gRPC thread.
    jobs_.Run([reactor, request, response, solve] {
        FinishWith(reactor, "UpdateSolve", [&] {
            const pb::UpdateSolveRequest& r = *request;
            std::optional<PolicyRequest> policy;
            OnSolvedScene(solve->grouped(), solve->scene(), [&] {
                if (r.has_policy()) {
                    policy = PolicyFromProto(r.policy(), solve->solve_scene());
                }
                if (r.has_walk()) {
                    if (!policy) policy.emplace();  // the policy in force goes on
                    policy->walk = WalkRequestFromProto(r.walk(), solve->solve_scene());
                }
            });
            // The action first: if the state forbids it, nothing else changes either.
            if (r.action() == pb::UpdateSolveRequest::ACTION_PAUSE) solve->Pause();
            if (r.action() == pb::UpdateSolveRequest::ACTION_RESUME) solve->Resume();
            if (r.has_max_paths() || r.has_max_seconds() ||
                r.has_target_relative_error()) {
                solve->ChangeStopping(
                    r.has_max_paths() ? std::optional(r.max_paths()) : std::nullopt,
                    r.has_max_seconds() ? std::optional(r.max_seconds()) : std::nullopt,
                    r.has_target_relative_error()
                        ? std::optional(r.target_relative_error())
                        : std::nullopt);
            }
            if (policy) {
                solve->ChangePolicy(std::move(*policy),
                                    r.has_policy_at_paths()
                                        ? std::optional(r.policy_at_paths())
                                        : std::nullopt);
            }
            ToProto(*solve, /*with_events=*/true, response);
        });
    });
    return reactor;
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::CancelSolve(
    grpc::CallbackServerContext* context, const pb::CancelSolveRequest* request,
    pb::SolveStatus* response) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("CancelSolve", context));
        return reactor;
    }
    FinishWith(reactor, "CancelSolve", [&] {
        std::shared_ptr<Solve> solve = FindSolve(request->solve_id());
        solve->Cancel("cancelled by a client");
        spdlog::info("solve cancel requested id={} peer={}", solve->id(),
                     context->peer());
        ToProto(*solve, /*with_events=*/true, response);
    });
    return reactor;
}

grpc::ServerUnaryReactor* RadiosityServiceImpl::DeleteSolve(
    grpc::CallbackServerContext* context, const pb::DeleteSolveRequest* request,
    pb::DeleteSolveResponse*) {
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    if (!Authorized(context)) {
        reactor->Finish(Unauthenticated("DeleteSolve", context));
        return reactor;
    }
    FinishWith(reactor, "DeleteSolve", [&] {
        std::shared_ptr<Solve> solve = FindSolve(request->solve_id());
        if (!solve->IsFinal()) {
            throw rad::Error(ErrorCode::kFailedPrecondition,
                             solve->id() + " is still active; cancel it first");
        }
        solve->Forget();
        std::lock_guard lock(mu_);
        solves_.erase(ResourceNumber("solve-", request->solve_id()));
        spdlog::info("solve deleted id={}", solve->id());
    });
    return reactor;
}

grpc::ServerWriteReactor<pb::SolveUpdate>* RadiosityServiceImpl::WatchSolve(
    grpc::CallbackServerContext* context, const pb::WatchSolveRequest* request) {
    if (!Authorized(context)) {
        return new FailedStream<pb::SolveUpdate>(Unauthenticated("WatchSolve", context));
    }
    try {
        CreditStream::Target target = WatchTarget(*request);
        return new SnapshotStream(std::move(target.solve), std::move(target.selection),
                                  target.min_interval, /*once=*/false);
    } catch (...) {
        return FailStream<pb::SolveUpdate>("WatchSolve");
    }
}

CreditStream::Target RadiosityServiceImpl::WatchTarget(
    const pb::WatchSolveRequest& request) {
    CreditStream::Target target;
    target.solve = FindSolve(request.solve_id());
    target.min_interval = request.min_interval_seconds();
    if (!std::isfinite(target.min_interval) || target.min_interval < 0 ||
        target.min_interval > 3600) {
        ThrowInvalid("min_interval_seconds must be in [0, 3600]");
    }
    target.selection =
        SelectionFromProto(request.patches(), request.max_patches_per_message(),
                           target.solve->solve_scene().num_patches());
    return target;
}

grpc::ServerBidiReactor<pb::WatchSolveWithCreditRequest, pb::SolveUpdate>*
RadiosityServiceImpl::WatchSolveWithCredit(grpc::CallbackServerContext* context) {
    if (!Authorized(context)) {
        return new FailedCreditStream(Unauthenticated("WatchSolveWithCredit", context));
    }
    // The service outlives its calls (the server waits for them before it goes).
    return new CreditStream(
        [this](const pb::WatchSolveRequest& request) { return WatchTarget(request); });
}

grpc::ServerWriteReactor<pb::SolveUpdate>* RadiosityServiceImpl::GetResult(
    grpc::CallbackServerContext* context, const pb::GetResultRequest* request) {
    if (!Authorized(context)) {
        return new FailedStream<pb::SolveUpdate>(Unauthenticated("GetResult", context));
    }
    try {
        std::shared_ptr<Solve> solve = FindSolve(request->solve_id());
        Selection selection =
            SelectionFromProto(request->patches(), request->max_patches_per_message(),
                               solve->solve_scene().num_patches());
        return new SnapshotStream(std::move(solve), std::move(selection), 0,
                                  /*once=*/true);
    } catch (...) {
        return FailStream<pb::SolveUpdate>("GetResult");
    }
}

grpc::ServerWriteReactor<pb::ExportChunk>* RadiosityServiceImpl::ExportResult(
    grpc::CallbackServerContext* context, const pb::ExportResultRequest* request) {
    if (!Authorized(context)) {
        return new FailedStream<pb::ExportChunk>(
            Unauthenticated("ExportResult", context));
    }
    try {
        return new ExportStream(&context_, FindSolve(request->solve_id()), *request);
    } catch (...) {
        return FailStream<pb::ExportChunk>("ExportResult");
    }
}

}  // namespace rad::service
