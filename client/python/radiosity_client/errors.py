# File: errors.py
# Typed errors for the radiosity service's status codes: every failed call raises a
# subclass of RadiosityError that carries the gRPC code and the server's message, so that
# callers catch the kind of failure they can act on (NotFound for an unknown id,
# InvalidArgument for a bad scene or option, ...) instead of parsing grpc.RpcError.
import grpc


class RadiosityError(Exception):
    """A call to the radiosity service failed.

    Attributes:
        code: the grpc.StatusCode the server (or the channel) answered with.
        message: the server's message, which names what is wrong.
    """

    code = grpc.StatusCode.UNKNOWN

    def __init__(self, message, code=None):
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code

    def __str__(self):
        return f"{self.code.name}: {self.message}"


class Cancelled(RadiosityError):
    """CANCELLED: the call was cancelled, e.g. the server is shutting down."""

    code = grpc.StatusCode.CANCELLED


class Unknown(RadiosityError):
    """UNKNOWN: an error the server did not classify."""

    code = grpc.StatusCode.UNKNOWN


class InvalidArgument(RadiosityError):
    """INVALID_ARGUMENT: a malformed scene (file, line, what is wrong) or a bad option."""

    code = grpc.StatusCode.INVALID_ARGUMENT


class DeadlineExceeded(RadiosityError):
    """DEADLINE_EXCEEDED: the call's timeout passed (the solve itself goes on)."""

    code = grpc.StatusCode.DEADLINE_EXCEEDED


class NotFound(RadiosityError):
    """NOT_FOUND: an unknown scene or solve id, or an unknown built-in scene."""

    code = grpc.StatusCode.NOT_FOUND


class AlreadyExists(RadiosityError):
    """ALREADY_EXISTS."""

    code = grpc.StatusCode.ALREADY_EXISTS


class PermissionDenied(RadiosityError):
    """PERMISSION_DENIED."""

    code = grpc.StatusCode.PERMISSION_DENIED


class ResourceExhausted(RadiosityError):
    """RESOURCE_EXHAUSTED: past a limit the server was started with (the message names
    the flag: --max-scene-bytes, --max-patches, --max-scenes, --max-solves, ...)."""

    code = grpc.StatusCode.RESOURCE_EXHAUSTED


class FailedPrecondition(RadiosityError):
    """FAILED_PRECONDITION: a change the solve's state does not allow (resume a finished
    solve, pause a paused one, delete a running one)."""

    code = grpc.StatusCode.FAILED_PRECONDITION


class Aborted(RadiosityError):
    """ABORTED."""

    code = grpc.StatusCode.ABORTED


class OutOfRange(RadiosityError):
    """OUT_OF_RANGE."""

    code = grpc.StatusCode.OUT_OF_RANGE


class Unimplemented(RadiosityError):
    """UNIMPLEMENTED: the server does not offer this call (an older server)."""

    code = grpc.StatusCode.UNIMPLEMENTED


class Internal(RadiosityError):
    """INTERNAL: a bug on the server's side."""

    code = grpc.StatusCode.INTERNAL


class Unavailable(RadiosityError):
    """UNAVAILABLE: the server cannot be reached (not running, wrong address, a TLS
    handshake that failed)."""

    code = grpc.StatusCode.UNAVAILABLE


class DataLoss(RadiosityError):
    """DATA_LOSS: a stream that broke the API's protocol (parts out of order, arrays of
    the wrong size)."""

    code = grpc.StatusCode.DATA_LOSS


class Unauthenticated(RadiosityError):
    """UNAUTHENTICATED: the call carried no bearer token or a wrong one (a server started
    with --auth-token-file)."""

    code = grpc.StatusCode.UNAUTHENTICATED


_BY_CODE = {
    cls.code: cls
    for cls in (Cancelled, Unknown, InvalidArgument, DeadlineExceeded, NotFound,
                AlreadyExists, PermissionDenied, ResourceExhausted, FailedPrecondition,
                Aborted, OutOfRange, Unimplemented, Internal, Unavailable, DataLoss,
                Unauthenticated)
}


def from_rpc_error(error):
    """The typed error for a grpc.RpcError (which is also a grpc.Call)."""
    code = error.code() if hasattr(error, "code") else grpc.StatusCode.UNKNOWN
    details = error.details() if hasattr(error, "details") else str(error)
    cls = _BY_CODE.get(code, RadiosityError)
    return cls(details or code.name, code)
