# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: Transfer Pose in the Blender layer onto a target of another mesh, against the same
operator onto a target that shares the source's mesh (the direct path).

Run:  .venv-bpy45/bin/python bench/bench_cross_operators.py [--runs 5]

Measured (bpy 4.5, 2-core EPYC under load, 1-minute load average 13-14, 3 runs, engine of
cross-core 2d684bb): direct 0.120 s first / 0.031 s cached; decimated 615-vertex target 2.66 /
0.029 s; full 13,718-vertex target 5.96 / 0.147 s.

Source: the 1,229-vertex Anny body of subject 0 (rest and pose 3). Targets, subject 1: the same
low-res mesh (direct path), that body decimated to half its vertices by Blender's Decimate modifier,
and the 13,718-vertex full body. "first" is the operator's first call on an empty cache
(correspondence fit, factorisation, transfer, writing the object); "cached" is a later call with
the correspondence and factorisation reused (the transfer and writing only). Runs of the three
targets are interleaved; medians, with the load average and thread counts printed beside them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import bpy
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from before_after import use_code  # bench/before_after.py

use_code(sys.argv)  # this checkout's liedt_addon first on sys.path

from machine import describe as describe_machine  # bench/machine.py

import liedt_addon
from liedt_addon import cli
from liedt_addon.blender import transfer_cache
from liedt_addon.core import threads

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def mesh_object(name, verts, faces):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(verts, np.float64).tolist(), [], np.asarray(faces).tolist())
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def build():
    low = np.load(DATA / "anny_lowres_1229v.npz")
    full = np.load(DATA / "anny_full_13718v.npz")
    mesh_object("A", low["verts"][0, 0], low["faces"])
    mesh_object("A_pose", low["verts"][0, 3], low["faces"])
    mesh_object("B_same", low["verts"][1, 0], low["faces"])
    base = mesh_object("B_decimated_base", low["verts"][1, 0], low["faces"])
    base.modifiers.new("decimate", "DECIMATE").ratio = 0.5
    mesh = bpy.data.meshes.new_from_object(base.evaluated_get(
        bpy.context.evaluated_depsgraph_get()))
    bpy.data.objects.remove(base)
    decimated = bpy.data.objects.new("B_decimated", mesh)
    bpy.context.scene.collection.objects.link(decimated)
    mesh_object("B_full", full["verts"][1, 0], full["faces"])


def transfer_seconds(target):
    before = set(bpy.data.objects)
    started = time.perf_counter()
    result = bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", target=target)
    seconds = time.perf_counter() - started
    assert result == {"FINISHED"}
    for obj in set(bpy.data.objects) - before:  # keep the scene as it was
        bpy.data.objects.remove(obj)
    return seconds


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args(argv)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    liedt_addon.register()
    build()
    targets = ("B_same", "B_decimated", "B_full")
    first = {t: [] for t in targets}
    cached = {t: [] for t in targets}
    load_before = os.getloadavg()[0]
    for _ in range(args.runs):
        for target in targets:  # interleaved
            transfer_cache.clear()
            first[target].append(transfer_seconds(target))
            cached[target].append(transfer_seconds(target))
    load_after = os.getloadavg()[0]
    print(f"machine: {describe_machine()}; load average {load_before:.1f} before / "
          f"{load_after:.1f} after; engine work threads {threads.work_threads()}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print(f"Transfer Pose, subject 0 low-res (1,229 vertices) onto subject 1, Lie method, "
          f"Joint-Aware (the default), median of {args.runs} interleaved runs\n")
    print("| target | vertices | path | first call (s) | cached call (s) |")
    print("|---|---:|---|---:|---:|")
    for target in targets:
        n = len(bpy.data.objects[target].data.vertices)
        path = "direct" if target == "B_same" else "correspondence"
        print(f"| {target} | {n:,} | {path} | {statistics.median(first[target]):.3f} | "
              f"{statistics.median(cached[target]):.3f} |")
    liedt_addon.unregister()
    return 0


if __name__ == "__main__":
    cli.leave(main(sys.argv[1:]))
