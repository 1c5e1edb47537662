# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Joint-Aware speed: plain against Joint-Aware, this tree's and (``--before TREE``) another tree's,
per pose and per 100 poses at 27k, 110k and 440k triangles, interleaved in one process.

    .venv-bpy45/bin/python bench/bench_joint_aware.py --before /tmp/main      # the table
    .venv-bpy45/bin/python bench/bench_joint_aware.py --sizes body --repeats 9  # quicker
    .venv-bpy45/bin/python bench/bench_joint_aware.py --before /tmp/main --write docs/speed-core.md

TREE is a checkout of the add-on (e.g. ``git -C /work/main archive HEAD | tar -x -C /tmp/main``)
whose ``liedt_addon`` is imported under another name. Meshes: the Anny body (13.7k vertices, 27k
triangles) and the body subdivided once (110k triangles) and twice (440k). Rows per mesh: "plain"
(``Transfer(...)``, the core default), "Joint-Aware" (``adaptive=True``, the panel's default) of
this tree and of TREE. Every engine transfers the same poses in turn, pose by pose (the 100-pose
batches batch by batch), so that load changes hit every row alike; medians. The machine, its load
average at the start and end of each mesh, and the BLAS threads are printed with the table.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from before_after import before_core
from bench_core import subdivide
from machine import describe

SIZES = {"body": 0, "body110k": 1, "body440k": 2}


def body(subdivisions: int):
    d = np.load(ROOT / "tests" / "data" / "anny_full_13718v.npz")
    V, F = d["verts"].astype(np.float64)[:2], d["faces"]
    for _ in range(subdivisions):
        V, F = subdivide(V, F)
    return V[0, 0], V[1, 0], F, V[0, 1:]


def measure(name, engines, repeats, batches, poses):
    """Rows (label, setup s, ms per pose, s per 100 poses) for engines {label: make()}."""
    load0 = os.getloadavg()[0]
    setup = {k: [] for k in engines}
    built = {}
    for _ in range(2):
        for label, make in engines.items():
            t0 = time.perf_counter()
            built[label] = make()
            setup[label].append(time.perf_counter() - t0)
    for t in built.values():
        t(poses[0])  # warm caches once
    single = {k: [] for k in built}
    for r in range(repeats):
        for label, t in built.items():
            p = poses[(r + 1) % len(poses)]
            t0 = time.perf_counter()
            t(p)
            single[label].append(time.perf_counter() - t0)
    hundred = np.concatenate([poses] * 13)[:100]
    batch = {k: [] for k in built}
    for _ in range(batches):
        for label, t in built.items():
            t0 = time.perf_counter()
            t(hundred)
            batch[label].append(time.perf_counter() - t0)
    load1 = os.getloadavg()[0]
    return [(label, min(setup[label]), 1e3 * float(np.median(single[label])),
             float(np.median(batch[label])) if batches else float("nan"), load0, load1)
            for label in built]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--before", metavar="TREE", help="also TREE's Joint-Aware (and plain)")
    ap.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    ap.add_argument("--repeats", type=int, default=15, help="poses per engine and mesh")
    ap.add_argument("--batches", type=int, default=1, help="100-pose batches per engine (0: none)")
    ap.add_argument("--write", metavar="MARKDOWN", help="also append the table to this file")
    args = ap.parse_args(argv)

    from liedt_addon.core import Transfer, threads

    before = tmp = None
    if args.before:
        before, tmp = before_core(args.before)
    lines = [(f"Machine: {describe()}; BLAS threads {threads.BLAS_THREADS} (threadpoolctl: "
             f"{threads.CONTROLLED}); work threads {threads.work_threads()}; medians of "
             f"{args.repeats} single poses and {args.batches} batch(es) of 100 poses per row, "
             "every row's pose in turn; setup: the faster of two."), "",
             ("| mesh | triangles | engine | setup ms | ms / pose | x plain | 100 poses s | "
             "load (start-end) |"), "|---|---:|---|---:|---:|---:|---:|---|"]
    for name in args.sizes:
        S00, T10, F, poses = body(SIZES[name])
        engines = {"plain": partial(Transfer, S00, T10, F),
                   "Joint-Aware": partial(Transfer, S00, T10, F, adaptive=True)}
        if before is not None:
            engines["before: plain"] = partial(before.Transfer, S00, T10, F)
            engines["before: Joint-Aware"] = partial(before.Transfer, S00, T10, F, adaptive=True)
        # The 440k-triangle Joint-Aware of earlier trees takes seconds per pose: fewer repeats,
        # and no 100-pose batches (minutes each).
        large = SIZES[name] >= 2
        repeats = max(3, args.repeats // 3) if large else args.repeats
        rows = measure(name, engines, repeats, 0 if large else args.batches, poses)
        plain = rows[0][2]
        for label, setup, pose, hundred, l0, l1 in rows:
            lines.append(f"| {name} | {len(F)} | {label} | {1e3 * setup:.0f} | {pose:.1f} | "
                         f"{pose / plain:.2f} | {hundred:.2f} | {l0:.1f}-{l1:.1f} |")
        print("\n".join(lines[-len(rows):]),
              file=sys.stderr)
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.write:
        with open(args.write, "a") as fh:
            fh.write("\n## Joint-Aware against plain (generated by bench/bench_joint_aware.py)\n\n"
                     + text)
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
