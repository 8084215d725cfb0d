#include "client/remote_client.h"

#include <grpcpp/support/client_interceptor.h>

#include <cctype>
#include <chrono>
#include <filesystem>
#include <sstream>

#include "engine/error.h"
#include "engine/file_util.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace rad::cli {
namespace {

void Check(const grpc::Status& status) {
    if (!status.ok()) throw RemoteError(status);
}

// The names after `mtllib` statements, in order.
std::vector<std::string> MtlLibraries(const std::string& obj_text) {
    std::vector<std::string> names;
    std::istringstream lines(obj_text);
    std::string line;
    while (std::getline(lines, line)) {
        std::istringstream tokens(line);
        std::string keyword, name;
        if (!(tokens >> keyword) || keyword != "mtllib") continue;
        while (tokens >> name) names.push_back(name);
    }
    return names;
}

[[noreturn]] void BadStream(const std::string& what) {
    throw RemoteError(
        grpc::Status(grpc::StatusCode::DATA_LOSS, "bad update stream: " + what));
}

}  // namespace

// Adds the bearer token to every call's initial metadata, so that code holding the stub
// (tests, the benchmark) needs no token of its own. A call credential would do the same
// over TLS only; the token also protects a plaintext loopback server.
class BearerInterceptor : public grpc::experimental::Interceptor {
  public:
    explicit BearerInterceptor(const std::string* value) : value_(value) {}
    void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
        if (methods->QueryInterceptionHookPoint(
                grpc::experimental::InterceptionHookPoints::PRE_SEND_INITIAL_METADATA)) {
            methods->GetSendInitialMetadata()->insert({"authorization", *value_});
        }
        methods->Proceed();
    }

  private:
    const std::string* value_;
};

class BearerInterceptorFactory
    : public grpc::experimental::ClientInterceptorFactoryInterface {
  public:
    explicit BearerInterceptorFactory(const std::string& token)
        : value_("Bearer " + token) {}
    grpc::experimental::Interceptor* CreateClientInterceptor(
        grpc::experimental::ClientRpcInfo*) override {
        return new BearerInterceptor(&value_);
    }

  private:
    const std::string value_;  // lives as long as the channel, which owns the factory
};

std::string ReadTokenFile(const std::string& path) {
    std::optional<std::string> text = ReadWholeFile(path);
    if (!text) ThrowInvalid("token file '" + path + "': cannot read it");
    while (!text->empty() && std::isspace(static_cast<unsigned char>(text->back())))
        text->pop_back();
    if (text->empty()) ThrowInvalid("token file '" + path + "' is empty");
    return *text;
}

ChannelSecurity SecurityFromFlags(const std::string& tls_ca,
                                  const std::string& token_file) {
    ChannelSecurity s;
    s.tls_ca_file = tls_ca;
    if (!token_file.empty()) s.token = ReadTokenFile(token_file);
    return s;
}

std::shared_ptr<grpc::Channel> MakeChannel(const std::string& server,
                                           const ChannelSecurity& security) {
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(64 << 20);
    std::shared_ptr<grpc::ChannelCredentials> credentials =
        grpc::InsecureChannelCredentials();
    if (!security.tls_ca_file.empty()) {
        std::optional<std::string> ca = ReadWholeFile(security.tls_ca_file);
        if (!ca || ca->empty()) {
            ThrowInvalid("--tls-ca '" + security.tls_ca_file + "': cannot read it");
        }
        grpc::SslCredentialsOptions ssl;
        ssl.pem_root_certs = *ca;
        credentials = grpc::SslCredentials(ssl);
        if (!security.tls_server_name.empty()) {
            args.SetSslTargetNameOverride(security.tls_server_name);
        }
    }
    if (security.token.empty()) {
        return grpc::CreateCustomChannel(server, credentials, args);
    }
    std::vector<std::unique_ptr<grpc::experimental::ClientInterceptorFactoryInterface>>
        interceptors;
    interceptors.push_back(std::make_unique<BearerInterceptorFactory>(security.token));
    return grpc::experimental::CreateCustomChannelWithInterceptors(
        server, credentials, args, std::move(interceptors));
}

bool SnapshotAssembler::Add(const pb::SolveUpdate& u) {
    if (u.part_count() == 0 || u.part_index() >= u.part_count())
        BadStream("part numbers");
    if (u.part_index() != next_part_ ||
        (next_part_ > 0 && u.snapshot() != building_.head.snapshot())) {
        BadStream("parts out of order");
    }
    if (u.radiosity_size() != u.variance_size() || u.radiosity_size() % 3 != 0 ||
        (u.patch_indices_size() > 0 &&
         3 * u.patch_indices_size() != u.radiosity_size()) ||
        (u.paths_size() > 0 && 3 * u.paths_size() != u.radiosity_size())) {
        BadStream("per-patch array sizes");
    }
    if (u.leaf_radiosity_size() != 3 * u.leaf_ids_size() ||
        u.leaf_variance_size() != 3 * u.leaf_ids_size()) {
        BadStream("leaf array sizes");
    }
    if (next_part_ == 0) {
        building_ = RemoteSnapshot();
        building_.head = u;
        building_.head.clear_radiosity();
        building_.head.clear_variance();
        building_.head.clear_patch_indices();
        building_.head.clear_paths();
        building_.head.clear_elements();
        building_.head.clear_leaf_ids();
        building_.head.clear_leaf_radiosity();
        building_.head.clear_leaf_variance();
        building_.has_patches = u.has_patches();
        building_.has_leaf_values = u.has_leaf_values();
        grown_.reset();
    }
    if (u.elements_size() > 0) {
        if (!grown_) {
            grown_ = mesh_ ? std::make_shared<std::vector<pb::Element>>(*mesh_)
                           : std::make_shared<std::vector<pb::Element>>();
        }
        for (const pb::Element& e : u.elements()) {
            if (e.id() != grown_->size()) BadStream("elements out of order");
            if (e.polygon_size() % 3 != 0) BadStream("an element's polygon size");
            grown_->push_back(e);
        }
    }
    building_.leaf_ids.insert(building_.leaf_ids.end(), u.leaf_ids().begin(),
                              u.leaf_ids().end());
    building_.leaf_radiosity.insert(building_.leaf_radiosity.end(),
                                    u.leaf_radiosity().begin(), u.leaf_radiosity().end());
    building_.leaf_variance.insert(building_.leaf_variance.end(),
                                   u.leaf_variance().begin(), u.leaf_variance().end());
    const int n = u.radiosity_size() / 3;
    for (int k = 0; k < n; ++k) {
        building_.patches.push_back(u.patch_indices_size() > 0
                                        ? u.patch_indices(k)
                                        : uint32_t(u.first_patch() + k));
    }
    building_.radiosity.insert(building_.radiosity.end(), u.radiosity().begin(),
                               u.radiosity().end());
    building_.variance.insert(building_.variance.end(), u.variance().begin(),
                              u.variance().end());
    building_.paths.insert(building_.paths.end(), u.paths().begin(), u.paths().end());
    if (++next_part_ < u.part_count()) return false;
    next_part_ = 0;
    if (grown_) mesh_ = std::move(grown_);
    building_.elements = mesh_;
    done_ = std::move(building_);
    return true;
}

RemoteClient::RemoteClient(const std::string& server, const ChannelSecurity& security)
    : RemoteClient(MakeChannel(server, security)) {}

RemoteClient::RemoteClient(std::shared_ptr<grpc::Channel> channel)
    : channel_(std::move(channel)), stub_(pb::RadiosityService::NewStub(channel_)) {}

pb::SceneInfo RemoteClient::UploadText(
    const std::string& obj_name, const std::string& obj_text,
    const std::vector<std::pair<std::string, std::string>>& mtls, double max_edge,
    size_t chunk_bytes) {
    grpc::ClientContext context;
    pb::SceneInfo info;
    auto writer = stub_->UploadScene(&context, &info);
    pb::UploadSceneRequest request;
    request.mutable_header()->set_obj_file(obj_name);
    request.mutable_header()->set_max_edge(max_edge);
    bool open = writer->Write(request);
    auto send = [&](const std::string& file, const std::string& bytes) {
        // At least one chunk per file, so that an empty file still arrives.
        for (size_t offset = 0; open && (offset < bytes.size() || offset == 0);) {
            const size_t n = std::min(chunk_bytes, bytes.size() - offset);
            request.mutable_chunk()->set_file(file);
            request.mutable_chunk()->set_data(bytes.substr(offset, n));
            open = writer->Write(request);
            offset += n;
            if (n == 0) break;
        }
    };
    send(obj_name, obj_text);
    for (const auto& [name, text] : mtls) send(name, text);
    // A failed Write means the server has ended the call (e.g. a limit); Finish says why.
    if (open) writer->WritesDone();
    Check(writer->Finish());
    return info;
}

pb::SceneInfo RemoteClient::UploadObj(const std::string& path, double max_edge,
                                      size_t chunk_bytes) {
    std::optional<std::string> obj = ReadWholeFile(path);
    if (!obj) throw rad::Error(ErrorCode::kNotFound, path + ": cannot open scene file");
    const std::filesystem::path dir = std::filesystem::path(path).parent_path();
    std::vector<std::pair<std::string, std::string>> mtls;
    for (const std::string& name : MtlLibraries(*obj)) {
        // One missing here is left for the server to report, with the OBJ's name.
        if (std::optional<std::string> text = ReadWholeFile(dir / name)) {
            mtls.emplace_back(name, std::move(*text));
        }
    }
    return UploadText(path, *obj, mtls, max_edge, chunk_bytes);
}

pb::SceneInfo RemoteClient::LoadBuiltin(const std::string& spec, double max_edge) {
    grpc::ClientContext context;
    pb::LoadBuiltinSceneRequest request;
    request.set_spec(spec);
    request.set_max_edge(max_edge);
    pb::SceneInfo info;
    Check(stub_->LoadBuiltinScene(&context, request, &info));
    return info;
}

pb::SceneInfo RemoteClient::LoadScene(const std::string& spec, double max_edge) {
    if (spec.rfind("builtin:", 0) == 0) return LoadBuiltin(spec, max_edge);
    return UploadObj(spec, max_edge);
}

pb::SceneInfo RemoteClient::GetScene(const std::string& id) {
    grpc::ClientContext context;
    pb::GetSceneRequest request;
    request.set_scene_id(id);
    pb::SceneInfo info;
    Check(stub_->GetScene(&context, request, &info));
    return info;
}

std::vector<pb::SceneInfo> RemoteClient::ListScenes() {
    grpc::ClientContext context;
    pb::ListScenesResponse response;
    Check(stub_->ListScenes(&context, pb::ListScenesRequest(), &response));
    return {response.scenes().begin(), response.scenes().end()};
}

void RemoteClient::DeleteScene(const std::string& id) {
    grpc::ClientContext context;
    pb::DeleteSceneRequest request;
    request.set_scene_id(id);
    pb::DeleteSceneResponse response;
    Check(stub_->DeleteScene(&context, request, &response));
}

pb::SolveStatus RemoteClient::StartSolve(const pb::StartSolveRequest& request) {
    grpc::ClientContext context;
    pb::SolveStatus status;
    Check(stub_->StartSolve(&context, request, &status));
    return status;
}

pb::SolveStatus RemoteClient::GetSolve(const std::string& id) {
    grpc::ClientContext context;
    pb::GetSolveRequest request;
    request.set_solve_id(id);
    pb::SolveStatus status;
    Check(stub_->GetSolve(&context, request, &status));
    return status;
}

std::vector<pb::SolveStatus> RemoteClient::ListSolves() {
    grpc::ClientContext context;
    pb::ListSolvesResponse response;
    Check(stub_->ListSolves(&context, pb::ListSolvesRequest(), &response));
    return {response.solves().begin(), response.solves().end()};
}

pb::SolveStatus RemoteClient::UpdateSolve(const pb::UpdateSolveRequest& request) {
    grpc::ClientContext context;
    pb::SolveStatus status;
    Check(stub_->UpdateSolve(&context, request, &status));
    return status;
}

pb::SolveStatus RemoteClient::CancelSolve(const std::string& id) {
    grpc::ClientContext context;
    pb::CancelSolveRequest request;
    request.set_solve_id(id);
    pb::SolveStatus status;
    Check(stub_->CancelSolve(&context, request, &status));
    return status;
}

void RemoteClient::DeleteSolve(const std::string& id) {
    grpc::ClientContext context;
    pb::DeleteSolveRequest request;
    request.set_solve_id(id);
    pb::DeleteSolveResponse response;
    Check(stub_->DeleteSolve(&context, request, &response));
}

RemoteSnapshot RemoteClient::Watch(
    const pb::WatchSolveRequest& request,
    const std::function<bool(const RemoteSnapshot&)>& on_snapshot, WatchFlow flow,
    int credit) {
    grpc::ClientContext context;
    SnapshotAssembler assembler;
    RemoteSnapshot last;
    pb::SolveUpdate update;
    bool stopped = false, completed = false, received = false;
    // Feeds one update to the assembler and the caller; false to stop reading.
    auto take = [&] {
        received = true;
        completed = assembler.Add(update);
        if (!completed) return true;
        last = assembler.snapshot();
        if (on_snapshot(last)) return true;
        stopped = true;
        context.TryCancel();
        return false;
    };
    grpc::Status status;
    if (flow == WatchFlow::kPlain) {
        auto reader = stub_->WatchSolve(&context, request);
        while (reader->Read(&update) && take()) {
        }
        status = reader->Finish();
    } else {
        auto stream = stub_->WatchSolveWithCredit(&context);
        pb::WatchSolveWithCreditRequest start;
        *start.mutable_start()->mutable_watch() = request;
        start.mutable_start()->set_credit(credit);
        if (stream->Write(start)) {
            pb::WatchSolveWithCreditRequest ack;
            while (stream->Read(&update)) {
                if (!take()) break;
                // Acknowledged once processed; a failed write means the call is over,
                // which the next Read reports.
                if (completed) {
                    ack.mutable_ack()->set_snapshot(update.snapshot());
                    stream->Write(ack);
                }
            }
        }
        if (!stopped) stream->WritesDone();
        status = stream->Finish();
        // A server from before the credit stream: watch it the plain way.
        if (status.error_code() == grpc::StatusCode::UNIMPLEMENTED && !received)
            return Watch(request, on_snapshot, WatchFlow::kPlain);
    }
    if (!stopped) Check(status);
    return last;
}

std::vector<rad::PatchResult> RemoteClient::GetResult(const std::string& id,
                                                      pb::SolveUpdate* head) {
    grpc::ClientContext context;
    pb::GetResultRequest request;
    request.set_solve_id(id);
    auto reader = stub_->GetResult(&context, request);
    SnapshotAssembler assembler;
    pb::SolveUpdate update;
    bool complete = false;
    while (reader->Read(&update)) complete = assembler.Add(update) || complete;
    Check(reader->Finish());
    if (!complete) BadStream("no complete snapshot");
    const RemoteSnapshot& s = assembler.snapshot();
    if (!s.has_patches) {
        throw RemoteError(grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                                       id + " has no per-patch estimate"));
    }
    std::vector<rad::PatchResult> results(s.patches.size());
    for (size_t k = 0; k < results.size(); ++k) {
        for (int c = 0; c < 3; ++c) {
            results[k].radiosity[c] = s.radiosity[3 * k + c];
            results[k].variance[c] = s.variance[3 * k + c];
        }
    }
    if (head) *head = s.head;
    return results;
}

std::string RemoteClient::Export(const std::string& id, pb::ExportFormat format,
                                 int width, int height) {
    grpc::ClientContext context;
    pb::ExportResultRequest request;
    request.set_solve_id(id);
    request.set_format(format);
    request.set_width(uint32_t(width));
    request.set_height(uint32_t(height));
    auto reader = stub_->ExportResult(&context, request);
    std::string data;
    pb::ExportChunk chunk;
    while (reader->Read(&chunk)) {
        if (data.empty()) data.reserve(chunk.total_bytes());
        data += chunk.data();
    }
    Check(reader->Finish());
    return data;
}

bool RemoteClient::Healthy(double timeout_seconds, std::string* status_text,
                           const std::string& service) {
    auto health = grpc::health::v1::Health::NewStub(channel_);
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() +
                         std::chrono::milliseconds(int64_t(timeout_seconds * 1000)));
    grpc::health::v1::HealthCheckResponse response;
    grpc::health::v1::HealthCheckRequest request;
    request.set_service(service);
    grpc::Status status = health->Check(&context, request, &response);
    if (!status.ok()) {
        *status_text = status.error_code() == grpc::StatusCode::NOT_FOUND
                           ? "unknown service: " + status.error_message()
                           : "unreachable: " + status.error_message();
        return false;
    }
    *status_text =
        grpc::health::v1::HealthCheckResponse::ServingStatus_Name(response.status());
    return response.status() == grpc::health::v1::HealthCheckResponse::SERVING;
}

}  // namespace rad::cli
