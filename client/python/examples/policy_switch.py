#!/usr/bin/env python3
# File: policy_switch.py
# Example of the Python client: a server-side solve that switches its survival policy
# mid-run, and a chart of its error against time. The error is measured two ways, both
# area-weighted RMS over all patches in W/m^2: the standard error the solve reports for
# itself (from the per-patch variance of B), and, when a reference is given, the actual
# error of B against it. The bottom panel shows standard error x sqrt(time), which stays
# flat while one policy runs and moves at the switch: lower is a more efficient policy.
#
#   PYTHONPATH=build/python MPLBACKEND=Agg /usr/bin/python3 \
#       client/python/examples/policy_switch.py --reference-from build/bin/radiosity
#
# Without --server (or $RADIOSITY_SERVER) it starts build/bin/radiosity-server itself.
import argparse
import csv
import io
import os
import subprocess
import sys
import tempfile
import textwrap

import numpy as np

import radiosity_client as rc

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))


def parse_args():
    p = argparse.ArgumentParser(description=__doc__ or "policy switch example")
    p.add_argument("--server", default=os.environ.get("RADIOSITY_SERVER"),
                   help="radiosity-server HOST:PORT (default $RADIOSITY_SERVER; without "
                        "either, start --server-bin on a free port)")
    p.add_argument("--server-bin", default=os.path.join(REPO, "build", "bin",
                                                        "radiosity-server"))
    p.add_argument("--token-file", help="bearer token file of the server")
    p.add_argument("--tls-ca", help="PEM CA file: speak TLS")
    p.add_argument("--scene", default="builtin:cornell", help="builtin:NAME or an OBJ file")
    p.add_argument("--max-edge", type=float, default=0.0, help="subdivision, scene units")
    p.add_argument("--before", default="reflectance", help="the initial survival policy")
    p.add_argument("--after", default="constant:0.9", help="the policy switched to")
    p.add_argument("--seconds", type=float, default=8.0, help="time budget of the solve")
    p.add_argument("--switch-at", type=float, default=None,
                   help="switch after this many seconds of running time (default half)")
    p.add_argument("--seed", type=int, default=1)
    ref = p.add_mutually_exclusive_group()
    ref.add_argument("--reference", help="a reference CSV (`radiosity reference --csv`)")
    ref.add_argument("--reference-from", metavar="RADIOSITY",
                     help="run this `radiosity` binary's `reference` command first")
    p.add_argument("--out", default="policy_switch.png", help="the chart, PNG")
    return p.parse_args()


def read_csv(data):
    """(areas (N,), B (N, 3)) from the bytes of a solve or reference CSV."""
    rows = list(csv.DictReader(io.StringIO(data.decode())))
    areas = np.array([float(r["area"]) for r in rows])
    b = np.array([[float(r["B_r"]), float(r["B_g"]), float(r["B_b"])] for r in rows])
    return areas, b


def start_server(binary):
    process = subprocess.Popen([binary, "--listen", "127.0.0.1:0", "--log-level", "warn"],
                               stdout=subprocess.PIPE, text=True)
    for line in process.stdout:
        if line.startswith("listening on "):
            return process, line[len("listening on "):].strip()
    raise SystemExit(f"{binary} exited before listening (status {process.wait()})")


def make_reference(args):
    if args.reference:
        with open(args.reference, "rb") as f:
            return f.read(), f"reference {args.reference}"
    if not args.reference_from:
        return None, None
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "reference.csv")
        command = [args.reference_from, "reference", args.scene, "--csv", out]
        if args.max_edge > 0:  # the command takes a positive edge or none
            command += ["--max-edge", str(args.max_edge)]
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        with open(out, "rb") as f:
            return f.read(), "`radiosity reference`, deterministic"


def run(args, client):
    switch_at = args.seconds / 2 if args.switch_at is None else args.switch_at
    reference, reference_label = make_reference(args)
    scene = client.load(args.scene, args.max_edge)
    print(f"{scene.scene_id}: {scene.name}, {scene.patch_count} patches")
    solve = client.solve(scene, policy=args.before, seed=args.seed, max_seconds=args.seconds)
    samples = []  # (seconds, paths, epoch, B, variance)
    switched_at = None
    for update in solve.watch():
        for event in update.events:
            print(f"event at path {event.paths}: {event.description}")
        p = update.progress
        if update.has_patches and p.paths > 0:
            samples.append((p.elapsed_seconds, p.paths, p.policy_epoch,
                            update.radiosity.copy(), update.variance.copy()))
        if switched_at is None and p.elapsed_seconds >= switch_at and not update.final:
            solve.update_policy(args.after)
            switched_at = p.elapsed_seconds
    print(f"{solve.id} {update.state}: {update.stop_reason}; {update.progress.paths} paths "
          f"in {update.progress.elapsed_seconds:.2f} s")
    if update.progress.variance_unreliable:
        print("warning: the reported variance is UNRELIABLE: " +
              update.progress.variance_warning)
    areas, _ = read_csv(solve.export("csv"))
    b_ref = None
    if reference is not None:
        ref_areas, b_ref = read_csv(reference)
        if len(ref_areas) != len(areas):
            raise SystemExit(f"the reference has {len(ref_areas)} patches, the scene "
                             f"{len(areas)}: give the same scene and --max-edge")

    weight = areas / (3 * areas.sum())  # area weights, averaged over r, g, b
    t = np.array([s[0] for s in samples])
    epoch = np.array([s[2] for s in samples])
    std_err = np.array([np.sqrt((weight[:, None] * s[4]).sum()) for s in samples])
    ref_err = None
    if b_ref is not None:
        ref_err = np.array([np.sqrt((weight[:, None] * (s[3] - b_ref) ** 2).sum())
                            for s in samples])

    for e in sorted(set(epoch.tolist())):
        k = np.nonzero(epoch == e)[0][-1]
        line = (f"epoch {e}: last update at {t[k]:.2f} s, {samples[k][1]} paths, "
                f"standard error {std_err[k]:.3e} W/m^2")
        if ref_err is not None:
            line += f", error against the reference {ref_err[k]:.3e} W/m^2"
        print(line)
    warning = update.progress.variance_warning if update.progress.variance_unreliable else ""
    plot(args, t, epoch, std_err, ref_err, reference_label, switched_at, scene, warning)
    print(f"wrote {args.out}")


def plot(args, t, epoch, std_err, ref_err, reference_label, switched_at, scene, warning):
    import matplotlib
    if not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True,
                                      gridspec_kw={"height_ratios": [2, 1]})
    top.loglog(t, std_err, "o-", ms=3, label="reported standard error (from the variance)")
    if ref_err is not None:
        top.loglog(t, ref_err, "s-", ms=3, label=f"error against the reference\n({reference_label})")
    else:
        top.text(0.02, 0.03, "no reference given: reported standard error only",
                 transform=top.transAxes, fontsize=8)
    # 1/sqrt(t), the rate of a Monte Carlo estimate, through the first policy's points (a
    # geometric mean, so that one noisy early update does not set it).
    level = np.exp(np.mean(np.log(std_err[epoch == epoch[0]] * np.sqrt(t[epoch == epoch[0]]))))
    top.loglog(t, level / np.sqrt(t), ":", color="grey", label=r"$\propto 1/\sqrt{t}$")
    if warning:
        top.text(0.02, 0.12, textwrap.fill("reported variance UNRELIABLE: " + warning, 80),
                 color="red", transform=top.transAxes, fontsize=7)
    top.set_ylabel("area-weighted RMS error of B,\nall patches (W/m$^2$)")
    top.set_title(f"{scene.name} ({scene.patch_count} patches): "
                  f"{args.before} then {args.after}")
    bottom.semilogx(t, std_err * np.sqrt(t), "o-", ms=3)
    bottom.set_ylabel(r"standard error $\times \sqrt{t}$" + "\n(lower: more efficient)")
    bottom.set_xlabel("running time (s)")
    for ax in (top, bottom):
        if switched_at is not None:
            ax.axvline(switched_at, color="k", ls="--", lw=1)
        ax.grid(True, which="both", alpha=0.3)
    if switched_at is not None:
        top.annotate(f"switch to {args.after}\n(policy epoch 1) ", (switched_at, 0.03),
                     xycoords=("data", "axes fraction"), ha="right", va="bottom", fontsize=8)
    top.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)


def main():
    args = parse_args()
    server = None
    address = args.server
    if not address:
        server, address = start_server(args.server_bin)
    try:
        with rc.Client(address, tls_ca=args.tls_ca, token_file=args.token_file) as client:
            run(args, client)
    except rc.RadiosityError as e:
        print(f"policy_switch.py: {e}", file=sys.stderr)
        return 1
    finally:
        if server is not None:
            server.terminate()
            server.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
