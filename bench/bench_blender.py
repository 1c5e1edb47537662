"""Benchmark of the Blender layer inside (headless) Blender, I/O included.

    .venv/bin/python bench/bench_blender.py [--repeats 7]

Scenario of the issue: 50 shape keys of the 13,718-vertex Anny body transferred with
``bpy.ops.liedt.transfer_shape_keys`` (target: at most 1 s), plus single-pose transfers. "cold" clears
the prepared-transfer cache first (triangulation + factorisation included), "warm" reuses it. Each
row gives the median and the range over the repeats; the phases of one cold shape-key run are
timed separately from the same calls the operator makes.
"""

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import bpy
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from machine import describe as describe_machine  # bench/machine.py

import liedt_addon
from liedt_addon.blender import mesh_io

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
    args = parser.parse_args()

    load_before = f"{os.getloadavg()[0]:.2f}"
    data = np.load(REPO / "tests/data/anny_full_13718v.npz")
    verts, faces = data["verts"], data["faces"]
    source, target = scene(verts, faces)

    def clear_target_keys():
        if target.data.shape_keys is not None:
            target.shape_key_clear()

    def cold_keys():
        clear_target_keys()
        mesh_io.clear_cache()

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
    for method in ("LIE", "SUMNER", "OFFSET"):
        bpy.context.scene.liedt.method = method
        rows.append((f"{N_KEYS} shape keys, {method.lower()}, cold",
                     timed(quiet(shape_keys), args.repeats, cold_keys)))
        rows.append((f"{N_KEYS} shape keys, {method.lower()}, warm",
                     timed(quiet(shape_keys), args.repeats, clear_target_keys)))
    bpy.context.scene.liedt.method = "LIE"
    for output in ("NEW_OBJECT", "SHAPE_KEY"):
        clear_target_keys()
        rows.append((f"1 pose -> {output.lower()}, lie, cold",
                     timed(quiet(pose(output)), args.repeats, mesh_io.clear_cache)))
        rows.append((f"1 pose -> {output.lower()}, lie, warm",
                     timed(quiet(pose(output)), args.repeats)))

    # Phases of a cold 50-key run, timed from the calls the operator makes (medians).
    phase_times = {}

    def phase(name, start):
        phase_times.setdefault(name, []).append(time.perf_counter() - start)

    for _ in range(args.repeats):
        clear_target_keys()
        mesh_io.clear_cache()
        t0 = time.perf_counter()
        topo = mesh_io.mesh_topology(target.data)
        source_rest = mesh_io.rest_positions(source).astype(np.float64)
        target_rest = mesh_io.rest_positions(target).astype(np.float64)
        blocks = list(source.data.shape_keys.key_blocks)[1:]
        posed = np.stack([mesh_io.read_shape_key(kb) for kb in blocks]).astype(np.float64)
        phase("read topology, rests, 50 keys", t0)
        t0 = time.perf_counter()
        transfer = mesh_io.prepared_transfer(topo, target_rest, "lie", source_rest)
        phase("triangulate + prepare (factorise)", t0)
        t0 = time.perf_counter()
        result = transfer(posed)
        phase("solve 50 keys (batched)", t0)
        t0 = time.perf_counter()
        target.shape_key_add(name="Basis", from_mix=False)
        for kb, x in zip(blocks, result):
            key = target.shape_key_add(name=kb.name, from_mix=False)
            key.value = 0.0
            mesh_io.write_shape_key(key, x)
        phase("create + write 50 keys", t0)
    phases = [(name, statistics.median(times)) for name, times in phase_times.items()]

    print(f"# Blender layer benchmark: {len(verts[0, 0])} vertices, {len(faces)} triangles")
    print(f"# machine: {describe_machine()}")
    print(f"# {args.repeats} repeats per row; times in seconds (wall clock unless CPU)")
    print(f"# load average before/after: {load_before} / {os.getloadavg()[0]:.2f}\n")
    print(f"| {'scenario':<38} | median | min    | max    | CPU median |")
    print(f"|{'-' * 40}|--------|--------|--------|------------|")
    for name, (times, cpu) in rows:
        print(f"| {name:<38} | {statistics.median(times):6.3f} | {min(times):6.3f} "
              f"| {max(times):6.3f} | {statistics.median(cpu):10.3f} |")
    print(f"\n| {'phase of a cold 50-key run (lie)':<38} | median |")
    print(f"|{'-' * 40}|--------|")
    for name, seconds in phases:
        print(f"| {name:<38} | {seconds:6.3f} |")
    liedt_addon.unregister()


if __name__ == "__main__":
    main()
