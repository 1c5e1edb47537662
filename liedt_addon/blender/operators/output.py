# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""What the operators write: shape keys (basis, new key at 0), a posed copy of the target linked
like it, and the Mesh Cache modifier that plays a PC2 bake."""

import bpy

from .. import mesh_io
from . import compare_reference, show_correspondence

# What Compare with Reference and Show Correspondence keep on the object they measured: about its
# rest shape and that object, stale on a posed copy of it.
ANALYSIS_ATTRIBUTES = (compare_reference.ERROR_ATTRIBUTE, compare_reference.ERROR_COLOR_ATTRIBUTE,
                       show_correspondence.DISTANCE_ATTRIBUTE,
                       show_correspondence.DISTANCE_COLOR_ATTRIBUTE)
ANALYSIS_PROPERTIES = (compare_reference.SUMMARY_PROPERTY, show_correspondence.SUMMARY_PROPERTY)

# Modifiers cannot hold custom properties: the name marks the one liedt manages, so "overwrite"
# never touches a user's own Mesh Cache modifier.
BAKE_MODIFIER_NAME = "liedt Mesh Cache"


def ensure_basis(obj):
    """Give ``obj`` a reference shape key from its mesh positions if it has none."""
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    return obj.data.shape_keys.reference_key


def add_shape_key(obj, name):
    """New shape key at value 0 (Blender 5.0 creates keys at 1.0); Blender makes the name unique."""
    key_block = obj.shape_key_add(name=name, from_mix=False)
    key_block.value = 0.0
    return key_block


def liedt_mesh_cache(obj):
    modifier = obj.modifiers.get(BAKE_MODIFIER_NAME)
    return modifier if modifier is not None and modifier.type == "MESH_CACHE" else None


def set_up_mesh_cache(target, filepath, first_frame, modifier):
    """The liedt Mesh Cache modifier (``modifier``, or a new one first in the stack) playing the
    PC2 file ``filepath`` from ``first_frame``."""
    if modifier is None:
        modifier = target.modifiers.new(BAKE_MODIFIER_NAME, "MESH_CACHE")
        # First in the stack: it replaces the rest positions, which later modifiers then see.
        target.modifiers.move(len(target.modifiers) - 1, 0)
    modifier.cache_format = "PC2"
    modifier.filepath = filepath
    # The modifier plays sample (scene frame - frame_start); default 0 would be one frame off.
    modifier.frame_start = float(first_frame)
    modifier.frame_scale = 1.0
    modifier.time_mode = "FRAME"
    modifier.play_mode = "SCENE"
    modifier.deform_mode = "OVERWRITE"
    modifier.factor = 1.0
    modifier.forward_axis = "POS_Y"
    modifier.up_axis = "POS_Z"
    # An enum set up to 4.x, three booleans in 5.0.
    modifier.flip_axis = set() if isinstance(modifier.flip_axis, set) else (False, False, False)
    return modifier


def _link_like(new_obj, template, context):
    # Linked (library) collections cannot take new objects: linking there would fail after the
    # object was made.
    collections = [c for c in template.users_collection
                   if c.library is None and getattr(c, "override_library", None) is None]
    for collection in collections or [context.scene.collection]:
        collection.objects.link(new_obj)


def _make_active(context, obj):
    """Select the new object and make it active, as Blender does for added objects."""
    view_layer = context.view_layer
    if view_layer is None:
        return
    for other in context.selected_objects:
        other.select_set(False, view_layer=view_layer)
    try:
        obj.select_set(True, view_layer=view_layer)
    except RuntimeError:
        return  # not in this view layer (e.g. its collection is excluded)
    view_layer.objects.active = obj


def posed_copy(context, target, positions, name, replace=None, keep_shape_keys=None):
    """A copy of ``target`` with ``positions``, linked where the target is, named ``name``,
    selected and active; ``replace`` (an existing object) is removed once the copy is linked.
    ``keep_shape_keys``: {key name: (V, 3)} keeps the target's keys with those shapes."""
    mesh = target.data.copy()
    new_obj = target.copy()
    new_obj.data = mesh
    if mesh.shape_keys is not None and keep_shape_keys:
        mesh_io.write_shape_key(mesh.shape_keys.reference_key, positions)
        for key_name, shape in keep_shape_keys.items():
            mesh_io.write_shape_key(mesh.shape_keys.key_blocks[key_name], shape)
    elif mesh.shape_keys is not None:
        # The target's keys are rest-pose shapes; on the posed copy they would undo the pose.
        # batch_remove frees the copied Key datablock (shape_key_clear leaves it orphaned).
        bpy.data.batch_remove([mesh.shape_keys])
    mesh_io.write_positions(mesh, positions)
    _without_analysis(new_obj, mesh)
    # A liedt Mesh Cache left by an earlier bake would replace these positions on playback.
    cache = liedt_mesh_cache(new_obj)
    if cache is not None:
        new_obj.modifiers.remove(cache)
    _link_like(new_obj, target, context)
    if replace is not None:
        old_mesh = replace.data if replace.type == "MESH" else None
        bpy.data.objects.remove(replace)
        if old_mesh is not None and old_mesh.users == 0:
            bpy.data.meshes.remove(old_mesh)
    new_obj.name = name
    mesh.name = new_obj.name
    _make_active(context, new_obj)
    return new_obj


def _without_analysis(obj, mesh):
    """The copy without the target's measurements (fit distance, error and their colours)."""
    for name in ANALYSIS_ATTRIBUTES:
        attribute = mesh.attributes.get(name)
        if attribute is not None:
            mesh.attributes.remove(attribute)
    for name in ANALYSIS_PROPERTIES:
        if name in obj:
            del obj[name]
