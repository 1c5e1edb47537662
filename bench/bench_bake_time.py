# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: a bake's cost per frame and target triangle, the coefficient behind the time estimate
a bake gives before its first frame (``blender/operators/bake_limits.SECONDS_PER_TRIANGLE``), and
with ``--playback 500,1000,2000`` the time a frame change takes with that many keyed shape keys
(``bake_limits.KEY_PLAYBACK_SECONDS``, times keys squared).

Run:  .venv-bpy45/bin/python bench/bench_bake_time.py [--runs 3] [--short 10] [--long 40]

For each body (the 1,229- and 13,718-vertex Anny, subject 0 animated by a keyed shape key onto
subject 1) and Joint-Aware on and off, times ``bpy.ops.liedt.bake_animation`` (PC2, background) over
``--short`` and ``--long`` frames with the factorisation cached, runs interleaved; the per-frame
cost is the difference over the extra frames (setup excluded), then divided by the target's
triangles. Prints a table with the load average; the coefficient to store is the 13.7k body's
median (the scale of the characters that bake for minutes).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from machine import describe as describe_machine  # bench/machine.py

import liedt_addon
from liedt_addon.blender import mesh_io
from liedt_addon.cli import leave

BODIES = {"1.2k": "anny_lowres_1229v.npz", "13.7k": "anny_full_13718v.npz"}


def build(path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    liedt_addon.register()
    data = np.load(ROOT / "tests" / "data" / path)
    verts, faces = data["verts"], data["faces"]
    for name, positions in (("Rest", verts[0, 0]), ("Anim", verts[0, 0]),
                            ("Target", verts[1, 0])):
        mesh = mesh_io.new_mesh(name, positions, faces)
        bpy.context.scene.collection.objects.link(bpy.data.objects.new(name, mesh))
    anim = bpy.data.objects["Anim"]
    anim.shape_key_add(name="Basis", from_mix=False)
    key = anim.shape_key_add(name="pose", from_mix=False)
    key.points.foreach_set("co", verts[0, 3].astype(np.float32).ravel())
    for frame, value in ((1, 0.0), (200, 1.0)):
        key.value = value
        key.keyframe_insert("value", frame=frame)
    return mesh_io.mesh_topology(bpy.data.objects["Target"].data).n_triangles


def bake(folder, frames, joint_aware):
    path = os.path.join(folder, f"b{frames}{int(joint_aware)}.pc2")
    started = time.perf_counter()
    result = bpy.ops.liedt.bake_animation(source_rest="Rest", source_pose="Anim", target="Target",
                                          frame_start=1, frame_end=frames, filepath=path,
                                          overwrite=True, joint_aware=joint_aware)
    elapsed = time.perf_counter() - started
    assert result == {"FINISHED"}, result
    return elapsed


def playback(counts, frames=10):
    """Seconds a frame change takes with n keyed shape keys (one per frame, as a shape-key bake
    writes them) on the 13.7k body: the coefficient behind ``bake_limits.playback_warning``."""
    from liedt_addon.blender.operators import bake_animation

    data = np.load(ROOT / "tests" / "data" / BODIES["13.7k"])
    rows = []
    for n in counts:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        obj = bpy.data.objects.new("Target", mesh_io.new_mesh("Target", data["verts"][1, 0],
                                                               data["faces"]))
        bpy.context.scene.collection.objects.link(obj)
        keys = list(range(1, n + 1))
        bake_animation._write_frame_shape_keys(obj, keys, [f"k{f:05d}" for f in keys],
                                               (data["verts"][1, 1 + f % 8] for f in keys), 1)
        scene = bpy.context.scene
        times = []
        for frame in range(n // 2, n // 2 + frames):
            started = time.perf_counter()
            scene.frame_set(frame)
            times.append(time.perf_counter() - started)
        median = statistics.median(times)
        rows.append((n, median, median / n ** 2))
    print("| keyed shape keys | s per frame change (median) | s / keys^2 |")
    print("|---:|---:|---:|")
    for n, median, coefficient in rows:
        print(f"| {n:,} | {median:.4f} | {coefficient:.2e} |")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--short", type=int, default=10)
    parser.add_argument("--long", type=int, default=40)
    parser.add_argument("--playback", type=lambda s: [int(x) for x in s.split(",")],
                        metavar="N,N,...",
                        help="instead: a frame change's time with N keyed shape keys")
    args = parser.parse_args()
    print(describe_machine())
    print(f"load average before: {os.getloadavg()[0]:.2f}; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    if args.playback:
        playback(args.playback)
        leave(0)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for body, path in BODIES.items():
            n_triangles = build(path)
            for joint_aware in (True, False):
                bake(folder, 2, joint_aware)  # factorisation cached, untimed
            costs = {True: [], False: []}
            for _ in range(args.runs):
                for joint_aware in (True, False):  # interleaved
                    short = bake(folder, args.short, joint_aware)
                    long = bake(folder, args.long, joint_aware)
                    costs[joint_aware].append((long - short) / (args.long - args.short))
            for joint_aware, per_frame in costs.items():
                median = statistics.median(per_frame)
                rows.append((body, n_triangles, joint_aware, median, median / n_triangles))
            liedt_addon.unregister()
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print("| body | triangles | Joint-Aware | ms per frame (median) | us per triangle |")
    print("|---|---:|---|---:|---:|")
    for body, n_triangles, joint_aware, median, per_triangle in rows:
        print(f"| {body} | {n_triangles:,} | {'on' if joint_aware else 'off'} | "
              f"{1e3 * median:.1f} | {1e6 * per_triangle:.2f} |")
    leave(0)


if __name__ == "__main__":
    main()
