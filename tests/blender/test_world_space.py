# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""World space and object motion. A Y-up target (mesh rotated, object rotated back: identical in
the world) used to come out 351-954 mm off in world space, silently; the armature object's own
travel was never carried. Space "AUTO" now transfers in the space where the rest shapes line up,
and Bake Animation carries the source object's motion (scaled) or says it does not."""

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object
from bpy_helpers import default_transfer as transfer  # the operators' defaults
from rig_scene import evaluated_positions, evaluated_world, rig_body, rotation_x

from liedt_addon.core import pc2

ATOL = 5e-6


def _world(obj, local):
    m = np.array(obj.matrix_world, np.float64)
    return np.asarray(local) @ m[:3, :3].T + m[:3, 3]


@pytest.fixture
def yup(addon, anny_low):
    """Source A (rest, pose) Z-up; target B stored Y-up (mesh rotated -90 deg about X) with its
    object rotated +90 deg back, and target C the same body merely turned 90 deg about Z."""
    verts, faces = anny_low
    rest = build_mesh_object("A", verts[0, 0], faces)
    pose = build_mesh_object("A_pose", verts[0, 3], faces)
    r = rotation_x(np.pi / 2)
    b = build_mesh_object("B", verts[1, 0] @ r, faces)  # r.T applied: rotated by -90 deg
    b.rotation_euler = (np.pi / 2, 0.0, 0.0)
    b.location = (2.0, 0.0, 0.0)
    c = build_mesh_object("C", verts[1, 0], faces)
    c.rotation_euler = (0.0, 0.0, np.pi / 2)
    bpy.context.view_layer.update()
    return {"rest": rest, "pose": pose, "B": b, "C": c, "verts": verts,
            "faces": faces.astype(np.int64)}


def test_y_up_target_matches_in_world(yup):
    verts, faces = yup["verts"], yup["faces"]
    b = yup["B"]
    np.testing.assert_allclose(_world(b, [v.co for v in b.data.vertices]) - [2.0, 0, 0],
                               verts[1, 0], atol=1e-6)  # the scene: identical in the world
    want = transfer(verts[0, 0], verts[0, 3], verts[1, 0], faces) + [2.0, 0.0, 0.0]
    assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", target="B",
                                       output_name="B_world") == {"FINISHED"}
    new = bpy.data.objects["B_world"]
    np.testing.assert_allclose(evaluated_world(new), want, atol=ATOL)
    # Local space (what every transfer did before) is far off in the world.
    assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", target="B",
                                       output_name="B_local", space="LOCAL") == {"FINISHED"}
    error = np.linalg.norm(evaluated_world(bpy.data.objects["B_local"]) - want, axis=1).max()
    assert error > 0.05  # 91 mm on this pose


def test_turned_character_stays_local(yup):
    verts, faces = yup["verts"], yup["faces"]
    want = transfer(verts[0, 0], verts[0, 3], verts[1, 0], faces)
    assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", target="C",
                                       output_name="C_auto") == {"FINISHED"}
    np.testing.assert_allclose(evaluated_positions(bpy.data.objects["C_auto"]), want, atol=ATOL)
    assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", target="C",
                                       output_name="C_world", space="WORLD") == {"FINISHED"}
    got = evaluated_positions(bpy.data.objects["C_world"])
    assert np.abs(got - want).max() > 1e-3  # world space really changes the turned result


def test_shape_keys_in_world_space(yup):
    verts, faces = yup["verts"], yup["faces"]
    rest = yup["rest"]
    rest.shape_key_add(name="Basis", from_mix=False)
    key = rest.shape_key_add(name="crouch", from_mix=False)
    for point, co in zip(key.data, verts[0, 6]):
        point.co = co
    assert bpy.ops.liedt.transfer_shape_keys(source_rest="A", target="B") == {"FINISHED"}
    b = yup["B"]
    local = np.array([p.co[:] for p in b.data.shape_keys.key_blocks["crouch"].data])
    want = transfer(verts[0, 0], verts[0, 6], verts[1, 0], faces) + [2.0, 0.0, 0.0]
    np.testing.assert_allclose(_world(b, local), want, atol=ATOL)


def test_bake_carries_or_reports_object_motion(addon, anny_low, tmp_path, capsys):
    verts, faces = anny_low
    faces = faces.astype(np.int64)
    build_mesh_object("A", verts[0, 0], faces)
    animated = build_mesh_object("A_walk", verts[0, 0], faces)
    rig = rig_body(animated, n_frames=6, travel=1.33)
    big = verts[1, 0] * 1.5  # a taller character: its root travel scales with it
    build_mesh_object("B", big, faces)
    kwargs = {"source_rest": "A", "source_pose": "A_walk", "target": "B", "frame_start": 1,
              "frame_end": 6, "batch_size": 2}
    assert bpy.ops.liedt.bake_animation(filepath=str(tmp_path / "still.pc2"), **kwargs) \
        == {"FINISHED"}
    assert "moves by 1.33 m over the bake as an object" in capsys.readouterr().out
    assert bpy.ops.liedt.bake_animation(filepath=str(tmp_path / "walk.pc2"), overwrite=True,
                                        object_motion="CARRY", **kwargs) == {"FINISHED"}
    still, _ = pc2.read_pc2(tmp_path / "still.pc2")
    walk, _ = pc2.read_pc2(tmp_path / "walk.pc2")
    ratio = np.linalg.norm(np.ptp(big, 0)) / np.linalg.norm(np.ptp(verts[0, 0], 0))
    scene = bpy.context.scene
    for k, frame in enumerate(range(1, 7)):
        scene.frame_set(frame)
        travel = np.array(rig.matrix_world)[1, 3]
        if frame in (1, 6):
            assert travel == pytest.approx(1.33 * k / 5)
        want = transfer(verts[0, 0], evaluated_positions(animated), big, faces)
        np.testing.assert_allclose(still[k], want, atol=ATOL)
        np.testing.assert_allclose(walk[k], want + [0.0, ratio * travel, 0.0], atol=ATOL)


def test_bake_onto_y_up_target(addon, anny_low, tmp_path):
    verts, faces = anny_low
    faces = faces.astype(np.int64)
    build_mesh_object("A", verts[0, 0], faces)
    animated = build_mesh_object("A_anim", verts[0, 0], faces)
    rig_body(animated, n_frames=4)
    b = build_mesh_object("B", verts[1, 0] @ rotation_x(np.pi / 2), faces)
    b.rotation_euler = (np.pi / 2, 0.0, 0.0)
    assert bpy.ops.liedt.bake_animation(source_rest="A", source_pose="A_anim", target="B",
                                        frame_start=1, frame_end=4,
                                        filepath=str(tmp_path / "b.pc2")) == {"FINISHED"}
    scene = bpy.context.scene
    for frame in range(1, 5):
        scene.frame_set(frame)
        want = transfer(verts[0, 0], evaluated_positions(animated), verts[1, 0], faces)
        np.testing.assert_allclose(evaluated_world(b), want, atol=ATOL)
