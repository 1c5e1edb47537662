# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Which bpy release writes and reads which pipeline format, measured: docs/formats.md.

``python bench/formats_support.py --write-docs`` runs ``--probe`` in each venv (bpy 4.2, 4.5,
5.3), each a fresh interpreter: a 1229-vertex body posed by a 3-bone armature over 24 frames is
written by liedt's cache writer (Alembic, USD in its three encodings) and read back with Blender's
importers, and exported with Blender's FBX / Alembic / USD exporters and read back by liedt's
source importer (the command line's and the batch's); every frame is compared with the evaluated
source (max abs error, metres) and the medians of 3 writes/reads are timed. Prints a table; with
--write-docs also writes docs/formats.md.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
VENVS = {release: str(REPO / f".venv-bpy{release.replace('.', '')}" / "bin" / "python")
         for release in ("4.2", "4.5", "5.3")}
N_FRAMES = 24
ROUNDS = 3
CACHE_OUTPUTS = ("abc", "usd", "usdc", "usda")
SOURCES = ("fbx", "abc", "usd")


def _median_time(action):
    times = []
    for _ in range(ROUNDS):
        start = time.perf_counter()
        result = action()
        times.append(time.perf_counter() - start)
    return result, statistics.median(times)


def _evaluated(obj):
    import bpy
    import numpy as np

    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    world = np.array(obj.matrix_world, np.float64)
    return co.reshape(-1, 3).astype(np.float64) @ world[:3, :3].T + world[:3, 3]


def _scene():
    """The rigged body and its evaluated world positions per frame (1..N_FRAMES)."""
    import bpy
    import numpy as np

    sys.path.insert(0, str(REPO / "tests" / "blender"))
    from bpy_helpers import build_mesh_object
    from rig_scene import rig_body

    data = np.load(REPO / "tests" / "data" / "anny_lowres_1229v.npz")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    body = build_mesh_object("Body", data["verts"][0, 0].astype(np.float64), data["faces"])
    rig = rig_body(body, n_frames=N_FRAMES)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, N_FRAMES
    frames = {}
    for frame in range(1, N_FRAMES + 1):
        scene.frame_set(frame)
        frames[frame] = _evaluated(body)
    scene.frame_set(1)
    return body, rig, frames


def _read_back(path, frames, importer):
    import bpy
    import numpy as np

    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = importer(path)
    scene = bpy.context.scene
    error = 0.0
    for frame, want in frames.items():
        scene.frame_set(frame)
        error = max(error, float(np.abs(_evaluated(obj) - want).max()))
    return error


def probe():
    import bpy
    import numpy as np

    from liedt_addon import scene_import
    from liedt_addon.blender import cache_export
    from liedt_addon.core import pc2

    folder = tempfile.mkdtemp(prefix="liedt_formats_")
    row = {"bpy": bpy.app.version_string, "outputs": {}, "sources": {}}

    def import_cache(path):
        if path.endswith(".abc"):
            bpy.ops.wm.alembic_import(filepath=path, set_frame_range=True)
        else:
            bpy.ops.wm.usd_import(filepath=path, set_frame_range=True)
        return next(o for o in bpy.data.objects if o.type == "MESH")

    for suffix in CACHE_OUTPUTS:
        body, _rig, frames = _scene()
        # The body's object is at the origin: its world positions are its local ones.
        scratch = os.path.join(folder, f"scratch_{suffix}.pc2")
        pc2.write_pc2(scratch, np.stack([frames[f] for f in sorted(frames)]), start_frame=1)
        path = os.path.join(folder, f"out.{suffix}")
        try:
            export = cache_export.CacheExport(body, scratch, 1, N_FRAMES, path,
                                              cache_export.output_of_path(path))
            _none, seconds = _median_time(
                lambda export=export: cache_export.write_caches(bpy.context, [export]))
            error = _read_back(path, frames, import_cache)
            row["outputs"][suffix] = {"ok": True, "error": error, "write_s": seconds,
                                      "bytes": os.path.getsize(path)}
        except Exception as err:  # noqa: BLE001 - a release that lacks it: recorded, not raised
            row["outputs"][suffix] = {"ok": False, "why": f"{type(err).__name__}: {err}"[:200]}

    for kind in SOURCES:
        body, rig, frames = _scene()
        path = os.path.join(folder, f"src.{kind}")
        for obj in bpy.context.view_layer.objects:
            obj.select_set(obj in (body, rig) if kind == "fbx" else obj == body)
        try:
            if kind == "fbx":
                bpy.ops.export_scene.fbx(filepath=path, use_selection=True, bake_anim=True,
                                         add_leaf_bones=False, object_types={"ARMATURE", "MESH"},
                                         bake_anim_simplify_factor=0.0)
            elif kind == "abc":
                bpy.ops.wm.alembic_export(filepath=path, start=1, end=N_FRAMES, selected=True,
                                          flatten=True, as_background_job=False)
            else:
                bpy.ops.wm.usd_export(filepath=path, selected_objects_only=True,
                                      export_animation=True, export_armatures=False,
                                      export_materials=False)

            found = row["sources"][kind] = {"ok": True}

            def importer(p, found=found):
                source = scene_import.import_animated(p)
                found["frames"] = list(source.frames)
                return source.obj

            found["error"] = _read_back(path, frames, importer)
        except Exception as err:  # noqa: BLE001
            row["sources"][kind] = {"ok": False, "why": f"{type(err).__name__}: {err}"[:200]}
    print("JSON" + json.dumps(row))


def _run_all():
    rows = []
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PYTHONPATH"] = str(REPO)
    for release, python in VENVS.items():
        done = subprocess.run([python, str(Path(__file__).resolve()), "--probe"], env=env,
                              capture_output=True, text=True, timeout=900, check=False)
        found = [line[4:] for line in done.stdout.splitlines() if line.startswith("JSON")]
        rows.append(json.loads(found[0]) if found else
                    {"bpy": release, "failed": (done.stderr or done.stdout)[-300:]})
    return rows


def _table(rows):
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    intro = (f"Measured by `bench/formats_support.py` (load average {load}, 2-core VM shared "
             "with other jobs: times are under load). A 1229-vertex body posed by a 3-bone "
             f"armature, {N_FRAMES} frames. Error: max abs difference from Blender's evaluated "
             "source over every frame, metres (float32 files). Write: median of "
             f"{ROUNDS} writes by liedt's cache writer.")
    lines = [intro, "",
             "| bpy | output | written | read back | max error (m) | write (s) | size (kB) |",
             "|---|---|---|---|---|---|---|"]
    for row in rows:
        if "failed" in row:
            lines.append(f"| {row['bpy']} | probe failed: {row['failed']!r} | | | | | |")
            continue
        for suffix, out in row["outputs"].items():
            if out["ok"]:
                lines.append(f"| {row['bpy']} | .{suffix} | yes | yes | {out['error']:.1e} | "
                             f"{out['write_s']:.3f} | {out['bytes'] / 1024:.0f} |")
            else:
                lines.append(f"| {row['bpy']} | .{suffix} | no: {out['why']} | | | | |")
    lines += ["", "| bpy | animated source | read | frames found | max error (m) |",
              "|---|---|---|---|---|"]
    for row in rows:
        for kind, src in row.get("sources", {}).items():
            if src["ok"]:
                frames = "-".join(map(str, src.get("frames", [])))
                lines.append(f"| {row['bpy']} | .{kind} | yes | {frames} | "
                             f"{src['error']:.1e} |")
            else:
                lines.append(f"| {row['bpy']} | .{kind} | no: {src['why']} | | |")
    return "\n".join(lines)


DOC_HEAD = """# Pipeline formats: which Blender writes and reads which

liedt writes Alembic (`.abc`) and USD (`.usd`, `.usdc`, `.usda`) caches with Blender's own
exporters, and reads FBX clips, Alembic and USD caches (and FBX / USD targets) with Blender's
importers, so what a release supports is what its exporters and importers do. Generated by
`bench/formats_support.py --write-docs`; every number below was measured on the machine named.

Notes that hold on every release measured:
- Alembic stores time in seconds: a cache is read at the scene's frame rate. Give `--fps` (command
  line) or `fps` (job file) for an Alembic source written at another rate than 24.
- USD keeps frame numbers (time codes) and writes `timeCodesPerSecond`, but Blender's USD importer
  does not set the scene's rate from it.
- Blender's USD importer names the imported object after the mesh prim (the mesh data's name); the
  Xform prim carries the object's name. A parent is written as an Xform prim above it; Alembic
  caches are written flattened (world transform on the object).
- FBX clips are read with the importer's default frame offset: time 0 is frame 1, as Blender's own
  FBX export of an action writes it (an export of the scene timeline with "All Actions" off
  comes back one frame later).

"""


def main(argv):
    if "--probe" in argv:
        sys.path.insert(0, str(REPO))
        probe()
        from liedt_addon.cli import leave

        leave(0)
    rows = _run_all()
    table = _table(rows)
    print(table)
    if "--write-docs" in argv:
        (REPO / "docs" / "formats.md").write_text(DOC_HEAD + table + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
