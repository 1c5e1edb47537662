# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Live preview: the target follows the animated source on every frame change; off, undo, save and
reload, and rendering leave the scene as it should be."""

import bpy
import numpy as np
import pytest
from bpy_helpers import animated_bodies, data_snapshot, key_co

import liedt_addon
from liedt_addon.blender import preview
from liedt_addon.core import transfer

ATOL = 2e-6  # float32 storage of metre-scale coordinates
PREVIEW = {"source_rest": "Rest", "source_pose": "Anim", "target": "Target"}


@pytest.fixture
def scene(addon, anny_low):
    return animated_bodies(*anny_low, frame=1)


def evaluated(obj):
    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    return np.array([v.co[:] for v in mesh.vertices], dtype=np.float64)


def expected_at(frame, verts, faces, joint_aware=True):
    """The core's transfer at ``frame`` with the panel's default options (Joint-Aware on, as the
    preview, Transfer Pose and Bake use it)."""
    scene = bpy.context.scene
    scene.frame_set(frame)
    return transfer(verts[0, 0], evaluated(bpy.data.objects["Anim"]), verts[1, 0], faces,
                    adaptive=joint_aware)


def test_target_follows_the_source_frame_by_frame_and_off_restores_it(scene):
    verts, faces = scene
    expected = {f: expected_at(f, verts, faces) for f in (4, 11, 20)}
    bpy.context.scene.frame_set(1)
    before = data_snapshot()
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    target = bpy.data.objects["Target"]
    assert preview.is_active(target)
    for frame in (11, 4, 20):  # scrubbing back and forth
        bpy.context.scene.frame_set(frame)
        np.testing.assert_allclose(evaluated(target), expected[frame], rtol=0, atol=ATOL,
                                   err_msg=f"frame {frame}")
    assert np.abs(expected[20] - verts[1, 0]).max() > 0.05  # the preview really moves the target
    assert bpy.ops.liedt.live_preview(target="Target") == {"FINISHED"}  # toggles off
    assert not preview.is_active(target)
    bpy.context.scene.frame_set(1)
    assert data_snapshot() == before
    assert target.data.shape_keys is None


@pytest.mark.parametrize("joint_aware", [True, False])
def test_the_preview_key_is_what_transfer_pose_writes_with_the_same_settings(scene, joint_aware):
    """Same options (Joint-Aware on or off, strength): the preview's key and Transfer Pose's
    result at the same frame agree to 1e-6 m."""
    options = {"joint_aware": joint_aware, "strength": 0.8}
    bpy.context.scene.frame_set(13)
    assert bpy.ops.liedt.transfer_pose(source_rest="Rest", source_pose="Anim", target="Target",
                                       output_name="Posed", use_modifiers=True,
                                       **options) == {"FINISHED"}
    posed = np.array([v.co[:] for v in bpy.data.objects["Posed"].data.vertices])
    assert bpy.ops.liedt.live_preview(**PREVIEW, **options) == {"FINISHED"}
    bpy.context.scene.frame_set(1)
    bpy.context.scene.frame_set(13)
    key = key_co(bpy.data.objects["Target"].data.shape_keys.key_blocks[preview.PREVIEW_KEY])
    np.testing.assert_allclose(key, posed, rtol=0, atol=1e-6)
    assert preview.settings_of(bpy.data.objects["Target"]).joint_aware == joint_aware
    assert np.abs(posed - scene[0][1, 0]).max() > 0.03  # a real pose, not the rest


def test_off_keeps_the_targets_own_keys_and_active_key(scene):
    verts, _faces = scene
    target = bpy.data.objects["Target"]
    target.shape_key_add(name="Basis", from_mix=False)
    smile = target.shape_key_add(name="smile", from_mix=False)
    smile.points.foreach_set("co", (verts[1, 0] + 0.01).astype(np.float32).ravel())
    target.shape_key_add(name="frown", from_mix=False)
    target.active_shape_key_index = 1
    before = data_snapshot()
    assert bpy.ops.liedt.live_preview(**PREVIEW, action="ON") == {"FINISHED"}
    assert [k.name for k in target.data.shape_keys.key_blocks] == [
        "Basis", "smile", "frown", preview.PREVIEW_KEY]
    assert target.active_shape_key_index == 1
    bpy.context.scene.frame_set(20)
    bpy.context.scene.frame_set(1)
    assert bpy.ops.liedt.live_preview(target="Target", action="OFF") == {"FINISHED"}
    assert data_snapshot() == before
    assert target.active_shape_key_index == 1
    np.testing.assert_allclose(key_co(target.data.shape_keys.key_blocks["smile"]),
                               verts[1, 0] + 0.01, atol=ATOL, rtol=0)


def test_keys_written_while_previewing_survive_turning_it_off(scene):
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    assert bpy.ops.liedt.transfer_pose(source_rest="Rest", source_pose="Anim", target="Target",
                                       use_modifiers=True, output="SHAPE_KEY",
                                       output_name="kept") == {"FINISHED"}
    assert bpy.ops.liedt.live_preview(target="Target") == {"FINISHED"}
    keys = bpy.data.objects["Target"].data.shape_keys
    assert [k.name for k in keys.key_blocks] == ["Basis", "kept"]
    assert preview.PREVIEW_PROPERTY not in keys


def test_undo_takes_the_preview_away_and_redo_brings_it_back(scene):
    verts, faces = scene
    expected = expected_at(11, verts, faces)
    bpy.context.scene.frame_set(1)
    before = data_snapshot()
    bpy.ops.ed.undo_push(message="before preview")
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    bpy.ops.ed.undo_push(message="preview on")
    bpy.ops.ed.undo()
    target = bpy.data.objects["Target"]  # undo reloads the data: references are new
    assert not preview.is_active(target)
    assert data_snapshot() == before
    bpy.context.scene.frame_set(11)  # a frame change with no preview writes nothing
    assert target.data.shape_keys is None
    bpy.ops.ed.redo()
    target = bpy.data.objects["Target"]
    assert preview.is_active(target)
    bpy.context.scene.frame_set(11)
    np.testing.assert_allclose(evaluated(target), expected, rtol=0, atol=ATOL)


def test_save_writes_no_preview_and_reload_keeps_the_file_as_saved(scene, tmp_path):
    verts, faces = scene
    bpy.context.scene.frame_set(1)
    before = data_snapshot()
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    bpy.context.scene.frame_set(15)
    expected = expected_at(15, verts, faces)
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    # After saving, the session still previews...
    target = bpy.data.objects["Target"]
    assert preview.is_active(target)
    np.testing.assert_allclose(evaluated(target), expected, rtol=0, atol=ATOL)
    # ...but the file holds the scene without it.
    bpy.ops.wm.open_mainfile(filepath=str(path))
    target = bpy.data.objects["Target"]
    assert not preview.is_active(target) and target.data.shape_keys is None
    bpy.context.scene.frame_set(1)
    assert data_snapshot() == before
    # Handlers survive loading a file and work on the reloaded data.
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    bpy.context.scene.frame_set(15)
    np.testing.assert_allclose(evaluated(bpy.data.objects["Target"]), expected, rtol=0,
                               atol=ATOL)


def _camera_on(target):
    camera = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.scene.collection.objects.link(camera)
    camera.location = (0.0, -5.0, 0.0)
    camera.rotation_euler = (np.pi / 2, 0.0, 0.0)
    scene = bpy.context.scene
    scene.camera = camera
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = 64, 64
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.film_transparent = False
    scene.world = bpy.data.worlds.new("World")
    scene.world.color = (1.0, 1.0, 1.0)
    scene.view_settings.view_transform = "Standard"
    return camera


def _render(path):
    scene = bpy.context.scene
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    try:
        return np.array(image.pixels[:], dtype=np.float32)
    finally:
        bpy.data.images.remove(image)


def test_a_render_shows_the_previewed_pose_and_changes_nothing(scene, tmp_path):
    target = bpy.data.objects["Target"]
    bpy.data.objects["Rest"].hide_render = bpy.data.objects["Anim"].hide_render = True
    _camera_on(target)
    bpy.context.scene.frame_set(20)
    plain = _render(tmp_path / "plain.png")
    assert 0.02 < (plain.reshape(-1, 4)[:, :3] < 0.9).all(axis=1).mean() < 0.9  # body in view
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    before = data_snapshot()
    previewed = _render(tmp_path / "preview.png")
    assert np.abs(previewed - plain).max() > 0.1  # the render sees the previewed pose
    assert data_snapshot() == before and preview.is_active(target)
    # An animation render changes frames through the handler (on the main thread here): each
    # frame shows that frame's pose, not the one previewed when the render started.
    scene_ = bpy.context.scene
    scene_.frame_start, scene_.frame_end = 10, 11
    scene_.render.filepath = str(tmp_path / "anim_")
    bpy.ops.render.render(animation=True)
    assert sorted(p.name for p in tmp_path.glob("anim_*")) == ["anim_0010.png", "anim_0011.png"]
    scene_.frame_set(11)
    still_11 = _render(tmp_path / "still_11.png")
    assert np.abs(still_11 - previewed).max() > 0.1
    image = bpy.data.images.load(str(tmp_path / "anim_0011.png"))
    np.testing.assert_allclose(np.array(image.pixels[:], dtype=np.float32), still_11, atol=1e-6)
    bpy.data.images.remove(image)
    scene_.frame_set(20)
    assert data_snapshot() == before
    assert bpy.ops.liedt.live_preview(target="Target", action="OFF") == {"FINISHED"}
    np.testing.assert_allclose(_render(tmp_path / "after.png"), plain, atol=1e-6)


def test_unregister_turns_previews_off_and_removes_every_handler(scene):
    handlers = bpy.app.handlers
    lists = (handlers.frame_change_post, handlers.undo_post, handlers.redo_post,
             handlers.save_pre, handlers.save_post, handlers.load_pre)
    counts = [len(h) for h in lists]
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    liedt_addon.unregister()
    try:
        assert bpy.data.objects["Target"].data.shape_keys is None
        assert [len(h) for h in lists] == [c - 1 for c in counts]
        assert not any(getattr(f, "__module__", "").startswith("liedt_addon")
                       for h in lists for f in h)
    finally:
        liedt_addon.register()  # the fixture unregisters at the end
    assert [len(h) for h in lists] == counts


def test_a_preview_whose_source_goes_away_stops_with_one_line(scene, capfd):
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    bpy.data.objects.remove(bpy.data.objects["Anim"])
    bpy.context.scene.frame_set(7)
    target = bpy.data.objects["Target"]
    assert not preview.is_active(target) and target.data.shape_keys is None
    out = capfd.readouterr().out
    assert "liedt: live preview of 'Target' stopped: " in out


def test_refusals_use_the_one_error_path(scene):
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="Animated source and target are the same object"):
        bpy.ops.liedt.live_preview(source_rest="Rest", source_pose="Target", target="Target")
    assert data_snapshot() == before


def test_a_bake_is_not_previewed_frame_by_frame_and_the_preview_resumes(scene, tmp_path,
                                                                        monkeypatch):
    verts, faces = scene
    expected = expected_at(9, verts, faces)
    assert bpy.ops.liedt.live_preview(**PREVIEW) == {"FINISHED"}
    updates, real = [], preview.update
    monkeypatch.setattr(preview, "update", lambda *a: updates.append(1) or real(*a))
    assert bpy.ops.liedt.bake_animation(**PREVIEW, frame_start=1, frame_end=12,
                                        filepath=str(tmp_path / "b.pc2")) == {"FINISHED"}
    assert len(updates) == 1  # only the frame restored at the end (9), not the 12 baked
    bpy.data.objects["Target"].modifiers.clear()  # the bake's Mesh Cache would hide the preview
    np.testing.assert_allclose(evaluated(bpy.data.objects["Target"]), expected, rtol=0,
                               atol=ATOL)
