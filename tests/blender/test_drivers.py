# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Transfer Shape Keys carries each key's drivers (retargeted from the source object, mesh and key
to the target's; bones kept) and the key action (copied or shared), and reports what it could not
carry. Before this, 0 of 4 drivers and 0 of 2 action curves reached the target."""

import bpy
import pytest
from rig_scene import FRAME_ON, face_scene, key_values

from liedt_addon.blender import drivers


def _transfer(**kwargs):
    return bpy.ops.liedt.transfer_shape_keys(source_rest="FaceA", target="FaceB", **kwargs)


def test_drivers_and_action_reach_the_target(addon, anny_low, capsys):
    source, target, rig = face_scene(anny_low, target_has_lid=False)
    assert _transfer() == {"FINISHED"}
    source_values = key_values(source, FRAME_ON)
    assert source_values["smile"] == 1.0 and source_values["cheek"] == pytest.approx(1 / 3)
    assert source_values["brow"] == 0.5 and source_values["lid"] == 0.25
    got = key_values(target, FRAME_ON)
    # Bone, other key and object property drivers all read the target side (or the shared rig).
    for name in ("smile", "cheek", "brow", "jaw_open", "pucker"):
        assert got[name] == pytest.approx(source_values[name], abs=1e-6), name
    # The 'lid' driver reads a property FaceB lacked: copied onto FaceB (the target's own from
    # then on), and the driver reads it there.
    assert target["lid_close"] == 0.25 and got["lid"] == pytest.approx(0.25)
    source["lid_close"] = 0.9
    source.data.shape_keys.update_tag()
    target.data.shape_keys.update_tag()
    assert key_values(source, FRAME_ON)["lid"] == pytest.approx(0.9)
    assert key_values(target, FRAME_ON)["lid"] == pytest.approx(0.25)
    target_key = target.data.shape_keys
    driven = {c.data_path for c in target_key.animation_data.drivers}
    assert driven == {f'key_blocks["{n}"].value' for n in ("smile", "cheek", "brow", "lid")}
    cheek = target_key.animation_data.drivers.find('key_blocks["cheek"].value').driver
    assert cheek.variables[0].targets[0].id == target_key
    brow = target_key.animation_data.drivers.find('key_blocks["brow"].value').driver
    assert brow.variables[0].targets[0].id == target
    smile = target_key.animation_data.drivers.find('key_blocks["smile"].value').driver
    assert smile.variables[0].targets[0].id == rig
    out = capsys.readouterr().out
    assert "carried 4 drivers and 2 key-action curves" in out
    assert "copied the custom properties 'lid_close' of 'FaceA' their drivers read" in out
    assert "Not carried" not in out
    # Copy (the default): the target has its own action; the source's is unchanged.
    assert target_key.animation_data.action is not source.data.shape_keys.animation_data.action
    assert len(drivers.action_fcurves(source.data.shape_keys)) == 2
    # The rig still drives both faces at another frame.
    assert key_values(target, 10)["smile"] == pytest.approx(key_values(source, 10)["smile"])


def test_driver_reading_a_present_property_is_carried(addon, anny_low):
    _source, target, _rig = face_scene(anny_low, target_has_lid=True)
    assert _transfer() == {"FINISHED"}
    assert key_values(target, FRAME_ON)["lid"] == 0.75  # FaceB's own lid_close


def test_renamed_keys_keep_their_drivers_and_curves(addon, anny_low):
    _source, target, _rig = face_scene(anny_low)
    target.shape_key_add(name="Basis", from_mix=False)
    for name in ("smile", "pucker"):  # FaceB's own: the transferred ones are smile.001, ...
        target.shape_key_add(name=name, from_mix=False).value = 0.0
    assert _transfer() == {"FINISHED"}
    got = key_values(target, FRAME_ON)
    assert got["smile.001"] == 1.0 and got["smile"] == 0.0
    assert got["cheek"] == pytest.approx(1 / 3)  # reads smile.001, not FaceB's own smile
    assert got["pucker.001"] == pytest.approx(0.4) and got["pucker"] == 0.0
    assert key_values(target, 1)["smile.001"] == 0.0  # animated, not a copied value


def test_share_assigns_the_source_action(addon, anny_low):
    source, target, _rig = face_scene(anny_low)
    assert _transfer(key_animation="SHARE") == {"FINISHED"}
    action = source.data.shape_keys.animation_data.action
    assert target.data.shape_keys.animation_data.action == action
    assert key_values(target, FRAME_ON)["jaw_open"] == pytest.approx(0.8)


def test_none_carries_nothing(addon, anny_low):
    _source, target, _rig = face_scene(anny_low)
    assert _transfer(key_animation="NONE") == {"FINISHED"}
    assert target.data.shape_keys.animation_data is None
    assert key_values(target, 1) == key_values(target, FRAME_ON)  # nothing animates them


def test_filter_carries_only_the_transferred_keys(addon, anny_low):
    _source, target, _rig = face_scene(anny_low)
    # cheek's driver reads smile, which the filter leaves out: reported, not created.
    assert _transfer(name_filter="cheek, pucker") == {"FINISHED"}
    anim = target.data.shape_keys.animation_data
    assert [c.data_path for c in anim.drivers] == []
    assert [c.data_path for c in drivers.action_fcurves(target.data.shape_keys)] == [
        'key_blocks["pucker"].value']
