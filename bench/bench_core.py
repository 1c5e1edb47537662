# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Speed of the core engine: setup, one pose, a batch of 100 poses, peak memory.

    .venv-bpy45/bin/python bench/bench_core.py            # full table (a few minutes)
    .venv-bpy45/bin/python bench/bench_core.py --quick    # fewer repeats
    .venv-bpy45/bin/python bench/bench_core.py --smoke    # the body, lie, once (the tests' run)
    .venv-bpy45/bin/python bench/bench_core.py --write docs/speed-core.md  # into the generated doc
    .venv-bpy45/bin/python bench/bench_core.py --adaptive  # lie with and without joint weights
    .venv-bpy45/bin/python bench/bench_core.py --before TREE   # setup and poses of TREE's
        # liedt_addon against this one, interleaved in one process (TREE: e.g. a `git archive`)
    .venv-bpy45/bin/python bench/bench_core.py --adaptive --before TREE   # the same, Joint-Aware

Meshes: the shared Anny body (13.7k vertices, 27k triangles, four components), two synthetic closed
tubes (a torus grid bent and twisted as the "pose") with 14k and 120k triangles, and the body
subdivided once (55k vertices, 110k triangles: a dense human mesh). Each
(method, mesh) case runs in a fresh subprocess so that its peak resident memory is its own.
Times are medians of wall-clock repeats; the machine is printed with the table. Method
"lie+adaptive" is ``Transfer(..., adaptive=True)`` (pose-adaptive joint weights, one factorisation
per pose); ``--adaptive`` measures it beside plain "lie" on the two body meshes.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine import describe as describe_machine


def torus(n_around: int, n_tube: int, R: float = 1.0, r: float = 0.3):
    """Closed torus grid with 2 * n_around * n_tube triangles, plus a 'posed' copy
    (bend + twist)."""
    u = np.linspace(0, 2 * np.pi, n_around, endpoint=False)[:, None]
    v = np.linspace(0, 2 * np.pi, n_tube, endpoint=False)[None, :]
    rr = r * (1 + 0.15 * np.sin(3 * u))  # uneven thickness: target and source differ in shape
    P = np.stack([(R + rr * np.cos(v)) * np.cos(u), (R + rr * np.cos(v)) * np.sin(u),
                  rr * np.sin(v) + 0 * u], -1).reshape(-1, 3)
    i = np.arange(n_around)[:, None]
    j = np.arange(n_tube)[None, :]
    a = (i * n_tube + j).ravel()
    b = (((i + 1) % n_around) * n_tube + j).ravel()
    c = (((i + 1) % n_around) * n_tube + (j + 1) % n_tube).ravel()
    d = (i * n_tube + (j + 1) % n_tube).ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return P, F


def deform(P: np.ndarray, amount: float) -> np.ndarray:
    """A smooth non-rigid 'pose': twist about z growing with x, and a bend."""
    ang = amount * P[:, 0]
    c, s = np.cos(ang), np.sin(ang)
    Q = P.copy()
    Q[:, 1], Q[:, 2] = c * P[:, 1] - s * P[:, 2], s * P[:, 1] + c * P[:, 2]
    Q[:, 2] += 0.2 * amount * P[:, 0] ** 2
    return Q


def subdivide(shapes: np.ndarray, faces: np.ndarray):
    """1-to-4 midpoint subdivision of every shape (..., V, 3) of one topology."""
    E = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(E, axis=0, return_inverse=True)
    mid = shapes.shape[-2] + inv.ravel()
    n = len(faces)
    a, b, c = faces.T
    ab, bc, ca = mid[:n], mid[n:2 * n], mid[2 * n:]
    new = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
                          np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)])
    mids = 0.5 * (shapes[..., uniq[:, 0], :] + shapes[..., uniq[:, 1], :])
    return np.concatenate([shapes, mids], axis=-2), new


def mesh_case(name: str):
    if name in ("body", "body110k"):
        d = np.load(ROOT / "tests" / "data" / "anny_full_13718v.npz")
        V = d["verts"].astype(np.float64)[:2]
        F = d["faces"]
        if name == "body110k":
            V, F = subdivide(V, F)
        return V[0, 0], V[1, 0], F, V[0, 1:]
    n_around, n_tube = {"torus14k": (120, 59), "torus120k": (400, 150)}[name]
    S00, F = torus(n_around, n_tube)
    T10, _ = torus(n_around, n_tube, R=1.1, r=0.25)
    poses = np.stack([deform(S00, a) for a in np.linspace(0.1, 0.8, 8)])
    return S00, T10, F, poses


def run_case(method: str, name: str, repeats: int) -> dict:
    from liedt_addon.core import Transfer

    S00, T10, F, poses = mesh_case(name)
    base_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    options = ({"method": "lie", "adaptive": True} if method == "lie+adaptive"
               else {"method": method})
    setup = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        t = Transfer(S00, T10, F, **options)
        setup.append(time.perf_counter() - t0)
    t(poses[0])  # warm caches once
    single = []
    for k in range(max(10, 4 * repeats)):
        t0 = time.perf_counter()
        t(poses[k % len(poses)])
        single.append(time.perf_counter() - t0)
    batch100 = np.concatenate([poses] * 13)[:100]
    batch = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        t(batch100)
        batch.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "method": method, "mesh": name, "vertices": len(S00), "triangles": len(F),
        "setup_s": float(np.median(setup)), "pose_ms": 1e3 * float(np.median(single)),
        "batch100_s": float(np.median(batch)), "peak_mib": peak / 1024.0,
        "above_data_mib": (peak - base_rss) / 1024.0,
    }


def compare(before_tree: str, repeats: int, adaptive: bool) -> str:
    """Setup and ms per pose of ``before_tree``'s engine against this one (``adaptive``: the
    Joint-Aware transfer, and this tree's plain one for scale), interleaved in one process (the
    before tree's package imported under another name), wall and CPU medians."""
    import importlib
    import os
    import shutil
    import tempfile

    from liedt_addon.core import Transfer, threads

    tmp = Path(tempfile.mkdtemp())
    shutil.copytree(Path(before_tree) / "liedt_addon", tmp / "liedt_before",
                    ignore=shutil.ignore_patterns("blender", "samples", "__pycache__"))
    sys.path.insert(0, str(tmp))
    before = importlib.import_module("liedt_before.core")
    kind = "adaptive" if adaptive else "not adaptive"
    lines = [(f"Machine: {describe_machine()}; BLAS threads {threads.BLAS_THREADS} "
              f"(threadpoolctl: {threads.CONTROLLED}); medians of {repeats} poses per row and "
              f"{max(3, repeats // 5)} setups, the rows interleaved pose by pose (setup by "
              "setup)."),
             "", ("| mesh | triangles | engine | setup ms | ms / pose (wall) | ms / pose (CPU) | "
                  "load (start-end) |"),
             "|---|---:|---|---:|---:|---:|---|"]
    for name in ("body", "body110k"):
        S00, T10, F, poses = mesh_case(name)
        makers = {f"before: {kind}": (before.Transfer, adaptive),
                  f"after: {kind}": (Transfer, adaptive)}
        if adaptive:
            makers["after: not adaptive"] = (Transfer, False)
        setup = {k: [] for k in makers}
        load0 = os.getloadavg()[0]
        for _ in range(max(3, repeats // 5)):
            for label, (make, joint) in makers.items():
                w0 = time.perf_counter()
                make(S00, T10, F, adaptive=joint)
                setup[label].append(time.perf_counter() - w0)
        engines = {label: make(S00, T10, F, adaptive=joint)
                   for label, (make, joint) in makers.items()}
        first, second = list(engines.values())[:2]
        diff = np.abs(first(poses[2]) - second(poses[2])).max()
        wall = {k: [] for k in engines}
        cpu = {k: [] for k in engines}
        for r in range(repeats):
            for label, t in engines.items():
                p = poses[r % len(poses)]
                w0, c0 = time.perf_counter(), time.process_time()
                t(p)
                wall[label].append(time.perf_counter() - w0)
                cpu[label].append(time.process_time() - c0)
        load1 = os.getloadavg()[0]
        for label in engines:
            lines.append(f"| {name} | {len(F)} | {label} | {1e3 * np.median(setup[label]):.1f} | "
                         f"{1e3 * np.median(wall[label]):.2f} | "
                         f"{1e3 * np.median(cpu[label]):.2f} | {load0:.1f}-{load1:.1f} |")
        lines.append(f"| {name} | | before - after, largest vertex difference | | {diff:.1e} | | |")
    shutil.rmtree(tmp, ignore_errors=True)
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--smoke", action="store_true",
                    help="the body and the lie method only, one repeat (the test suite's run)")
    ap.add_argument("--write", metavar="MARKDOWN", help="also write the table to this file")
    ap.add_argument("--adaptive", action="store_true",
                    help="only lie and lie+adaptive on the body meshes")
    ap.add_argument("--before", metavar="TREE",
                    help="compare TREE's engine with this one in one process (with --adaptive: "
                         "the Joint-Aware one)")
    ap.add_argument("--case", nargs=3, metavar=("METHOD", "MESH", "REPEATS"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.case:
        method, name, repeats = args.case
        print(json.dumps(run_case(method, name, int(repeats))))
        return 0
    repeats = 1 if args.smoke else 3 if args.quick else 7
    if args.before:
        print(compare(args.before, 5 * repeats, args.adaptive), end="")
        return 0
    rows = []
    meshes = (("body",) if args.smoke else ("body", "body110k") if args.adaptive
              else ("body", "torus14k", "torus120k", "body110k"))
    methods = (("lie",) if args.smoke else ("lie", "lie+adaptive") if args.adaptive
               else ("lie", "sumner", "offset", "lie+adaptive"))
    for name in meshes:
        for method in methods:
            out = subprocess.run([sys.executable, __file__, "--case", method, name, str(repeats)],
                                 capture_output=True, text=True, check=True)
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            r = rows[-1]
            print(f"  measured {method:12s} {name:9s} pose {r['pose_ms']:.2f} ms", file=sys.stderr)
    from liedt_addon.core import threads

    blas = (f"{threads.BLAS_THREADS} (threadpoolctl)" if threads.CONTROLLED
            else "not controlled (no threadpoolctl)")
    lines = [f"Machine: {describe_machine()}; BLAS threads {blas}",
             (f"Medians of {repeats} setups, {max(10, 4 * repeats)} single poses, "
              f"{repeats} batches."), "",
             ("| mesh | vertices | triangles | method | setup | per pose | 100 poses | peak RSS "
              "(above data) |"), "|---|---:|---:|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['mesh']} | {r['vertices']} | {r['triangles']} | {r['method']} | "
            f"{1e3 * r['setup_s']:.0f} ms | {r['pose_ms']:.1f} ms | {r['batch100_s']:.2f} s | "
            f"{r['peak_mib']:.0f} MiB ({r['above_data_mib']:.0f}) |")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.write:
        Path(args.write).write_text(
            "# Core engine speed (generated by bench/bench_core.py)\n\n" + text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
