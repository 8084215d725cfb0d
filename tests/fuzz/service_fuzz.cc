// File: tests/fuzz/service_fuzz.cc
// Fuzzes the service's request handling: an input is up to 8 calls, each a selector byte
// (which RPC), a 2-byte little-endian length and that many bytes, parsed as the RPC's
// request message (ParseFromArray; a call whose bytes do not parse is skipped). UploadScene
// takes its bytes as a stream of up to 8 messages, each a length byte and a message. The
// calls go to one in-process RadiosityServer over its in-process channel, started once,
// with tiny limits (patches, scenes, solves, one worker thread) so that one input costs
// little. The id "@" in a scene_id or solve_id stands for a built-in box loaded at start or
// for the last solve started, so that calls reach past the id lookup. After each input the
// solves it started are cancelled and the scenes it uploaded deleted.
#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "radiosity/v1/radiosity.grpc.pb.h"
#include "service/server.h"

namespace {

namespace pb = ::radiosity::v1;

struct Fixture {
    std::unique_ptr<rad::service::RadiosityServer> server;
    std::unique_ptr<pb::RadiosityService::Stub> stub;
    std::string scene_id;  // the built-in box "@" stands for
    std::string solve_id;  // the last solve started

    Fixture() {
        // The server logs every refused request; thousands a second would only slow it.
        spdlog::set_level(spdlog::level::off);
        rad::service::ServerOptions options;
        options.listen = "127.0.0.1:0";
        options.limits.max_scene_bytes = 64 << 10;
        options.limits.max_patches = 2000;
        options.limits.max_scenes = 4;
        options.limits.max_active_solves = 2;
        options.limits.max_finished_solves = 2;
        options.limits.max_form_factor_bytes = 8 << 20;
        options.limits.max_predict_patches = 50;
        options.limits.threads = 1;
        options.max_receive_message_bytes = 1 << 20;
        server = std::make_unique<rad::service::RadiosityServer>(options);
        stub = pb::RadiosityService::NewStub(server->InProcessChannel());
        grpc::ClientContext context;
        pb::LoadBuiltinSceneRequest request;
        request.set_spec("builtin:box");
        pb::SceneInfo info;
        stub->LoadBuiltinScene(&context, request, &info);
        scene_id = info.scene_id();
    }
};

Fixture& TheFixture() {
    // Never destroyed: a server shut down at exit would only slow libFuzzer's exit.
    static Fixture* fixture = new Fixture;
    return *fixture;
}

// Replaces "@" in the message's top-level scene_id and solve_id by the fixture's ids.
void SubstituteIds(google::protobuf::Message* message, const Fixture& f) {
    const google::protobuf::Descriptor* d = message->GetDescriptor();
    const google::protobuf::Reflection* r = message->GetReflection();
    for (const auto& [name, id] : {std::pair{"scene_id", &f.scene_id},
                                   std::pair{"solve_id", &f.solve_id}}) {
        const google::protobuf::FieldDescriptor* field = d->FindFieldByName(name);
        if (field && field->type() == google::protobuf::FieldDescriptor::TYPE_STRING &&
            !field->is_repeated() && r->GetString(*message, field) == "@") {
            r->SetString(message, field, *id);
        }
    }
}

// A call with a deadline, so that no input can block the harness.
struct Call {
    grpc::ClientContext context;
    Call() {
        context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    }
};

template <class Request>
bool Parse(const std::string& bytes, const Fixture& f, Request* request) {
    if (!request->ParseFromArray(bytes.data(), int(bytes.size()))) return false;
    SubstituteIds(request, f);
    return true;
}

// Reads a few messages of a server stream, then cancels it.
template <class Message, class Reader>
void ReadSome(Call& call, Reader& reader) {
    Message message;
    for (int i = 0; i < 4 && reader->Read(&message); ++i) {
    }
    call.context.TryCancel();
    reader->Finish();
}

void Upload(Fixture& f, const std::string& bytes, std::vector<std::string>* uploaded) {
    Call call;
    pb::SceneInfo info;
    auto writer = f.stub->UploadScene(&call.context, &info);
    size_t at = 0;
    for (int n = 0; n < 8 && at < bytes.size(); ++n) {
        const size_t length = std::min<size_t>(uint8_t(bytes[at]), bytes.size() - at - 1);
        pb::UploadSceneRequest part;
        if (part.ParseFromArray(bytes.data() + at + 1, int(length)) && !writer->Write(part))
            break;
        at += 1 + length;
    }
    writer->WritesDone();
    if (writer->Finish().ok()) uploaded->push_back(info.scene_id());
}

void OneCall(Fixture& f, uint8_t selector, const std::string& bytes,
             std::vector<std::string>* started, std::vector<std::string>* uploaded) {
    Call call;
    switch (selector % 13) {
        case 0:
            Upload(f, bytes, uploaded);
            break;
        case 1: {
            pb::LoadBuiltinSceneRequest request;
            pb::SceneInfo info;
            if (Parse(bytes, f, &request) &&
                f.stub->LoadBuiltinScene(&call.context, request, &info).ok())
                uploaded->push_back(info.scene_id());
            break;
        }
        case 2: {
            pb::ListScenesRequest request;
            pb::ListScenesResponse response;
            if (Parse(bytes, f, &request)) f.stub->ListScenes(&call.context, request, &response);
            break;
        }
        case 3: {
            pb::GetSceneRequest request;
            pb::SceneInfo info;
            if (Parse(bytes, f, &request)) f.stub->GetScene(&call.context, request, &info);
            break;
        }
        case 4: {
            pb::DeleteSceneRequest request;
            pb::DeleteSceneResponse response;
            // The built-in box stays: the ids of later inputs stand for it.
            if (Parse(bytes, f, &request) && request.scene_id() != f.scene_id)
                f.stub->DeleteScene(&call.context, request, &response);
            break;
        }
        case 5: {
            pb::StartSolveRequest request;
            pb::SolveStatus status;
            if (Parse(bytes, f, &request) &&
                f.stub->StartSolve(&call.context, request, &status).ok()) {
                f.solve_id = status.solve_id();
                started->push_back(status.solve_id());
            }
            break;
        }
        case 6: {
            pb::GetSolveRequest request;
            pb::SolveStatus status;
            if (Parse(bytes, f, &request)) f.stub->GetSolve(&call.context, request, &status);
            break;
        }
        case 7: {
            pb::ListSolvesRequest request;
            pb::ListSolvesResponse response;
            if (Parse(bytes, f, &request)) f.stub->ListSolves(&call.context, request, &response);
            break;
        }
        case 8: {
            pb::UpdateSolveRequest request;
            pb::SolveStatus status;
            if (Parse(bytes, f, &request)) f.stub->UpdateSolve(&call.context, request, &status);
            break;
        }
        case 9: {
            pb::CancelSolveRequest request;
            pb::SolveStatus status;
            if (Parse(bytes, f, &request)) f.stub->CancelSolve(&call.context, request, &status);
            break;
        }
        case 10: {
            pb::DeleteSolveRequest request;
            pb::DeleteSolveResponse response;
            if (Parse(bytes, f, &request)) f.stub->DeleteSolve(&call.context, request, &response);
            break;
        }
        case 11: {
            pb::WatchSolveRequest request;
            if (!Parse(bytes, f, &request)) break;
            auto reader = f.stub->WatchSolve(&call.context, request);
            ReadSome<pb::SolveUpdate>(call, reader);
            break;
        }
        case 12: {
            // GetResult and ExportResult share a selector: the length's low bit picks.
            if (bytes.size() % 2 == 0) {
                pb::GetResultRequest request;
                if (!Parse(bytes, f, &request)) break;
                auto reader = f.stub->GetResult(&call.context, request);
                ReadSome<pb::SolveUpdate>(call, reader);
            } else {
                pb::ExportResultRequest request;
                if (!Parse(bytes, f, &request)) break;
                // A PNG is rendered whole before its first chunk: keep it small.
                request.set_width(std::min(request.width(), 32u));
                request.set_height(std::min(request.height(), 32u));
                auto reader = f.stub->ExportResult(&call.context, request);
                ReadSome<pb::ExportChunk>(call, reader);
            }
            break;
        }
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    Fixture& f = TheFixture();
    std::vector<std::string> started, uploaded;
    size_t at = 0;
    for (int n = 0; n < 8 && at + 3 <= size; ++n) {
        const uint8_t selector = data[at];
        const size_t length =
            std::min<size_t>(data[at + 1] | size_t(data[at + 2]) << 8, size - at - 3);
        const std::string bytes(reinterpret_cast<const char*>(data + at + 3), length);
        OneCall(f, selector, bytes, &started, &uploaded);
        at += 3 + length;
    }
    for (const std::string& id : started) {
        Call call;
        pb::CancelSolveRequest request;
        request.set_solve_id(id);
        pb::SolveStatus status;
        f.stub->CancelSolve(&call.context, request, &status);
        // Deleted once it has stopped (a cancel lands at the next chunk), so that no solve
        // outlives its input: finished solves would hold the uploaded scenes, and a solve's
        // walker holds its per-thread scratch in TBB's allocator, which LeakSanitizer does
        // not scan, so libFuzzer's check after the input would take its buffers for leaks.
        for (int tries = 0; tries < 2000; ++tries) {
            Call get;
            pb::GetSolveRequest query;
            query.set_solve_id(id);
            if (!f.stub->GetSolve(&get.context, query, &status).ok()) break;
            if (status.state() != pb::SOLVE_STATE_RUNNING &&
                status.state() != pb::SOLVE_STATE_PAUSED) {
                Call remove;
                pb::DeleteSolveRequest deletion;
                deletion.set_solve_id(id);
                pb::DeleteSolveResponse deleted;
                f.stub->DeleteSolve(&remove.context, deletion, &deleted);
                break;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
    }
    for (const std::string& id : uploaded) {
        Call call;
        pb::DeleteSceneRequest request;
        request.set_scene_id(id);
        pb::DeleteSceneResponse response;
        f.stub->DeleteScene(&call.context, request, &response);
    }
    return 0;
}
