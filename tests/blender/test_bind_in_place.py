# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Correspondence "Bind in Place": a garment placed on the source follows it through every operator
that takes a target, with the engine's result (a direct core call bound in place), a report that
says so, the live preview showing what Transfer Pose writes, a fitted correspondence of the same
meshes kept apart from it, and a target off the source refused with nothing created."""

import re

import bpy
import numpy as np
import pytest
from bpy_helpers import (
    animate_by_shape_key,
    build_mesh_object,
    data_snapshot,
    key_co,
    positions_of,
    shirt,
)

from liedt_addon import core
from liedt_addon.blender import mesh_io, transfer_cache

ATOL = 1e-5  # float32 storage of the results
IN_PLACE_INFO = re.compile(r"'Shirt': different mesh: transferred through a correspondence "
                           r"bound in \d+\.\d\d s( \(reused\))?, mean distance \d+\.\d\d mm; "
                           r"bound in place on the source, not fitted")


@pytest.fixture
def scene(addon, anny_low):
    verts, faces = anny_low
    build_mesh_object("SrcRest", verts[0, 0], faces)
    build_mesh_object("SrcPose", verts[0, 3], faces)
    build_mesh_object("Shirt", *shirt(verts[0, 0].astype(np.float64), faces.astype(np.int64)))
    transfer_cache.clear()
    return verts, faces


def engine(poses, **kwargs):
    """The engine's transfer of ``poses`` onto the shirt bound in place, called directly."""
    source, target = bpy.data.objects["SrcRest"], bpy.data.objects["Shirt"]
    source_topo, target_topo = (mesh_io.mesh_topology(o.data) for o in (source, target))
    source_rest = mesh_io.rest_positions(source).astype(np.float64)
    target_rest = mesh_io.rest_positions(target).astype(np.float64)
    meshes = (source_rest, mesh_io.triangulate(source_topo, source_rest), target_rest,
              mesh_io.triangulate(target_topo, target_rest))
    transfer = core.CrossTopologyTransfer(*meshes, adaptive=kwargs.pop("adaptive", True),
                                          correspondence=core.correspond(*meshes, in_place=True))
    return transfer(np.asarray(poses, np.float64), **kwargs)


def test_a_garment_bound_in_place_follows_the_body(scene, capsys):
    """The shirt follows the posed body within 1.2 mm of the same shirt built on it; fitted as
    another character it is refused, the message naming binding in place."""
    verts, faces = scene
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="No correspondence from source rest 'SrcRest' onto "
                       "target 'Shirt' .*can be bound in place instead of fitted"):
        bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Shirt",
                                    correspondence="FIT")
    assert data_snapshot() == before
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Shirt", output_name="posed",
                                       correspondence="IN_PLACE") == {"FINISHED"}
    assert IN_PLACE_INFO.search(capsys.readouterr().out)
    result = positions_of(bpy.data.objects["posed"])
    np.testing.assert_allclose(result, engine(verts[0, 3]), atol=ATOL)
    truth, _ = shirt(verts[0, 0].astype(np.float64), faces.astype(np.int64),
                     verts[0, 3].astype(np.float64))
    assert core.metrics.rigid_error(result, truth) < 2e-3
    # Its look in the viewport says how it was made; the fitted one is its own cache entry
    # (refused, as above: not the bound one reused).
    assert bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target="Shirt",
                                             correspondence="IN_PLACE") == {"FINISHED"}
    assert "bound in place on the source, not fitted" in capsys.readouterr().out
    summary = bpy.data.objects["Shirt"]["liedt_correspondence"]
    assert bool(summary["in_place"]) and not bool(summary["same_surface"])
    assert 15.0 < summary["mean_mm"] < 25.0  # 2 cm off a coarse body's surface
    with pytest.raises(RuntimeError, match="not two whole characters"):
        bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target="Shirt",
                                          correspondence="FIT")


def test_the_panel_setting_reaches_shape_keys_bake_and_the_live_preview(scene, tmp_path, capsys):
    verts, faces = scene
    settings = bpy.context.scene.liedt
    settings.source_rest = bpy.data.objects["SrcRest"]
    settings.target = bpy.data.objects["Shirt"]
    settings.correspondence = "IN_PLACE"
    rest = bpy.data.objects["SrcRest"]
    rest.shape_key_add(name="Basis", from_mix=False)
    key = rest.shape_key_add(name="P1", from_mix=False)
    key.points.foreach_set("co", verts[0, 5].astype(np.float32).ravel())
    assert bpy.ops.liedt.transfer_shape_keys() == {"FINISHED"}
    assert IN_PLACE_INFO.search(capsys.readouterr().out)
    shirt_obj = bpy.data.objects["Shirt"]
    np.testing.assert_allclose(key_co(shirt_obj.data.shape_keys.key_blocks["P1"]),
                               engine(verts[0, 5]), atol=ATOL)
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (3, 1.0)))
    path = tmp_path / "shirt.pc2"
    assert bpy.ops.liedt.bake_animation(source_pose="Anim", frame_start=2, frame_end=2,
                                        filepath=str(path)) == {"FINISHED"}
    assert IN_PLACE_INFO.search(capsys.readouterr().out)
    bpy.context.scene.frame_set(2)
    posed = mesh_io.read_positions(anim.evaluated_get(bpy.context.evaluated_depsgraph_get()).data)
    want = engine(posed)
    np.testing.assert_allclose(core.pc2.read_pc2(path)[0][0], want, atol=ATOL)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.liedt.live_preview(source_pose="Anim", action="ON") == {"FINISHED"}
    assert IN_PLACE_INFO.search(capsys.readouterr().out)
    settings.correspondence = "FIT"  # the running preview keeps how it started
    bpy.context.scene.frame_set(2)
    np.testing.assert_allclose(key_co(shirt_obj.data.shape_keys.key_blocks["liedt preview"]),
                               want, atol=ATOL)
    assert bpy.ops.liedt.live_preview(action="OFF") == {"FINISHED"}


def test_a_target_off_the_source_is_one_error_with_nothing_created(scene):
    shirt_obj = bpy.data.objects["Shirt"]
    for v in shirt_obj.data.vertices:
        v.co.x += 1.0
    before = data_snapshot()
    with pytest.raises(RuntimeError) as error:
        bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Shirt",
                                    correspondence="IN_PLACE")
    lines = [line for line in str(error.value).splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in lines[0]
    assert "the target is not placed on the source" in lines[0]
    assert data_snapshot() == before


def test_bound_where_it_is_placed_whatever_the_objects_origins(scene, capsys):
    """The shirt's object moved and turned, its mesh moved back so that it is where it was in the
    scene (a garment with its own origin); the body's object moved too: bound in place it gives
    the same result in the scene as with both at the origin, written in its own local frame."""
    from mathutils import Matrix

    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Shirt", output_name="at_origin",
                                       correspondence="IN_PLACE") == {"FINISHED"}
    at_origin = positions_of(bpy.data.objects["at_origin"])
    shirt_obj, body = bpy.data.objects["Shirt"], bpy.data.objects["SrcRest"]
    move = Matrix.Translation((0.3, -0.2, 1.0)) @ Matrix.Rotation(0.7, 4, "Z")
    shirt_obj.data.transform(move.inverted())
    shirt_obj.matrix_world = move
    lift = Matrix.Translation((0.0, 0.0, 0.5))
    for obj in (body, bpy.data.objects["SrcPose"]):
        obj.data.transform(lift.inverted())
        obj.matrix_world = lift
    bpy.context.view_layer.update()
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Shirt", output_name="moved",
                                       correspondence="IN_PLACE") == {"FINISHED"}
    capsys.readouterr()
    moved = bpy.data.objects["moved"]
    world = positions_of(moved) @ np.array(move)[:3, :3].T + np.array(move)[:3, 3]
    np.testing.assert_allclose(world, at_origin, atol=1e-5)


def test_the_live_preview_notices_the_garment_moved_on_the_body(scene):
    """Bound in place, where the shirt sits on the body is an input: moving its object re-binds
    the running preview on the next frame (as Transfer Pose would bind it now), not the old
    placement's result."""
    from mathutils import Matrix

    verts, faces = scene
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (3, 1.0)))
    assert bpy.ops.liedt.live_preview(source_rest="SrcRest", source_pose="Anim", target="Shirt",
                                      correspondence="IN_PLACE", action="ON") == {"FINISHED"}
    shirt_obj = bpy.data.objects["Shirt"]
    bpy.context.scene.frame_set(2)
    shirt_obj.matrix_world = Matrix.Translation((0.0, 0.01, 0.0))  # 1 cm further out
    bpy.context.view_layer.update()
    bpy.context.scene.frame_set(3)
    posed = mesh_io.read_positions(anim.evaluated_get(bpy.context.evaluated_depsgraph_get()).data)
    shown = key_co(shirt_obj.data.shape_keys.key_blocks["liedt preview"])
    build_mesh_object("Pose3", posed, faces)
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="Pose3",
                                       target="Shirt", output_name="now",
                                       correspondence="IN_PLACE") == {"FINISHED"}
    np.testing.assert_allclose(shown, positions_of(bpy.data.objects["now"]), atol=ATOL)
    # Not the old placement's binding (the engine on the shirt's local rest, where it was).
    assert np.abs(shown - engine(posed)).max() > 1e-3
    assert bpy.ops.liedt.live_preview(target="Shirt", action="OFF") == {"FINISHED"}


def shirt_on_walking_body(verts, faces, last):
    """"Anim" deforms to pose 3 and walks 1 m along X over frames 1..``last``, the shirt parented
    to it (the source rest stays put); the scene at frame 1. Returns the shirt."""
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (last, 1.0)))
    for frame, x in ((1, 0.0), (last, 1.0)):
        anim.location.x = x
        anim.keyframe_insert("location", frame=frame)
    shirt_obj = bpy.data.objects["Shirt"]
    shirt_obj.parent = anim
    bpy.context.scene.frame_set(1)
    return shirt_obj


def test_a_garment_parented_to_the_walking_body_is_previewed_as_baked(scene, tmp_path):
    """The shirt parented to the animated body, which walks 1 m while it deforms (the source rest
    stays put): the bake binds it once, and the live preview shows the bake's frames, binding once
    too (its placement moves with the parent, not by the user)."""
    from liedt_addon.core import pc2

    shirt_obj = shirt_on_walking_body(*scene, last=4)
    path = tmp_path / "shirt.pc2"
    assert bpy.ops.liedt.bake_animation(source_rest="SrcRest", source_pose="Anim",
                                        target="Shirt", frame_start=1, frame_end=4,
                                        filepath=str(path), correspondence="IN_PLACE") \
        == {"FINISHED"}
    baked = pc2.read_pc2(path)[0]
    shirt_obj.modifiers.remove(shirt_obj.modifiers[0])
    assert bpy.ops.liedt.live_preview(source_rest="SrcRest", source_pose="Anim", target="Shirt",
                                      correspondence="IN_PLACE", action="ON") == {"FINISHED"}
    entries = transfer_cache.size()
    for frame in (2, 3, 4):
        bpy.context.scene.frame_set(frame)
        shown = key_co(shirt_obj.data.shape_keys.key_blocks["liedt preview"])
        np.testing.assert_allclose(shown, baked[frame - 1], atol=ATOL)
    assert transfer_cache.size() == entries  # bound and factorised once
    assert bpy.ops.liedt.live_preview(target="Shirt", action="OFF") == {"FINISHED"}


def test_carry_moves_a_garment_bound_in_place_with_the_body(scene, tmp_path):
    """Object Motion: Carry. The body's object travels 1 m and turns a quarter about its own
    origin; the shirt bound in place (its object with an origin of its own) moves exactly with it,
    as a garment on the body (not by the size ratio and about its own origin, as another
    character beside the source would)."""
    from mathutils import Matrix

    from liedt_addon.core import pc2

    verts, faces = scene
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    shirt_obj = bpy.data.objects["Shirt"]
    own = Matrix.Translation((0.3, 0.0, 1.0))
    shirt_obj.data.transform(own.inverted())
    shirt_obj.matrix_world = own
    for frame, (x, turn) in ((1, (0.0, 0.0)), (3, (1.0, np.pi / 2))):
        anim.location.x, anim.rotation_euler.z = x, turn
        anim.keyframe_insert("location", frame=frame)
        anim.keyframe_insert("rotation_euler", frame=frame)
    bpy.context.scene.frame_set(1)
    path = tmp_path / "shirt.pc2"
    assert bpy.ops.liedt.bake_animation(source_rest="SrcRest", source_pose="Anim",
                                        target="Shirt", frame_start=1, frame_end=3,
                                        filepath=str(path), correspondence="IN_PLACE",
                                        object_motion="CARRY") == {"FINISHED"}
    last = pc2.read_pc2(path)[0][2].astype(np.float64)
    rest_world = positions_of(shirt_obj) + np.array(own)[:3, 3]
    moved = Matrix.Translation((1.0, 0.0, 0.0)) @ Matrix.Rotation(np.pi / 2, 4, "Z")
    want_world = rest_world @ np.array(moved)[:3, :3].T + np.array(moved)[:3, 3]
    # The body is not deformed: the shirt's rest, moved as the body moved (its local frame).
    np.testing.assert_allclose(last + np.array(own)[:3, 3], want_world, atol=1e-4)


def test_object_motion_is_not_added_to_a_garment_its_parent_moves(scene, tmp_path, capsys):
    """The shirt parented to the walking body moves with it already: Object Motion: Carry adds
    nothing more (it moved it twice), and Report does not warn that the motion is lost."""
    from liedt_addon.core import pc2

    shirt_obj = shirt_on_walking_body(*scene, last=3)
    baked = {}
    for motion in ("REPORT", "CARRY"):
        path = tmp_path / f"{motion}.pc2"
        assert bpy.ops.liedt.bake_animation(source_rest="SrcRest", source_pose="Anim",
                                            target="Shirt", frame_start=1, frame_end=3,
                                            filepath=str(path), correspondence="IN_PLACE",
                                            object_motion=motion, overwrite=True) \
            == {"FINISHED"}
        assert "over the bake as an object" not in capsys.readouterr().out
        baked[motion] = pc2.read_pc2(path)[0]
    np.testing.assert_allclose(baked["CARRY"], baked["REPORT"], atol=ATOL)
    # Unparented, the same walk is reported, and carried.
    shirt_obj.parent = None
    assert bpy.ops.liedt.bake_animation(source_rest="SrcRest", source_pose="Anim",
                                        target="Shirt", frame_start=1, frame_end=3,
                                        filepath=str(tmp_path / "alone.pc2"),
                                        correspondence="IN_PLACE", overwrite=True) == {"FINISHED"}
    assert "that motion is not carried to 'Shirt'" in capsys.readouterr().out


def test_auto_binds_the_garment_and_fits_the_character_in_one_transfer(scene, anny_full, capsys):
    """Correspondence Auto (the default): one Transfer Pose onto a shirt on the body and another
    character beside it binds the shirt in place and fits the character, each as its own choice
    gives it; marker groups ask for the fit."""
    full_verts, full_faces = anny_full
    other = build_mesh_object("Other", full_verts[1, 0], full_faces)
    other.location = (1.5, 0.0, 0.0)
    assert bpy.context.scene.liedt.correspondence == "AUTO"
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       targets="Shirt, Other", output_name="auto") \
        == {"FINISHED"}
    out = capsys.readouterr().out
    assert IN_PLACE_INFO.search(out)
    assert re.search(r"'Other': different mesh: transferred through a correspondence fitted", out)
    assert re.search(r"'Other': .*bound in place", out) is None
    auto = {name: positions_of(bpy.data.objects[f"{name}_auto"]) for name in ("Shirt", "Other")}
    for name, mode in (("Shirt", "IN_PLACE"), ("Other", "FIT")):
        assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                           target=name, output_name=f"{name}_own",
                                           correspondence=mode) == {"FINISHED"}
        np.testing.assert_array_equal(auto[name], positions_of(bpy.data.objects[f"{name}_own"]))
    # A marker pair on the shirt: the user asks for a fit, which refuses a shirt (bound in
    # place, the markers would be refused instead).
    for obj in (bpy.data.objects["SrcRest"], bpy.data.objects["Shirt"]):
        obj.vertex_groups.new(name="liedt_marker_1").add([0], 1.0, "REPLACE")
    with pytest.raises(RuntimeError, match="No correspondence from source rest 'SrcRest' onto "
                       "target 'Shirt'") as refused:
        bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose", target="Shirt")
    assert "overlap after alignment" in str(refused.value)
