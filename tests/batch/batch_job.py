# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Builds the batch test job from the bundled low-res Anny bodies (1229 vertices): .blend files,
OBJ/PLY files and a job file, in a folder. Needs the bpy module (used by the tests and by
bench/bench_batch.py).

Clips (all from subject 0):
  anim  - object 'Src' in src.blend, animated by shape-key values: frame f shows pose 1 + (f-1) % 8
  keys  - the shape keys p05..p08 of 'Src' (filter "p0[5-8]")
  files - rest.obj + pose files p02.obj, p04.ply, p06.obj
Targets: t1, t2 (subjects 1, 2) objects in crowd.blend; t3 (subject 3) t3.obj;
  t4 (subject 4) t4.ply.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / "data" / "anny_lowres_1229v.npz"


def anny(path=DATA):
    data = np.load(path)
    return data["verts"].astype(np.float64), data["faces"].astype(np.int64)


def anim_pose_index(frame):
    return 1 + (frame - 1) % 8


def _mesh_object(name, verts, faces):
    import bpy

    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", np.asarray(verts, np.float32).ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", np.asarray(faces, np.int32).ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _animated_source(verts, faces, n_frames):
    """'Src': subject 0 rest with keys p01..p08, keyed so that each frame shows exactly one pose."""
    obj = _mesh_object("Src", verts[0, 0], faces)
    obj.shape_key_add(name="Basis", from_mix=False)
    keys = []
    for p in range(1, 9):
        key = obj.shape_key_add(name=f"p{p:02d}", from_mix=False)
        key.points.foreach_set("co", np.asarray(verts[0, p], np.float32).ravel())
        keys.append(key)
    import bpy

    # Constant keys: frame f shows exactly one pose (no blend between neighbouring keys).
    bpy.context.preferences.edit.keyframe_new_interpolation_type = "CONSTANT"
    for frame in range(1, n_frames + 1):
        for p, key in enumerate(keys, 1):
            key.value = 1.0 if p == anim_pose_index(frame) else 0.0
            key.keyframe_insert("value", frame=frame)
    return obj


def write_obj(path, verts, faces):
    with open(path, "w") as f:
        f.writelines(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in np.asarray(verts, np.float32))
        f.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)


def write_ply(path, verts, faces):
    with open(path, "w") as f:
        f.write(f"ply\nformat ascii 1.0\nelement vertex {len(verts)}\nproperty float x\n"
                f"property float y\nproperty float z\nelement face {len(faces)}\n"
                "property list uchar int vertex_indices\nend_header\n")
        f.writelines(f"{x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in np.asarray(verts, np.float32))
        f.writelines(f"3 {a} {b} {c}\n" for a, b, c in faces)


def save_blend(path):
    import bpy

    bpy.ops.wm.save_as_mainfile(filepath=str(path))


def new_scene(n_frames=1):
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, n_frames


JOB_TOML = """\
[output]
folder = "out"
name = "{{target}}/{{clip}}.pc2"

[[clip]]
name = "anim"
blend = "src.blend"
object = "Src"
frames = [1, {n_frames}]

[[clip]]
name = "keys"
blend = "src.blend"
object = "Src"
shape_keys = "p0[5-8]"

[[clip]]
name = "files"
rest = "rest.obj"
poses = ["p02.obj", "p04.ply", "p06.obj"]

[[target]]
name = "t1"
blend = "crowd.blend"
object = "T1"

[[target]]
name = "t2"
blend = "crowd.blend"
object = "T2"

[[target]]
name = "t3"
mesh = "t3.obj"

[[target]]
name = "t4"
mesh = "t4.ply"
"""

FILE_POSES = (2, 4, 6)
KEY_POSES = (5, 6, 7, 8)


def build(folder, n_frames=24):
    """Write the job's inputs and job.toml into ``folder``; return the job file path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    verts, faces = anny()
    new_scene(n_frames)
    _animated_source(verts, faces, n_frames)
    save_blend(folder / "src.blend")
    new_scene()
    _mesh_object("T1", verts[1, 0], faces)
    _mesh_object("T2", verts[2, 0], faces)
    save_blend(folder / "crowd.blend")
    write_obj(folder / "rest.obj", verts[0, 0], faces)
    for p in FILE_POSES:
        (write_ply if p == 4 else write_obj)(folder / f"p{p:02d}.{'ply' if p == 4 else 'obj'}",
                                             verts[0, p], faces)
    write_obj(folder / "t3.obj", verts[3, 0], faces)
    write_ply(folder / "t4.ply", verts[4, 0], faces)
    new_scene()
    job = folder / "job.toml"
    job.write_text(JOB_TOML.format(n_frames=n_frames))
    return job


TARGET_SUBJECTS = {"t1": 1, "t2": 2, "t3": 3, "t4": 4}


def source_poses(clip, n_frames):
    """Indices of subject 0's poses that the clip's frames show, in output order."""
    if clip == "anim":
        return [anim_pose_index(f) for f in range(1, n_frames + 1)]
    return list(KEY_POSES if clip == "keys" else FILE_POSES)


def add_topology_changing_clip(path, n_frames=4):
    """A .blend whose 'Src' is animated like src.blend's but gets a Subdivision modifier switched
    on from frame 3: the first frame is fine, frame 3 has other vertices."""
    verts, faces = anny()
    new_scene(n_frames)
    obj = _animated_source(verts, faces, n_frames)
    modifier = obj.modifiers.new("Subdiv", "SUBSURF")
    for frame in range(1, n_frames + 1):
        modifier.show_viewport = frame >= 3
        modifier.keyframe_insert("show_viewport", frame=frame)
    save_blend(path)
    new_scene()
