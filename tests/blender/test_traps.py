# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The traps a rigger used to fall into, each now held, refused or warned about: a shape-key bake
snapping to rest after its last frame, Overwrite leaving an earlier, longer bake's keys animated, a
cache file another object plays, a new object deformed twice by the target's Armature modifier, a
PC2 bake hiding the target's own keys, a pose equal to the rest (Use Modifiers off on a rigged
source), and the target's own keys dropped from new objects."""

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, data_snapshot
from bpy_helpers import default_transfer as transfer  # the operators' defaults
from rig_scene import add_keys, evaluated_positions, rig_body

from liedt_addon.blender import drivers

ATOL = 5e-6


@pytest.fixture
def walk(addon, anny_low):
    verts, faces = anny_low
    build_mesh_object("A", verts[0, 0], faces)
    animated = build_mesh_object("A_anim", verts[0, 0], faces)
    rig = rig_body(animated, n_frames=6)
    target = build_mesh_object("B", verts[1, 0], faces)
    return {"animated": animated, "rig": rig, "target": target, "verts": verts,
            "faces": faces.astype(np.int64)}


def _bake(**kwargs):
    return bpy.ops.liedt.bake_animation(source_rest="A", source_pose="A_anim", target="B",
                                        **kwargs)


def test_shape_key_bake_holds_its_last_frame(walk):
    assert _bake(frame_start=1, frame_end=5, output="SHAPE_KEYS") == {"FINISHED"}
    scene, target = bpy.context.scene, walk["target"]
    scene.frame_set(5)
    last = evaluated_positions(target)
    scene.frame_set(9)  # was: back to the rest shape here
    np.testing.assert_allclose(evaluated_positions(target), last, atol=ATOL)
    assert np.abs(last - walk["verts"][1, 0]).max() > 1e-3


def test_overwrite_removes_the_previous_bake(walk):
    assert _bake(frame_start=1, frame_end=5, output="SHAPE_KEYS") == {"FINISHED"}
    assert _bake(frame_start=1, frame_end=3, output="SHAPE_KEYS", overwrite=True) \
        == {"FINISHED"}
    key = walk["target"].data.shape_keys
    assert [kb.name for kb in key.key_blocks] == ["Basis", "liedt_f0001", "liedt_f0002",
                                                  "liedt_f0003"]
    paths = sorted(c.data_path for c in drivers.action_fcurves(key))
    assert paths == [f'key_blocks["liedt_f000{f}"].value' for f in (1, 2, 3)]
    scene = bpy.context.scene
    scene.frame_set(3)
    at_three = evaluated_positions(walk["target"])
    scene.frame_set(5)  # was: the old frame 5 key still animated here
    np.testing.assert_allclose(evaluated_positions(walk["target"]), at_three, atol=ATOL)


def test_cache_file_played_by_another_object_is_refused(walk, tmp_path):
    path = tmp_path / "shared.pc2"
    other = build_mesh_object("C", walk["verts"][2, 0], walk["faces"])
    modifier = other.modifiers.new("Cache", "MESH_CACHE")
    modifier.filepath = str(path)
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="is played by the Mesh Cache modifier 'Cache' of 'C'"):
        _bake(frame_start=1, frame_end=3, filepath=str(path), overwrite=True)
    assert data_snapshot() == before and not path.exists()


def test_pc2_bake_warns_that_it_hides_target_keys(walk, tmp_path, capsys):
    add_keys(walk["target"], {"smile": walk["verts"][1, 2]})
    assert _bake(frame_start=1, frame_end=3, filepath=str(tmp_path / "b.pc2")) == {"FINISHED"}
    assert "'B' has 1 shape keys of its own: the Mesh Cache modifier replaces them" \
        in capsys.readouterr().out


def test_inherited_armature_modifier_warns(walk, capsys):
    target = walk["target"]
    target_rig = rig_body(target, n_frames=2)
    verts = walk["verts"]
    build_mesh_object("A_pose", verts[0, 3], walk["faces"])
    assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", target="B",
                                       output_name="B_pose") == {"FINISHED"}
    out = capsys.readouterr().out
    assert "'B_pose' keeps the Armature modifier Armature of 'B'" in out
    assert "deforms it a second time" in out
    assert bpy.data.objects["B_pose"].modifiers["Armature"].object == target_rig


def test_pose_equal_to_rest_warns_and_names_use_modifiers(walk, capsys):
    # Use Modifiers off: the rigged source's mesh data is its rest shape.
    assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_anim", target="B",
                                       output_name="B_same", use_modifiers=False) \
        == {"FINISHED"}
    out = capsys.readouterr().out
    assert "Source pose 'A_anim' equals source rest 'A': there is nothing to transfer" in out
    assert "enable Use Modifiers" in out
    bpy.context.scene.frame_set(4)
    assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_anim", target="B",
                                       output_name="B_moved", use_modifiers=True) \
        == {"FINISHED"}
    assert "nothing to transfer" not in capsys.readouterr().out


def test_new_object_keeps_target_keys_on_request(walk):
    verts, faces = walk["verts"], walk["faces"]
    target = walk["target"]
    add_keys(target, {"blink": verts[1, 7]})
    target.data.shape_keys.key_blocks["blink"].value = 0.0
    build_mesh_object("A_pose", verts[0, 3], faces)
    kwargs = {"source_rest": "A", "source_pose": "A_pose", "target": "B"}
    assert bpy.ops.liedt.transfer_pose(output_name="B_plain", **kwargs) == {"FINISHED"}
    assert bpy.data.objects["B_plain"].data.shape_keys is None  # the default, as before
    assert bpy.ops.liedt.transfer_pose(output_name="B_keys", keep_target_shape_keys=True,
                                       **kwargs) == {"FINISHED"}
    new = bpy.data.objects["B_keys"]
    posed = transfer(verts[0, 0], verts[0, 3], verts[1, 0], faces)
    np.testing.assert_allclose(evaluated_positions(new), posed, atol=ATOL)  # blink at 0
    blink = np.array([p.co[:] for p in new.data.shape_keys.key_blocks["blink"].data])
    # The blink's deformation of B's rest, carried onto the pose.
    np.testing.assert_allclose(blink, transfer(verts[1, 0], verts[1, 7], posed, faces),
                               atol=ATOL)
    assert target.data.shape_keys.key_blocks["blink"].value == 0.0  # the target is untouched
