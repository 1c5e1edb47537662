# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake Animation operator: an armature-driven source baked onto another body.

The expected result of every frame is computed here from the source evaluated by Blender and the
core's one-shot ``transfer``; the bake must reproduce it through the Mesh Cache playback (PC2) or
through the keyed shape keys, frame by frame.
"""

import os
import re
import threading

import bpy
import numpy as np
import pytest
from bpy_helpers import animate_by_shape_key, build_mesh_object, data_snapshot
from bpy_helpers import default_transfer as transfer  # the operators' defaults
from rig_scene import rig_body

from liedt_addon.core import pc2

FIRST, LAST = 3, 10  # not starting at 1: Mesh Cache frame_start must follow the bake range
ATOL = 2e-6  # float32 storage of metre-scale coordinates


def evaluated_positions(obj):
    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    buf = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.attributes["position"].data.foreach_get("vector", buf)
    return buf.reshape(-1, 3).astype(np.float64)


@pytest.fixture
def scene_setup(addon, anny_low):
    verts = anny_low[0][:, 0].astype(np.float64)  # subjects in their rest pose
    faces = anny_low[1].astype(np.int64)
    rest = build_mesh_object("source_rest", verts[0], faces)
    animated = build_mesh_object("source_anim", verts[0], faces)
    target = build_mesh_object("target", verts[1], faces)
    rig = rig_body(animated)
    rig.name = "rig"  # the refusal cases name it
    return {"rest": rest, "animated": animated, "target": target, "rig": rig,
            "verts": verts, "faces": faces}


def expected_frames(setup, frames, method="lie", strength=1.0):
    """Core transfer of Blender's evaluated source, one frame at a time."""
    scene = bpy.context.scene
    keep = scene.frame_current
    out = {}
    for frame in frames:
        scene.frame_set(frame)
        posed = evaluated_positions(setup["animated"])
        out[frame] = transfer(setup["verts"][0], posed, setup["verts"][1], setup["faces"],
                              method=method, strength=strength)
    scene.frame_set(keep)
    return out


def test_pc2_bake_plays_back_exactly_on_every_frame(scene_setup, tmp_path, capfd):
    scene = bpy.context.scene
    scene.frame_set(7)
    path = tmp_path / "bake.pc2"
    result = bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        frame_start=FIRST, frame_end=LAST, output="PC2", filepath=str(path), batch_size=3,
    )
    assert result == {"FINISHED"}
    assert scene.frame_current == 7
    # Background mode: progress goes to stdout, one line per batch.
    lines = capfd.readouterr().out.splitlines()
    progress = [line for line in lines if line.startswith("liedt: bake: ")
                and "prepare" not in line]
    assert progress == ["liedt: bake: 0/8"] + [f"liedt: bake: {n}/8 frames" for n in (3, 6, 8)]
    # The factorisation's stages come first, each with the time elapsed.
    stages = [re.fullmatch(r"liedt: bake: prepare: (\w+) \((\d+\.\d\d) s\)", line)
              for line in lines if line.startswith("liedt: bake: prepare")]
    assert [m.group(1) for m in stages] == ["assembly", "factorisation", "placement", "frames",
                                            "done"]
    elapsed = [float(m.group(2)) for m in stages]
    assert elapsed == sorted(elapsed)

    target = scene_setup["target"]
    caches = [m for m in target.modifiers if m.type == "MESH_CACHE"]
    assert len(caches) == 1 and caches[0].cache_format == "PC2"
    assert caches[0].frame_start == FIRST
    samples, header = pc2.read_pc2(path)
    assert header.num_samples == LAST - FIRST + 1 and header.num_points == 1229

    expected = expected_frames(scene_setup, range(FIRST, LAST + 1))
    moves = [np.abs(expected[f + 1] - expected[f]).max() for f in range(FIRST, LAST)]
    assert min(moves) > 1000 * ATOL  # a playback one frame off could not pass
    for frame in range(FIRST, LAST + 1):
        scene.frame_set(frame)
        played = evaluated_positions(target)
        np.testing.assert_allclose(played, expected[frame], rtol=0, atol=ATOL,
                                   err_msg=f"frame {frame}")
        np.testing.assert_allclose(samples[frame - FIRST], expected[frame], rtol=0, atol=ATOL)
    # Source objects are never modified.
    assert len(scene_setup["animated"].modifiers) == 1
    assert scene_setup["rest"].modifiers[:] == []


def test_threaded_transfer_gives_the_same_bytes_as_one_thread(scene_setup, tmp_path,
                                                             monkeypatch):
    from liedt_addon.blender.operators import bake_job

    caches = {}
    for workers in (1, 3):
        monkeypatch.setattr(bake_job, "WORKERS", workers)
        path = tmp_path / f"w{workers}.pc2"
        assert bpy.ops.liedt.bake_animation(
            source_rest="source_rest", source_pose="source_anim", target="target",
            frame_start=1, frame_end=LAST, filepath=str(path), batch_size=2, overwrite=True,
        ) == {"FINISHED"}
        caches[workers] = path.read_bytes()
    assert caches[1] == caches[3]


def test_rebake_replaces_only_when_asked(scene_setup, tmp_path):
    path = tmp_path / "bake.pc2"
    kwargs = {"source_pose": "source_anim", "source_rest": "source_rest", "target": "target",
              "frame_start": FIRST, "frame_end": LAST, "filepath": str(path)}
    assert bpy.ops.liedt.bake_animation(**kwargs) == {"FINISHED"}
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.liedt.bake_animation(**kwargs, strength=0.5)
    assert path.read_bytes() == before

    target = bpy.data.objects["target"]
    cache = target.modifiers[0]
    cache.forward_axis, cache.frame_start, cache.factor = "NEG_X", 0.0, 0.3  # user fiddling
    assert bpy.ops.liedt.bake_animation(**kwargs, strength=0.5, overwrite=True) == {"FINISHED"}
    assert [m.type for m in target.modifiers] == ["MESH_CACHE"]
    expected = expected_frames(scene_setup, [FIRST + 2], strength=0.5)
    bpy.context.scene.frame_set(FIRST + 2)
    np.testing.assert_allclose(evaluated_positions(target), expected[FIRST + 2], atol=ATOL,
                               rtol=0)

    # A different file but the liedt modifier still there: also needs consent.
    with pytest.raises(RuntimeError, match="Mesh Cache"):
        bpy.ops.liedt.bake_animation(**{**kwargs, "filepath": str(tmp_path / "other.pc2")})
    assert not (tmp_path / "other.pc2").exists()


def test_liedt_modifier_goes_first_and_user_mesh_cache_is_left_alone(scene_setup, tmp_path,
                                                                     capfd):
    target = scene_setup["target"]
    user_cache = target.modifiers.new("My Cache", "MESH_CACHE")
    user_cache.filepath = "/somewhere/else.pc2"
    path = tmp_path / "b.pc2"
    assert bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        frame_start=FIRST, frame_end=FIRST + 1, filepath=str(path),
    ) == {"FINISHED"}
    assert [m.name for m in target.modifiers][1:] == ["My Cache"]
    assert "Warning: 'target' also has the modifiers My Cache" in capfd.readouterr().out
    assert target.modifiers[0].filepath == str(path)
    assert user_cache.filepath == "/somewhere/else.pc2"


def test_relative_path_next_to_saved_blend_file(scene_setup, tmp_path):
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    assert bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        frame_start=FIRST, frame_end=FIRST + 2, filepath="//cache/../anim.pc2",
    ) == {"FINISHED"}
    samples, header = pc2.read_pc2(tmp_path / "anim.pc2")
    assert header.num_samples == 3
    # The modifier keeps the relative path so the .blend and its cache can move together...
    target = bpy.data.objects["target"]
    assert target.modifiers[0].filepath == "//cache/../anim.pc2"
    # ...and Blender resolves it: the playback is the baked sample.
    bpy.context.scene.frame_set(FIRST + 1)
    np.testing.assert_allclose(evaluated_positions(target), samples[1], rtol=0, atol=ATOL)
    assert np.abs(samples[1] - scene_setup["verts"][1]).max() > 1e-3


def test_panel_pickers_and_own_rest_shape(scene_setup, tmp_path):
    """Empty names: the panel's pickers; no source rest: the animated object's undeformed mesh."""
    settings = bpy.context.scene.liedt
    settings.source_pose = scene_setup["animated"]
    settings.target = scene_setup["target"]
    path = tmp_path / "panel.pc2"
    assert bpy.ops.liedt.bake_animation(
        frame_start=FIRST, frame_end=FIRST + 3, filepath=str(path)
    ) == {"FINISHED"}
    expected = expected_frames(scene_setup, range(FIRST, FIRST + 4))
    samples, _ = pc2.read_pc2(path)
    for i, frame in enumerate(range(FIRST, FIRST + 4)):
        np.testing.assert_allclose(samples[i], expected[frame], rtol=0, atol=ATOL)


def test_unset_options_follow_the_panel_and_the_scene_range(scene_setup, tmp_path):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 4, 6
    scene.liedt.method, scene.liedt.strength = "SUMNER", 0.7
    path = tmp_path / "panel_options.pc2"
    assert bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        filepath=str(path),
    ) == {"FINISHED"}
    samples, header = pc2.read_pc2(path)
    assert (header.start_frame, header.num_samples) == (4.0, 3)
    expected = expected_frames(scene_setup, range(4, 7), method="sumner", strength=0.7)
    for i, frame in enumerate(range(4, 7)):
        np.testing.assert_allclose(samples[i], expected[frame], rtol=0, atol=ATOL)

    # Options given by the caller win over the panel.
    assert bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        filepath=str(path), overwrite=True, method="LIE", strength=1.0, frame_start=5, frame_end=5,
    ) == {"FINISHED"}
    samples, header = pc2.read_pc2(path)
    assert (header.start_frame, header.num_samples) == (5.0, 1)
    np.testing.assert_allclose(samples[0], expected_frames(scene_setup, [5])[5], rtol=0,
                               atol=ATOL)


def test_mask_vertex_group_weights_the_bake(scene_setup, tmp_path):
    target = scene_setup["target"]
    x = scene_setup["verts"][1][:, 0]
    weights = np.round(np.clip((x - x.min()) / (x.max() - x.min()), 0, 1), 2)
    group = target.vertex_groups.new(name="mask")
    for w in np.unique(weights[weights > 0]):
        group.add(np.flatnonzero(weights == w).tolist(), float(w), "REPLACE")
    path = tmp_path / "masked.pc2"
    assert bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        frame_start=FIRST, frame_end=FIRST + 2, filepath=str(path), mask_vertex_group="mask",
        strength=0.8,
    ) == {"FINISHED"}
    samples, _ = pc2.read_pc2(path)
    scene = bpy.context.scene
    for i, frame in enumerate(range(FIRST, FIRST + 3)):
        scene.frame_set(frame)
        posed = evaluated_positions(scene_setup["animated"])
        expected = transfer(scene_setup["verts"][0], posed, scene_setup["verts"][1],
                            scene_setup["faces"], strength=0.8, weights=weights)
        np.testing.assert_allclose(samples[i], expected, rtol=0, atol=ATOL)
        unmasked = transfer(scene_setup["verts"][0], posed, scene_setup["verts"][1],
                            scene_setup["faces"], strength=0.8)
        assert np.abs(samples[i] - unmasked).max() > 1e-3  # the mask really was applied


def test_shape_key_bake_keys_each_frame_on_and_off(scene_setup):
    scene = bpy.context.scene
    scene.frame_set(1)
    result = bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        frame_start=FIRST, frame_end=LAST, output="SHAPE_KEYS", method="SUMNER", batch_size=4,
    )
    assert result == {"FINISHED"}
    assert scene.frame_current == 1
    target = scene_setup["target"]
    key_blocks = target.data.shape_keys.key_blocks
    names = [f"liedt_f{f:04d}" for f in range(FIRST, LAST + 1)]
    assert [k.name for k in key_blocks] == ["Basis", *names]
    np.testing.assert_array_equal(
        np.array([p.co for p in key_blocks["Basis"].data]),
        scene_setup["verts"][1].astype(np.float32),
    )

    expected = expected_frames(scene_setup, range(FIRST, LAST + 1), method="sumner")
    for frame in range(FIRST - 1, LAST + 2):
        scene.frame_set(frame)
        values = {name: key_blocks[name].value for name in names}
        on = f"liedt_f{min(max(frame, FIRST), LAST):04d}"  # the first/last frame is held
        assert values == {name: (1.0 if name == on else 0.0) for name in names}, frame
        held = min(max(frame, FIRST), LAST)  # outside the range: the nearest end, like PC2
        key = np.array([p.co for p in key_blocks[on].data])
        np.testing.assert_allclose(key, expected[held], rtol=0, atol=ATOL)
        np.testing.assert_allclose(evaluated_positions(target), expected[held],
                                   rtol=0, atol=ATOL)


def _value_curves(obj):
    """{key name: its value F-curve} of the object's key action (either action layout)."""
    from liedt_addon.blender.drivers import action_fcurves

    out = {}
    for curve in action_fcurves(obj.data.shape_keys):
        out[curve.data_path.split('"')[1]] = curve
    return out


def test_baked_key_curves_are_the_ones_keyframe_insert_makes(scene_setup):
    """The bake makes most key curves directly (keyframe_insert is quadratic over many keys): each
    must be the curve Blender's own keyframe_insert makes for the same keyframes, handles and
    in-between values included, also beside a key action the target had already."""
    target = scene_setup["target"]
    target.shape_key_add(name="Basis", from_mix=False)
    own = target.shape_key_add(name="smile", from_mix=False)
    own.keyframe_insert("value", frame=1)  # the target's key action, kept by the bake
    assert bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        frame_start=FIRST, frame_end=FIRST + 4, output="SHAPE_KEYS") == {"FINISHED"}
    curves = _value_curves(target)
    assert sorted(curves) == sorted(["smile"] + [f"liedt_f{f:04d}" for f in range(FIRST,
                                                                                 FIRST + 5)])
    # The reference: keyframe_insert on a key of a fresh object, the same keyframes.
    reference = build_mesh_object("reference", scene_setup["verts"][1], scene_setup["faces"])
    reference.shape_key_add(name="Basis", from_mix=False)
    for frame in range(FIRST, FIRST + 5):
        key = reference.shape_key_add(name=f"liedt_f{frame:04d}", from_mix=False)
        points = [(at, 1.0 if at == frame else 0.0) for at in (frame - 1, frame, frame + 1)
                  if FIRST <= at <= FIRST + 4 or at == frame]
        for at, value in points:
            key.value = value
            key.keyframe_insert("value", frame=at)
    expected = _value_curves(reference)
    for name, curve in expected.items():
        got = curves[name]
        assert len(got.keyframe_points) == len(curve.keyframe_points), name
        for a, b in zip(got.keyframe_points, curve.keyframe_points):
            assert (a.interpolation, a.handle_left_type, a.handle_right_type) == (
                b.interpolation, b.handle_left_type, b.handle_right_type), name
            for attribute in ("co", "handle_left", "handle_right"):
                np.testing.assert_allclose(getattr(a, attribute), getattr(b, attribute),
                                           rtol=0, atol=1e-6, err_msg=f"{name} {attribute}")
        for t in np.arange(FIRST - 2, FIRST + 7, 0.25):
            assert got.evaluate(t) == pytest.approx(curve.evaluate(t), abs=1e-6), (name, t)


def _record_mutes(target, log):
    def record(scene, *_):
        log.append((scene.frame_current, {n: c.mute for n, c in _value_curves(target).items()}))
    return record


@pytest.mark.parametrize("fails", [False, True])
def test_a_rebake_steps_its_frames_with_the_targets_key_curves_muted(scene_setup, fails):
    """Blender evaluates every keyed shape key at each frame change (quadratic in their number),
    so a re-bake onto an earlier bake's keys mutes the target's key curves while it steps the
    source's frames, and leaves them as they were after it, done or failed."""
    target = scene_setup["target"]
    target.shape_key_add(name="Basis", from_mix=False)
    for name in ("smile", "frown"):
        target.shape_key_add(name=name, from_mix=False).keyframe_insert("value", frame=1)
    kwargs = {"source_rest": "source_rest", "source_pose": "source_anim", "target": "target",
              "frame_start": FIRST, "frame_end": LAST, "output": "SHAPE_KEYS",
              "overwrite": True}
    assert bpy.ops.liedt.bake_animation(**kwargs) == {"FINISHED"}
    _value_curves(target)["frown"].mute = True  # muted by the user: stays so
    if fails:  # the source's topology changes at frame 8, found mid-bake
        subsurf = scene_setup["animated"].modifiers.new("Subdivision", "SUBSURF")
        for frame, levels in ((1, 0), (7, 0), (8, 1)):
            subsurf.levels = levels
            subsurf.keyframe_insert("levels", frame=frame)
    bpy.context.scene.frame_set(1)
    log = []
    handler = _record_mutes(target, log)
    bpy.app.handlers.frame_change_pre.append(handler)
    try:
        if fails:
            with pytest.raises(RuntimeError, match="At frame 8"):
                bpy.ops.liedt.bake_animation(**kwargs, strength=0.5)
        else:
            assert bpy.ops.liedt.bake_animation(**kwargs, strength=0.5) == {"FINISHED"}
    finally:
        bpy.app.handlers.frame_change_pre.remove(handler)
    stepped = [frame for frame, _ in log[:-1]]
    assert stepped == list(range(FIRST, 9 if fails else LAST + 1))
    assert all(all(mutes.values()) for _, mutes in log[:-1])  # every frame the bake evaluated
    assert log[-1][0] == 1  # the frame restored, with the curves as they were
    assert {n: m for n, m in log[-1][1].items() if "liedt" not in n} == {"smile": False,
                                                                         "frown": True}
    after = {n: c.mute for n, c in _value_curves(target).items()}
    assert after == {"smile": False, "frown": True,
                     **{f"liedt_f{f:04d}": False for f in range(FIRST, LAST + 1)}}


def test_a_key_action_the_source_shares_with_the_target_stays_playing(scene_setup, tmp_path):
    # Drivers + Same Action gives the target the source's key action itself: muting the target's
    # curves would freeze the source, and the bake would read one pose.
    setup = scene_setup
    animated, target = setup["animated"], setup["target"]
    animate_by_shape_key(animated, setup["verts"][2], keys=((FIRST, 0.0), (LAST, 1.0)))
    target.shape_key_add(name="Basis", from_mix=False)
    target.shape_key_add(name="pose", from_mix=False)
    target.data.shape_keys.animation_data_create()
    target.data.shape_keys.animation_data.action = \
        animated.data.shape_keys.animation_data.action
    log = []
    handler = _record_mutes(animated, log)
    bpy.app.handlers.frame_change_pre.append(handler)
    try:
        assert bpy.ops.liedt.bake_animation(
            source_rest="source_rest", source_pose="source_anim", target="target",
            frame_start=FIRST, frame_end=LAST, output="PC2",
            filepath=str(tmp_path / "b.pc2")) == {"FINISHED"}
    finally:
        bpy.app.handlers.frame_change_pre.remove(handler)
    assert log and not any(any(mutes.values()) for _, mutes in log)
    samples, _ = pc2.read_pc2(tmp_path / "b.pc2")
    expected = expected_frames(setup, range(FIRST, LAST + 1))
    for frame in range(FIRST, LAST + 1):
        np.testing.assert_allclose(samples[frame - FIRST], expected[frame], rtol=0, atol=ATOL)


def test_shape_key_names_clash_needs_overwrite(scene_setup):
    kwargs = {"source_rest": "source_rest", "source_pose": "source_anim", "target": "target",
              "frame_start": FIRST, "frame_end": FIRST + 1, "output": "SHAPE_KEYS"}
    assert bpy.ops.liedt.bake_animation(**kwargs) == {"FINISHED"}
    keys = bpy.data.objects["target"].data.shape_keys.key_blocks
    first_key = np.array([p.co for p in keys[1].data])
    with pytest.raises(RuntimeError, match="liedt_f0003"):
        bpy.ops.liedt.bake_animation(**kwargs, strength=0.3)
    np.testing.assert_array_equal(np.array([p.co for p in keys[1].data]), first_key)
    assert bpy.ops.liedt.bake_animation(**kwargs, strength=0.3, overwrite=True) == {"FINISHED"}
    assert len(keys) == 3
    assert np.abs(np.array([p.co for p in keys[1].data]) - first_key).max() > 1e-3


# -- bad input: a specific message, CANCELLED, nothing created or changed ----------------------


def snapshot(folder):
    """Everything a failed bake could have touched: bpy.data (shared helper), the actions and
    armatures it does not list, and the output folder."""
    state = data_snapshot()
    state["actions"] = sorted(a.name for a in bpy.data.actions)
    state["armatures"] = sorted(a.name for a in bpy.data.armatures)
    state["files"] = sorted(os.listdir(folder))
    return state


def _make_bad_object(setup, kind):
    verts, faces = setup["verts"], setup["faces"]
    if kind == "edit_mode":
        bpy.context.view_layer.objects.active = setup["target"]
        bpy.ops.object.mode_set(mode="EDIT")
        return setup["target"].name
    if kind == "subdivided":  # same mesh data, but a modifier adds vertices when evaluated
        animated = setup["animated"]
        animated.modifiers.new("Subdivision", "SUBSURF").levels = 1
        return animated.name
    if kind == "vertex_count":
        return build_mesh_object("small", verts[1][:-1], faces[(faces < 1228).all(axis=1)]).name
    rewired = faces.copy()
    rewired[17] = rewired[17][[0, 2, 1]]  # same vertex count, polygon 17 differs
    return build_mesh_object("rewired", verts[1], rewired).name


BAD_INPUTS = {
    "frame_range": ({"frame_start": 10, "frame_end": 4}, "before frame start"),
    # A missing folder is made (as Blender's caches do); one under a file cannot be.
    "folder_under_a_file": ({"filepath": "{tmp}/existing.pc2/folder/x.pc2"}, "is a file"),
    "path_is_folder": ({"filepath": "{tmp}"}, "is a directory"),
    "relative_unsaved": ({"filepath": "//x.pc2"}, "not saved"),
    "existing_file": ({"filepath": "{tmp}/existing.pc2"}, "already exists"),
    # A target may have another mesh (test_cross_topology.py); the animated source may not.
    "vertex_count": ({"source_pose": "<vertex_count>"},
                     "Vertex counts differ: animated source 'small' has 1228"),
    "topology": ({"source_pose": "<topology>"}, "polygon 17 of animated source 'rewired'"),
    "not_a_mesh": ({"target": "rig"}, "not a mesh"),
    "edit_mode": ({"target": "<edit_mode>"}, "Edit Mode"),
    "source_not_a_mesh": ({"source_pose": "rig"}, "not a mesh"),
    "same_object": ({"target": "source_anim"},
                    "Animated source and target are the same object 'source_anim'"),
    "evaluated_topology": ({"source_pose": "<subdivided>"}, "changes the topology"),
    "no_such_object": ({"source_rest": "nobody"}, "there is no object named 'nobody'"),
    "missing_mask": ({"mask_vertex_group": "nope"}, "no vertex group 'nope'"),
    "no_target": ({"target": ""}, "Target is not set"),
    "use_modifiers_off": ({"use_modifiers": False}, "use_modifiers"),
    "key_prefix_empty": ({"output": "SHAPE_KEYS", "shape_key_prefix": ""}, "prefix is empty"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_is_cancelled_with_nothing_changed(scene_setup, tmp_path, case):
    overrides, message = BAD_INPUTS[case]
    (tmp_path / "existing.pc2").write_bytes(b"keep me")
    kwargs = {"source_rest": "source_rest", "source_pose": "source_anim", "target": "target",
              "frame_start": FIRST, "frame_end": LAST, "filepath": str(tmp_path / "new.pc2")}
    for name, value in overrides.items():
        if isinstance(value, str) and value.startswith("<"):
            value = _make_bad_object(scene_setup, value.strip("<>"))
        elif isinstance(value, str):
            value = value.format(tmp=tmp_path)
        kwargs[name] = value
    bpy.context.scene.frame_set(5)
    before = snapshot(tmp_path)
    frames_visited = []

    def count_frame_changes(scene, *_):
        frames_visited.append(scene.frame_current)

    bpy.app.handlers.frame_change_pre.append(count_frame_changes)
    try:
        with pytest.raises(RuntimeError, match=message):
            bpy.ops.liedt.bake_animation(**kwargs)
    finally:
        bpy.app.handlers.frame_change_pre.remove(count_frame_changes)
    assert frames_visited == []  # rejected before any frame was evaluated
    after = snapshot(tmp_path)
    assert after == before
    assert (tmp_path / "existing.pc2").read_bytes() == b"keep me"


def test_linked_target_is_refused(scene_setup, tmp_path):
    library = tmp_path / "library.blend"
    bpy.data.libraries.write(str(library), {scene_setup["target"].data, scene_setup["target"]})
    with bpy.data.libraries.load(str(library), link=True) as (_in_file, linked):
        linked.objects = ["target"]
    linked_target = linked.objects[0]
    bpy.context.scene.collection.objects.link(linked_target)
    assert linked_target.library is not None
    before = snapshot(tmp_path)
    with pytest.raises(RuntimeError, match="linked from a library"):
        bpy.ops.liedt.bake_animation(
            source_rest="source_rest", source_pose="source_anim",
            target=linked_target.name_full, frame_start=FIRST, frame_end=LAST,
            filepath=str(tmp_path / "x.pc2"),
        )
    assert snapshot(tmp_path) == before


def test_topology_change_during_the_range_cancels_mid_bake_cleanly(scene_setup, tmp_path):
    """Subdivision switched on at frame 8: found while baking, after batches were in flight."""
    subsurf = scene_setup["animated"].modifiers.new("Subdivision", "SUBSURF")
    for frame, levels in ((1, 0), (7, 0), (8, 1)):
        subsurf.levels = levels
        subsurf.keyframe_insert("levels", frame=frame)
    bpy.context.scene.frame_set(2)
    before = snapshot(tmp_path)
    with pytest.raises(RuntimeError, match="At frame 8: .*changes the topology"):
        bpy.ops.liedt.bake_animation(
            source_rest="source_rest", source_pose="source_anim", target="target",
            frame_start=FIRST, frame_end=LAST, filepath=str(tmp_path / "x.pc2"), batch_size=2,
        )
    assert snapshot(tmp_path) == before  # no cache file, no modifier, frame 2 again


def test_out_of_range_strength_is_refused_not_clamped(scene_setup, tmp_path):
    before = snapshot(tmp_path)
    with pytest.raises(RuntimeError, match=r"strength 2\.5 is outside \[-1, 2\]"):
        bpy.ops.liedt.bake_animation(source_rest="source_rest", source_pose="source_anim",
                                     target="target", frame_start=FIRST, frame_end=LAST,
                                     filepath=str(tmp_path / "x.pc2"), strength=2.5)
    assert snapshot(tmp_path) == before


def test_new_object_from_a_baked_target_drops_the_liedt_cache(scene_setup, tmp_path):
    """A pose written to a copy of a target that carries a liedt Mesh Cache must not be replaced
    by the old bake on playback."""
    assert bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        frame_start=FIRST, frame_end=LAST, filepath=str(tmp_path / "b.pc2")) == {"FINISHED"}
    assert bpy.ops.liedt.transfer_pose(
        source_rest="source_rest", source_pose="source_anim", target="target",
        use_modifiers=True, output="NEW_OBJECT", output_name="posed") == {"FINISHED"}
    posed = bpy.data.objects["posed"]
    assert not [m for m in posed.modifiers if m.type == "MESH_CACHE"]
    assert [m.name for m in scene_setup["target"].modifiers] == ["liedt Mesh Cache"]
    np.testing.assert_allclose(evaluated_positions(posed),
                               np.array([v.co[:] for v in posed.data.vertices]), atol=0)


def test_bake_batches_do_not_split_onto_more_threads(scene_setup, monkeypatch):
    # The bake's own workers already run batches side by side: the engine's work threads
    # (core.threads.in_parts) must stay off inside them, or the two would oversubscribe the cores.
    from liedt_addon.core import threads

    monkeypatch.setattr(threads, "WORK_THREADS", 2)
    calls = []
    real_in_parts = threads.in_parts

    def in_parts(work, n_items, max_parts):
        calls.append((threading.current_thread() is threading.main_thread(),
                      getattr(threads._local, "serial", False)))
        return real_in_parts(work, n_items, max_parts)
    monkeypatch.setattr(threads, "in_parts", in_parts)
    result = bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        frame_start=FIRST, frame_end=LAST, output="SHAPE_KEYS", batch_size=4)
    assert result == {"FINISHED"}
    assert calls and all(not on_main and serial for on_main, serial in calls)


def test_joint_aware_bake_of_a_large_target_says_what_it_costs(scene_setup, monkeypatch, capfd):
    from liedt_addon.blender import checks

    monkeypatch.setattr(checks, "JOINT_AWARE_SLOW_TRIANGLES", 1000)
    n_triangles = len(scene_setup["faces"])
    capfd.readouterr()
    assert bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target",
        frame_start=FIRST, frame_end=LAST, output="SHAPE_KEYS") == {"FINISHED"}
    assert (f"Joint-Aware corrected the {n_triangles:,}-triangle result of 'target' for "
            f"each of the {LAST - FIRST + 1} poses") in capfd.readouterr().out


def test_bad_thread_count_in_the_environment_cancels_the_bake_leaving_nothing(scene_setup,
                                                                              monkeypatch,
                                                                              tmp_path):
    # The bake's workers run serially, but a bad LIEDT_THREADS is still reported, not ignored.
    monkeypatch.setenv("LIEDT_THREADS", "0")
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="LIEDT_THREADS must be a positive whole number"):
        bpy.ops.liedt.bake_animation(
            source_rest="source_rest", source_pose="source_anim", target="target",
            frame_start=FIRST, frame_end=LAST, output="PC2", filepath=str(tmp_path / "x.pc2"))
    assert data_snapshot() == before
    assert list(tmp_path.iterdir()) == []
