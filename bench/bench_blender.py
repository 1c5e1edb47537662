# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark of the Blender layer inside (headless) Blender, I/O included.

    .venv-bpy45/bin/python bench/bench_blender.py [--repeats 7] [--before OTHER_TREE]
    .venv-bpy45/bin/python bench/bench_blender.py --smoke   # 3 keys, lie, once (the tests' run)

Scenario: 50 shape keys of the 13,718-vertex Anny body transferred with
``bpy.ops.liedt.transfer_shape_keys`` (target: at most 1 s), plus single-pose transfers. "cold"
clears the prepared-transfer cache first (triangulation + factorisation included), "warm" reuses
it; the "mixed" rows make every third key relative to an earlier key, so those are solved on other
bases. Each row gives the median and the range over the repeats. ``--before TREE`` runs the same
rows against another checkout, interleaved (see before_after.py).
"""

import argparse
import json
import os
import statistics
import sys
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

REPO = Path(__file__).resolve().parents[1]

N_KEYS = 50


def scene(verts, faces):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    liedt_addon.register()
    source = mesh_io.new_mesh_object("Source", verts[0, 0], faces)
    mesh_io.new_mesh_object("SourcePose", verts[0, 4], faces)
    target = mesh_io.new_mesh_object("Target", verts[3, 0], faces)
    source.shape_key_add(name="Basis", from_mix=False)
    rng = np.random.default_rng(0)
    for i in range(N_KEYS):
        a, b = rng.integers(1, verts.shape[1], size=2)
        w = rng.random()
        key = source.shape_key_add(name=f"key_{i:02d}", from_mix=False)
        mesh_io.write_shape_key(key, w * verts[0, a] + (1 - w) * verts[0, b])
    return source, target


def set_relative_keys(source, mixed):
    """Every third key relative to the key before it (mixed) or all relative to the basis."""
    blocks = source.data.shape_keys.key_blocks
    for i in range(N_KEYS):
        key = blocks[f"key_{i:02d}"]
        key.relative_key = blocks[f"key_{i - 1:02d}"] if mixed and i % 3 == 2 else blocks[0]


def timed(fn, repeats, setup=None):
    """(wall times, process CPU times): CPU time is less disturbed by other load on the machine."""
    wall, cpu = [], []
    for _ in range(repeats):
        if setup is not None:
            setup()
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return wall, cpu


def quiet(fn):
    """Run fn with stdout (the operators' background progress lines) silenced."""
    def run():
        saved = os.dup(1)
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            try:
                return fn()
            finally:
                sys.stdout.flush()
                os.dup2(saved, 1)
                os.close(saved)
    return run


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--smoke", action="store_true",
                        help="3 shape keys, the lie method, one repeat (the test suite's run)")
    add_code_argument(parser)
    args = parser.parse_args()
    if args.smoke:
        global N_KEYS
        N_KEYS, args.repeats = 3, 1
    if args.before is not None:
        run_interleaved(Path(__file__), sys.argv[1:], args.before, args.rounds, args.after)
        return

    load_before = f"{os.getloadavg()[0]:.2f}"
    data = np.load(REPO / "tests/data/anny_full_13718v.npz")
    verts, faces = data["verts"], data["faces"]
    source, target = scene(verts, faces)

    def clear_target_keys():
        if target.data.shape_keys is not None:
            target.shape_key_clear()

    def cold_keys():
        clear_target_keys()
        clear_cache()

    def shape_keys():
        assert bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target") == \
            {"FINISHED"}
        assert len(target.data.shape_keys.key_blocks) == N_KEYS + 1

    def pose(output):
        def run():
            assert bpy.ops.liedt.transfer_pose(
                source_rest="Source", source_pose="SourcePose", target="Target", output=output,
                output_name="bench_pose", overwrite=True) == {"FINISHED"}
        return run

    rows = []
    for method in ["LIE"] if args.smoke else [m.upper() for m in core.METHODS]:
        bpy.context.scene.liedt.method = method
        rows.append((f"{N_KEYS} shape keys, {method.lower()}, cold",
                     timed(quiet(shape_keys), args.repeats, cold_keys)))
        rows.append((f"{N_KEYS} shape keys, {method.lower()}, warm",
                     timed(quiet(shape_keys), args.repeats, clear_target_keys)))
    bpy.context.scene.liedt.method = "LIE"
    set_relative_keys(source, mixed=True)
    rows.append((f"{N_KEYS} shape keys mixed relative, lie, cold",
                 timed(quiet(shape_keys), args.repeats, cold_keys)))
    rows.append((f"{N_KEYS} shape keys mixed relative, lie, warm",
                 timed(quiet(shape_keys), args.repeats, clear_target_keys)))
    set_relative_keys(source, mixed=False)
    for output in ("NEW_OBJECT", "SHAPE_KEY"):
        clear_target_keys()
        rows.append((f"1 pose -> {output.lower()}, lie, cold",
                     timed(quiet(pose(output)), args.repeats, clear_cache)))
        rows.append((f"1 pose -> {output.lower()}, lie, warm",
                     timed(quiet(pose(output)), args.repeats)))

    if args.json:
        print(json.dumps({name: statistics.median(times) for name, (times, _cpu) in rows}))
        liedt_addon.unregister()
        return

    print(f"# Blender layer benchmark: {len(verts[0, 0])} vertices, {len(faces)} triangles")
    print(f"# machine: {describe_machine()}")
    print(f"# {args.repeats} repeats per row; times in seconds (wall clock unless CPU)")
    print(f"# load average before/after: {load_before} / {os.getloadavg()[0]:.2f}\n")
    print(f"| {'scenario':<38} | median | min    | max    | CPU median |")
    print(f"|{'-' * 40}|--------|--------|--------|------------|")
    for name, (times, cpu) in rows:
        print(f"| {name:<38} | {statistics.median(times):6.3f} | {min(times):6.3f} "
              f"| {max(times):6.3f} | {statistics.median(cpu):10.3f} |")
    liedt_addon.unregister()


if __name__ == "__main__":
    main()
