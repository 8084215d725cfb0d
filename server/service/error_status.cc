#include "service/error_status.h"

#include <spdlog/spdlog.h>

#include <new>
#include <stdexcept>
#include <string>

#include "engine/error.h"
#include "service/metrics.h"

namespace rad::service {

grpc::Status ToGrpcStatus(std::exception_ptr error, std::string_view rpc) {
    grpc::StatusCode code = grpc::StatusCode::INTERNAL;
    std::string message;
    try {
        std::rethrow_exception(error);
    } catch (const rad::Error& e) {
        message = e.what();
        switch (e.code()) {
            case ErrorCode::kInvalidArgument:
                code = grpc::StatusCode::INVALID_ARGUMENT;
                break;
            case ErrorCode::kNotFound:
                code = grpc::StatusCode::NOT_FOUND;
                break;
            case ErrorCode::kResourceExhausted:
                code = grpc::StatusCode::RESOURCE_EXHAUSTED;
                break;
            case ErrorCode::kFailedPrecondition:
                code = grpc::StatusCode::FAILED_PRECONDITION;
                break;
            case ErrorCode::kCancelled:
                code = grpc::StatusCode::CANCELLED;
                break;
            case ErrorCode::kInternal:
                code = grpc::StatusCode::INTERNAL;
                break;
        }
    } catch (const std::bad_alloc&) {
        code = grpc::StatusCode::RESOURCE_EXHAUSTED;
        message = "the server ran out of memory for this request; others go on";
    } catch (const std::length_error& e) {
        // A container asked for more than it can ever hold: a size from the request that
        // no memory could serve, the same for the client as running out.
        code = grpc::StatusCode::RESOURCE_EXHAUSTED;
        message =
            std::string("the request needs more memory than the server can give (") +
            e.what() + "); others go on";
    } catch (const std::exception& e) {
        message = std::string("internal error: ") + e.what();
    } catch (...) {
        message = "internal error";
    }
    if (code == grpc::StatusCode::INTERNAL ||
        code == grpc::StatusCode::RESOURCE_EXHAUSTED) {
        spdlog::error("rpc={} code={} error=\"{}\"", rpc, int(code), message);
    } else {
        spdlog::warn("rpc={} code={} error=\"{}\"", rpc, int(code), message);
    }
    Metrics::Global().CountRejected(int(code));
    return grpc::Status(code, message);
}

}  // namespace rad::service
