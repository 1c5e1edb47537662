# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Helpers for the Blender-layer tests: mesh builders and a snapshot of bpy.data, read with plain
per-item access (independent of the add-on's float32 fast paths)."""

import hashlib

import bpy
import numpy as np

from liedt_addon.core.closest_point import vertex_normals


def build_mesh_object(name, verts, polygons, collection=None):
    """Mesh object from vertices and a list of polygons (any sizes) via from_pydata."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(verts, np.float64).tolist(), [],
                     [list(map(int, p)) for p in polygons])
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def animate_by_shape_key(obj, pose, keys=((1, 0.0), (20, 1.0))):
    """Give ``obj`` a shape key of ``pose`` (V, 3) whose value is keyed at (frame, value) ``keys``,
    so that every frame in between is a different pose."""
    obj.shape_key_add(name="Basis", from_mix=False)
    key = obj.shape_key_add(name="pose", from_mix=False)
    key.points.foreach_set("co", np.asarray(pose, np.float32).ravel())
    for frame, value in keys:
        key.value = value
        key.keyframe_insert("value", frame=frame)
    return key


def animated_bodies(verts, faces, frame):
    """Objects "Rest" and "Target" (subjects 0 and 1 at rest) and "Anim" (subject 0 moving to pose 3
    by a keyed shape key over frames 1-20), the scene at ``frame``."""
    build_mesh_object("Rest", verts[0, 0], faces)
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    build_mesh_object("Target", verts[1, 0], faces)
    animate_by_shape_key(anim, verts[0, 3])
    bpy.context.scene.frame_set(frame)
    return verts, faces


def positions_of(obj_or_mesh):
    mesh = getattr(obj_or_mesh, "data", obj_or_mesh)
    return np.array([v.co[:] for v in mesh.vertices], dtype=np.float64)


def key_co(key_block):
    return np.array([p.co[:] for p in key_block.data], dtype=np.float64)


def _digest(values):
    return hashlib.sha1(np.asarray(values, dtype=np.float64).tobytes()).hexdigest()


def data_snapshot():
    """Everything an operator could have created or modified, read with plain per-item access
    (independent of the add-on's fast paths)."""
    snap = {
        "objects": sorted(o.name for o in bpy.data.objects),
        "meshes": sorted(m.name for m in bpy.data.meshes),
        "keys": sorted(k.name for k in bpy.data.shape_keys),
        "materials": sorted(m.name for m in bpy.data.materials),
        "collections": sorted(c.name for c in bpy.data.collections),
        "modifiers": sorted((o.name, m.name) for o in bpy.data.objects for m in o.modifiers),
        "vertex_groups": sorted((o.name, g.name) for o in bpy.data.objects
                                for g in o.vertex_groups),
        "frame": bpy.context.scene.frame_current,
    }
    for mesh in bpy.data.meshes:
        snap[f"mesh:{mesh.name}"] = (len(mesh.vertices), len(mesh.polygons),
                                     _digest(positions_of(mesh)))
    for key in bpy.data.shape_keys:
        for kb in key.key_blocks:
            snap[f"key:{key.user.name}:{kb.name}"] = (
                _digest(key_co(kb)), kb.value, kb.mute, kb.slider_min, kb.slider_max,
                kb.vertex_group, kb.relative_key.name)
    for obj in bpy.data.objects:
        snap[f"object:{obj.name}"] = (tuple(map(tuple, obj.matrix_world)),
                                      obj.data.name if obj.data else None)
    return snap


# What the operators compute with their default options (Joint-Aware on: the core's adaptive joint
# weights). Tests comparing an operator's default result with the core import these, by the core's
# names, so the configuration they compare with is stated in one place.
def default_transfer(*args, **kwargs):
    from liedt_addon import core

    kwargs.setdefault("adaptive", True)
    return core.transfer(*args, **kwargs)


def DefaultTransfer(*args, **kwargs):  # named like the class core.Transfer it stands for
    from liedt_addon import core

    kwargs.setdefault("adaptive", True)
    return core.Transfer(*args, **kwargs)


def read_png(path):
    """(height, width, 4) float32 pixels of a PNG file, read through bpy.data.images."""
    image = bpy.data.images.load(str(path))
    try:
        w, h = image.size
        return np.array(image.pixels[:], dtype=np.float32).reshape(h, w, 4)
    finally:
        bpy.data.images.remove(image)


def shirt(verts, faces, posed=None):
    """A shirt: the body's triangles between 45% and 75% of its height, 2 cm out along its normals:
    (vertices, triangles) of another mesh, placed on the body; built on ``posed`` (the same
    triangles) when given: the shirt's exact posed shape, by a rule that is not the binding's."""
    z = verts[:, 2]
    centre = verts[faces].mean(axis=1)[:, 2]
    kept = faces[(centre > z.min() + 0.45 * np.ptp(z)) & (centre < z.min() + 0.75 * np.ptp(z))]
    used, corners = np.unique(kept, return_inverse=True)
    body = verts if posed is None else posed
    return (body + 0.02 * vertex_normals(body, faces))[used], corners.reshape(kept.shape)
