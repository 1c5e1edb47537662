# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The demo: transfer poses between the bundled CC0 sample bodies, save a .blend, render a PNG.

    python tools/demo.py [OUTPUT_DIR]        # with the bpy module (`make demo`)
    python tools/demo.py OUTPUT_DIR --width 600   # a smaller picture (the test's; the render
                                                  # takes most of the demo's time)

The source body carries its poses as shape keys; ``liedt.transfer_pose`` moves each onto the target
body as a new object and ``liedt.transfer_shape_keys`` moves them all as shape keys, exactly as an
artist's clicks would. Because both bodies were posed with the same parameters, the target's own
poses are the exact answers, so the demo prints measured errors next to Sumner & Popovic and
Blender's offset copy, and renders source rest, source pose, target, result and ground truth side by
side. Nothing outside OUTPUT_DIR (default ``./out/demo``) is written.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]  # the add-on and tools/render.py, run from anywhere

SAMPLES = HERE / "samples" / "anny_demo.npz"
DEFAULT_OUT = Path("out") / "demo"
DEFAULT_WIDTH = 1800  # pixels of the comparison picture


def _mesh_object(name, verts, faces):
    from liedt_addon.blender import mesh_io

    obj = mesh_io.new_mesh_object(name, verts, faces)
    obj.data.shade_smooth()
    return obj


# Blender's headless OpenGL start-up tries EGL configurations that this machine's driver refuses
# before one works; the render is unaffected.
EGL_NOISE = b"EGL Error (0x3009)"


def _without_egl_noise(captured):
    lines = captured.splitlines(keepends=True)
    kept = [line for line in lines if EGL_NOISE not in line]
    if len(kept) < len(lines):
        kept.append(f"liedt demo: Blender reported {len(lines) - len(kept)} 'EGL Error (0x3009)' "
                    "lines while setting up offscreen OpenGL; harmless, the render succeeded "
                    "(hidden)\n".encode())
    return b"".join(kept)


def _render(bpy, png, rows, faces, labels, width):
    import render

    from liedt_addon.cli_files import held_output

    scene = render.new_render_scene("liedt_demo_render")
    render.set_shading(scene, "studio")
    layout = render.grid_layout(rows, gap=0.15, yaw_deg=-25.0)
    for r, row in enumerate(layout.placed):
        for c, verts in enumerate(row):
            render.add_mesh(scene, f"demo_{r}_{c}", verts, faces,
                            color=(0.55, 0.75, 0.95) if c == 3 else (0.8, 0.8, 0.8))
    (x0, z0), (x1, z1) = layout.bounds
    text = 0.07
    for c, label in enumerate(labels):
        render.add_text(scene, label, (layout.col_centres[c], -1.0, z1 + 1.2 * text), size=text)
    render.frame_camera(scene, (x0, z0), (x1, z1 + 2.4 * text), pixel_width=width)
    print(f"liedt demo: rendering the comparison picture, {width} pixels wide (about 30 s on 2 "
          f"cores without a GPU at {DEFAULT_WIDTH}) ...",
          flush=True)
    with held_output(replay=_without_egl_noise):
        seconds = render.render_to_file(scene, str(png))
    render.remove_render_scene(scene)
    return seconds


def run(out_dir: str | os.PathLike | None = None, width: int = DEFAULT_WIDTH) -> int:
    import bpy

    from liedt_addon import core, register, unregister

    out = Path(out_dir or DEFAULT_OUT).resolve()
    out.mkdir(parents=True, exist_ok=True)
    data = np.load(SAMPLES)
    V, F = data["verts"].astype(np.float64), data["faces"]
    pose_names = [str(p) for p in data["poses"]]
    subjects = [str(s) for s in data["subjects"]]

    bpy.ops.wm.read_factory_settings(use_empty=True)
    register()
    try:
        source = _mesh_object("Source", V[0, 0], F)
        source.shape_key_add(name="Basis", from_mix=False)
        for k, name in enumerate(pose_names[1:], start=1):
            key = source.shape_key_add(name=name, from_mix=False)
            key.data.foreach_set("co", V[0, k].astype(np.float32).ravel())
            key.value = 0.0  # Blender 5.0 creates keys at 1.0
        target = _mesh_object("Target", V[1, 0], F)
        target.location.x = 1.0
        source.data.update()
        # Wide enough for the widest pose of either body.
        spacing = 1.15 * float(max(np.ptp(V[:2, :, :, 0], axis=2).max(), 0.5))

        rows, results, timings = [], {}, []
        for k, name in enumerate(pose_names[1:], start=1):
            t0 = time.perf_counter()
            status = bpy.ops.liedt.transfer_pose(
                source_rest="Source", source_shape_key=name, target="Target",
                output="NEW_OBJECT", output_name=f"Target {name}")
            timings.append(time.perf_counter() - t0)
            if status != {"FINISHED"}:
                print(f"liedt demo: transfer of {name} did not finish ({status})", file=sys.stderr)
                return 1
            result = bpy.data.objects[f"Target {name}"]
            # Side by side to the right of the target, not on top of it.
            result.location.x = target.location.x + k * spacing
            X = np.array([v.co[:] for v in result.data.vertices])
            results[name] = X
            rows.append([V[0, 0], V[0, k], V[1, 0], X, V[1, k]])
        status = bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target")
        if status != {"FINISHED"}:
            print(f"liedt demo: shape-key transfer did not finish ({status})", file=sys.stderr)
            return 1

        blend = out / "liedt_demo.blend"
        filepaths = bpy.context.preferences.filepaths
        save_version, filepaths.save_version = filepaths.save_version, 0  # no .blend1 backup
        try:
            bpy.ops.wm.save_as_mainfile(filepath=str(blend), check_existing=False)
        finally:
            filepaths.save_version = save_version
        png = out / "liedt_demo.png"
        render_s = _render(bpy, png, rows, F,
                           ["source rest", "source pose", "target rest", "liedt result",
                            "ground truth"], width)
    finally:
        unregister()

    print(f"liedt demo: {subjects[0]} -> {subjects[1]}, {len(F)} triangles, "
          f"{len(pose_names) - 1} poses")
    print("mean per-vertex error after rigid alignment (mm), measured against the exact answer;")
    print("each method with and without Joint-Aware (the add-on's result is Lie, Joint-Aware on,")
    print("the panel's default):")
    columns = [("lie", True), ("lie", False), ("sumner", True), ("sumner", False),
               ("offset", False)]
    print(f"  {'pose':24s} " + " ".join(f"{m + (' JA' if ja else ''):>10s}" for m, ja in columns))
    ratios = {True: [], False: []}
    for k, name in enumerate(pose_names[1:], start=1):
        row = []
        for method, joint_aware in columns:
            if (method, joint_aware) == ("lie", True):
                X = results[name]
            else:
                X = core.transfer(V[0, 0], V[0, k], V[1, 0], F, method=method,
                                  adaptive=joint_aware)
            row.append(1e3 * core.metrics.rigid_error(X, V[1, k]))
        ratios[True].append(row[0] / row[2])
        ratios[False].append(row[1] / row[3])
        print(f"  {name:24s} " + " ".join(f"{e:10.2f}" for e in row))
    for joint_aware, r in ratios.items():
        median = float(np.median(r))
        verdict = ("a tie (within 1%)" if abs(median - 1.0) <= 0.01
                   else "Lie lower" if median < 1.0 else "Sumner lower")
        print(f"Lie / Sumner, Joint-Aware {'on' if joint_aware else 'off'}: median per-pose "
              f"ratio {median:.3f}, {verdict}")
    print(f"transfer_pose operator: {1e3 * np.median(timings):.0f} ms median per pose "
          "(I/O included)")
    print(f"wrote {blend}")
    print(f"wrote {png} (rendered in {render_s:.1f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", nargs="?", default=None, metavar="OUTPUT_DIR",
                        help=f"where the .blend and the PNG go (default {DEFAULT_OUT})")
    parser.add_argument("--width", type=int, default=DEFAULT_WIDTH, metavar="PIXELS",
                        help=f"width of the rendered picture (default {DEFAULT_WIDTH})")
    args = parser.parse_args(argv)
    if args.width < 16:
        parser.error(f"--width must be at least 16 pixels, got {args.width}")
    return run(args.out_dir, args.width)


if __name__ == "__main__":
    from liedt_addon.cli import leave

    leave(main())
