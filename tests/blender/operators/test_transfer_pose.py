# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""liedt.transfer_pose on the Anny bodies: results equal the core's, outputs keep what they must."""

import bpy
import numpy as np
import pytest
from bpy_helpers import DefaultTransfer as Transfer  # the operators' defaults
from bpy_helpers import build_mesh_object, data_snapshot, key_co, positions_of
from bpy_helpers import default_transfer as transfer  # the operators' defaults
from rig_scene import add_keys

ATOL = 2e-6  # float32 storage of metre-scale coordinates


@pytest.fixture
def bodies(addon, anny_low):
    """Source rest (subject 0, rest), source pose (subject 0, pose 3), target (subject 1, rest)."""
    verts, faces = anny_low
    rest = build_mesh_object("SrcRest", verts[0, 0], faces)
    pose = build_mesh_object("SrcPose", verts[0, 3], faces)
    target = build_mesh_object("Target", verts[1, 0], faces)
    return rest, pose, target


def expected(anny_low, pose_index=3, **kwargs):
    verts, faces = anny_low
    return transfer(verts[0, 0], verts[0, pose_index], verts[1, 0], faces, **kwargs)


@pytest.mark.parametrize("method", ["LIE", "SUMNER", "OFFSET"])
def test_new_object_equals_core(bodies, anny_low, method):
    _rest, _pose, target = bodies
    before = {o.name: positions_of(o) for o in bodies}
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target", method=method) == {"FINISHED"}
    # Exactly one object and one mesh more, nothing else.
    assert (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.shape_keys)) == (4, 4, 0)
    result = bpy.data.objects["Target_SrcPose"]
    want = expected(anny_low, method=method.lower())
    np.testing.assert_allclose(positions_of(result), want, atol=ATOL, rtol=0)
    # Inputs untouched.
    for obj in bodies:
        np.testing.assert_array_equal(positions_of(obj), before[obj.name])
    assert target.data.shape_keys is None


@pytest.mark.parametrize("method", ["LIE", "SUMNER"])
def test_joint_aware_off_is_the_core_with_one_factorisation(bodies, anny_low, method):
    """Joint-Aware off gives the core's non-adaptive transfer, on (the default) the adaptive one,
    and the two differ (the option is not ignored)."""
    for joint_aware, name in ((False, "off"), (True, "on")):
        assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                           target="Target", method=method, output_name=name,
                                           joint_aware=joint_aware) == {"FINISHED"}
    off, on = (positions_of(bpy.data.objects[name]) for name in ("off", "on"))
    np.testing.assert_allclose(off, expected(anny_low, method=method.lower(), adaptive=False),
                               atol=ATOL, rtol=0)
    np.testing.assert_allclose(on, expected(anny_low, method=method.lower()), atol=ATOL, rtol=0)
    assert np.abs(on - off).max() > 100 * ATOL


def test_methods_differ(bodies, anny_low):
    """Guards against the method option being ignored: the three results are distinct."""
    results = []
    for method in ("LIE", "SUMNER", "OFFSET"):
        bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                    target="Target", method=method, output_name=method)
        results.append(positions_of(bpy.data.objects[method]))
    assert np.abs(results[0] - results[1]).max() > 1e-4
    assert np.abs(results[0] - results[2]).max() > 1e-3


def test_new_object_keeps_target_attributes(bodies, anny_low):
    _rest, _pose, target = bodies
    material = bpy.data.materials.new("Skin")
    target.data.materials.append(material)
    uv = target.data.uv_layers.new(name="UVMap")
    uv_values = np.random.default_rng(0).random(len(uv.data) * 2).astype(np.float32)
    uv.data.foreach_set("uv", uv_values)
    colour = target.data.attributes.new("tint", "FLOAT", "POINT")
    colour.data.foreach_set("value", np.arange(len(target.data.vertices), dtype=np.float32))
    for polygon in target.data.polygons:
        polygon.use_smooth = True
    target.location = (1.0, 2.0, 3.0)
    target.rotation_euler = (0.1, 0.2, 0.3)
    target.scale = (1.5, 1.5, 1.5)
    characters = bpy.data.collections.new("Characters")
    bpy.context.scene.collection.children.link(characters)
    characters.objects.link(target)
    bpy.context.scene.collection.objects.unlink(target)
    target.vertex_groups.new(name="arm")
    target.modifiers.new("Smooth", "SMOOTH")
    bpy.context.view_layer.update()
    target.select_set(True)

    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target",
                                output_name="Posed")
    new = bpy.data.objects["Posed"]
    assert new.data != target.data and new.data.users == 1
    np.testing.assert_allclose(positions_of(new), expected(anny_low), atol=ATOL, rtol=0)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(np.array(new.matrix_world), np.array(target.matrix_world),
                               atol=1e-6)
    assert [m.name for m in new.data.materials] == ["Skin"]
    assert new.data.uv_layers.active.name == "UVMap"
    got_uv = np.empty(len(uv_values), dtype=np.float32)
    new.data.uv_layers["UVMap"].data.foreach_get("uv", got_uv)
    np.testing.assert_array_equal(got_uv, uv_values)
    got_tint = np.empty(len(new.data.vertices), dtype=np.float32)
    new.data.attributes["tint"].data.foreach_get("value", got_tint)
    np.testing.assert_array_equal(got_tint, np.arange(len(new.data.vertices)))
    assert all(p.use_smooth for p in new.data.polygons)
    assert [c.name for c in new.users_collection] == ["Characters"]
    assert [g.name for g in new.vertex_groups] == ["arm"]
    assert [m.type for m in new.modifiers] == ["SMOOTH"]
    # The new object becomes the selected, active one.
    assert bpy.context.view_layer.objects.active == new
    assert new.select_get() and not target.select_get()


def test_new_object_from_target_with_shape_keys_drops_them(bodies, anny_low):
    """The target's keys are rest-pose shapes; kept on the posed copy they would undo the pose."""
    _rest, _pose, target = bodies
    target.shape_key_add(name="Basis")
    target.shape_key_add(name="Smile")
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target")
    new = bpy.data.objects["Target_SrcPose"]
    assert new.data.shape_keys is None
    assert len(bpy.data.shape_keys) == 1  # no orphan copy of the target's keys left behind
    assert [k.name for k in target.data.shape_keys.key_blocks] == ["Basis", "Smile"]
    np.testing.assert_allclose(positions_of(new), expected(anny_low), atol=ATOL, rtol=0)


def test_shape_key_output_value_zero_with_basis(bodies, anny_low):
    _rest, _pose, target = bodies
    target_rest = positions_of(target)
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target",
                                output="SHAPE_KEY", output_name="pose3")
    blocks = target.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "pose3"]
    np.testing.assert_array_equal(key_co(blocks["Basis"]), target_rest)
    assert blocks["pose3"].value == 0.0
    assert blocks["pose3"].relative_key == blocks["Basis"]
    np.testing.assert_allclose(key_co(blocks["pose3"]), expected(anny_low), atol=ATOL, rtol=0)
    # No new object, and the displayed shape is still the rest (value 0).
    assert len(bpy.data.objects) == 3
    assert "Target_SrcPose" not in bpy.data.objects


def test_shape_key_output_overwrite_replaces_in_place(bodies, anny_low):
    _rest, _pose, target = bodies
    target.shape_key_add(name="Basis")
    target.shape_key_add(name="pose").value = 0.25
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target",
                                output="SHAPE_KEY", output_name="pose", overwrite=True)
    blocks = target.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "pose"]
    assert blocks["pose"].value == 0.25  # the replaced key keeps its settings
    np.testing.assert_allclose(key_co(blocks["pose"]), expected(anny_low), atol=ATOL, rtol=0)


def test_new_object_overwrite_replaces_previous_result(bodies, anny_low):
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target",
                                output_name="Posed", strength=0.3)
    n_objects, n_meshes = len(bpy.data.objects), len(bpy.data.meshes)
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target",
                                output_name="Posed", overwrite=True)
    assert (len(bpy.data.objects), len(bpy.data.meshes)) == (n_objects, n_meshes)
    np.testing.assert_allclose(positions_of(bpy.data.objects["Posed"]), expected(anny_low),
                               atol=ATOL, rtol=0)


def test_derived_shape_key_name_is_made_unique(bodies, anny_low):
    _rest, _pose, target = bodies
    for _ in range(2):
        bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                    target="Target", output="SHAPE_KEY")
    assert [k.name for k in target.data.shape_keys.key_blocks] == ["Basis", "SrcPose",
                                                                   "SrcPose.001"]


def test_source_pose_as_shape_key_of_source_rest(bodies, anny_low):
    verts, _faces = anny_low
    rest, _pose, _target = bodies
    add_keys(rest, {"P5": verts[0, 5]})
    source_before = data_snapshot()
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_shape_key="P5", target="Target")
    new = bpy.data.objects["Target_P5"]
    np.testing.assert_allclose(positions_of(new), expected(anny_low, 5), atol=ATOL, rtol=0)
    after = data_snapshot()
    assert after["key:SrcRest:P5"] == source_before["key:SrcRest:P5"]


def test_strength_and_mask(bodies, anny_low):
    verts, _faces = anny_low
    _rest, _pose, target = bodies
    group = target.vertex_groups.new(name="upper")
    z = verts[1, 0, :, 2]
    weights = np.clip((z - z.min()) / (z.max() - z.min()), 0, 1).round(3)
    for w in np.unique(weights[weights > 0]):
        group.add(np.flatnonzero(weights == w).tolist(), float(w), "REPLACE")
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target",
                                strength=0.6, mask_vertex_group="upper", output_name="masked")
    want = expected(anny_low, strength=0.6, weights=weights)
    np.testing.assert_allclose(positions_of(bpy.data.objects["masked"]), want, atol=ATOL, rtol=0)
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target",
                                strength=1.8, output_name="strong")
    np.testing.assert_allclose(positions_of(bpy.data.objects["strong"]),
                               expected(anny_low, strength=1.8), atol=ATOL, rtol=0)


def test_use_modifiers_reads_evaluated_source_pose(bodies, anny_low):
    """Same object as rest and pose: rest is the undeformed mesh, pose its evaluated state (here a
    shape key mixed in at 1.0, as an armature or any modifier would deform it)."""
    verts, _faces = anny_low
    rest, _pose, _target = bodies
    add_keys(rest, {"P4": verts[0, 4]}).key_blocks["P4"].value = 1.0
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcRest", target="Target",
                                use_modifiers=True, output_name="evaluated")
    np.testing.assert_allclose(positions_of(bpy.data.objects["evaluated"]),
                               expected(anny_low, 4), atol=ATOL, rtol=0)


def test_use_modifiers_with_armature(bodies, anny_low):
    """A separate source pose object bent by an armature: the pose read is the evaluated mesh."""
    verts, faces = anny_low
    rest, pose, _target = bodies
    pose.data = rest.data.copy()  # undeformed copy of the rest, posed only by the armature
    armature = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", armature)
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    bone = armature.edit_bones.new("spine")
    bone.head, bone.tail = (0.0, 0.0, 0.9), (0.0, 0.0, 1.4)
    bpy.ops.object.mode_set(mode="OBJECT")
    upper = np.flatnonzero(verts[0, 0, :, 2] > 0.9).tolist()
    pose.vertex_groups.new(name="spine").add(upper, 1.0, "REPLACE")
    pose.modifiers.new("Armature", "ARMATURE").object = rig
    angle = 0.4
    rig.pose.bones["spine"].rotation_mode = "XYZ"
    rig.pose.bones["spine"].rotation_euler = (angle, 0.0, 0.0)
    bpy.context.view_layer.update()

    # Expected pose computed here: rotation of the upper body about the bone head (bone along +Z,
    # so its local X is world X).
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    head = np.array([0.0, 0.0, 0.9])
    posed = verts[0, 0].astype(np.float64).copy()
    posed[upper] = (posed[upper] - head) @ rotation.T + head

    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target",
                                use_modifiers=True, output_name="bent")
    want = transfer(verts[0, 0], posed, verts[1, 0], faces)
    np.testing.assert_allclose(positions_of(bpy.data.objects["bent"]), want, atol=2e-5, rtol=0)
    # Without use_modifiers the undeformed pose mesh equals the rest: the target comes back as is.
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target",
                                use_modifiers=False, output_name="plain")
    np.testing.assert_allclose(positions_of(bpy.data.objects["plain"]), verts[1, 0], atol=ATOL,
                               rtol=0)


def test_panel_settings_are_used_when_operator_options_are_unset(bodies, anny_low, addon):
    rest, pose, target = bodies
    addon.source_rest, addon.source_pose, addon.target = rest, pose, target
    addon.method = "SUMNER"
    addon.strength = 0.5
    addon.output = "SHAPE_KEY"
    addon.output_name = "from_panel"
    assert bpy.ops.liedt.transfer_pose() == {"FINISHED"}
    key = target.data.shape_keys.key_blocks["from_panel"]
    np.testing.assert_allclose(key_co(key), expected(anny_low, method="sumner", strength=0.5),
                               atol=ATOL, rtol=0)
    # An operator option that is set wins over the panel.
    bpy.ops.liedt.transfer_pose(method="LIE", strength=1.0, output="NEW_OBJECT",
                                output_name="explicit")
    np.testing.assert_allclose(positions_of(bpy.data.objects["explicit"]), expected(anny_low),
                               atol=ATOL, rtol=0)


def test_panel_shape_key_pose_type(bodies, anny_low, addon):
    verts, _faces = anny_low
    rest, _pose, target = bodies
    add_keys(rest, {"P6": verts[0, 6]})
    addon.source_rest, addon.target = rest, target
    addon.source_pose_type = "SHAPE_KEY"
    addon.source_shape_key = "P6"
    bpy.ops.liedt.transfer_pose()
    np.testing.assert_allclose(positions_of(bpy.data.objects["Target_P6"]),
                               expected(anny_low, 6), atol=ATOL, rtol=0)


def test_full_body_four_components(addon, anny_full):
    """The 13.7k-vertex body has four closed components; the operator must match the core."""
    verts, faces = anny_full
    build_mesh_object("A", verts[2, 0], faces)
    build_mesh_object("A7", verts[2, 7], faces)
    build_mesh_object("B", verts[4, 0], faces)
    bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A7", target="B",
                                output="SHAPE_KEY", output_name="p7")
    got = key_co(bpy.data.objects["B"].data.shape_keys.key_blocks["p7"])
    want = Transfer(verts[2, 0], verts[4, 0], faces)(verts[2, 7])
    np.testing.assert_allclose(got, want, atol=ATOL, rtol=0)


def test_background_progress_lines(bodies, capfd):
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Target")
    out = capfd.readouterr().out
    assert "liedt: transfer pose: 0/2" in out and "liedt: transfer pose: 2/2" in out


def test_derived_name_equal_to_the_reference_key_is_made_unique(bodies, anny_low):
    """The source's own 'Basis' picked as the pose: identity transfer, key 'Basis.001'."""
    rest, _pose, target = bodies
    rest.shape_key_add(name="Basis")
    target.shape_key_add(name="Basis")
    bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_shape_key="Basis", target="Target",
                                output="SHAPE_KEY")
    blocks = target.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "Basis.001"]
    np.testing.assert_allclose(key_co(blocks["Basis.001"]), anny_low[0][1, 0], atol=ATOL, rtol=0)


def test_pose_from_a_key_relative_to_another_key_is_what_blender_shows(bodies, anny_low):
    """Blender displays a key relative to another key as reference + (key - relative key) at
    value 1; that is the pose transferred."""
    verts, faces = anny_low
    rest, _pose, target = bodies
    rest.shape_key_add(name="Basis", from_mix=False)
    for name, pose in (("A", 2), ("B", 5)):
        key = rest.shape_key_add(name=name, from_mix=False)
        key.data.foreach_set("co", verts[0, pose].astype(np.float32).ravel())
    keys = rest.data.shape_keys.key_blocks
    keys["B"].relative_key = keys["A"]
    assert bpy.ops.liedt.transfer_pose(source_rest=rest.name, source_shape_key="B",
                                       target=target.name, output="NEW_OBJECT",
                                       output_name="out") == {"FINISHED"}
    shown = verts[0, 0].astype(np.float64) + (verts[0, 5].astype(np.float64)
                                              - verts[0, 2].astype(np.float64))
    expected = transfer(verts[0, 0], shown, verts[1, 0], faces)
    np.testing.assert_allclose(positions_of(bpy.data.objects["out"]), expected, atol=2e-5)


def test_joint_aware_on_a_large_target_says_what_it_costs(bodies, monkeypatch, capfd):
    # The 2.4k-triangle body stands in for a large one (the threshold lowered): with Joint-Aware
    # the report says the factorisation ran per pose and what is faster; without it, nothing.
    from liedt_addon.blender import checks

    monkeypatch.setattr(checks, "JOINT_AWARE_SLOW_TRIANGLES", 1000)
    n_triangles = len(bodies[2].data.polygons)  # a triangle mesh
    capfd.readouterr()
    for joint_aware, name in ((True, "on"), (False, "off")):
        assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                           target="Target", output_name=name,
                                           joint_aware=joint_aware) == {"FINISHED"}
        out = capfd.readouterr().out
        warned = (f"Joint-Aware corrected the {n_triangles:,}-triangle result of 'Target' "
                  "for the pose") in out
        assert warned == joint_aware, out
    monkeypatch.setattr(checks, "JOINT_AWARE_SLOW_TRIANGLES", n_triangles + 1)
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target", output_name="small") == {"FINISHED"}
    assert "Joint-Aware corrected" not in capfd.readouterr().out
