# File: service_compare.py
# The service under mpirun against one process (tests/cluster/service_test.sh): the same
# requests to a radiosity-server of 2 ranks and to one of one process must stream the
# same numbers. Run with the built Python client on PYTHONPATH:
#
#   python3 service_compare.py MPI_ADDRESS ONE_PROCESS_ADDRESS
#
# Exit status 0 when every check holds; 1 with a line per failure otherwise.
import sys
import threading
import time

import numpy as np

from radiosity_client import Client, errors

BATCH = 16384
SECOND_CHANGE = 1 << 20  # the walk switches to gathering here
BUDGET = SECOND_CHANGE + (1 << 18)
POLICY_CHANGED, STOPPING_CHANGED, WALK_CHANGED = 2, 3, 8

failures = []


def check(ok, what):
    if not ok:
        failures.append(what)
        print("FAILED: " + what, file=sys.stderr)


def record(updates):
    """The per-patch values of every update seen, by path count, and the last update."""
    seen, last = {}, None
    for u in updates:
        if u.has_patches:
            seen[u.progress.paths] = (u.radiosity.copy(), u.variance.copy(),
                                      u.progress.relative_standard_error,
                                      u.progress.policy_epoch)
        last = u
    return seen, last


def epochs_and_walks(solve):
    """The events that fix a solve's numbers: its policy, walk and stopping changes."""
    return [(e.kind, e.paths, e.policy_epoch, e.description)
            for e in solve.status().events
            if e.kind in (POLICY_CHANGED, STOPPING_CHANGED, WALK_CHANGED)]


def changing_solve(client):
    """A solve that changes policy at path 65,536, pauses once the change is in, is told to
    switch to gathering at SECOND_CHANGE while paused, and ends at BUDGET."""
    scene = client.load_builtin("builtin:cornell", max_edge=0.1)
    solve = client.solve(scene, seed=11, batch_paths=BATCH, max_paths=BUDGET,
                         start_paused=True)
    solve.update_policy("constant:0.7", at_paths=65536)
    solve.resume()
    seen, paused_at = {}, None

    def updates():
        nonlocal paused_at
        asked = False
        for u in solve.watch():
            yield u
            if not asked and u.progress.policy_epoch >= 1:
                solve.pause()
                asked = True
            if asked and u.state == "PAUSED" and paused_at is None:
                paused_at = u.progress.paths
                solve.update_policy("reflectance", at_paths=SECOND_CHANGE,
                                    walk={"estimator": "gathering"})
                solve.resume()

    seen, last = record(updates())
    return solve, seen, last, paused_at


def compare_changing(mpi, one):
    runs = [changing_solve(c) for c in (mpi, one)]
    for (solve, seen, last, paused_at), name in zip(runs, ("2 ranks", "1 process")):
        check(last.state == "DONE" and last.progress.paths == BUDGET,
              f"{name}: the solve ended {last.state} at {last.progress.paths} paths, "
              f"not DONE at {BUDGET}")
        check(paused_at is not None and paused_at < SECOND_CHANGE,
              f"{name}: paused at {paused_at}, not before path {SECOND_CHANGE}")
    (s0, seen0, last0, _), (s1, seen1, last1, _) = runs
    e0, e1 = epochs_and_walks(s0), epochs_and_walks(s1)
    check(e0 == e1, f"the policy and walk changes differ: 2 ranks {e0}, 1 process {e1}")
    # The policy at 65,536; the walk, and with it a policy epoch, at SECOND_CHANGE.
    check([(kind, paths) for kind, paths, _, _ in e0] ==
          [(POLICY_CHANGED, 65536), (WALK_CHANGED, SECOND_CHANGE),
           (POLICY_CHANGED, SECOND_CHANGE)],
          f"the changes are not where they were asked for: {e0}")
    r0, r1 = s0.result(), s1.result()
    check(np.array_equal(r0.radiosity, r1.radiosity) and
          np.array_equal(r0.variance, r1.variance),
          "the final results differ (largest |dB| "
          f"{np.max(np.abs(r0.radiosity - r1.radiosity)):.3g})")
    common = sorted(set(seen0) & set(seen1))
    check(len(common) >= 5, f"only {len(common)} boundaries were streamed by both")
    differ = [p for p in common
              if not (np.array_equal(seen0[p][0], seen1[p][0]) and
                      np.array_equal(seen0[p][1], seen1[p][1]) and
                      seen0[p][2:] == seen1[p][2:])]
    check(not differ, f"the streamed numbers differ at paths {differ[:5]}")
    print(f"changing solve: {len(common)} boundaries streamed by both, equal; "
          f"epochs from paths {[paths for _, paths, _, _ in e0]}")


def plain_solve(client, spec, seed, budget=1 << 19):
    scene = client.load_builtin(spec, max_edge=0.1)
    return client.solve(scene, seed=seed, batch_paths=BATCH, max_paths=budget)


def compare_concurrent(mpi, one):
    """Two solves at once on the 2 ranks (their batches take turns at the cluster), each
    against the same solve alone on one process."""
    specs = (("builtin:cornell", 3), ("builtin:box", 4))
    started = [plain_solve(mpi, spec, seed) for spec, seed in specs]
    finals = [None, None]

    def wait(k):
        finals[k] = started[k].wait(timeout=300)

    threads = [threading.Thread(target=wait, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k, (spec, seed) in enumerate(specs):
        alone = plain_solve(one, spec, seed)
        alone.wait(timeout=300)
        a, b = started[k].result(), alone.result()
        check(finals[k].state == "DONE" and np.array_equal(a.radiosity, b.radiosity),
              f"{spec} run beside another on 2 ranks ({finals[k].state}) differs from "
              "one process")
    print("two solves at once on 2 ranks: each equals its one-process solve")


def cancel_delete_and_errors(mpi):
    """A solve with no budget cancelled, a scene deleted and another solved, an unknown id:
    the 2-rank server keeps serving throughout."""
    scene = mpi.load_builtin("builtin:cornell", max_edge=0.2)
    endless = mpi.solve(scene, seed=5, batch_paths=BATCH)
    for k, u in enumerate(endless.watch(patches="none")):
        if k == 2:
            endless.cancel()
        if u.state != "RUNNING":
            break
    final = endless.wait(timeout=60)
    check(final.state == "CANCELLED" and final.progress.paths > 0,
          f"the endless solve ended {final.state} at {final.progress.paths} paths")
    check(endless.result().radiosity.shape[0] > 0, "the cancelled solve has no result")
    mpi.delete_scene(scene.scene_id)
    try:
        mpi.solve(scene.scene_id, seed=1)
        check(False, "a solve on a deleted scene was accepted")
    except errors.NotFound:
        pass
    again = plain_solve(mpi, "builtin:cornell", seed=6, budget=1 << 18)
    check(again.wait(timeout=120).state == "DONE", "a solve after the deletion did not end")
    print("cancel, delete and an unknown id: the 2-rank server went on serving")


def main():
    mpi_address, one_address = sys.argv[1], sys.argv[2]
    with Client(mpi_address) as mpi, Client(one_address) as one:
        for part in (lambda: compare_changing(mpi, one), lambda: compare_concurrent(mpi, one),
                     lambda: cancel_delete_and_errors(mpi)):
            t0 = time.monotonic()
            part()
            print(f"  ({time.monotonic() - t0:.1f} s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
