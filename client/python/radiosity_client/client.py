# File: client.py
# The Python client of the radiosity.v1 API: Client wraps one channel to a
# radiosity-server (plaintext or TLS, with or without a bearer token) and Solve one
# server-side solve. It sends what the C++ client sends (client/remote_client.cc): an
# OBJ's upload is a header, then the OBJ's bytes and those of the MTL files its mtllib
# lines name, in chunks of 1 MiB; snapshots are put together from their parts by
# snapshot.SnapshotAssembler. Every failed call raises a typed errors.RadiosityError.
import os

import grpc

from . import errors
from ._options import build_start_request, enum_names, enum_value, set_fields
from ._proto import health_pb2, health_pb2_grpc
from ._proto import radiosity_pb2 as pb
from ._proto import radiosity_pb2_grpc as pb_grpc
from .snapshot import SnapshotAssembler, state_name

# As the C++ client: the API keeps its messages under 4 MiB; the margin is for a server
# configured with larger parts.
_MAX_RECEIVE_BYTES = 64 << 20
_CHUNK_BYTES = 1 << 20


def _mtl_libraries(obj_text):
    """The names after `mtllib` statements, in order (as the C++ client reads them)."""
    names = []
    for line in obj_text.split("\n"):
        tokens = line.split()
        if tokens and tokens[0] == "mtllib":
            names.extend(tokens[1:])
    return names


def _read_token_file(path):
    try:
        with open(path, "r", encoding="utf-8") as f:
            token = f.read().rstrip()
    except OSError as e:
        raise ValueError(f"token file '{path}': cannot read it ({e.strerror})") from None
    if not token:
        raise ValueError(f"token file '{path}' is empty")
    return token


def _selection(patches):
    """A PatchSelection from watch()'s `patches`: None = every patch, "none" or False =
    no per-patch data, a range = first/count, a sequence = explicit indices."""
    selection = pb.PatchSelection()
    if patches is None:
        return selection
    if patches is False or (isinstance(patches, str) and patches == "none"):
        selection.none = True
    elif isinstance(patches, (str, bytes)):
        raise ValueError(f"patches: expected None, 'none', a range or indices, got {patches!r}")
    elif isinstance(patches, range):
        if patches.step != 1 or len(patches) == 0:
            raise ValueError(f"patches: a range must be non-empty with step 1, got {patches!r}")
        selection.first = patches.start
        selection.count = len(patches)
    else:
        try:
            selection.indices.extend(int(i) for i in patches)
        except (TypeError, ValueError) as e:
            raise TypeError(f"patches: expected patch indices, got {patches!r} ({e})") from None
        if len(selection.indices) == 0:
            raise ValueError("patches: an empty list selects nothing; use 'none'")
    return selection


class Client:
    """A connection to a radiosity-server.

    Args:
        address: HOST:PORT of the server; None reads $RADIOSITY_SERVER.
        token: the bearer token of a server started with --auth-token-file; every call
            then carries "authorization: Bearer TOKEN".
        tls_ca: path of a PEM CA file: speak TLS and trust only servers that CA signed.
        token_file: read the token from this file instead (trailing whitespace dropped);
            with neither token nor token_file, $RADIOSITY_TOKEN_FILE if set.
        tls_server_name: the name the server's certificate must carry when it is not the
            address's host.
        timeout: default deadline of each unary call, seconds; None = no deadline.

    Use it as a context manager, or call close(), to close the channel.
    """

    def __init__(self, address=None, token=None, tls_ca=None, *, token_file=None,
                 tls_server_name=None, timeout=None):
        if address is None:
            address = os.environ.get("RADIOSITY_SERVER")
            if not address:
                raise ValueError("no server address: pass HOST:PORT or set $RADIOSITY_SERVER")
        if token is None:
            token_file = token_file or os.environ.get("RADIOSITY_TOKEN_FILE") or None
            if token_file:
                token = _read_token_file(token_file)
        self.address = address
        self._timeout = timeout
        self._metadata = (("authorization", "Bearer " + token),) if token else ()
        options = [("grpc.max_receive_message_length", _MAX_RECEIVE_BYTES)]
        if tls_ca:
            with open(tls_ca, "rb") as f:
                ca = f.read()
            if not ca:
                raise ValueError(f"tls_ca '{tls_ca}' is empty")
            if tls_server_name:
                options.append(("grpc.ssl_target_name_override", tls_server_name))
            self._channel = grpc.secure_channel(
                address, grpc.ssl_channel_credentials(root_certificates=ca), options)
        else:
            self._channel = grpc.insecure_channel(address, options)
        self._stub = pb_grpc.RadiosityServiceStub(self._channel)

    def close(self):
        """Closes the channel; calls in flight end CANCELLED."""
        self._channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def stub(self):
        """The generated RadiosityServiceStub, for calls this class does not wrap (pass
        metadata=client.metadata when the server needs a token)."""
        return self._stub

    @property
    def metadata(self):
        return self._metadata

    # -- calls --------------------------------------------------------------------------

    def _unary(self, method, request, timeout=None):
        try:
            return method(request, timeout=timeout if timeout is not None else self._timeout,
                          metadata=self._metadata)
        except grpc.RpcError as e:
            raise errors.from_rpc_error(e) from None

    def _stream(self, method, request, timeout=None):
        """Yields a server stream's messages; cancels the call when the caller stops."""
        call = method(request, timeout=timeout, metadata=self._metadata)
        try:
            for message in call:
                yield message
        except grpc.RpcError as e:
            raise errors.from_rpc_error(e) from None
        finally:
            call.cancel()

    def health(self, service="", timeout=5.0):
        """The grpc.health.v1 status of the server ("") or of one service, e.g.
        "SERVING". Raises Unavailable when the server cannot be reached in time."""
        stub = health_pb2_grpc.HealthStub(self._channel)
        response = self._unary(stub.Check, health_pb2.HealthCheckRequest(service=service),
                               timeout)
        return health_pb2.HealthCheckResponse.ServingStatus.Name(response.status)

    # -- scenes -------------------------------------------------------------------------

    def upload(self, path, max_edge=0.0, files=(), chunk_bytes=_CHUNK_BYTES):
        """Uploads an OBJ scene with the MTL files its mtllib lines name (looked up beside
        it; one that is missing is left for the server to report, naming it).

        Args:
            path: the OBJ file; it is sent under this name, which becomes the scene's
                name and appears in the server's error messages.
            max_edge: subdivide faces until no patch edge is longer than this, scene
                units; 0 = none.
            files: further files to send (under their base names), for scene formats
                that name other files.
            chunk_bytes: bytes per message.

        Returns the radiosity.v1.SceneInfo (scene_id, patch_count, ...).
        """
        path = os.fspath(path)
        with open(path, "rb") as f:
            obj = f.read()
        directory = os.path.dirname(path)
        uploads = [(path, obj)]
        for name in _mtl_libraries(obj.decode("utf-8", "surrogateescape")):
            try:
                with open(os.path.join(directory, name), "rb") as f:
                    uploads.append((name, f.read()))
            except OSError:
                pass
        for extra in files:
            with open(extra, "rb") as f:
                uploads.append((os.path.basename(os.fspath(extra)), f.read()))
        return self._upload(path, uploads, max_edge, chunk_bytes)

    def upload_text(self, obj_name, obj_text, mtls=(), max_edge=0.0, chunk_bytes=_CHUNK_BYTES):
        """Uploads an OBJ given in memory (str or bytes) with (name, text) MTL pairs."""
        def as_bytes(text):
            return text.encode("utf-8") if isinstance(text, str) else bytes(text)
        uploads = [(obj_name, as_bytes(obj_text))]
        uploads += [(name, as_bytes(text)) for name, text in mtls]
        return self._upload(obj_name, uploads, max_edge, chunk_bytes)

    def _upload(self, obj_name, uploads, max_edge, chunk_bytes):
        if chunk_bytes < 1:
            raise ValueError(f"chunk_bytes must be at least 1, got {chunk_bytes}")

        def requests():
            yield pb.UploadSceneRequest(
                header=pb.UploadHeader(obj_file=obj_name, max_edge=float(max_edge)))
            for name, data in uploads:
                # At least one chunk per file, so that an empty file still arrives.
                offset = 0
                while True:
                    piece = data[offset:offset + chunk_bytes]
                    yield pb.UploadSceneRequest(chunk=pb.FileChunk(file=name, data=piece))
                    offset += len(piece)
                    if offset >= len(data):
                        break

        return self._unary(self._stub.UploadScene, requests())

    def load_builtin(self, spec, max_edge=0.0):
        """Loads a built-in scene, e.g. "builtin:cornell" or "builtin:box:w=2"; returns
        its SceneInfo."""
        return self._unary(self._stub.LoadBuiltinScene,
                           pb.LoadBuiltinSceneRequest(spec=spec, max_edge=float(max_edge)))

    def load(self, spec, max_edge=0.0):
        """builtin:NAME or an OBJ path, as the `radiosity` command's SCENE argument."""
        if str(spec).startswith("builtin:"):
            return self.load_builtin(spec, max_edge)
        return self.upload(spec, max_edge)

    def scenes(self):
        """The loaded scenes' SceneInfo, in the order they were loaded."""
        return list(self._unary(self._stub.ListScenes, pb.ListScenesRequest()).scenes)

    def scene(self, scene_id):
        """One scene's SceneInfo."""
        return self._unary(self._stub.GetScene, pb.GetSceneRequest(scene_id=scene_id))

    def delete_scene(self, scene_id):
        """Forgets a scene (solves that use it keep it until they are deleted)."""
        self._unary(self._stub.DeleteScene, pb.DeleteSceneRequest(scene_id=scene_id))

    # -- solves -------------------------------------------------------------------------

    def solve(self, scene, **options):
        """Starts a solve on a loaded scene and returns its Solve handle.

        Args:
            scene: a scene id ("scene-1") or the SceneInfo upload()/load_builtin()
                returned.
            **options: StartSolveRequest fields by their proto names, those of its
                `options` (SolveOptions) and `stopping` (StoppingRule) included:
                estimator ("shooting"/"gathering"), starts, transition, sampler,
                policy (a spec such as "constant:0.6", a per-patch alpha sequence, or a
                dict of SurvivalPolicy fields such as {"spec": ..., "no_clamp": True}),
                seed, batch_paths, threads, region, light_sampling, adaptive (True or a
                dict of AdaptiveElements fields), max_paths, max_seconds,
                target_relative_error, start_paused, predict. Unset options take the
                server's defaults.

        Raises TypeError for an unknown option or a value of the wrong type, ValueError
        for a value out of range or an unknown enum name (nothing is sent then), and the
        server's InvalidArgument for an option it refuses.
        """
        scene_id = scene.scene_id if hasattr(scene, "scene_id") else scene
        if not isinstance(scene_id, str):
            raise TypeError(f"scene: expected a scene id or a SceneInfo, got {scene!r}")
        request = build_start_request(pb.StartSolveRequest, scene_id, options)
        status = self._unary(self._stub.StartSolve, request)
        return Solve(self, status.solve_id, status)

    def get_solve(self, solve_id):
        """A handle on an existing solve (NotFound if the server does not know it)."""
        return Solve(self, solve_id, self._get_solve(solve_id))

    def _get_solve(self, solve_id):
        return self._unary(self._stub.GetSolve, pb.GetSolveRequest(solve_id=solve_id))

    def solves(self):
        """The SolveStatus of every solve the server remembers (without their events)."""
        return list(self._unary(self._stub.ListSolves, pb.ListSolvesRequest()).solves)


def _export_format(name):
    if isinstance(name, str):
        return enum_value(pb.ExportFormat.DESCRIPTOR, name, "format")
    raise TypeError(f"format: expected one of {enum_names(pb.ExportFormat.DESCRIPTOR)}, "
                    f"got {name!r}")


class Solve:
    """A server-side solve. Attributes: id ("solve-4"), scene_id, and started, the
    SolveStatus StartSolve answered (or GetSolve, for get_solve())."""

    def __init__(self, client, solve_id, status):
        self._client = client
        self.id = solve_id
        self.scene_id = status.scene_id
        self.started = status

    def __repr__(self):
        return f"Solve({self.id!r}, scene {self.scene_id!r})"

    def status(self):
        """The solve's SolveStatus now: state, options, stopping rule, progress, events."""
        return self._client._get_solve(self.id)

    def state(self):
        """The state now: "RUNNING", "PAUSED", "DONE", "CANCELLED" or "FAILED"."""
        return state_name(self.status().state, pb.SolveState)

    def watch(self, patches=None, interval=0.0, max_patches_per_message=0, timeout=None):
        """Yields an Update per snapshot the solve publishes, the current state first, until
        the final one (DONE, CANCELLED or FAILED). Leaving the loop early cancels the
        stream (the solve goes on).

        Args:
            patches: None = every patch; "none" = progress and events only; a range of
                patch indices; or a sequence of indices.
            interval: at most one snapshot per this many seconds (state changes are sent
                at once); 0 = every snapshot the client keeps up with.
            max_patches_per_message: per-patch values per message; 0 = the server's 32768.
            timeout: deadline of the whole stream, seconds (DeadlineExceeded after it).
        """
        request = pb.WatchSolveRequest(solve_id=self.id, patches=_selection(patches),
                                       min_interval_seconds=float(interval),
                                       max_patches_per_message=max_patches_per_message)
        assembler = SnapshotAssembler(pb.SolveState)
        for message in self._client._stream(self._client._stub.WatchSolve, request, timeout):
            update = assembler.add(message)
            if update is not None:
                yield update

    def wait(self, timeout=None):
        """Blocks until the solve is final; returns its last Update (no per-patch data)."""
        last = None
        for last in self.watch(patches="none", timeout=timeout):
            pass
        return last

    def result(self, patches=None, max_patches_per_message=0, timeout=None):
        """The current estimate (GetResult) as one Update; for a running solve the server
        waits for the next batch boundary if its latest snapshot has no per-patch data."""
        request = pb.GetResultRequest(solve_id=self.id, patches=_selection(patches),
                                      max_patches_per_message=max_patches_per_message)
        assembler = SnapshotAssembler(pb.SolveState)
        update = None
        for message in self._client._stream(self._client._stub.GetResult, request, timeout):
            update = assembler.add(message) or update
        if update is None:
            raise errors.DataLoss("bad update stream: no complete snapshot")
        return update

    def update(self, **fields):
        """UpdateSolve with UpdateSolveRequest fields by name: policy, walk (a dict of
        WalkChange fields), policy_at_paths, max_paths, max_seconds,
        target_relative_error, action ("pause"/"resume"). Changes apply at the next
        batch boundary; returns the SolveStatus after the request was accepted."""
        request = pb.UpdateSolveRequest(solve_id=self.id)
        if "solve_id" in fields:
            raise TypeError("update(): solve_id is the handle's own")
        set_fields(request, fields)
        return self._client._unary(self._client._stub.UpdateSolve, request)

    def update_policy(self, policy, at_paths=None, no_clamp=None, label=None, walk=None):
        """Switches the survival policy (a new policy epoch) at the next batch boundary,
        or exactly when `at_paths` paths have been played.

        Args:
            policy: a spec ("reflectance", "constant:0.8", "infinite:8",
                "importance-driven:REGION", "radiosity-driven"), a per-patch alpha
                sequence, or a dict of SurvivalPolicy fields.
            at_paths: switch exactly at this many paths (bit-reproducible).
            no_clamp: do not raise alpha to R^2 + 0.001.
            label: how a per-patch policy is described in updates and logs.
            walk: a dict of WalkChange fields to switch at the same boundary.
        """
        if isinstance(policy, str):
            policy = {"spec": policy}
        elif isinstance(policy, pb.SurvivalPolicy):
            copy = pb.SurvivalPolicy()
            copy.CopyFrom(policy)
            policy = copy
        elif not isinstance(policy, dict):
            policy = {"alpha": list(policy)}
        else:
            policy = dict(policy)
        extra = {k: v for k, v in (("no_clamp", no_clamp), ("label", label)) if v is not None}
        if extra:
            if isinstance(policy, dict):
                policy.update(extra)
            else:
                set_fields(policy, extra, "policy.")
        return self.update(policy=policy, policy_at_paths=at_paths, walk=walk)

    def pause(self):
        """Pauses the solve at the next batch boundary."""
        return self.update(action="pause")

    def resume(self):
        """Resumes a paused solve."""
        return self.update(action="resume")

    def cancel(self):
        """Stops the solve within one chunk of paths; its estimate so far is kept.
        FailedPrecondition if it has already finished."""
        return self._client._unary(self._client._stub.CancelSolve,
                                   pb.CancelSolveRequest(solve_id=self.id))

    def delete(self):
        """Forgets a finished solve (FailedPrecondition while it is active)."""
        self._client._unary(self._client._stub.DeleteSolve,
                            pb.DeleteSolveRequest(solve_id=self.id))

    def export(self, format, path=None, width=0, height=0, timeout=None):
        """The current estimate as a file written by the server (ExportResult).

        Args:
            format: an ExportFormat name: "csv", "png", "ply", or any format the server's
                API lists (radiosity_pb2.ExportFormat).
            path: also write the bytes to this file.
            width, height: PNG size in pixels; 0 = 512.

        Returns the file's bytes.
        """
        request = pb.ExportResultRequest(solve_id=self.id, format=_export_format(format),
                                         width=width, height=height)
        parts = []
        for chunk in self._client._stream(self._client._stub.ExportResult, request, timeout):
            parts.append(chunk.data)
        data = b"".join(parts)
        if path is not None:
            with open(path, "wb") as f:
                f.write(data)
        return data
