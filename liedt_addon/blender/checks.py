"""Input checks shared by every operator: one object resolver, small checks with one message each,
one input-error class, and one path from an input error to a report and CANCELLED.

Each check raises :class:`InputError` with its message; :func:`poll_check` runs context checks
inside ``poll`` (the message then shows as the greyed-out button's tooltip) and
:func:`cancels_on_input_error` turns an error raised in ``execute`` into an ERROR report and
``{'CANCELLED'}``.
"""

import functools
import shutil

import bpy

from .. import core
from ..core import memory
from . import mesh_io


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


def is_mesh(obj, label):
    if obj.type != "MESH":
        raise InputError(f"{label} '{obj.name}' is not a mesh (it is a {obj.type.lower()})")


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


def in_view_layer(obj, label, view_layer):
    if obj.name not in view_layer.objects:
        raise InputError(f"{label} '{obj.name}' is not in the current view layer, so it cannot "
                         "be evaluated")


# -- meshes ------------------------------------------------------------------------------------


def has_faces(obj, topology):
    if topology.n_vertices == 0:
        raise InputError(f"'{obj.name}' is an empty mesh (no vertices): deformation transfer "
                         "needs a surface")
    if topology.n_polygons == 0:
        raise InputError(f"'{obj.name}' has no faces: deformation transfer needs a surface")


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
    anything changed) becomes an ERROR report and CANCELLED; any other exception propagates."""

    @functools.wraps(execute)
    def wrapper(self, context):
        try:
            return execute(self, context)
        except (InputError, core.LiedtError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}

    return wrapper
