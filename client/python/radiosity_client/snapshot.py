# File: snapshot.py
# Streamed snapshots put back together. WatchSolve and GetResult split each snapshot of a
# solve into `part_count` SolveUpdate messages; SnapshotAssembler joins them exactly as
# the C++ client does (client/remote_client.cc, SnapshotAssembler): part 0 carries the
# head (state, progress, events), the parts' per-patch arrays are concatenated in order,
# and an adaptive solve's elements accumulate over the stream's snapshots. A stream that
# breaks that protocol raises DataLoss, as the C++ client's does.
import dataclasses
from typing import List

import numpy as np

from .errors import DataLoss

_FINAL_STATES = ("DONE", "CANCELLED", "FAILED")


def _bad_stream(what):
    raise DataLoss("bad update stream: " + what)


def state_name(number, enum_type):
    """A SolveState number as its short name: "RUNNING", "DONE", ..."""
    name = enum_type.Name(number)
    return name[len("SOLVE_STATE_"):] if name.startswith("SOLVE_STATE_") else name


@dataclasses.dataclass
class Update:
    """One complete snapshot of a solve, as watch() yields it and result() returns it.

    Attributes:
        solve_id: the solve, e.g. "solve-4".
        snapshot: increases by one with every snapshot the solve publishes.
        state: "RUNNING", "PAUSED", "DONE", "CANCELLED" or "FAILED".
        progress: the radiosity.v1.Progress message at the snapshot's batch boundary
            (paths, rays, elapsed_seconds, relative_standard_error, policy,
            policy_epoch, rho, variance_unreliable, ...).
        events: radiosity.v1.SolveEvent messages the stream had not sent before.
        stop_reason: why the solve stopped, once final.
        has_patches: whether the snapshot carries per-patch values; when False the
            arrays below are empty (a watch with patches="none", or a late joiner's first
            update before the solve computed them).
        patches: (N,) uint32, the scene's patch index of each row below.
        radiosity: (N, 3) float64, B = E + mean b per patch, r, g, b, W/m^2.
        variance: (N, 3) float64, the estimated variance of that B (of the mean over
            paths), (W/m^2)^2.
        paths: (N,) uint64, the paths each patch's estimate is over; empty for an
            adaptive solve.
        elements: adaptive solves: every radiosity.v1.Element the stream has sent so far
            (the whole mesh at this snapshot), in id order.
        has_leaf_values, leaf_ids, leaf_radiosity, leaf_variance: adaptive solves: the
            current leaves' element ids and their B and variance, (L,) and (L, 3).
        head: part 0 of the snapshot as received, without its per-patch arrays.
    """

    solve_id: str
    snapshot: int
    state: str
    progress: object
    events: list
    stop_reason: str
    has_patches: bool
    patches: np.ndarray
    radiosity: np.ndarray
    variance: np.ndarray
    paths: np.ndarray
    elements: List[object]
    has_leaf_values: bool
    leaf_ids: np.ndarray
    leaf_radiosity: np.ndarray
    leaf_variance: np.ndarray
    head: object

    @property
    def final(self):
        """True once the solve has reached DONE, CANCELLED or FAILED."""
        return self.state in _FINAL_STATES

    @property
    def policy_epoch(self):
        """Policy changes so far (0 for the initial policy)."""
        return self.progress.policy_epoch

    @property
    def standard_error(self):
        """(N, 3) float64: the standard error of each patch's B, sqrt(variance)."""
        return np.sqrt(self.variance)


def _rgb(values, rows):
    return np.asarray(values, dtype=np.float64).reshape(rows, 3)


class SnapshotAssembler:
    """Joins the parts of streamed snapshots; add() returns an Update when one is
    complete, None while parts are missing."""

    def __init__(self, solve_state_enum):
        self._state_enum = solve_state_enum
        self._next_part = 0
        self._mesh = []  # an adaptive solve's elements as of the last snapshot
        self._reset()

    def _reset(self):
        self._head = None
        self._patches, self._radiosity, self._variance, self._paths = [], [], [], []
        self._new_elements = []
        self._leaf_ids, self._leaf_radiosity, self._leaf_variance = [], [], []

    def add(self, u):
        if u.part_count == 0 or u.part_index >= u.part_count:
            _bad_stream("part numbers")
        if u.part_index != self._next_part or (self._next_part > 0 and
                                               u.snapshot != self._head.snapshot):
            _bad_stream("parts out of order")
        n_values = len(u.radiosity)
        if (len(u.variance) != n_values or n_values % 3 != 0 or
                (len(u.patch_indices) > 0 and 3 * len(u.patch_indices) != n_values) or
                (len(u.paths) > 0 and 3 * len(u.paths) != n_values)):
            _bad_stream("per-patch array sizes")
        if (len(u.leaf_radiosity) != 3 * len(u.leaf_ids) or
                len(u.leaf_variance) != 3 * len(u.leaf_ids)):
            _bad_stream("leaf array sizes")
        if self._next_part == 0:
            self._reset()
            head = type(u)()
            head.CopyFrom(u)
            for name in ("radiosity", "variance", "patch_indices", "paths", "elements",
                         "leaf_ids", "leaf_radiosity", "leaf_variance"):
                head.ClearField(name)
            self._head = head
        mesh_size = len(self._mesh) + len(self._new_elements)
        for e in u.elements:
            if e.id != mesh_size:
                _bad_stream("elements out of order")
            if len(e.polygon) % 3 != 0:
                _bad_stream("an element's polygon size")
            self._new_elements.append(e)
            mesh_size += 1
        rows = n_values // 3
        if len(u.patch_indices) > 0:
            self._patches.append(np.asarray(u.patch_indices, dtype=np.uint32))
        else:
            self._patches.append(np.arange(u.first_patch, u.first_patch + rows,
                                           dtype=np.uint64).astype(np.uint32))
        self._radiosity.append(_rgb(u.radiosity, rows))
        self._variance.append(_rgb(u.variance, rows))
        if len(u.paths) > 0:
            self._paths.append(np.asarray(u.paths, dtype=np.uint64))
        if len(u.leaf_ids) > 0:
            self._leaf_ids.append(np.asarray(u.leaf_ids, dtype=np.uint32))
            self._leaf_radiosity.append(_rgb(u.leaf_radiosity, len(u.leaf_ids)))
            self._leaf_variance.append(_rgb(u.leaf_variance, len(u.leaf_ids)))
        self._next_part += 1
        if self._next_part < u.part_count:
            return None
        self._next_part = 0
        if self._new_elements:
            # A new list, so that an Update already handed out keeps its own mesh.
            self._mesh = self._mesh + self._new_elements
        return self._finish()

    def _finish(self):
        h = self._head

        def joined(parts, shape, dtype):
            return np.concatenate(parts) if parts else np.zeros(shape, dtype=dtype)

        return Update(
            solve_id=h.solve_id,
            snapshot=h.snapshot,
            state=state_name(h.state, self._state_enum),
            progress=h.progress,
            events=list(h.events),
            stop_reason=h.stop_reason,
            has_patches=h.has_patches,
            patches=joined(self._patches, (0,), np.uint32),
            radiosity=joined(self._radiosity, (0, 3), np.float64),
            variance=joined(self._variance, (0, 3), np.float64),
            paths=joined(self._paths, (0,), np.uint64),
            elements=self._mesh,
            has_leaf_values=h.has_leaf_values,
            leaf_ids=joined(self._leaf_ids, (0,), np.uint32),
            leaf_radiosity=joined(self._leaf_radiosity, (0, 3), np.float64),
            leaf_variance=joined(self._leaf_variance, (0, 3), np.float64),
            head=h,
        )

