# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark: Live Preview throughput on the 13.7k-vertex body, in frames per second.

Run:  .venv-bpy45/bin/python bench/bench_preview.py [--rounds 5] [--frames 60] [--method LIE]
                                              [--no-joint-aware]

Builds (untimed) the Anny full body: subject 0 driven by a bone chain keyed over the range (as in
bench_bake.py) and subject 1 as the target, turns the live preview on, then plays the range with
``scene.frame_set`` three ways, interleaved round by round:

- "frame change, preview off": what Blender's own evaluation of the frame costs;
- "frame change, preview on": the same with the preview handler writing the target's preview key;
- "preview handler": the handler's own work (read the evaluated source, transfer with the cached
  prepared transfer, write the key), timed from outside around ``preview.update_all``.

Medians over rounds; the target is >= 30 fps for the handler (transfer throughput).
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

sys.path.insert(0, os.fspath(Path(__file__).resolve().parent))
from bench_bake import rig  # bench/bench_bake.py: the same armature-driven body
from machine import describe as describe_machine  # bench/machine.py

import liedt_addon
from liedt_addon.blender import mesh_io, preview

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "anny_full_13718v.npz"
TARGET_FPS = 30.0


def build_scene(n_frames):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    liedt_addon.register()
    data = np.load(DATA)
    verts, faces = data["verts"], data["faces"]
    objects = {}
    for name, positions in (("Rest", verts[0, 0]), ("Anim", verts[0, 0]), ("Target", verts[1, 0])):
        obj = bpy.data.objects.new(name, mesh_io.new_mesh(name, positions, faces))
        bpy.context.scene.collection.objects.link(obj)
        objects[name] = obj
    rig(objects["Anim"], n_bones=4, n_frames=n_frames)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, n_frames
    return objects


def play(frames):
    scene = bpy.context.scene
    tic = time.perf_counter()
    for frame in frames:
        scene.frame_set(frame)
    return time.perf_counter() - tic


class HandlerTimer:
    """Seconds spent inside the preview handler's update_all, timed from outside."""

    def __init__(self):
        self.seconds, self._real = 0.0, preview.update_all

        def timed(scene, depsgraph):
            tic = time.perf_counter()
            try:
                return self._real(scene, depsgraph)
            finally:
                self.seconds += time.perf_counter() - tic

        preview.update_all = timed


def blas_threads():
    """What the engine runs with: 1 when it controls BLAS threads (threadpoolctl), else
    OpenBLAS's own default (OPENBLAS_NUM_THREADS, else one per core)."""
    from liedt_addon.core import threads

    if threads.CONTROLLED and threads.BLAS_THREADS is not None:
        return f"{threads.BLAS_THREADS} (threadpoolctl)"
    return (f"{os.environ.get('OPENBLAS_NUM_THREADS', os.cpu_count())} "
            "(not controlled: no threadpoolctl)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--method", default="LIE", choices=("LIE", "SUMNER", "OFFSET"))
    parser.add_argument("--joint-aware", action=argparse.BooleanOptionalAction, default=True,
                        help="the preview's Joint-Aware option (default: on, the panel's)")
    args = parser.parse_args()

    build_scene(args.frames)
    frames = list(range(1, args.frames + 1))
    timer = HandlerTimer()
    kwargs = {"source_rest": "Rest", "source_pose": "Anim", "target": "Target",
              "method": args.method, "joint_aware": args.joint_aware}
    tic = time.perf_counter()
    assert bpy.ops.liedt.live_preview(**kwargs, action="ON") == {"FINISHED"}
    turn_on = time.perf_counter() - tic
    assert bpy.ops.liedt.live_preview(target="Target", action="OFF") == {"FINISHED"}
    off, on, handler, loads = [], [], [], []
    for _ in range(args.rounds):
        loads.append(os.getloadavg()[0])
        off.append(play(frames))
        assert bpy.ops.liedt.live_preview(**kwargs, action="ON") == {"FINISHED"}
        timer.seconds = 0.0
        on.append(play(frames))
        handler.append(timer.seconds)
        assert bpy.ops.liedt.live_preview(target="Target", action="OFF") == {"FINISHED"}

    def fps(seconds):
        return args.frames / statistics.median(seconds)

    print(f"Live preview, {args.method}, Joint-Aware {'on' if args.joint_aware else 'off'}, "
          "Anny body 13,718 vertices / 27,420 triangles, "
          f"{args.frames} frames x {args.rounds} rounds (medians)")
    print(f"Machine: {describe_machine()}; BLAS threads: {blas_threads()}; "
          f"load during rounds {min(loads):.1f}-{max(loads):.1f}")
    print(f"First turn-on (factorisation included): {turn_on * 1e3:.0f} ms")
    print()
    print("| what | ms per frame | frames per second |")
    print("|---|---:|---:|")
    for label, seconds in (("frame change, preview off", off), ("frame change, preview on", on),
                           ("preview handler (transfer throughput)", handler)):
        per_frame = statistics.median(seconds) / args.frames * 1e3
        print(f"| {label} | {per_frame:.1f} | {fps(seconds):.1f} |")
    verdict = "meets" if fps(handler) >= TARGET_FPS else "misses"
    print(f"\nHandler throughput {fps(handler):.1f} fps {verdict} the target of "
          f">= {TARGET_FPS:g} fps.")
    liedt_addon.unregister()


if __name__ == "__main__":
    main()
