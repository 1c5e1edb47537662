# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: Bake Animation of an armature-driven 13.7k-vertex body over 250 frames, I/O included.

Run:  .venv-bpy45/bin/python bench/bench_bake.py [--runs 3] [--frames 250] [--method LIE]
                                           [--before OTHER_TREE]

Builds (untimed) the Anny full body, subject 0 driven by a chain of bones weighted by height and
keyed over the range, and subject 1 as the target; then times ``bpy.ops.liedt.bake_animation``
writing a PC2 cache plus its Mesh Cache modifier. "cold" runs clear the prepared-transfer cache
(factorisation included), "warm" runs reuse it (a re-bake). The transfer time is measured from
outside, by timing every call of the core's ``Transfer`` (summed over the worker threads, so it
overlaps frame evaluation). ``--before TREE`` runs against another checkout too, interleaved (see
before_after.py). Target: total <= 5 s on the 2-core dev machine.

Then (``--characters N``, default 10; 0 skips) the many-characters line: the same armature source
baked over ``--character-frames`` (default 100) frames onto one character and onto N characters
(each a different body, so each has its own factorisation) in one operator call, cold, runs
interleaved. Target: N characters <= 2 x one bake + N transfers, where "a transfer" is the core
time one target's frames cost (prepare and solves, measured in the one-target bake); N separate
calls (all the operator allowed before) cost about N x one bake.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import bpy
import numpy as np
from before_after import (  # bench/before_after.py
    add_code_argument,
    clear_cache,
    run_interleaved,
    use_code,
)

use_code(sys.argv)

from machine import describe as describe_machine  # bench/machine.py

import liedt_addon
from liedt_addon import core
from liedt_addon.blender import mesh_io

ROOT = Path(__file__).resolve().parents[1]

DATA = ROOT / "tests" / "data" / "anny_full_13718v.npz"
TARGET_SECONDS = 5.0


def rig(obj, n_bones, n_frames):
    """Bone chain along Z, linear weights between neighbouring bones, keys every 10 frames."""
    positions = np.empty(len(obj.data.vertices) * 3, np.float32)
    obj.data.vertices.foreach_get("co", positions)
    z = positions.reshape(-1, 3)[:, 2]
    z_low, z_high = float(z.min()), float(z.max())
    armature = bpy.data.armatures.new("rig")
    rig_obj = bpy.data.objects.new("rig", armature)
    bpy.context.scene.collection.objects.link(rig_obj)
    bpy.context.view_layer.objects.active = rig_obj
    bpy.ops.object.mode_set(mode="EDIT")
    parent = None
    for i in range(n_bones):
        bone = armature.edit_bones.new(f"bone{i}")
        bone.head = (0.0, 0.0, z_low + (z_high - z_low) * i / n_bones)
        bone.tail = (0.0, 0.0, z_low + (z_high - z_low) * (i + 1) / n_bones)
        if parent is not None:
            bone.parent, bone.use_connect = parent, True
        parent = bone
    bpy.ops.object.mode_set(mode="OBJECT")
    height = np.clip((z - z_low) / (z_high - z_low) * n_bones - 0.5, 0, n_bones - 1)
    for i in range(n_bones):
        group = obj.vertex_groups.new(name=f"bone{i}")
        weights = np.round(np.clip(1.0 - np.abs(height - i), 0.0, 1.0), 3)
        for w in np.unique(weights[weights > 0]):
            group.add(np.flatnonzero(weights == w).tolist(), float(w), "REPLACE")
    obj.modifiers.new("Armature", "ARMATURE").object = rig_obj
    for frame in range(1, n_frames + 1, 10):
        for i, pose_bone in enumerate(rig_obj.pose.bones):
            pose_bone.rotation_mode = "XYZ"
            pose_bone.rotation_euler = (0.3 * np.sin(0.05 * frame + i), 0.2 * np.cos(0.03 * frame),
                                        0.1 * np.sin(0.02 * frame * i))
            pose_bone.keyframe_insert("rotation_euler", frame=frame)


def set_workers(n):
    """The bake's worker-thread count, set from outside (default: the operator's own)."""
    try:
        from liedt_addon.blender.operators import bake_job
    except ImportError:  # before the operators package
        from liedt_addon.blender import operators_bake
        operators_bake.TRANSFER_WORKERS = n
    else:
        bake_job.WORKERS = n


class TransferTimer:
    """Seconds spent in core ``Transfer.__call__``, summed over threads."""

    def __init__(self):
        self.seconds, self._lock, self._real = 0.0, threading.Lock(), core.Transfer.__call__
        timer = self

        def timed_call(transfer, *args, **kwargs):
            tic = time.perf_counter()
            try:
                return timer._real(transfer, *args, **kwargs)
            finally:
                with timer._lock:
                    timer.seconds += time.perf_counter() - tic

        core.Transfer.__call__ = timed_call


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--frames", type=int, default=250)
    parser.add_argument("--bones", type=int, default=6)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--method", default="LIE", choices=[m.upper() for m in core.METHODS])
    parser.add_argument("--output", default="PC2", choices=("PC2", "SHAPE_KEYS"))
    parser.add_argument("--joint-aware", action=argparse.BooleanOptionalAction, default=True,
                        help="the operator's Joint-Aware option (default on, as in the panel)")
    parser.add_argument("--workers", type=int, help="transfer threads (default: the operator's)")
    # A shape-key re-bake ("warm") of thousands of frames evaluates the earlier bake's keys at every
    # frame: Blender's cost grows with the square of their number (bake_limits.playback_warning).
    parser.add_argument("--modes", type=lambda s: s.split(","), default=["cold", "warm"],
                        help="cold, warm or both (comma-separated)")
    parser.add_argument("--characters", type=int, default=10)
    parser.add_argument("--character-frames", type=int, default=100)
    add_code_argument(parser)
    args = parser.parse_args()
    if args.before is not None:
        run_interleaved(Path(__file__), sys.argv[1:], args.before, args.rounds, args.after)
        return
    if args.workers is not None:
        set_workers(args.workers)
    timer = TransferTimer()
    data = np.load(DATA)
    verts, faces = data["verts"][:, 0], data["faces"]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    liedt_addon.register()
    source = mesh_io.new_mesh_object("source", verts[0], faces)
    mesh_io.new_mesh_object("target", verts[1], faces)
    rig(source, args.bones, args.frames)

    load_before = os.getloadavg()[0]
    results = {"cold": [], "warm": []}
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "bake.pc2")
        for mode in args.modes:
            for _ in range(args.runs):
                if mode == "cold":
                    clear_cache()
                timer.seconds = 0.0
                tic, cpu = time.perf_counter(), time.process_time()
                result = bpy.ops.liedt.bake_animation(
                    source_pose="source", target="target", method=args.method,
                    joint_aware=args.joint_aware,
                    frame_start=1, frame_end=args.frames, output=args.output, filepath=path,
                    overwrite=True, batch_size=args.batch_size,
                )
                wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
                assert result == {"FINISHED"}, result
                results[mode].append({"wall": wall, "cpu": cpu, "transfer": timer.seconds})
        written = (f"PC2 {os.path.getsize(path) / 1e6:.1f} MB" if args.output == "PC2"
                   else f"{args.frames} shape keys")
    liedt_addon.unregister()

    n = args.frames
    if args.json:
        print(json.dumps({f"bake {n} frames, {mode}, {key}": statistics.median(
            r[key] for r in results[mode]) for mode in args.modes for key in ("wall", "transfer")}))
        return
    print(f"bench_bake: {n} frames, {len(verts[0])} vertices, {len(faces)} triangles, "
          f"{args.bones}-bone armature, method {args.method}, batch {args.batch_size}, "
          f"{args.workers or 'default'} transfer thread(s), "
          f"{written}")
    load_after = os.getloadavg()[0]
    print(f"machine: {describe_machine()}; load average {load_before:.1f} before / "
          f"{load_after:.1f} after | median of {args.runs} runs each | method {args.method}, "
          f"joint-aware {'on' if args.joint_aware else 'off'}")
    rows = (
        ("total (operator call)", "wall"),
        ("  CPU time of this process", "cpu"),
        ("  transfer: solves (sum over threads)", "transfer"),
    )
    print(f"| {'phase':<37} | {'cold s':>7} | {'cold ms/frame':>13} | {'warm s':>7} |"
          f" {'warm ms/frame':>13} |")
    print(f"|{'-' * 39}|{'-' * 9}|{'-' * 15}|{'-' * 9}|{'-' * 15}|")
    for label, key in rows:
        cold, warm = (statistics.median(r[key] for r in results[mode]) if results[mode]
                      else float("nan") for mode in ("cold", "warm"))
        print(f"| {label:<37} | {cold:7.3f} | {1e3 * cold / n:13.2f} | {warm:7.3f} |"
              f" {1e3 * warm / n:13.2f} |")
    for mode in args.modes:  # a shape-key warm run after the first re-bakes over its keys
        print(f"{mode} runs, wall s in order: "
              + ", ".join(f"{r['wall']:.1f}" for r in results[mode]))
    if results["cold"]:
        cold_total = statistics.median(r["wall"] for r in results["cold"])
        verdict = "OK" if cold_total <= TARGET_SECONDS else "OVER"
        print(f"target: cold total <= {TARGET_SECONDS:.1f} s -> {cold_total:.2f} s {verdict}")
    if args.characters > 0:
        many_characters(args, verts, faces, timer)


def many_characters(args, verts, faces, timer):
    """One bake onto 1 character and onto ``args.characters`` in one call, cold, interleaved."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    liedt_addon.register()
    source = mesh_io.new_mesh_object("source", verts[0], faces)
    rig(source, args.bones, args.character_frames)
    names = []
    for i in range(args.characters):
        # Different bodies (subjects 1-4, each a little taller per round): no shared factor.
        body = verts[1 + i % (len(verts) - 1)] * (1.0 + 0.02 * (i // (len(verts) - 1)))
        names.append(mesh_io.new_mesh_object(f"char{i:02d}", body, faces).name)
    n, load_before = args.character_frames, os.getloadavg()[0]
    one, many, core_one = [], [], []
    with tempfile.TemporaryDirectory() as folder:
        filepath = os.path.join(folder, "{target}.pc2")
        for _ in range(args.runs):
            for label in ("one", "many"):
                clear_cache()
                timer.seconds = 0.0
                tic = time.perf_counter()
                result = bpy.ops.liedt.bake_animation(
                    source_pose="source", targets=names[0] if label == "one" else ", ".join(names),
                    method=args.method, joint_aware=args.joint_aware, frame_start=1,
                    frame_end=n, filepath=filepath,
                    overwrite=True, batch_size=args.batch_size)
                wall = time.perf_counter() - tic
                assert result == {"FINISHED"}, result
                if label == "one":
                    one.append(wall)
                    core_one.append(timer.seconds + prepare_seconds(verts[1], faces, args.method,
                                                                    args.joint_aware))
                else:
                    many.append(wall)
    liedt_addon.unregister()
    t_one, t_many, t_core = (statistics.median(x) for x in (one, many, core_one))
    limit = 2 * t_one + args.characters * t_core
    print(f"\nmany characters: {n} frames onto {args.characters} characters in one call "
          f"(cold, median of {args.runs}; load average {load_before:.1f} before / "
          f"{os.getloadavg()[0]:.1f} after)")
    print(f"| {'bake':<34} | {'s':>7} |")
    print(f"|{'-' * 36}|{'-' * 9}|")
    print(f"| {'1 character':<34} | {t_one:7.2f} |")
    print(f"| {f'{args.characters} characters, one call':<34} | {t_many:7.2f} |")
    print(f"| {f'{args.characters} separate calls (estimate)':<34} | "
          f"{args.characters * t_one:7.2f} |")
    print(f"| {'  one transfer (prepare + solves)':<34} | {t_core:7.2f} |")
    verdict = "OK" if t_many <= limit else "OVER"
    print(f"target: {args.characters} characters <= 2 x one bake + {args.characters} transfers "
          f"= {limit:.2f} s -> {t_many:.2f} s {verdict}")


def prepare_seconds(target_rest, faces, method, joint_aware):
    """Wall time of one cold factorisation onto ``target_rest`` (the bake's hidden setup)."""
    tic = time.perf_counter()
    core.Transfer(target_rest, target_rest, faces, method=method.lower(), adaptive=joint_aware)
    return time.perf_counter() - tic


if __name__ == "__main__":
    main()
