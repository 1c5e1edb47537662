# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Every bad input: a specific error report, CANCELLED, and bpy.data exactly as before."""

import re

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, data_snapshot
from bpy_helpers import default_transfer as transfer  # the operators' defaults

from liedt_addon.core import LiedtError


@pytest.fixture
def scene(addon, anny_low):
    verts, faces = anny_low
    rest = build_mesh_object("SrcRest", verts[0, 0], faces)
    build_mesh_object("SrcPose", verts[0, 3], faces)
    target = build_mesh_object("Target", verts[1, 0], faces)
    rest.shape_key_add(name="Basis", from_mix=False)
    for name, pose in (("P1", 1), ("P3", 3)):
        key = rest.shape_key_add(name=name, from_mix=False)
        for point, co in zip(key.data, verts[0, pose]):
            point.co = co
    rest.data.shape_keys.key_blocks["P3"].relative_key = rest.data.shape_keys.key_blocks["P1"]
    target.vertex_groups.new(name="arm")
    bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.scene.collection.objects.link(bpy.data.objects["Cam"])
    return anny_low


def assert_cancelled(op, message, **kwargs):
    before = data_snapshot()
    with pytest.raises(RuntimeError, match=re.escape(message)):
        op(**kwargs)
    assert data_snapshot() == before


POSE = {"source_rest": "SrcRest", "source_pose": "SrcPose", "target": "Target"}


def _replace(**changes):
    return {**POSE, **changes}


POSE_CASES = {
    "target not a mesh": (_replace(target="Cam"), "Target 'Cam' is not a mesh (it is a camera)"),
    "source rest not a mesh": (_replace(source_rest="Cam"), "Source rest 'Cam' is not a mesh"),
    "source pose not a mesh": (_replace(source_pose="Cam"), "Source pose 'Cam' is not a mesh"),
    "unknown object": (_replace(target="Nope"), "Target: there is no object named 'Nope'"),
    "source rest picker empty": (_replace(source_rest=""), "Source rest is not set"),
    "target picker empty": (_replace(target=""), "Target is not set"),
    "source pose picker empty": (_replace(source_pose=""), "Source pose is not set"),
    "rest is target": (_replace(target="SrcRest"),
                       "Source rest and target are the same object 'SrcRest'"),
    "pose is target": (_replace(source_pose="Target"),
                       "Source pose and target are the same object 'Target'"),
    "rest is pose": (_replace(source_pose="SrcRest"),
                     "Source rest and source pose are the same object 'SrcRest'"),
    "mask group missing": (_replace(mask_vertex_group="leg"),
                           "Target 'Target' has no vertex group 'leg' (mask)"),
    "object name taken": (_replace(output_name="Cam"),
                          ("An object named 'Cam' already exists: choose another output name "
                          "or enable Overwrite")),
    "overwrite an input": (_replace(output_name="SrcPose", overwrite=True),
                           "Output name 'SrcPose' is one of the input objects"),
    "source shape key missing": ({"source_rest": "SrcRest", "source_shape_key": "P9",
                                      "target": "Target"},
                                 "Source rest 'SrcRest' has no shape key 'P9'"),
    "pose object and shape key": (_replace(source_shape_key="P1"),
                                  "Give either source_pose or source_shape_key, not both"),
}


@pytest.mark.parametrize("case", sorted(POSE_CASES))
def test_transfer_pose_bad_input(scene, case):
    kwargs, message = POSE_CASES[case]
    assert_cancelled(bpy.ops.liedt.transfer_pose, message, **kwargs)


def test_shape_key_output_name_taken(scene):
    target = bpy.data.objects["Target"]
    target.shape_key_add(name="Basis", from_mix=False)
    target.shape_key_add(name="pose", from_mix=False)
    assert_cancelled(bpy.ops.liedt.transfer_pose,
                     "Target 'Target' already has a shape key 'pose': choose another output "
                     "name or enable Overwrite", output="SHAPE_KEY", output_name="pose", **POSE)
    assert_cancelled(bpy.ops.liedt.transfer_pose,
                     "Output name 'Basis' is the reference shape key of 'Target'",
                     output="SHAPE_KEY", output_name="Basis", overwrite=True, **POSE)


def test_different_vertex_counts(scene):
    verts, faces = scene
    extra = np.vstack([verts[2, 0], [[0.0, 0.0, 3.0]]])
    build_mesh_object("Bigger", extra, faces)
    # A target may have another mesh (tests/blender/test_cross_topology.py); the pose may not.
    assert_cancelled(bpy.ops.liedt.transfer_pose,
                     "Vertex counts differ: source pose 'Bigger' has 1230 vertices, source rest "
                     "'SrcRest' has 1229", **_replace(source_pose="Bigger"))


def test_same_count_different_polygons_names_the_polygon(scene):
    verts, faces = scene
    flipped = faces.copy()
    flipped[17] = flipped[17, ::-1]
    build_mesh_object("Flipped", verts[2, 0], flipped)
    assert_cancelled(bpy.ops.liedt.transfer_pose,
                     "Same vertex count but different polygons: polygon 17 of source pose "
                     "'Flipped' differs from polygon 17 of source rest 'SrcRest'",
                     **_replace(source_pose="Flipped"))
    reordered = faces.copy()
    reordered[[600, 601]] = reordered[[601, 600]]
    build_mesh_object("Reordered", verts[0, 4], reordered)
    assert_cancelled(bpy.ops.liedt.transfer_pose, "polygon 600 of source pose 'Reordered'",
                     **_replace(source_pose="Reordered"))
    fewer = build_mesh_object("Fewer", verts[2, 0], faces[:-1])
    assert len(fewer.data.polygons) == len(faces) - 1
    assert_cancelled(bpy.ops.liedt.transfer_pose,
                     f"polygon {len(faces) - 1} of source pose 'Fewer'",
                     **_replace(source_pose="Fewer"))


def test_target_without_faces(scene):
    verts, _faces = scene
    build_mesh_object("Cloud", verts[2, 0], [])
    assert_cancelled(bpy.ops.liedt.transfer_pose,
                     "'Cloud' has no faces: deformation transfer needs a surface",
                     **_replace(target="Cloud"))


def test_empty_pickers_in_panel_mode(scene, addon):
    """No names and no pickers: the panel path reports the empty picker."""
    assert_cancelled(bpy.ops.liedt.transfer_pose, "Source rest is not set")
    addon.source_rest = bpy.data.objects["SrcRest"]
    addon.target = bpy.data.objects["Target"]
    addon.source_pose_type = "SHAPE_KEY"
    assert_cancelled(bpy.ops.liedt.transfer_pose, "Source shape key is not set")


SHAPE_KEY_CASES = {
    "source without keys": ({"source_rest": "SrcPose", "target": "Target"},
                            "Source 'SrcPose' has no shape keys to transfer"),
    "filter matches nothing": ({"source_rest": "SrcRest", "target": "Target", "name_filter": "Q*"},
                               "No shape key of 'SrcRest' matches the filter 'Q*'"),
    "relative key left out": ({"source_rest": "SrcRest", "target": "Target", "name_filter": "P3"},
                              ("Shape key 'P3' is relative to 'P1', which the filter 'P3' leaves "
                              "out and the target does not have")),
    "target not a mesh": ({"source_rest": "SrcRest", "target": "Cam"},
                          "Target 'Cam' is not a mesh"),
    "same object": ({"source_rest": "SrcRest", "target": "SrcRest"},
                    "Source rest and target are the same object 'SrcRest'"),
    "mask group missing": ({"source_rest": "SrcRest", "target": "Target", "mask_vertex_group": "x"},
                           "Target 'Target' has no vertex group 'x' (mask)"),
    "target picker empty": ({"source_rest": "SrcRest"}, "Target is not set"),
}


@pytest.mark.parametrize("case", sorted(SHAPE_KEY_CASES))
def test_transfer_shape_keys_bad_input(scene, case):
    kwargs, message = SHAPE_KEY_CASES[case]
    assert_cancelled(bpy.ops.liedt.transfer_shape_keys, message, **kwargs)


def test_shape_keys_onto_other_polygons_go_through_a_correspondence(scene, capsys):
    """A target whose polygons differ from the source's (one turned) is no longer refused: it is
    another mesh, transferred through a correspondence, and the report says so."""
    verts, faces = scene
    flipped = faces.copy()
    flipped[3] = flipped[3, ::-1]
    build_mesh_object("Flipped", verts[2, 0], flipped)
    assert bpy.ops.liedt.transfer_shape_keys(source_rest="SrcRest", target="Flipped") \
        == {"FINISHED"}
    assert "'Flipped': different mesh: transferred through a correspondence" \
        in capsys.readouterr().out


def test_relative_key_cycle(scene):
    keys = bpy.data.objects["SrcRest"].data.shape_keys.key_blocks
    keys["P1"].relative_key = keys["P3"]
    assert_cancelled(bpy.ops.liedt.transfer_shape_keys, "form a cycle",
                     source_rest="SrcRest", target="Target")


def test_object_in_edit_mode(scene):
    target = bpy.data.objects["Target"]
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        assert_cancelled(bpy.ops.liedt.transfer_pose,
                         "Target 'Target' is in Edit Mode: switch to Object Mode first", **POSE)
        assert_cancelled(bpy.ops.liedt.transfer_shape_keys, "Target 'Target' is in Edit Mode",
                         source_rest="SrcRest", target="Target")
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


def test_overwrite_refuses_a_non_mesh_object(scene):
    assert_cancelled(bpy.ops.liedt.transfer_pose,
                     "Output name 'Cam' belongs to a camera object, which Overwrite does not "
                     "replace", output_name="Cam", overwrite=True, **POSE)


@pytest.mark.parametrize("op", ["transfer_pose", "transfer_shape_keys"])
def test_strength_out_of_range_from_a_script(scene, op):
    """Scripts are not clamped silently: the core's range error is reported."""
    kwargs = POSE if op == "transfer_pose" else {"source_rest": "SrcRest", "target": "Target"}
    assert_cancelled(getattr(bpy.ops.liedt, op), "strength 5.0 is outside [-1, 2]", strength=5.0,
                     **kwargs)


def test_linked_target_is_not_changed(scene, tmp_path):
    target = bpy.data.objects["Target"]
    target.name = "LibBody"
    library_path = tmp_path / "library.blend"
    bpy.data.libraries.write(str(library_path), {target})
    target.name = "Target"
    with bpy.data.libraries.load(str(library_path), link=True) as (_source, linked):
        linked.objects = ["LibBody"]
    linked_body = linked.objects[0]
    assert linked_body.library is not None
    bpy.context.scene.collection.objects.link(linked_body)
    message = "Target 'LibBody' is linked from a library and cannot be changed"
    assert_cancelled(bpy.ops.liedt.transfer_pose, message,
                     **_replace(target="LibBody", output="SHAPE_KEY"))
    assert_cancelled(bpy.ops.liedt.transfer_shape_keys, message, source_rest="SrcRest",
                     target="LibBody")
    # A new object is a local copy: allowed.
    assert bpy.ops.liedt.transfer_pose(**_replace(target="LibBody"),
                                       output_name="Local") == {"FINISHED"}
    assert bpy.data.objects["Local"].library is None


def test_shape_key_outputs_refuse_a_target_sharing_the_source_mesh(scene):
    """Linked duplicates (Alt+D) share one mesh: keys written to the target would change the
    source, so both shape-key outputs cancel with nothing changed."""
    twin = bpy.data.objects.new("Twin", bpy.data.objects["SrcRest"].data)
    bpy.context.scene.collection.objects.link(twin)
    assert_cancelled(bpy.ops.liedt.transfer_shape_keys, "share the mesh", source_rest="SrcRest",
                     target="Twin", overwrite=True)
    assert_cancelled(bpy.ops.liedt.transfer_pose, "share the mesh", source_rest="SrcRest",
                     source_pose="SrcPose", target="Twin", output="SHAPE_KEY", output_name="x")
    # A new object is a copy: sharing is harmless there.
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Twin", output="NEW_OBJECT") == {"FINISHED"}


@pytest.mark.parametrize("operator, kwargs", [
    ("transfer_pose", POSE),
    ("transfer_shape_keys", {"source_rest": "SrcRest", "target": "Target"}),
])
def test_bad_thread_count_in_the_environment_is_one_error(scene, monkeypatch, operator, kwargs):
    monkeypatch.setenv("LIEDT_THREADS", "0")
    assert_cancelled(getattr(bpy.ops.liedt, operator),
                     "LIEDT_THREADS must be a positive whole number of threads, got '0'", **kwargs)


def test_a_non_finite_rest_names_its_object_among_several_targets(scene, anny_low):
    """A NaN or inf in one target's rest shape (which the core rejects too, naming only its
    array): the message names that target, whichever operator and however many targets, and
    nothing changed."""
    verts, faces = anny_low
    broken = verts[2, 0].copy()
    broken[5] = np.nan
    build_mesh_object("Broken", broken, faces)
    infinite = verts[2, 0].copy()
    infinite[0] = np.inf
    build_mesh_object("Infinite", infinite, faces)
    with pytest.raises(LiedtError, match="non-finite coordinate"):
        transfer(verts[0, 0], verts[0, 3], broken, faces)
    message = "Target 'Broken' has a NaN or infinite coordinate at vertex 5 of its rest shape"
    assert_cancelled(bpy.ops.liedt.transfer_pose, message, **_replace(target="Broken"))
    assert_cancelled(bpy.ops.liedt.transfer_pose, message, source_rest="SrcRest",
                     source_pose="SrcPose", targets="Target, Broken")
    assert_cancelled(bpy.ops.liedt.bake_animation, message, source_rest="SrcRest",
                     source_pose="SrcPose", targets="Target, Broken", frame_start=1, frame_end=1,
                     output="SHAPE_KEYS")
    assert_cancelled(bpy.ops.liedt.show_correspondence, message, source_rest="SrcRest",
                     target="Broken")
    assert_cancelled(bpy.ops.liedt.transfer_shape_keys,
                     "Target 'Infinite' has a NaN or infinite coordinate at vertex 0",
                     source_rest="SrcRest", target="Infinite")
