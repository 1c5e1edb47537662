# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Add Marker: pair the one selected vertex of the source rest with the one selected vertex of a
target of another mesh, as a marker of the correspondence fit (``markers.py``): a vertex group
``liedt_marker_<name>`` holding that vertex on each mesh.

Markers are what brings a transfer between different bodies closest to a shared mesh (the limbs'
joints, which the automatic landmarks do not find), and placing them by hand meant naming two
vertex groups alike and assigning one vertex to each. Here: select the vertex on each mesh (in
Edit Mode with both objects, or beforehand in Object Mode) and press once per pair. The next fit
of that pair uses the new marker (the correspondence cache notices it)."""

import bmesh
import bpy
import numpy as np

from .. import checks, mesh_io, preview
from ..checks import InputError
from ..options import MARKER_PREFIX, operator_options
from ..properties import settings as panel_settings


def selected_vertices(obj):
    """Indices of the selected vertices of a mesh object, in Edit Mode from its edit mesh."""
    if obj.mode == "EDIT":
        bm = bmesh.from_edit_mesh(obj.data)
        return [v.index for v in bm.verts if v.select]
    mesh = obj.data
    flags = np.zeros(len(mesh.vertices), dtype=bool)
    mesh.vertices.foreach_get("select", flags)
    return np.flatnonzero(flags).tolist()


def one_selected_vertex(obj, label):
    picked = selected_vertices(obj)
    if len(picked) != 1:
        raise InputError(f"Select exactly one vertex on {label} '{obj.name}' ({len(picked)} "
                         "selected): the marker pairs one vertex of each mesh")
    return picked[0]


def marker_name(name, source, target):
    """The group name: ``name`` with the marker prefix, or the next free numbered one."""
    taken = {g.name for obj in (source, target) for g in obj.vertex_groups}
    if name:
        full = name if name.startswith(MARKER_PREFIX) else MARKER_PREFIX + name
        for obj in (source, target):
            if full in obj.vertex_groups:
                raise InputError(f"'{obj.name}' already has a vertex group '{full}': give "
                                 "another name, or delete that marker first")
        return full
    n = 1
    while f"{MARKER_PREFIX}{n:02d}" in taken:
        n += 1
    return f"{MARKER_PREFIX}{n:02d}"


def _assign(obj, group, vertex):
    """Weight 1 on ``vertex`` in ``group``: through the edit mesh in Edit Mode (the mesh data is
    written back from it on leaving), else in the mesh data."""
    if obj.mode == "EDIT":
        bm = bmesh.from_edit_mesh(obj.data)
        layer = bm.verts.layers.deform.verify()
        bm.verts.ensure_lookup_table()
        bm.verts[vertex][layer][group.index] = 1.0
        bmesh.update_edit_mesh(obj.data)
    else:
        group.add([vertex], 1.0, "REPLACE")


def _marker_count(obj):
    return sum(1 for g in obj.vertex_groups if g.name.startswith(MARKER_PREFIX))


@operator_options("source_rest", "target", "marker_name")
class LIEDT_OT_add_marker(checks.SceneOperator, bpy.types.Operator):
    """Pair the selected vertex of the source rest with the selected vertex of the target as a
    correspondence marker (a vertex group liedt_marker_<name> on each)"""

    bl_idname = "liedt.add_marker"
    bl_label = "Add Marker"

    @checks.cancels_on_input_error
    def execute(self, context):
        settings = panel_settings(context)
        objects = []
        for prop, label in (("source_rest", "Source rest"), ("target", "Target")):
            obj = checks.resolve_object(getattr(self, prop), getattr(settings, prop, None),
                                        label, checks.picker_hint(prop))
            checks.is_mesh(obj, label)
            checks.editable(obj, label)
            objects.append(obj)
        source, target = objects
        checks.distinct(source, "Source rest", target, "target")
        pair = (one_selected_vertex(source, "source rest"),
                one_selected_vertex(target, "target"))
        name = marker_name(self.marker_name, source, target)
        made = []
        try:
            for obj, vertex in zip(objects, pair):
                group = obj.vertex_groups.new(name=name)
                made.append((obj, group))
                _assign(obj, group, vertex)
        except BaseException:
            for obj, group in made:
                obj.vertex_groups.remove(group)
            raise
        preview.forget(source, target)  # a live preview of the pair fits again with it
        self.report({"INFO"}, f"Marker '{name}': source rest '{source.name}' vertex {pair[0]} "
                              f"<-> target '{target.name}' vertex {pair[1]} "
                              f"({_marker_count(source)} on the source rest)")
        if mesh_io.same_mesh(mesh_io.mesh_topology(source.data),
                             mesh_io.mesh_topology(target.data)):
            self.report({"WARNING"}, f"'{source.name}' and '{target.name}' share a mesh: "
                                     "transfers between them are direct and use no markers")
        return {"FINISHED"}
