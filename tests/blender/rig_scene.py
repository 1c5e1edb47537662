# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""A rigger's scene for the Blender-layer tests: a face with shape keys driven by a bone, by another
key and by object properties, a key action, and an armature that animates them."""

import bpy
import numpy as np
from bpy_helpers import build_mesh_object

FRAME_ON = 20  # the jaw bone is fully raised here


def armature(name, bones=("jaw",)):
    """An armature object with one bone per name along Z (built in Edit Mode, back in Object)."""
    data = bpy.data.armatures.new(name)
    rig = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    for i, bone_name in enumerate(bones):
        bone = data.edit_bones.new(bone_name)
        bone.head, bone.tail = (0.0, 0.0, float(i)), (0.0, 0.0, float(i) + 1.0)
    bpy.ops.object.mode_set(mode="OBJECT")
    return rig


def add_keys(obj, shapes):
    obj.shape_key_add(name="Basis", from_mix=False)
    for name, positions in shapes.items():
        key = obj.shape_key_add(name=name, from_mix=False)
        for point, co in zip(key.data, positions):
            point.co = co
    return obj.data.shape_keys


def single_prop(driver, name, id_type, id_, path):
    var = driver.variables.new()
    var.name, var.type = name, "SINGLE_PROP"
    var.targets[0].id_type = id_type
    var.targets[0].id = id_
    var.targets[0].data_path = path
    return var


def face_scene(anny_low, target_has_lid=False):
    """Source face 'FaceA' (keys smile, cheek, brow, lid, jaw_open, pucker) whose drivers read the
    rig's jaw bone (smile), the smile key (cheek = smile / 3), the object's 'brow_up' property
    (brow) and its 'lid_close' property (lid); jaw_open and pucker are keyed in the key action.
    Target 'FaceB' has 'brow_up' (and 'lid_close' only if ``target_has_lid``)."""
    verts, faces = anny_low
    source = build_mesh_object("FaceA", verts[0, 0], faces)
    target = build_mesh_object("FaceB", verts[1, 0], faces)
    names = ("smile", "cheek", "brow", "lid", "jaw_open", "pucker")
    key = add_keys(source, {n: verts[0, i + 1] for i, n in enumerate(names)})
    rig = armature("Rig")
    for obj in (source, target):
        obj["brow_up"] = 0.5
    source["lid_close"] = 0.25
    if target_has_lid:
        target["lid_close"] = 0.75

    smile = key.key_blocks["smile"].driver_add("value").driver
    smile.type = "SCRIPTED"
    var = smile.variables.new()
    var.name, var.type = "jaw", "TRANSFORMS"
    var.targets[0].id = rig
    var.targets[0].bone_target = "jaw"
    var.targets[0].transform_type = "LOC_Y"
    var.targets[0].transform_space = "LOCAL_SPACE"
    smile.expression = "jaw"

    cheek = key.key_blocks["cheek"].driver_add("value").driver
    cheek.type = "SCRIPTED"
    single_prop(cheek, "smile", "KEY", key, 'key_blocks["smile"].value')
    cheek.expression = "smile / 3"

    brow = key.key_blocks["brow"].driver_add("value").driver
    brow.type = "AVERAGE"
    single_prop(brow, "up", "OBJECT", source, '["brow_up"]')

    lid = key.key_blocks["lid"].driver_add("value").driver
    lid.type = "AVERAGE"
    single_prop(lid, "close", "OBJECT", source, '["lid_close"]')

    for frame, value in ((1, 0.0), (FRAME_ON, 1.0)):
        bone = rig.pose.bones["jaw"]
        bone.location = (0.0, value, 0.0)
        bone.keyframe_insert("location", frame=frame)
        for name, scale in (("jaw_open", 0.8), ("pucker", 0.4)):
            kb = key.key_blocks[name]
            kb.value = value * scale
            kb.keyframe_insert("value", frame=frame)
    bpy.context.scene.frame_set(1)  # jaw down: every animated key at 0 when transferred
    return source, target, rig


def key_values(obj, frame):
    bpy.context.scene.frame_set(frame)
    keys = obj.data.shape_keys
    return {kb.name: round(kb.value, 6) for kb in keys.key_blocks[1:]}


def rotation_x(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rig_body(obj, n_bones=3, n_frames=12, travel=0.0):
    """A bone chain along Z skinning ``obj`` by height (linear weights between neighbouring
    bones), bones keyed on every other frame; the armature *object* travels ``travel`` m along Y
    over the frames (root motion), with ``obj`` parented to it."""
    positions = np.array([v.co for v in obj.data.vertices])
    z_low, z_high = positions[:, 2].min(), positions[:, 2].max()
    bones = [f"bone{i}" for i in range(n_bones)]
    rig = armature(f"{obj.name}_rig", ())
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    parent = None
    for i, name in enumerate(bones):
        bone = rig.data.edit_bones.new(name)
        bone.head = (0.0, 0.0, z_low + (z_high - z_low) * i / n_bones)
        bone.tail = (0.0, 0.0, z_low + (z_high - z_low) * (i + 1) / n_bones)
        if parent is not None:
            bone.parent, bone.use_connect = parent, True
        parent = bone
    bpy.ops.object.mode_set(mode="OBJECT")
    height = (positions[:, 2] - z_low) / (z_high - z_low) * n_bones - 0.5
    for i, name in enumerate(bones):
        group = obj.vertex_groups.new(name=name)
        weights = np.round(np.clip(1.0 - np.abs(height - i), 0.0, 1.0), 3)
        weights[(height < 0) if i == 0 else np.zeros_like(height, bool)] = 1.0
        if i == n_bones - 1:
            weights[height > n_bones - 1] = 1.0
        for w in np.unique(weights[weights > 0]):
            group.add(np.flatnonzero(weights == w).tolist(), float(w), "REPLACE")
    obj.modifiers.new("Armature", "ARMATURE").object = rig
    obj.parent = rig
    for frame in range(1, n_frames + 1, 2):
        for i, pose_bone in enumerate(rig.pose.bones):
            pose_bone.rotation_mode = "XYZ"
            pose_bone.rotation_euler = (0.35 * np.sin(0.6 * frame + i), 0.25 * np.cos(frame), 0.0)
            pose_bone.keyframe_insert("rotation_euler", frame=frame)
    if travel:
        for frame in (1, n_frames):
            rig.location = (0.0, travel * (frame - 1) / (n_frames - 1), 0.0)
            rig.keyframe_insert("location", frame=frame)
    return rig


def evaluated_positions(obj):
    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    return np.array([v.co[:] for v in mesh.vertices], np.float64)


def evaluated_world(obj):
    obj_eval = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    m = np.array(obj_eval.matrix_world, np.float64)
    return evaluated_positions(obj) @ m[:3, :3].T + m[:3, 3]
