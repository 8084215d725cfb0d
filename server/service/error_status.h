// File: error_status.h
// The one place where failures become gRPC statuses. Handlers catch whatever escapes
// them and pass it here: rad::Error codes map one to one onto gRPC codes (the engine's
// codes mirror the canonical ones), anything else becomes RESOURCE_EXHAUSTED (out of
// memory) or INTERNAL. Every mapped error is logged once, with the RPC it came from.
#pragma once

#include <grpcpp/support/status.h>

#include <exception>
#include <string_view>

namespace rad::service {

grpc::Status ToGrpcStatus(std::exception_ptr error, std::string_view rpc);

}  // namespace rad::service
