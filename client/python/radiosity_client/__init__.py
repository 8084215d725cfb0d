# File: __init__.py
# radiosity_client: the Python client of radiosity-server (proto/radiosity/v1). See
# README.md, "Python client".
"""Python client of the radiosity service.

    from radiosity_client import Client
    with Client("127.0.0.1:50051") as client:
        scene = client.load_builtin("builtin:cornell")
        solve = client.solve(scene, seed=7, max_paths=1_000_000)
        for update in solve.watch():
            print(update.progress.paths, update.radiosity.shape)
"""
from .client import Client, Solve
from .errors import (Aborted, AlreadyExists, Cancelled, DataLoss, DeadlineExceeded,
                     FailedPrecondition, Internal, InvalidArgument, NotFound, OutOfRange,
                     PermissionDenied, RadiosityError, ResourceExhausted, Unauthenticated,
                     Unavailable, Unimplemented, Unknown)
from .snapshot import SnapshotAssembler, Update
from ._proto import radiosity_pb2 as pb

__all__ = [
    "Client", "Solve", "Update", "SnapshotAssembler", "pb", "RadiosityError", "Aborted",
    "AlreadyExists", "Cancelled", "DataLoss", "DeadlineExceeded", "FailedPrecondition",
    "Internal", "InvalidArgument", "NotFound", "OutOfRange", "PermissionDenied",
    "ResourceExhausted", "Unauthenticated", "Unavailable", "Unimplemented", "Unknown",
]
