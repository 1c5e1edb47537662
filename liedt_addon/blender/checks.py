# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Input checks shared by every operator: one object resolver, small checks with one message each,
one input-error class, and one path from an input error to a report and CANCELLED.

Each check raises :class:`InputError` with its message; :func:`poll_check` runs context checks
inside ``poll`` (the message then shows as the greyed-out button's tooltip) and
:func:`cancels_on_input_error` turns an error raised in ``execute`` into an ERROR report and
``{'CANCELLED'}``.
"""

import functools
import math
import shutil

import bpy
import numpy as np

from .. import core
from ..core import memory, validation
from . import mesh_io, transfer_cache


class InputError(Exception):
    """Bad input found before any change; the message is reported to the user verbatim."""


# -- objects -----------------------------------------------------------------------------------


def find_object(name):
    """The object called ``name``, or ``"Name [library.blend]"`` for a linked object (the name a
    local object of the same name leaves it); None if there is none."""
    obj = bpy.data.objects.get(name)
    if obj is None:
        obj = next((o for o in bpy.data.objects if o.name_full == name), None)
    return obj


def resolve_object(name, fallback, label, unset_hint):
    """The object named by an operator property, else ``fallback`` (a panel picker, the active
    object...); an unknown name or no object at all is an InputError."""
    if name:
        obj = find_object(name)
        if obj is None:
            raise InputError(f"{label}: there is no object named '{name}'")
        return obj
    if fallback is None:
        raise InputError(f"{label} is not set: {unset_hint}")
    return fallback


def picker_hint(prop):
    return f"pick an object in the Liedt panel or pass {prop}='<name>'"


def with_article(word):
    """``word`` after "a" or "an" ("an empty", "a curve")."""
    return f"{'an' if word[:1].lower() in 'aeiou' else 'a'} {word}"


def is_mesh(obj, label):
    if obj.type != "MESH":
        raise InputError(f"{label} '{obj.name}' is not a mesh (it is "
                         f"{with_article(obj.type.lower())})")


def not_in_edit_mode(obj, label):
    # Edit-mode changes live in the edit mesh, not in the mesh data read and written here.
    if obj.mode == "EDIT":
        raise InputError(f"{label} '{obj.name}' is in Edit Mode: switch to Object Mode first")


def usable_mesh(obj, label):
    """A mesh object whose mesh data is current (not in Edit Mode)."""
    is_mesh(obj, label)
    not_in_edit_mode(obj, label)


def editable(obj, label):
    if obj.library is not None or obj.data.library is not None:
        raise InputError(f"{label} '{obj.name}' is linked from a library and cannot be changed")


def distinct(a, label_a, b, label_b):
    if a == b:
        raise InputError(f"{label_a} and {label_b} are the same object '{a.name}'")


def mesh_not_shared(target, sources):
    """Outputs written into the target's mesh (shape keys) would also change a source sharing that
    mesh (linked duplicates): refuse before anything is written. ``sources``: (object, label)."""
    for obj, label in sources:
        if obj is not None and obj != target and obj.data == target.data:
            raise InputError(
                f"{label} '{obj.name}' and target '{target.name}' share the mesh "
                f"'{target.data.name}': writing shape keys to the target would change the source; "
                "make the target single-user first (Object > Relations > Make Single User)")


def checked_rest(obj, label):
    """The rest positions (V, 3) float64 of ``obj``; one with a NaN or infinite coordinate is
    refused naming its object (the engine's own message would not say which of several
    targets)."""
    positions = mesh_io.rest_positions(obj).astype(np.float64)
    bad = ~np.isfinite(positions).all(axis=1)
    if bad.any():
        raise InputError(f"{label} '{obj.name}' has a NaN or infinite coordinate at vertex "
                         f"{int(np.flatnonzero(bad)[0])} of its rest shape: fix or remove that "
                         "vertex")
    return positions


def meshes_not_shared(targets):
    """Shape keys for two targets sharing one mesh (linked duplicates) would be written twice into
    it: refuse before anything is written."""
    for i, obj in enumerate(targets):
        for other in targets[:i]:
            if other.data == obj.data:
                raise InputError(
                    f"Targets '{other.name}' and '{obj.name}' share the mesh '{obj.data.name}' "
                    "(linked duplicates): their shape keys would be written twice into it; give "
                    "one of them, or make them single-user first (Object > Relations > Make "
                    "Single User)")


def in_view_layer(obj, label, view_layer):
    if obj.name not in view_layer.objects:
        raise InputError(f"{label} '{obj.name}' is not in the current view layer, so it cannot "
                         "be evaluated")


def resolve_targets(names, collection_name):
    """The targets named by ``names`` (commas), else the meshes of the collection
    ``collection_name``; each one once."""
    if names.strip():
        found = [resolve_object(n.strip(), None, "Target", "") for n in names.split(",")
                 if n.strip()]
        if not found:
            raise InputError(f"Targets '{names}' names no object")
    else:
        collection = bpy.data.collections.get(collection_name)
        if collection is None:
            raise InputError(f"Target collection: there is no collection named "
                             f"'{collection_name}'")
        found = sorted((o for o in collection.all_objects if o.type == "MESH"),
                       key=lambda o: o.name)
        if not found:
            raise InputError(f"Target collection '{collection_name}' has no mesh objects")
    for i, obj in enumerate(found):
        if obj in found[:i]:
            raise InputError(f"Target '{obj.name}' is given twice")
    return found


def cache_paths_distinct(paths_by_target, what="cache file"):
    """Several targets must not write one cache file (each would play the last one's bake)."""
    seen = {}
    for target, path in paths_by_target:
        if path in seen:
            raise InputError(f"Targets '{seen[path]}' and '{target}' would share the {what} "
                             f"{path}: put {{target}} in the {what} path")
        seen[path] = target


def cache_not_played_elsewhere(path, target, abspath):
    """No other object's Mesh Cache modifier plays ``path`` (overwriting it would change that
    object's playback). ``abspath``: modifier file path -> normalised absolute path."""
    for obj in bpy.data.objects:
        if obj == target:
            continue
        for modifier in obj.modifiers:
            if modifier.type == "MESH_CACHE" and modifier.filepath \
                    and abspath(modifier.filepath) == path:
                raise InputError(f"Cache file {path} is played by the Mesh Cache modifier "
                                 f"'{modifier.name}' of '{obj.name}': choose another path")


def world_space_invertible(obj, label, remedy="fix its scale or use Space: Local"):
    """World space applies the object's rotation and scale and undoes them on the result: a zero
    (or vanishing) scale on an axis cannot be undone."""
    linear = np.array(obj.matrix_world, np.float64)[:3, :3]
    size = max(float(np.abs(linear).max()), 1e-300)
    if abs(float(np.linalg.det(linear))) <= 1e-12 * size ** 3:
        scale = ", ".join(f"{v:g}" for v in obj.matrix_world.to_scale())
        raise InputError(f"{label} '{obj.name}' has a zero scale on an axis (scale {scale}): "
                         f"world space cannot be undone on it; {remedy}")


# Blender stores an operator's float in single precision: inf arrives as the largest float32.
_FLOAT32_MAX = float(np.finfo(np.float32).max)


def strength(value):
    """The strength by the core's rule (``validation.strength``), with an infinite one named so
    (not as the largest float32 the property holds)."""
    value = float(value)
    if abs(value) >= _FLOAT32_MAX:
        value = math.copysign(math.inf, value)
    return validation.strength(value)


# -- meshes ------------------------------------------------------------------------------------


def has_faces(obj, topology, label=""):
    """``label`` ("Source rest"...) names the object's role in the message."""
    name = f"{label} '{obj.name}'" if label else f"'{obj.name}'"
    if topology.n_vertices == 0:
        raise InputError(f"{name} is an empty mesh (no vertices): deformation transfer "
                         "needs a surface")
    if topology.n_polygons == 0:
        raise InputError(f"{name} has no faces: deformation transfer needs a surface")


def same_topology(reference, reference_topo, reference_label, other, other_topo, other_label):
    """``other`` has the vertices and polygons of ``reference``; the first differing polygon is
    named."""
    if other_topo.n_vertices == 0:
        raise InputError(f"{other_label[0].upper()}{other_label[1:]} '{other.name}' is an empty "
                         "mesh (no vertices): it needs the vertices and polygons of "
                         f"{reference_label} '{reference.name}'")
    if other_topo.n_vertices != reference_topo.n_vertices:
        raise InputError(
            f"Vertex counts differ: {other_label} '{other.name}' has {other_topo.n_vertices} "
            f"vertices, {reference_label} '{reference.name}' has {reference_topo.n_vertices}")
    polygon = mesh_io.first_differing_polygon(reference_topo, other_topo)
    if polygon is not None:
        raise InputError(
            f"Same vertex count but different polygons: polygon {polygon} of {other_label} "
            f"'{other.name}' differs from polygon {polygon} of {reference_label} "
            f"'{reference.name}'")


def evaluated_vertex_count(obj, evaluated_count, expected_count):
    if evaluated_count == 0:
        raise InputError(f"the evaluated '{obj.name}' is an empty mesh (no vertices): the mesh "
                         "is empty or one of its modifiers removes every vertex")
    if evaluated_count != expected_count:
        raise InputError(
            f"the evaluated '{obj.name}' has {evaluated_count} vertices instead of "
            f"{expected_count}: one of its modifiers changes the topology (disable it or bake "
            "before it)")


def mask_weights(target, group_name):
    """(V,) weights of the mask vertex group, None without a mask; the group must exist."""
    if not group_name:
        return None
    if group_name not in target.vertex_groups:
        raise InputError(f"Target '{target.name}' has no vertex group '{group_name}' (mask)")
    return mesh_io.vertex_group_weights(target, group_name)


# -- warnings (the operation goes ahead; the user is told what to look at) --------------------


def double_deform_warning(result, target):
    """A new object that keeps the target's Armature modifier is posed twice when the rig moves."""
    names = [m.name for m in result.modifiers if m.type == "ARMATURE" and m.object is not None
             and m.show_viewport]
    if not names:
        return None
    return (f"'{result.name}' keeps the Armature modifier {', '.join(names)} of '{target.name}': "
            "it is already posed, and posing that rig deforms it a second time (disable or "
            "remove the modifier)")


def hidden_keys_warning(target):
    keys = target.data.shape_keys
    if keys is None or len(keys.key_blocks) < 2:
        return None
    return (f"'{target.name}' has {len(keys.key_blocks) - 1} shape keys of its own: the Mesh "
            "Cache modifier replaces them during playback (bake as shape keys to keep them "
            "working)")


def nothing_to_transfer_warning(pose_label, rest_label, use_modifiers, pose_has_modifiers):
    hint = (": enable Use Modifiers to read its armature-posed shape"
            if not use_modifiers and pose_has_modifiers else "")
    return (f"Source pose '{pose_label}' equals source rest '{rest_label}': there is nothing to "
            f"transfer, the result is the target's rest shape{hint}")


# From this many triangles a Joint-Aware pose (its preconditioned step and the crease detection and
# repair, on the target's one factorisation) costs seconds over a bake. Measured (core, one pose,
# project machine under load, bench/bench_joint_aware.py): 833 against 420 ms without it at 440k
# triangles, 160 against 54 ms at 110k.
JOINT_AWARE_SLOW_TRIANGLES = 200_000


def joint_aware_cost_warning(inputs, n_poses):
    """For a Joint-Aware transfer of ``n_poses`` onto a large target: what it cost, and the
    faster choice (None for small targets, or without Joint-Aware)."""
    n_triangles = inputs.topology.n_triangles
    if (not inputs.joint_aware or inputs.method == "offset"
            or n_triangles < JOINT_AWARE_SLOW_TRIANGLES):
        return None
    each = "the pose" if n_poses == 1 else f"each of the {n_poses} poses"
    return (f"Joint-Aware corrected the {n_triangles:,}-triangle result of "
            f"'{inputs.target.name}' for {each} (one more solve and a crease check per pose, "
            "about twice a plain pose at this size): without Joint-Aware poses run about twice "
            "as fast (slightly less accurate at the joints)")


def object_motion_warning(animated, distance, targets=None):
    """``targets``: those the motion is not carried to (None: every target)."""
    which = ("the targets" if targets is None else
             ", ".join(f"'{t.name}'" for t in targets))
    return (f"Source '{animated.name}' moves by {distance:.3g} m over the bake as an object; "
            f"that motion is not carried to {which} (Object Motion: Carry carries it)")


def key_animation_report(carried, not_carried):
    """INFO text of what Transfer Shape Keys carried, and one WARNING text or None."""
    info = f"carried {carried['drivers']} drivers and {carried['curves']} key-action curves"
    if carried.get("action"):
        info += (f" (added to its key action '{carried['action']}', which keeps its "
                 f"{carried['kept']} curves of earlier keys)")
    if carried.get("properties"):
        info += ("; copied the custom properties " + ", ".join(carried["properties"])
                 + " their drivers read")
    warning = ("Not carried: " + "; ".join(not_carried)) if not_carried else None
    return info, warning

# -- resources (before a long job starts) ------------------------------------------------------


def _size(n_bytes):
    return f"{n_bytes / 1e9:.1f} GB" if n_bytes >= 1e8 else f"{n_bytes / 1e6:.1f} MB"


def fits_on_disk(need, directory, what):
    """``need`` bytes fit in the free space of ``directory``."""
    free = shutil.disk_usage(directory).free
    if need > free:
        raise InputError(f"{what} needs about {_size(need)} on disk but {directory} has "
                         f"{_size(free)} free: bake a shorter frame range or free some space")


def fits_in_memory(need, what):
    """``need`` bytes fit in the memory the process may still use (the core's budget)."""
    have = memory.budget()
    if have is not None and need > have:
        raise InputError(f"{what} needs about {_size(need)} of memory, {_size(have)} available: "
                         "bake a shorter frame range, or to a PC2 cache")


# -- context (usable in poll) ------------------------------------------------------------------


def has_scene(context):
    if context.scene is None:
        raise InputError("liedt needs a scene")


def has_view_layer(context):
    if context.view_layer is None:
        raise InputError("liedt needs a view layer")


def poll_check(cls, context, *checks):
    """Run context checks in ``poll``: False with the first failing check's message shown by
    Blender (``poll_message_set``), True when all pass."""
    for check in checks:
        try:
            check(context)
        except InputError as err:
            cls.poll_message_set(str(err))
            return False
    return True


class SceneOperator:
    """Mixin of every liedt operator: undoable, and available when there is a scene (the reason
    shows on the greyed-out button otherwise)."""

    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

    @classmethod
    def poll(cls, context):
        return poll_check(cls, context, has_scene)


# -- the one path from an input error to the user ----------------------------------------------


def cancels_on_input_error(execute):
    """Decorate ``Operator.execute``: an InputError or core error (a user mistake, raised before
    anything changed) becomes an ERROR report and CANCELLED; any other exception propagates.
    Correspondence files are written only when the operation succeeds (a refused one leaves
    none behind)."""

    @functools.wraps(execute)
    def wrapper(self, context):
        try:
            with transfer_cache.files_on_success() as failures:
                result = execute(self, context)
        except (InputError, core.LiedtError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        for failure in failures:  # after the results were written: said, not undone
            self.report({"WARNING"}, failure)
        return result

    return wrapper
