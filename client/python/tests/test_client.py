# File: test_client.py
# The Python client against a real radiosity-server process (and, for the snapshot
# assembly and the option mapping, against hand-made messages): upload of the Cornell
# OBJ+MTL, solve and watch to the end, the final B equal bit for bit to the C++ client's
# CSV for the same seed, exported bytes equal to the C++ client's, a policy switch that
# starts a new epoch (at the next boundary and at an exact path), cancel, typed errors,
# a server with a bearer token, one with TLS, and the example script run headless.
# run_tests.py runs one class per ctest entry.
import csv
import os
import subprocess
import sys
import tempfile
import unittest

import numpy as np

import radiosity_client as rc
from radiosity_client import pb
from radiosity_client._options import build_start_request
from server_process import ServerProcess, binary

DATA = os.environ.get("RADIOSITY_DATA", "")
CORNELL_OBJ = os.path.join(DATA, "CornellBox-Original.obj")
OUT = os.environ.get("RADIOSITY_TEST_OUT") or tempfile.mkdtemp(prefix="radiosity_py_")
os.makedirs(OUT, exist_ok=True)


def radiosity(*args):
    """Runs the C++ `radiosity` command; returns its stdout, failing on a non-zero exit."""
    done = subprocess.run([binary("radiosity"), *args], capture_output=True, text=True,
                          timeout=180)
    if done.returncode != 0:
        raise AssertionError(f"radiosity {' '.join(args)} exited {done.returncode}: "
                             f"{done.stderr}")
    return done.stdout


def read_csv_b(path):
    """patch indices and (N, 3) B, (N, 3) variance from a `radiosity solve --csv` file."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    patches = np.array([int(r["patch"]) for r in rows])
    b = np.array([[float(r["B_r"]), float(r["B_g"]), float(r["B_b"])] for r in rows])
    var = np.array([[float(r["var_r"]), float(r["var_g"]), float(r["var_b"])] for r in rows])
    return patches, b, var


def stop_cleanly(server):
    """Stops a server and fails unless it exits 0 (under ASan, also: nothing leaked)."""
    status = server.stop()
    if status != 0:
        raise AssertionError(f"radiosity-server exited {status}: "
                             f"{''.join(server.stderr_lines)}")


class ServerTestCase(unittest.TestCase):
    """One server for the class, a client connected to it."""

    server_args = ()

    @classmethod
    def setUpClass(cls):
        cls.server = ServerProcess(*cls.server_args)
        cls.client = rc.Client(cls.server.address, timeout=60)

    @classmethod
    def tearDownClass(cls):
        cls.client.close()
        stop_cleanly(cls.server)


def _part(snapshot, index, count, first, values, **kw):
    u = pb.SolveUpdate(solve_id="solve-1", snapshot=snapshot, part_index=index,
                       part_count=count, has_patches=True, first_patch=first,
                       state=pb.SOLVE_STATE_RUNNING, **kw)
    u.radiosity.extend(values)
    u.variance.extend([v / 10 for v in values])
    return u


class AssemblerTest(unittest.TestCase):
    """Snapshots put together from their parts as the C++ client does, with no server."""

    def test_parts_are_concatenated_in_order(self):
        a = rc.SnapshotAssembler(pb.SolveState)
        head = _part(7, 0, 2, 0, [1, 2, 3, 4, 5, 6], paths=[10, 11])
        head.progress.paths = 99
        head.events.add(sequence=1, kind=pb.EVENT_KIND_STARTED)
        self.assertIsNone(a.add(head))
        u = a.add(_part(7, 1, 2, 2, [7, 8, 9], paths=[12]))
        self.assertIsNotNone(u)
        self.assertEqual(u.snapshot, 7)
        self.assertEqual(u.state, "RUNNING")
        self.assertEqual(u.progress.paths, 99)
        self.assertEqual([e.kind for e in u.events], [pb.EVENT_KIND_STARTED])
        np.testing.assert_array_equal(u.patches, [0, 1, 2])
        np.testing.assert_array_equal(u.radiosity, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
        self.assertEqual(u.radiosity.dtype, np.float64)
        self.assertEqual(u.variance.shape, (3, 3))
        np.testing.assert_allclose(u.variance[2], [0.7, 0.8, 0.9])
        np.testing.assert_array_equal(u.paths, [10, 11, 12])
        self.assertEqual(len(u.head.radiosity), 0)  # the head keeps no arrays

    def test_an_index_list_gives_the_patches(self):
        a = rc.SnapshotAssembler(pb.SolveState)
        u = a.add(_part(1, 0, 1, 0, [1, 1, 1, 2, 2, 2], patch_indices=[5, 3]))
        np.testing.assert_array_equal(u.patches, [5, 3])

    def test_a_snapshot_without_patches_has_empty_arrays(self):
        a = rc.SnapshotAssembler(pb.SolveState)
        u = a.add(pb.SolveUpdate(snapshot=1, part_count=1, state=pb.SOLVE_STATE_DONE))
        self.assertFalse(u.has_patches)
        self.assertTrue(u.final)
        self.assertEqual(u.radiosity.shape, (0, 3))

    def test_a_broken_stream_is_data_loss(self):
        cases = {
            "parts out of order": [_part(1, 1, 2, 0, [1, 2, 3])],
            "part numbers": [_part(1, 0, 0, 0, [1, 2, 3])],
            "per-patch array sizes": [_part(1, 0, 1, 0, [1, 2])],
        }
        mixed = [_part(1, 0, 2, 0, [1, 2, 3]), _part(2, 1, 2, 1, [1, 2, 3])]
        cases["parts out of order (snapshots mixed)"] = mixed
        for what, parts in cases.items():
            with self.subTest(what):
                a = rc.SnapshotAssembler(pb.SolveState)
                with self.assertRaises(rc.DataLoss) as caught:
                    for p in parts:
                        a.add(p)
                self.assertIn(what.split(" (")[0], caught.exception.message)

    def test_adaptive_elements_accumulate_over_snapshots(self):
        a = rc.SnapshotAssembler(pb.SolveState)
        first = pb.SolveUpdate(snapshot=1, part_count=1)
        first.elements.add(id=0, polygon=[0, 0, 0, 1, 0, 0, 0, 1, 0])
        first.elements.add(id=1)
        u1 = a.add(first)
        second = pb.SolveUpdate(snapshot=2, part_count=1, has_leaf_values=True)
        second.elements.add(id=2)
        second.leaf_ids.extend([1, 2])
        second.leaf_radiosity.extend([1, 2, 3, 4, 5, 6])
        second.leaf_variance.extend([0, 0, 0, 0, 0, 0])
        u2 = a.add(second)
        self.assertEqual([e.id for e in u1.elements], [0, 1])
        self.assertEqual([e.id for e in u2.elements], [0, 1, 2])
        np.testing.assert_array_equal(u2.leaf_ids, [1, 2])
        self.assertEqual(u2.leaf_radiosity.shape, (2, 3))
        gap = pb.SolveUpdate(snapshot=3, part_count=1)
        gap.elements.add(id=5)
        with self.assertRaises(rc.DataLoss):
            a.add(gap)


class OptionsTest(unittest.TestCase):
    """solve()'s keyword arguments map to StartSolveRequest fields by name."""

    def request(self, **options):
        return build_start_request(pb.StartSolveRequest, "scene-1", options)

    def test_fields_by_name(self):
        r = self.request(seed=7, estimator="gathering", starts="area", sampler="RANDOM",
                         transition=pb.TRANSITION_CONTINUOUS, batch_paths=4096, threads=2,
                         region="material:red", light_sampling=True, max_paths=1000,
                         max_seconds=2, target_relative_error=0.01, predict=True,
                         start_paused=True, policy="constant:0.6")
        self.assertEqual(r.scene_id, "scene-1")
        self.assertTrue(r.options.HasField("seed"))
        self.assertEqual(r.options.seed, 7)
        self.assertEqual(r.options.estimator, pb.ESTIMATOR_GATHERING)
        self.assertEqual(r.options.starts, pb.STARTS_AREA)
        self.assertEqual(r.options.sampler, pb.SAMPLER_RANDOM)
        self.assertEqual(r.options.transition, pb.TRANSITION_CONTINUOUS)
        self.assertEqual((r.options.batch_paths, r.options.threads), (4096, 2))
        self.assertEqual(r.options.region, "material:red")
        self.assertTrue(r.options.light_sampling)
        self.assertEqual(r.stopping.max_paths, 1000)
        self.assertEqual(r.stopping.max_seconds, 2.0)
        self.assertEqual(r.stopping.target_relative_error, 0.01)
        self.assertTrue(r.predict and r.start_paused)
        self.assertEqual(r.options.policy.spec, "constant:0.6")

    def test_unset_options_stay_unset(self):
        r = self.request(seed=None)
        self.assertFalse(r.options.HasField("seed"))
        self.assertFalse(r.HasField("stopping"))

    def test_policy_forms(self):
        self.assertEqual(list(self.request(policy=[0.5, 1.0]).options.policy.alpha), [0.5, 1.0])
        self.assertEqual(list(self.request(policy=np.array([0.25])).options.policy.alpha),
                         [0.25])
        p = self.request(policy={"spec": "reflectance", "no_clamp": True}).options.policy
        self.assertTrue(p.no_clamp)
        self.assertEqual(p.spec, "reflectance")
        a = self.request(adaptive=True).options.adaptive
        self.assertTrue(a.enabled)
        a = self.request(adaptive={"enabled": True, "max_elements": 500}).options.adaptive
        self.assertEqual(a.max_elements, 500)

    def test_unknown_options_are_type_errors_naming_them(self):
        with self.assertRaisesRegex(TypeError, "unknown option 'paths'.*max_paths"):
            self.request(paths=10)
        with self.assertRaisesRegex(TypeError, "unknown option 'policy.spek'"):
            self.request(policy={"spek": "reflectance"})

    def test_bad_values_name_the_option(self):
        with self.assertRaisesRegex(ValueError, "estimator: unknown value 'foo'.*shooting"):
            self.request(estimator="foo")
        with self.assertRaisesRegex(ValueError, "estimator: unknown value 9"):
            self.request(estimator=9)
        with self.assertRaisesRegex(TypeError, "seed: expected a whole number"):
            self.request(seed="7")
        with self.assertRaisesRegex(TypeError, "seed: expected a whole number"):
            self.request(seed=2.5)
        with self.assertRaisesRegex(ValueError, "max_paths: -1 does not fit"):
            self.request(max_paths=-1)
        with self.assertRaisesRegex(TypeError, "light_sampling: expected True or False"):
            self.request(light_sampling=1)
        with self.assertRaisesRegex(TypeError, "max_seconds: expected a number"):
            self.request(max_seconds="2")

    def test_export_formats_by_name(self):
        from radiosity_client.client import _export_format
        self.assertEqual(_export_format("csv"), pb.EXPORT_FORMAT_CSV)
        self.assertEqual(_export_format("PLY"), pb.EXPORT_FORMAT_PLY)
        with self.assertRaisesRegex(ValueError, "format: unknown value 'bmp'.*png"):
            _export_format("bmp")

    def test_watch_selections(self):
        from radiosity_client.client import _selection
        self.assertTrue(_selection("none").none)
        s = _selection(range(2, 5))
        self.assertEqual((s.first, s.count), (2, 3))
        self.assertEqual(list(_selection([4, 1]).indices), [4, 1])
        with self.assertRaises(ValueError):
            _selection(range(0, 10, 2))


class SolveTest(ServerTestCase):
    """Upload, solve, watch, result, export, policy switches and cancel on a real server."""

    @classmethod
    def setUpClass(cls):
        super().setUpClass()
        cls.scene = cls.client.upload(CORNELL_OBJ)

    def test_upload_sends_the_obj_with_its_mtl(self):
        self.assertTrue(self.scene.scene_id.startswith("scene-"))
        self.assertEqual(self.scene.name, CORNELL_OBJ)
        self.assertGreater(self.scene.patch_count, 0)
        self.assertGreater(self.scene.emitter_count, 0)  # the light's Ke is in the MTL
        self.assertIn(self.scene.scene_id, [s.scene_id for s in self.client.scenes()])
        self.assertEqual(self.client.scene(self.scene.scene_id).patch_count,
                         self.scene.patch_count)

    def test_watch_to_the_end_and_the_same_b_as_the_cpp_client(self):
        n = self.scene.patch_count
        solve = self.client.solve(self.scene, seed=3, max_paths=200000, batch_paths=16384)
        updates = list(solve.watch())
        self.assertGreaterEqual(len(updates), 2)
        self.assertEqual(updates[-1].state, "DONE")
        self.assertTrue(all(not u.final for u in updates[:-1]))
        snapshots = [u.snapshot for u in updates]
        self.assertEqual(snapshots, sorted(set(snapshots)))
        with_patches = [u for u in updates if u.has_patches]
        self.assertTrue(with_patches)
        for u in with_patches:
            self.assertEqual(u.radiosity.shape, (n, 3))
            self.assertEqual(u.variance.shape, (n, 3))
            self.assertEqual(u.radiosity.dtype, np.float64)
            self.assertTrue(np.all(np.isfinite(u.radiosity)))
            self.assertTrue(np.all(np.isfinite(u.variance)))
            self.assertTrue(np.all(u.variance >= 0))
            np.testing.assert_array_equal(u.patches, np.arange(n))
        final = updates[-1]
        self.assertEqual(final.progress.paths, 200000)
        self.assertTrue(final.has_patches)
        self.assertGreater(final.radiosity.sum(), 0)

        # The C++ client, same scene file, seed and budget: its CSV's numbers (shortest
        # form that reads back exactly) equal the Python client's doubles bit for bit.
        cpp_csv = os.path.join(OUT, "solve_cpp.csv")
        radiosity("solve", CORNELL_OBJ, "--paths", "200000", "--seed", "3", "--server",
                  self.server.address, "--csv", cpp_csv)
        patches, b, var = read_csv_b(cpp_csv)
        np.testing.assert_array_equal(patches, final.patches)
        np.testing.assert_array_equal(b, final.radiosity)
        np.testing.assert_array_equal(var, final.variance)
        result = solve.result()
        np.testing.assert_array_equal(result.radiosity, final.radiosity)
        self.assertEqual(result.state, "DONE")

        # Exports: the same bytes as `radiosity result` writes for the same solve.
        paths = {f: os.path.join(OUT, f"result_cpp.{f}") for f in ("csv", "png", "ply")}
        radiosity("result", solve.id, "--server", self.server.address, "--csv", paths["csv"],
                  "--png", paths["png"], "--ply", paths["ply"])
        for fmt, path in paths.items():
            with self.subTest(fmt):
                with open(path, "rb") as f:
                    expected = f.read()
                mine = os.path.join(OUT, f"result_py.{fmt}")
                self.assertEqual(solve.export(fmt, mine), expected)
                with open(mine, "rb") as f:
                    self.assertEqual(f.read(), expected)
        self.assertTrue(solve.export("png", width=64, height=48).startswith(b"\x89PNG"))

    def test_a_patch_range_and_a_list(self):
        solve = self.client.solve(self.scene, seed=5, max_paths=50000)
        final = None
        for final in solve.watch(patches=range(2, 5)):
            pass
        self.assertEqual(final.state, "DONE")
        np.testing.assert_array_equal(final.patches, [2, 3, 4])
        whole = solve.result()
        np.testing.assert_array_equal(final.radiosity, whole.radiosity[2:5])
        listed = solve.result(patches=[4, 0])
        np.testing.assert_array_equal(listed.patches, [4, 0])
        np.testing.assert_array_equal(listed.radiosity, whole.radiosity[[4, 0]])
        quiet = solve.result(patches="none")
        self.assertFalse(quiet.has_patches)
        small = solve.result(max_patches_per_message=4)  # several parts per snapshot
        np.testing.assert_array_equal(small.radiosity, whole.radiosity)

    def test_update_policy_starts_a_new_epoch(self):
        solve = self.client.solve(self.scene, seed=9, batch_paths=4096, max_seconds=60)
        switched = None
        try:
            for u in solve.watch(patches="none"):
                if switched is None and u.progress.paths > 0:
                    self.assertEqual(u.policy_epoch, 0)
                    status = solve.update_policy("constant:0.8")
                    self.assertEqual(status.solve_id, solve.id)
                    switched = u.progress.paths
                if u.policy_epoch == 1:
                    break
            else:
                self.fail("the watch ended before the policy epoch changed")
            self.assertTrue(u.progress.policy.startswith("constant:0.8"), u.progress.policy)
            changes = [e for e in u.events if e.kind == pb.EVENT_KIND_POLICY_CHANGED]
            self.assertEqual([e.policy_epoch for e in changes], [1])
            self.assertGreaterEqual(changes[0].paths, switched)
            # An exact switch: the solve cuts a batch at the path asked for. Paused first,
            # so that the path asked for is still ahead however slow this machine is.
            solve.pause()
            for u in solve.watch(patches="none"):
                if u.state == "PAUSED":
                    break
            at = u.progress.paths + 3 * 4096 + 100
            solve.update_policy("reflectance", at_paths=at)
            solve.resume()
            for u in solve.watch(patches="none"):
                if u.policy_epoch == 2:
                    break
            status = solve.status()
            events = [e for e in status.events if e.kind == pb.EVENT_KIND_POLICY_CHANGED]
            self.assertEqual(events[-1].policy_epoch, 2)
            self.assertEqual(events[-1].paths, at)
        finally:
            if solve.state() not in ("DONE", "CANCELLED", "FAILED"):
                solve.cancel()

    def test_cancel_ends_the_watch_with_the_estimate_kept(self):
        solve = self.client.solve(self.scene, seed=11, batch_paths=4096)  # no stopping rule
        updates = solve.watch(patches="none")
        first = next(u for u in updates if u.progress.paths > 0)
        self.assertEqual(first.state, "RUNNING")
        cancelled = solve.cancel()
        self.assertEqual(cancelled.solve_id, solve.id)
        last = None
        for last in updates:
            pass
        self.assertEqual(last.state, "CANCELLED")
        self.assertTrue(last.final)
        self.assertEqual(solve.state(), "CANCELLED")
        kept = solve.result()
        self.assertEqual(kept.radiosity.shape, (self.scene.patch_count, 3))
        self.assertTrue(np.all(np.isfinite(kept.radiosity)))
        with self.assertRaises(rc.FailedPrecondition):
            solve.cancel()
        solve.delete()
        with self.assertRaises(rc.NotFound):
            solve.status()

    def test_leaving_a_watch_early_leaves_the_solve_running(self):
        solve = self.client.solve(self.scene, seed=12, batch_paths=4096)
        for u in solve.watch(patches="none"):
            break
        self.assertEqual(solve.state(), "RUNNING")
        solve.pause()
        solve.cancel()
        final = solve.wait(timeout=30)
        self.assertEqual(final.state, "CANCELLED")

    def test_builtin_scene(self):
        scene = self.client.load_builtin("builtin:cornell", max_edge=0.5)
        self.assertEqual(scene.name, "builtin:cornell")
        solve = self.client.solve(scene.scene_id, seed=1, max_paths=20000)
        self.assertEqual(solve.wait(timeout=60).state, "DONE")
        self.assertIn(solve.id, [s.solve_id for s in self.client.solves()])
        self.assertEqual(self.client.get_solve(solve.id).scene_id, scene.scene_id)


class ErrorsTest(ServerTestCase):
    """Status codes become typed errors carrying the server's message."""

    def test_unknown_ids_are_not_found(self):
        with self.assertRaises(rc.NotFound) as caught:
            self.client.solve("scene-99", max_paths=10)
        self.assertIn("scene-99", caught.exception.message)
        self.assertEqual(caught.exception.code.name, "NOT_FOUND")
        self.assertIsInstance(caught.exception, rc.RadiosityError)
        with self.assertRaises(rc.NotFound):
            self.client.get_solve("solve-77")
        with self.assertRaisesRegex(rc.NotFound, "teapot"):
            self.client.load_builtin("builtin:teapot")

    def test_bad_options_are_invalid_argument(self):
        scene = self.client.load_builtin("builtin:cornell")
        with self.assertRaisesRegex(rc.InvalidArgument, "constant:2"):
            self.client.solve(scene, policy="constant:2", max_paths=100)
        with self.assertRaisesRegex(rc.InvalidArgument, "max_seconds"):
            self.client.solve(scene, max_seconds=-1)
        with self.assertRaisesRegex(rc.InvalidArgument, "light_sampling"):
            self.client.solve(scene, light_sampling=True, max_paths=100)
        with self.assertRaisesRegex(rc.InvalidArgument, "max_edge"):
            self.client.load_builtin("builtin:cornell", max_edge=-1)
        # A bad scene: the message names the file and what is wrong.
        with self.assertRaisesRegex(rc.InvalidArgument, "room.mtl.*not uploaded"):
            self.client.upload_text("room.obj", "mtllib room.mtl\nv 0 0 0\n")
        with self.assertRaisesRegex(rc.InvalidArgument, "Kd"):
            self.client.upload_text("room.obj", "mtllib room.mtl\nusemtl a\nv 0 0 0\n"
                                    "v 1 0 0\nv 0 1 0\nf 1 2 3\n",
                                    [("room.mtl", "newmtl a\nKd 1.5 0 0\n")])
        # The server goes on serving.
        self.assertEqual(self.client.health(), "SERVING")

    def test_client_side_mistakes_send_nothing(self):
        before = len(self.client.solves())
        with self.assertRaises(TypeError):
            self.client.solve("scene-1", seeds=3)
        with self.assertRaises(ValueError):
            self.client.solve("scene-1", sampler="sobol")
        self.assertEqual(len(self.client.solves()), before)

    def test_illegal_state_changes_are_failed_precondition(self):
        scene = self.client.load_builtin("builtin:cornell")
        solve = self.client.solve(scene, max_paths=5000)
        solve.wait(timeout=60)
        with self.assertRaisesRegex(rc.FailedPrecondition, "finished"):
            solve.update_policy("constant:0.5")
        with self.assertRaisesRegex(rc.InvalidArgument, "nothing to change"):
            solve.update()

    def test_an_unreachable_server_is_unavailable(self):
        with rc.Client("127.0.0.1:1", timeout=5) as dead:
            with self.assertRaises(rc.Unavailable):
                dead.scenes()

    def test_a_short_deadline_is_deadline_exceeded(self):
        scene = self.client.load_builtin("builtin:cornell")
        solve = self.client.solve(scene, batch_paths=4096, start_paused=True)
        try:
            with self.assertRaises(rc.DeadlineExceeded):
                for _ in solve.watch(patches="none", timeout=0.5):
                    pass
        finally:
            solve.cancel()


class LimitsTest(ServerTestCase):
    """Past a limit the server was started with: ResourceExhausted naming the flag."""

    server_args = ("--max-scene-bytes", "3000", "--max-solves", "1")

    def test_limits_are_resource_exhausted(self):
        # The OBJ and its MTL are 4,043 bytes together: the upload ends part-way.
        with self.assertRaisesRegex(rc.ResourceExhausted, "--max-scene-bytes"):
            self.client.upload(CORNELL_OBJ)
        scene = self.client.load_builtin("builtin:cornell")
        running = self.client.solve(scene, start_paused=True)
        try:
            with self.assertRaisesRegex(rc.ResourceExhausted, "--max-solves"):
                self.client.solve(scene, start_paused=True)
        finally:
            running.cancel()
        self.assertEqual(self.client.health(), "SERVING")


class AuthTest(unittest.TestCase):
    """A server started with --auth-token-file refuses calls without the token."""

    @classmethod
    def setUpClass(cls):
        cls.token_file = os.path.join(OUT, "token.txt")
        with open(cls.token_file, "w") as f:
            f.write("s3cret-token\n")
        cls.server = ServerProcess("--auth-token-file", cls.token_file)

    @classmethod
    def tearDownClass(cls):
        stop_cleanly(cls.server)

    def test_the_token_is_needed(self):
        with rc.Client(self.server.address, timeout=30) as anonymous:
            with self.assertRaisesRegex(rc.Unauthenticated, "authorization: Bearer"):
                anonymous.load_builtin("builtin:cornell")
            # Health checks stay open.
            self.assertEqual(anonymous.health(), "SERVING")
        with rc.Client(self.server.address, token="wrong", timeout=30) as wrong:
            with self.assertRaises(rc.Unauthenticated):
                wrong.scenes()
        with rc.Client(self.server.address, token="s3cret-token", timeout=30) as client:
            scene = client.load_builtin("builtin:cornell")
            solve = client.solve(scene, max_paths=5000)
            self.assertEqual(solve.wait(timeout=60).state, "DONE")
            self.assertTrue(solve.export("csv").startswith(b"patch,"))
        with rc.Client(self.server.address, token_file=self.token_file, timeout=30) as client:
            self.assertEqual(len(client.scenes()), 1)


class TlsTest(unittest.TestCase):
    """A TLS server with a token: the right CA and token connect; plaintext or another CA
    do not (the handshake fails: Unavailable)."""

    @classmethod
    def setUpClass(cls):
        cls.tls = os.environ["RADIOSITY_TLS_DATA"]
        cls.token_file = os.path.join(OUT, "tls_token.txt")
        with open(cls.token_file, "w") as f:
            f.write("tls-token")
        cls.server = ServerProcess("--tls-cert", os.path.join(cls.tls, "server.crt"),
                                   "--tls-key", os.path.join(cls.tls, "server.key"),
                                   "--auth-token-file", cls.token_file)

    @classmethod
    def tearDownClass(cls):
        stop_cleanly(cls.server)

    def test_the_right_ca_and_token_connect(self):
        ca = os.path.join(self.tls, "server.crt")
        with rc.Client(self.server.address, token="tls-token", tls_ca=ca, timeout=30) as c:
            scene = c.load_builtin("builtin:cornell")
            solve = c.solve(scene, max_paths=5000, seed=2)
            self.assertEqual(solve.wait(timeout=60).state, "DONE")
        with rc.Client(self.server.address, tls_ca=ca, timeout=30) as c:
            with self.assertRaises(rc.Unauthenticated):
                c.scenes()
        with rc.Client(self.server.address, token="tls-token", timeout=5) as plain:
            with self.assertRaises(rc.Unavailable):
                plain.scenes()
        other = os.path.join(self.tls, "other_ca.crt")
        with rc.Client(self.server.address, token="tls-token", tls_ca=other, timeout=5) as c:
            with self.assertRaises(rc.Unavailable):
                c.scenes()


class ExampleTest(ServerTestCase):
    """examples/policy_switch.py runs headless and draws its chart."""

    def test_policy_switch_example_writes_a_png(self):
        examples = os.environ["RADIOSITY_EXAMPLES"]
        png = os.path.join(OUT, "policy_switch.png")
        if os.path.exists(png):
            os.remove(png)
        env = dict(os.environ, MPLBACKEND="Agg")
        done = subprocess.run(
            [sys.executable, os.path.join(examples, "policy_switch.py"), "--server",
             self.server.address, "--seconds", "3", "--switch-at", "1.5",
             "--reference-from", binary("radiosity"), "--out", png],
            capture_output=True, text=True, env=env, timeout=180)
        self.assertEqual(done.returncode, 0, done.stderr)
        with open(png, "rb") as f:
            self.assertEqual(f.read(8), b"\x89PNG\r\n\x1a\n")
        self.assertGreater(os.path.getsize(png), 10000)
        # It says what it measured: both errors, and the policy epochs it saw.
        self.assertIn("against the reference", done.stdout)
        self.assertIn("epoch 1", done.stdout)


if __name__ == "__main__":
    unittest.main()
