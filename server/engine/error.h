// File: error.h
// The engine's one error type. Every failure a user can cause (a malformed scene, an
// out-of-range option, a request past a limit) is thrown as rad::Error with a code and a
// message that says what is wrong and where. The codes mirror the canonical status codes
// that the service maps one to one onto gRPC codes; the engine itself knows nothing of
// gRPC.
#pragma once

#include <stdexcept>
#include <string>

namespace rad {

enum class ErrorCode {
    kInvalidArgument,     // bad scene data or options
    kNotFound,            // unknown file, built-in or id
    kResourceExhausted,   // past a configured limit
    kFailedPrecondition,  // illegal state change
    kCancelled,           // the caller asked to stop
    kInternal,            // a bug or a library failure
};

class Error : public std::runtime_error {
  public:
    Error(ErrorCode code, const std::string& message)
        : std::runtime_error(message), code_(code) {}
    ErrorCode code() const { return code_; }

  private:
    ErrorCode code_;
};

[[noreturn]] inline void ThrowInvalid(const std::string& message) {
    throw Error(ErrorCode::kInvalidArgument, message);
}

}  // namespace rad
