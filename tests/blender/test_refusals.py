# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""One table of refusals run against every operator that reads objects: each check of
``liedt_addon.blender.checks`` gives the same exact message from every operator, CANCELLED, and
``bpy.data`` (sources included) exactly as before."""

import re
from types import SimpleNamespace

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, data_snapshot

from liedt_addon.blender import checks


@pytest.fixture
def scene(addon, anny_low):
    verts, faces = anny_low
    rest = build_mesh_object("SrcRest", verts[0, 0], faces)
    build_mesh_object("SrcPose", verts[0, 3], faces)
    build_mesh_object("Target", verts[1, 0], faces)
    rest.shape_key_add(name="Basis", from_mix=False)
    key = rest.shape_key_add(name="P1", from_mix=False)
    key.data.foreach_set("co", verts[0, 1].astype(np.float32).ravel())
    build_mesh_object("Bigger", np.vstack([verts[2, 0], [[0.0, 0.0, 3.0]]]), faces)
    flipped = faces.copy()
    flipped[17] = flipped[17, ::-1]
    build_mesh_object("Flipped", verts[2, 0], flipped)
    build_mesh_object("Cloud", verts[2, 0], [])
    camera = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.scene.collection.objects.link(camera)
    return anny_low


# Each operator with valid inputs, and the keyword that names the object being checked ("role").
OPERATORS = {
    "transfer_pose": ({"source_rest": "SrcRest", "source_pose": "SrcPose", "target": "Target"},
                      "target", "Target"),
    "transfer_shape_keys": ({"source_rest": "SrcRest", "target": "Target"}, "target", "Target"),
    "bake_animation": ({"source_rest": "SrcRest", "source_pose": "SrcPose", "target": "Target",
                        "frame_start": 1, "frame_end": 2, "output": "SHAPE_KEYS"},
                       "target", "Target"),
    # Compare checks the reference against the result (here: the target as the result).
    "compare_reference": ({"result": "Target", "reference": "SrcRest"}, "reference",
                          "Reference"),
}

# refusal -> (object given in the role, message with {label} for the role's label)
REFUSALS = {
    "unknown object": ("Nope", "{label}: there is no object named 'Nope'"),
    "not a mesh": ("Cam", "{label} 'Cam' is not a mesh (it is a camera)"),
}

# Refusals whose message depends on the operator's other inputs: operator -> message.
# A target of another mesh is taken (through a correspondence): only Compare refuses one here;
# the source pose's topology is checked against the source rest (test_pose_topology_refusal).
TOPOLOGY_REFUSALS = {
    "vertex count": ("Bigger", {
        "compare_reference": "Vertex counts differ: reference 'Bigger' has 1230 vertices, result "
                             "'Target' has 1229",
    }),
    "polygons differ": ("Flipped", {
        "compare_reference": "Same vertex count but different polygons: polygon 17 of reference "
                             "'Flipped' differs from polygon 17 of result 'Target'",
    }),
    "same object": ("SrcRest", {
        "transfer_pose": "Source rest and target are the same object 'SrcRest'",
        "transfer_shape_keys": "Source rest and target are the same object 'SrcRest'",
        "bake_animation": "Source rest and target are the same object 'SrcRest'",
        "compare_reference": None,  # the reference is SrcRest already: see below
    }),
}

CASES = [(op, refusal) for op in OPERATORS for refusal in REFUSALS] + [
    (op, refusal) for refusal, (_obj, messages) in TOPOLOGY_REFUSALS.items()
    for op, message in messages.items() if message is not None]


def assert_cancelled(op_name, message, **kwargs):
    before = data_snapshot()
    with pytest.raises(RuntimeError, match=re.escape(message)) as error:
        getattr(bpy.ops.liedt, op_name)(**kwargs)
    assert str(error.value).strip() == f"Error: {message}"  # exactly this message, nothing more
    assert data_snapshot() == before


@pytest.mark.parametrize("op_name, refusal", CASES)
def test_refusal(scene, op_name, refusal):
    kwargs, role, label = OPERATORS[op_name]
    if refusal in REFUSALS:
        obj, message = REFUSALS[refusal]
        message = message.format(label=label)
    else:
        obj, messages = TOPOLOGY_REFUSALS[refusal]
        message = messages[op_name]
    assert_cancelled(op_name, message, **{**kwargs, role: obj})


# The source pose (Transfer Pose) or animated source (Bake) must have the source rest's mesh.
POSE_TOPOLOGY_REFUSALS = {
    ("transfer_pose", "Bigger"): "Vertex counts differ: source pose 'Bigger' has 1230 vertices, "
                                 "source rest 'SrcRest' has 1229",
    ("transfer_pose", "Flipped"): "Same vertex count but different polygons: polygon 17 of "
                                  "source pose 'Flipped' differs from polygon 17 of source rest "
                                  "'SrcRest'",
    ("bake_animation", "Bigger"): "Vertex counts differ: animated source 'Bigger' has 1230 "
                                  "vertices, source rest 'SrcRest' has 1229",
    ("bake_animation", "Flipped"): "Same vertex count but different polygons: polygon 17 of "
                                   "animated source 'Flipped' differs from polygon 17 of source "
                                   "rest 'SrcRest'",
}


@pytest.mark.parametrize("op_name, pose", sorted(POSE_TOPOLOGY_REFUSALS))
def test_pose_topology_refusal(scene, op_name, pose):
    kwargs, _role, _label = OPERATORS[op_name]
    assert_cancelled(op_name, POSE_TOPOLOGY_REFUSALS[op_name, pose],
                     **{**kwargs, "source_pose": pose})


def test_compare_same_object(scene):
    assert_cancelled("compare_reference", "Result and reference are the same object 'Target'",
                     result="Target", reference="Target")


@pytest.mark.parametrize("op_name", ["transfer_pose", "transfer_shape_keys", "bake_animation"])
def test_target_without_faces(scene, op_name):
    kwargs, role, _label = OPERATORS[op_name]
    # Compare reads the faceless mesh as the result: same check, same message.
    assert_cancelled(op_name, "'Cloud' has no faces: deformation transfer needs a surface",
                     **{**kwargs, role: "Cloud"})


def test_compare_result_without_faces(scene):
    build_mesh_object("Cloud2", scene[0][2, 0], [])
    assert_cancelled("compare_reference",
                     "'Cloud' has no faces: deformation transfer needs a surface",
                     result="Cloud", reference="Cloud2")


@pytest.mark.parametrize("op_name", ["transfer_pose", "transfer_shape_keys", "bake_animation"])
def test_missing_mask_group(scene, op_name):
    kwargs, _role, _label = OPERATORS[op_name]
    assert_cancelled(op_name, "Target 'Target' has no vertex group 'leg' (mask)",
                     **kwargs, mask_vertex_group="leg")


@pytest.mark.parametrize("op_name", sorted(OPERATORS))
def test_edit_mode(scene, op_name):
    kwargs, _role, _label = OPERATORS[op_name]
    label = "Result" if op_name == "compare_reference" else "Target"
    target = bpy.data.objects["Target"]
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        assert_cancelled(op_name, f"{label} 'Target' is in Edit Mode: switch to Object Mode first",
                         **kwargs)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


def test_poll_reports_the_check_message():
    messages = []
    cls = SimpleNamespace(poll_message_set=messages.append)
    assert not checks.poll_check(cls, SimpleNamespace(scene=None), checks.has_scene)
    assert messages == ["liedt needs a scene"]
    assert checks.poll_check(cls, SimpleNamespace(scene=object(), view_layer=object()),
                             checks.has_scene, checks.has_view_layer)
    assert messages == ["liedt needs a scene"]


def test_linked_name_is_accepted_by_every_resolver(scene, tmp_path):
    """"Name [library.blend]" names a linked object shadowed by a local one of the same name."""
    target = bpy.data.objects["Target"]
    library = tmp_path / "lib.blend"
    bpy.data.libraries.write(str(library), {target})
    with bpy.data.libraries.load(str(library), link=True) as (_source, linked):
        linked.objects = ["Target"]
    linked_target = linked.objects[0]
    assert linked_target.name_full == "Target [lib.blend]"
    assert checks.find_object("Target [lib.blend]") == linked_target
    assert checks.find_object("Target") == target
    # A linked target cannot take shape keys: every shape-key output refuses it by its name.
    message = "Target 'Target' is linked from a library and cannot be changed"
    assert_cancelled("transfer_shape_keys", message, source_rest="SrcRest",
                     target="Target [lib.blend]")
    assert_cancelled("transfer_pose", message, source_rest="SrcRest", source_pose="SrcPose",
                     target="Target [lib.blend]", output="SHAPE_KEY")
    assert_cancelled("compare_reference",
                     "Result 'Target' is linked from a library and cannot be changed",
                     result="Target [lib.blend]", reference="SrcRest")
