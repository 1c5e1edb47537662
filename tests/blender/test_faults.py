# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The last fault paths, each a correct result or one clear refusal that leaves nothing behind:
repeated key transfers keep every key's animation, Live Preview follows its target by identity and
notices an edited rest, bakes estimate their time and disk together and clean up after
themselves, and the messages say what they mean."""

import math
import os
import re
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import bpy
import numpy as np
import pytest
from bpy_helpers import animated_bodies, build_mesh_object, data_snapshot, key_co
from rig_scene import FRAME_ON, face_scene, key_values

import liedt_addon
from liedt_addon.blender import checks, preview
from liedt_addon.blender.operators import bake_animation, bake_limits, bake_run
from liedt_addon.core import transfer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core"))
from disk_faults import fill_buffered_disk_after  # tests/core/disk_faults.py

ATOL = 2e-6
PREVIEW = {"source_rest": "Rest", "source_pose": "Anim", "target": "Target"}


def evaluated(obj):
    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    return np.array([v.co[:] for v in mesh.vertices], dtype=np.float64)


def assert_refused(op, message, **kwargs):
    before = data_snapshot()
    n_actions = len(bpy.data.actions)
    with pytest.raises(RuntimeError, match=message):
        op(**kwargs)
    assert data_snapshot() == before
    assert len(bpy.data.actions) == n_actions


def _three_bodies(verts, faces, *extra_targets):
    for name, positions in (("Rest", verts[0, 0]), ("Pose", verts[0, 3]), ("Target", verts[1, 0]),
                            *((name, verts[2 + i, 0]) for i, name in enumerate(extra_targets))):
        build_mesh_object(name, positions, faces)
    return verts, faces


# -- repeated Transfer Shape Keys ------------------------------------------------------------


def test_repeated_shape_key_transfers_keep_every_keys_animation(addon, anny_low, capsys):
    source, target, _rig = face_scene(anny_low)
    run = {"source_rest": "FaceA", "target": "FaceB", "name_filter": "jaw_open, pucker"}
    assert bpy.ops.liedt.transfer_shape_keys(**run) == {"FINISHED"}
    n_actions = len(bpy.data.actions)  # the source's, the rig's and the target's copy
    assert bpy.ops.liedt.transfer_shape_keys(**run) == {"FINISHED"}  # named jaw_open.001, ...
    on = key_values(target, FRAME_ON)
    for name, value in (("jaw_open", 0.8), ("jaw_open.001", 0.8), ("pucker", 0.4),
                        ("pucker.001", 0.4)):
        assert on[name] == pytest.approx(value), name
    assert key_values(target, 1)["jaw_open"] == 0.0  # animated, not a copied value
    assert "keeps its 2 curves of earlier keys" in capsys.readouterr().out
    # Overwrite re-runs replace the curves of the keys they rewrite, in the same action.
    for _ in range(3):
        assert bpy.ops.liedt.transfer_shape_keys(**run, overwrite=True) == {"FINISHED"}
    on = key_values(target, FRAME_ON)
    assert on["jaw_open"] == pytest.approx(0.8) and on["jaw_open.001"] == pytest.approx(0.8)
    assert len(bpy.data.actions) == n_actions  # no copy per run
    assert all(a.users > 0 for a in bpy.data.actions)
    assert target.data.shape_keys.animation_data.action != \
        source.data.shape_keys.animation_data.action


def test_same_action_onto_a_target_with_its_own_key_action_is_refused(addon, anny_low):
    _source, _target, _rig = face_scene(anny_low)
    run = {"source_rest": "FaceA", "target": "FaceB", "name_filter": "jaw_open"}
    assert bpy.ops.liedt.transfer_shape_keys(**run) == {"FINISHED"}
    assert_refused(bpy.ops.liedt.transfer_shape_keys,
                   "^Error: Target 'FaceB' already has the key action 'FaceB_.*': Same Action "
                   "would replace it and drop its curves; use Drivers \\+ Action Copy\n$",
                   **run, key_animation="SHARE")


def test_a_driven_custom_property_is_copied_with_its_settings(addon, anny_low, capsys):
    source, target, _rig = face_scene(anny_low)
    source.id_properties_ui("lid_close").update(min=0.0, max=1.0, soft_min=0.1, soft_max=0.9,
                                                description="How far the lid closes",
                                                subtype="FACTOR")
    assert bpy.ops.liedt.transfer_shape_keys(source_rest="FaceA", target="FaceB",
                                             name_filter="lid") == {"FINISHED"}
    assert target["lid_close"] == 0.25
    ui = target.id_properties_ui("lid_close").as_dict()
    assert (ui["min"], ui["max"], ui["soft_min"], ui["soft_max"]) == (0.0, 1.0, 0.1, 0.9)
    assert ui["description"] == "How far the lid closes" and ui["subtype"] == "FACTOR"
    target["lid_close"] = 0.6  # the target's own control now
    target.data.shape_keys.update_tag()
    assert key_values(target, FRAME_ON)["lid"] == pytest.approx(0.6)
    assert "copied the custom properties 'lid_close' of 'FaceA'" in capsys.readouterr().out


def test_a_nested_property_the_target_lacks_is_still_skipped(addon, anny_low, capsys):
    source, target, _rig = face_scene(anny_low)
    source["group"] = {"inner": 1.0}
    lid = source.data.shape_keys.animation_data.drivers.find('key_blocks["lid"].value').driver
    lid.variables[0].targets[0].data_path = '["group"]["inner"]'
    assert bpy.ops.liedt.transfer_shape_keys(source_rest="FaceA", target="FaceB",
                                             name_filter="lid") == {"FINISHED"}
    assert "group" not in target
    assert "which 'FaceB' does not have" in capsys.readouterr().out


def test_several_targets_refuse_a_clashing_key_as_bake_does(addon, anny_low):
    _three_bodies(*anny_low, "Other")
    source = bpy.data.objects["Rest"]
    source.shape_key_add(name="Basis", from_mix=False)
    source.shape_key_add(name="P1", from_mix=False)
    other = bpy.data.objects["Other"]
    other.shape_key_add(name="Basis", from_mix=False)
    other.shape_key_add(name="P1", from_mix=False)
    assert_refused(bpy.ops.liedt.transfer_shape_keys,
                   "^Error: 'Other' already has shape key 'P1' \\(1 clash in total\\): enable "
                   "Overwrite to replace them, or transfer onto it alone to add them renamed\n$",
                   source_rest="Rest", targets="Target, Other")
    assert bpy.ops.liedt.transfer_shape_keys(source_rest="Rest", targets="Target, Other",
                                             overwrite=True) == {"FINISHED"}
    assert [k.name for k in other.data.shape_keys.key_blocks] == ["Basis", "P1"]


# -- Live Preview ------------------------------------------------------------------------------


@pytest.fixture
def moving(addon, anny_low):
    return animated_bodies(*anny_low, frame=1)


def _expected(frame, verts, faces, target_rest=None):
    bpy.context.scene.frame_set(frame)
    rest = verts[1, 0] if target_rest is None else target_rest
    # The preview transfers with Joint-Aware, the panel's default, as Transfer Pose does.
    return transfer(verts[0, 0], evaluated(bpy.data.objects["Anim"]), rest, faces, adaptive=True)


def _saved_and_reopened(tmp_path):
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))


def test_live_preview_follows_a_renamed_target_and_is_never_saved(moving, tmp_path):
    verts, faces = moving
    expected = _expected(15, verts, faces)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    target = bpy.data.objects["Target"]
    target.name = "Hero"
    bpy.data.objects["Anim"].name = "Walker"  # a renamed source is followed too
    bpy.context.scene.frame_set(15)
    assert preview.is_active(target)
    np.testing.assert_allclose(evaluated(target), expected, rtol=0, atol=ATOL)
    _saved_and_reopened(tmp_path)
    hero = bpy.data.objects["Hero"]
    assert hero.data.shape_keys is None and len(bpy.data.shape_keys) == 1  # Walker's own


def test_live_preview_follows_its_target_through_rename_and_undo(moving):
    verts, faces = moving
    expected = _expected(8, verts, faces)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    bpy.ops.ed.undo_push(message="preview on")
    bpy.data.objects["Target"].name = "Hero"
    bpy.ops.ed.undo_push(message="renamed")
    bpy.ops.ed.undo()
    bpy.ops.ed.redo()  # renamed again, through the undo system's reloaded data
    hero = bpy.data.objects["Hero"]
    bpy.context.scene.frame_set(8)
    assert preview.is_active(hero)
    np.testing.assert_allclose(evaluated(hero), expected, rtol=0, atol=ATOL)


def test_a_duplicated_preview_target_carries_no_frozen_key(moving, tmp_path):
    verts, faces = moving
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    target = bpy.data.objects["Target"]
    with bpy.context.temp_override(active_object=target, selected_objects=[target],
                                   object=target):
        assert bpy.ops.object.duplicate(linked=False) == {"FINISHED"}
    copy = bpy.data.objects["Target.001"]
    assert copy.data != target.data
    bpy.context.scene.frame_set(12)
    assert copy.data.shape_keys is None  # the copied Basis + preview Key removed
    np.testing.assert_allclose(evaluated(copy), verts[1, 0], rtol=0, atol=ATOL)
    assert preview.is_active(target)
    np.testing.assert_allclose(evaluated(target), _expected(12, verts, faces), rtol=0, atol=ATOL)
    # Saved straight after a duplicate (no frame change between): the copy's key is not saved.
    with bpy.context.temp_override(active_object=target, selected_objects=[target],
                                   object=target):
        assert bpy.ops.object.duplicate(linked=False) == {"FINISHED"}
    _saved_and_reopened(tmp_path)
    assert all(o.data.shape_keys is None for o in bpy.data.objects if o.name != "Anim")


def test_a_file_saved_with_a_preview_loses_it_on_loading(moving, tmp_path):
    # As an autosave would write it (save_pre not run): loading takes the preview out.
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    bpy.context.scene.frame_set(12)
    handlers = bpy.app.handlers.save_pre
    handlers.remove(preview._on_save_pre)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "autosave.blend"))
    finally:
        handlers.append(preview._on_save_pre)
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "autosave.blend"))
    target = bpy.data.objects["Target"]
    assert target.data.shape_keys is None and not preview.active_previews()


def test_a_preview_key_deleted_by_hand_leaves_no_stale_settings(moving, capfd):
    target = bpy.data.objects["Target"]
    target.shape_key_add(name="Basis", from_mix=False)
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    target.shape_key_remove(target.data.shape_keys.key_blocks[preview.PREVIEW_KEY])
    for frame in (5, 6):
        bpy.context.scene.frame_set(frame)
    assert preview.PREVIEW_PROPERTY not in target.data.shape_keys
    assert "stopped" not in capfd.readouterr().out


def test_live_preview_notices_an_edited_target_rest(moving):
    verts, faces = moving
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    target = bpy.data.objects["Target"]
    basis = target.data.shape_keys.reference_key
    edited = verts[1, 0].astype(np.float64) * np.array([1.0, 1.0, 1.1])  # a taller character
    basis.points.foreach_set("co", edited.astype(np.float32).ravel())
    expected = _expected(15, verts, faces, target_rest=key_co(basis))
    np.testing.assert_allclose(evaluated(target), expected, rtol=0, atol=ATOL)
    assert np.abs(expected - _expected(15, verts, faces)).max() > 0.05


@pytest.mark.parametrize("strength, shown", [(5.0, "5.0"), (math.nan, "nan"), (math.inf, "inf")])
def test_live_preview_checks_its_settings_before_adding_anything(moving, strength, shown):
    assert_refused(bpy.ops.liedt.live_preview,
                   f"^Error: strength {shown} is outside \\[-1, 2\\]\n$", **PREVIEW,
                   strength=strength)
    assert len(bpy.data.shape_keys) == 1  # Anim's own: no Key datablock made for Target
    assert preview.PREVIEW_PROPERTY not in bpy.data.shape_keys[0]


def test_a_refused_setting_on_a_running_preview_leaves_it_running(moving):
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    bpy.context.scene.frame_set(9)
    assert_refused(bpy.ops.liedt.live_preview, "^Error: Target 'Target' has no vertex group "
                   "'nope' \\(mask\\)\n$", **PREVIEW, action="ON", mask_vertex_group="nope")
    assert preview.is_active(bpy.data.objects["Target"])


# -- world space, strength and article messages -----------------------------------------------


@pytest.fixture
def small(addon, anny_low):
    return _three_bodies(*anny_low)


def test_world_space_with_a_zero_scale_axis_is_refused_up_front(small, tmp_path):
    bpy.data.objects["Target"].scale = (1.0, 1.0, 0.0)
    bpy.context.view_layer.update()  # matrix_world follows
    message = ("^Error: Target 'Target' has a zero scale on an axis \\(scale 1, 1, 0\\): world "
               "space cannot be undone on it; fix its scale or use Space: Local\n$")
    assert_refused(bpy.ops.liedt.transfer_pose, message, source_rest="Rest", source_pose="Pose",
                   target="Target", space="WORLD")
    assert_refused(bpy.ops.liedt.bake_animation, message, source_rest="Rest", source_pose="Pose",
                   target="Target", space="WORLD", filepath=str(tmp_path / "b.pc2"))
    assert os.listdir(tmp_path) == []


def test_an_infinite_strength_and_an_empty_are_named_plainly(small):
    assert_refused(bpy.ops.liedt.transfer_pose, "^Error: strength inf is outside \\[-1, 2\\]\n$",
                   source_rest="Rest", source_pose="Pose", target="Target", strength=math.inf)
    empty = bpy.data.objects.new("Marker", None)
    bpy.context.scene.collection.objects.link(empty)
    assert_refused(bpy.ops.liedt.transfer_pose,
                   "^Error: Target 'Marker' is not a mesh \\(it is an empty\\)\n$",
                   source_rest="Rest", source_pose="Pose", target="Marker")
    assert checks.with_article("armature") == "an armature"
    assert checks.with_article("curve") == "a curve"


# -- bakes -------------------------------------------------------------------------------------


def test_caches_that_fit_alone_but_not_together_are_refused(addon, anny_low, tmp_path,
                                                            monkeypatch):
    _three_bodies(*anny_low, "Other")
    one = 32 + 12 * 1229 * 12
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(checks.shutil, "disk_usage",
                        lambda _d: usage._replace(free=int(1.5 * one)))
    assert_refused(bpy.ops.liedt.bake_animation,
                   f"^Error: Baking 12 frames onto 2 targets needs about 0.4 MB on disk but "
                   f"{re.escape(str(tmp_path))} has 0.3 MB free: bake a shorter frame range or "
                   "free some space\n$", source_rest="Rest", source_pose="Pose",
                   targets="Target, Other", frame_start=1, frame_end=12,
                   filepath=str(tmp_path / "{target}.pc2"))
    assert os.listdir(tmp_path) == []


def test_a_full_disk_under_buffered_caches_of_several_targets_is_one_error(
        addon, anny_low, tmp_path, monkeypatch):
    _three_bodies(*anny_low, "Other")
    # Every frame stays in the buffer: the disk fills when it is flushed, and again on closing.
    fill_buffered_disk_after(monkeypatch, 32 + 3 * 1229 * 12, buffer_size=1 << 20)
    assert_refused(bpy.ops.liedt.bake_animation, "^Error: could not write PC2 file .*: No space "
                   "left on device\n$", source_rest="Rest", source_pose="Pose",
                   targets="Target, Other", frame_start=1, frame_end=12, batch_size=2,
                   filepath=str(tmp_path / "{target}.pc2"))
    assert os.listdir(tmp_path) == []


def test_a_missing_cache_folder_is_made_and_removed_again_when_the_bake_fails(
        small, tmp_path, monkeypatch):
    bake = {"source_rest": "Rest", "source_pose": "Pose", "target": "Target",
            "frame_start": 1, "frame_end": 4}
    assert bpy.ops.liedt.bake_animation(**bake, filepath=str(tmp_path / "cache" /
                                                             "{target}.pc2")) == {"FINISHED"}
    assert os.listdir(tmp_path / "cache") == ["Target.pc2"]
    bpy.data.objects["Target"].modifiers.clear()
    fill_buffered_disk_after(monkeypatch, 100, buffer_size=1 << 20)
    with pytest.raises(RuntimeError, match="No space left on device"):
        bpy.ops.liedt.bake_animation(**bake, filepath=str(tmp_path / "new" / "deeper" / "b.pc2"))
    assert sorted(os.listdir(tmp_path)) == ["cache"]  # new/deeper made, then removed


def test_a_cache_folder_that_cannot_be_made_is_refused(small, tmp_path):
    (tmp_path / "file").write_text("")
    assert_refused(bpy.ops.liedt.bake_animation, "^Error: Cannot write the cache: PC2 output "
                   "folder is a file: ", source_rest="Rest", source_pose="Pose", target="Target",
                   filepath=str(tmp_path / "file" / "b.pc2"))


def test_disabling_the_addon_mid_bake_removes_its_temporary_files(small, tmp_path):
    job = SimpleNamespace(path=str(tmp_path / "b.pc2"), n_vertices=1229, frames=[1, 2, 3],
                          output="PC2", new_folders=[str(tmp_path)], scratch="",
                          animated=bpy.data.objects["Pose"],
                          inputs=SimpleNamespace(target=bpy.data.objects["Target"]))
    run = bake_run.BakeRun(bpy.context, [job])  # a bake with its PC2 writer open, as mid-bake
    assert [n for n in os.listdir(tmp_path) if n.endswith(".pc2.tmp")]
    liedt_addon.unregister()
    try:
        assert os.listdir(tmp_path) == []
        assert run.baked is None
    finally:
        liedt_addon.register()


def test_a_bake_that_will_run_for_minutes_says_so_before_its_first_frame(small, tmp_path,
                                                                        monkeypatch, capfd):
    # A controlled cost: 1 ms (Joint-Aware) and 0.25 ms per triangle and frame, 2,454 triangles:
    # 73.6 s for 30 frames, 18.4 s without Joint-Aware.
    monkeypatch.setattr(bake_limits, "SECONDS_PER_TRIANGLE", {True: 1e-3, False: 0.25e-3})
    assert bpy.ops.liedt.bake_animation(source_rest="Rest", source_pose="Pose", target="Target",
                                        frame_start=1, frame_end=30,
                                        filepath=str(tmp_path / "b.pc2")) == {"FINISHED"}
    lines = capfd.readouterr().out.splitlines()
    warning = ("liedt: WARNING: Baking 30 frames will take about 74 s: with Joint-Aware off "
               "(faster, with more creased joints) about 18 s")
    assert warning in lines
    assert lines.index(warning) < lines.index("liedt: bake: 0/30")
    # Without Joint-Aware the same estimate is under a minute: no warning.
    assert bpy.ops.liedt.bake_animation(source_rest="Rest", source_pose="Pose", target="Target",
                                        frame_start=1, frame_end=30, joint_aware=False,
                                        overwrite=True,
                                        filepath=str(tmp_path / "b.pc2")) == {"FINISHED"}
    assert not [line for line in capfd.readouterr().out.splitlines() if "WARNING" in line]


def test_the_bake_dialog_shows_the_estimate_for_its_current_options(small, monkeypatch):
    monkeypatch.setattr(bake_limits, "SECONDS_PER_TRIANGLE", {True: 1e-3, False: 0.25e-3})
    op = SimpleNamespace(target="Target", targets="", target_collection="", use_scene_range=False,
                         frame_start=1, frame_end=30, joint_aware=True, method="LIE",
                         properties=SimpleNamespace(is_property_set=lambda _name: True))
    op._triangles = bake_animation._target_triangles(op, bpy.context)
    assert op._triangles == [2454]
    scene = bpy.context.scene
    assert bake_animation.dialog_time_warning(op, scene).startswith(
        "Baking 30 frames will take about 74 s: with Joint-Aware off")
    op.joint_aware = False  # switched off in the dialog: 18 s, no warning
    assert bake_animation.dialog_time_warning(op, scene) is None
    op.joint_aware, op.frame_end = True, 10  # a shorter range: 25 s
    assert bake_animation.dialog_time_warning(op, scene) is None


def test_a_long_shape_key_bake_says_first_that_it_will_play_back_slowly(small, monkeypatch,
                                                                         capfd, tmp_path):
    # A controlled coefficient: 30 frames as shape keys would take 0.9 s a frame to show.
    monkeypatch.setattr(bake_limits, "KEY_PLAYBACK_SECONDS", 1e-3)
    assert bpy.ops.liedt.bake_animation(source_rest="Rest", source_pose="Pose", target="Target",
                                        frame_start=1, frame_end=30, output="SHAPE_KEYS",
                                        joint_aware=False) == {"FINISHED"}
    lines = capfd.readouterr().out.splitlines()
    warning = ("liedt: WARNING: 30 frames as shape keys will play back slowly (Blender reads "
               "every key to show a frame: about 900 ms per frame); a PC2, Alembic or USD cache "
               "plays any length at full speed")
    assert warning in lines
    assert lines.index(warning) < lines.index("liedt: bake: 0/30")
    # A cache plays at any length: no warning.
    assert bpy.ops.liedt.bake_animation(source_rest="Rest", source_pose="Pose", target="Target",
                                        frame_start=1, frame_end=30, joint_aware=False,
                                        filepath=str(tmp_path / "b.pc2")) == {"FINISHED"}
    assert not [line for line in capfd.readouterr().out.splitlines() if "play back" in line]


def test_the_playback_warning_follows_the_frames_and_the_output():
    assert bake_limits.playback_warning(500, "SHAPE_KEYS") is None  # 10 ms a frame
    assert bake_limits.playback_warning(10_000, "PC2") is None
    assert bake_limits.playback_warning(10_000, "ALEMBIC") is None
    assert "about 4.0 s per frame" in bake_limits.playback_warning(10_000, "SHAPE_KEYS")
    assert "about 160 ms per frame" in bake_limits.playback_warning(2_000, "SHAPE_KEYS")
    # The dialog's, for its options as they are set now.
    op = SimpleNamespace(use_scene_range=False, frame_start=1, frame_end=2_000,
                         output="SHAPE_KEYS")
    assert bake_animation.dialog_playback_warning(op, bpy.context.scene).startswith(
        "2000 frames as shape keys will play back slowly")
    op.output = "PC2"
    assert bake_animation.dialog_playback_warning(op, bpy.context.scene) is None


def test_the_time_estimate_and_its_advice():
    rate = bake_limits.SECONDS_PER_TRIANGLE
    assert bake_limits.time_need(100, [(1000, True), (2000, False)]) == pytest.approx(
        100 * (1000 * rate[True] + 2000 * rate[False]))
    # 10^4 frames of the 13.7k body (27,420 triangles), Joint-Aware: minutes, and the advice.
    text = bake_limits.time_warning(10_000, [(27_420, True)])
    assert re.fullmatch(r"Baking 10000 frames will take about \d+ min: with Joint-Aware off "
                        r"\(faster, with more creased joints\) about \d+ min", text)
    assert bake_limits.time_warning(100, [(27_420, True)]) is None
    assert bake_limits.time_warning(10**6, [(27_420, False)]).endswith(
        "bake a shorter frame range to make it faster")
