# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Add Marker: the one selected vertex of the source rest and of the target become a pair of
marker vertex groups that the correspondence reads (``markers.marker_pairs``), in Object Mode and
in Edit Mode with both meshes; any other selection or a taken name is refused with nothing
added."""

import re

import bmesh
import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, data_snapshot

from liedt_addon.blender import markers

PAIR = {"source_rest": "Src", "target": "Tgt"}


@pytest.fixture
def meshes(addon, anny_low):
    """Src (subject 0) and Tgt (subject 1 on another mesh: one triangle fewer)."""
    verts, faces = anny_low
    build_mesh_object("Src", verts[0, 0], faces)
    build_mesh_object("Tgt", verts[1, 0], faces[:-1])
    return bpy.data.objects["Src"], bpy.data.objects["Tgt"]


def select_only(obj, indices):
    flags = np.zeros(len(obj.data.vertices), dtype=bool)
    flags[list(indices)] = True
    obj.data.vertices.foreach_set("select", flags)


def group_members(obj, name):
    """(vertex, weight) of every vertex in the group, read vertex by vertex."""
    index = obj.vertex_groups[name].index
    return [(v.index, g.weight) for v in obj.data.vertices for g in v.groups
            if g.group == index]


def test_each_press_pairs_the_selected_vertices_under_the_next_free_name(meshes):
    source, target = meshes
    select_only(source, [5])
    select_only(target, [100])
    assert bpy.ops.liedt.add_marker(**PAIR) == {"FINISHED"}
    select_only(source, [700])
    select_only(target, [12])
    assert bpy.ops.liedt.add_marker(**PAIR) == {"FINISHED"}
    assert group_members(source, "liedt_marker_01") == [(5, 1.0)]
    assert group_members(target, "liedt_marker_01") == [(100, 1.0)]
    assert group_members(source, "liedt_marker_02") == [(700, 1.0)]
    assert markers.marker_pairs(source, target).tolist() == [[5, 100], [700, 12]]


def test_a_given_name_gets_the_prefix_and_a_taken_one_is_refused(meshes):
    source, target = meshes
    select_only(source, [3])
    select_only(target, [4])
    bpy.ops.liedt.add_marker(**PAIR, marker_name="knee_l")
    assert markers.marker_pairs(source, target).tolist() == [[3, 4]]
    assert "liedt_marker_knee_l" in target.vertex_groups
    before = data_snapshot()
    message = ("'Src' already has a vertex group 'liedt_marker_knee_l': give another name, or "
               "delete that marker first")
    with pytest.raises(RuntimeError, match=re.escape(message)):
        bpy.ops.liedt.add_marker(**PAIR, marker_name="liedt_marker_knee_l")
    assert data_snapshot() == before


@pytest.mark.parametrize(("on_source", "on_target", "message"), [
    ([1, 2], [3], "Select exactly one vertex on source rest 'Src' (2 selected)"),
    ([1], [], "Select exactly one vertex on target 'Tgt' (0 selected)"),
])
def test_another_selection_is_refused_with_nothing_added(meshes, on_source, on_target, message):
    source, target = meshes
    select_only(source, on_source)
    select_only(target, on_target)
    before = data_snapshot()
    with pytest.raises(RuntimeError, match=re.escape(message)):
        bpy.ops.liedt.add_marker(**PAIR)
    assert data_snapshot() == before
    assert not source.vertex_groups and not target.vertex_groups


def test_in_edit_mode_with_both_meshes(meshes):
    source, target = meshes
    for obj in (source, target):
        obj.select_set(True)
    bpy.context.view_layer.objects.active = source
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        assert source.mode == target.mode == "EDIT"
        bpy.ops.mesh.select_all(action="DESELECT")
        for obj, vertex in ((source, 42), (target, 43)):
            bm = bmesh.from_edit_mesh(obj.data)
            bm.verts.ensure_lookup_table()
            bm.verts[vertex].select = True
        assert bpy.ops.liedt.add_marker(**PAIR) == {"FINISHED"}
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    # Left in the mesh data when Edit Mode ends, where the correspondence reads them.
    assert group_members(source, "liedt_marker_01") == [(42, 1.0)]
    assert markers.marker_pairs(source, target).tolist() == [[42, 43]]
