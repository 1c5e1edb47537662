# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Several targets in one call: every transfer operator takes target names or a collection, reads
and evaluates the source once (per frame), gives each target its own cache file, and writes
nothing unless every target passes its checks. Before this: one target per call, From Selection
refused more than three meshes, the cache kept 4 prepared targets and every bake defaulted to the
same //liedt_bake.pc2."""

import re

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, data_snapshot
from bpy_helpers import default_transfer as transfer  # the operators' defaults
from rig_scene import evaluated_positions, rig_body

from liedt_addon.blender import transfer_cache
from liedt_addon.core import pc2

NAMES = ("B", "C", "D")
FIRST, LAST = 2, 7


@pytest.fixture
def crowd(addon, anny_low):
    verts, faces = anny_low
    rest = build_mesh_object("A", verts[0, 0], faces)
    pose = build_mesh_object("A_pose", verts[0, 3], faces)
    collection = bpy.data.collections.new("Crowd")
    bpy.context.scene.collection.children.link(collection)
    targets = [build_mesh_object(n, verts[i + 1, 0], faces, collection)
               for i, n in enumerate(NAMES)]
    return {"rest": rest, "pose": pose, "targets": targets, "verts": verts,
            "faces": faces.astype(np.int64)}


def _positions(obj):
    return np.array([v.co[:] for v in obj.data.vertices])


@pytest.mark.parametrize("how", [{"targets": "B, C, D"}, {"target_collection": "Crowd"}])
def test_pose_onto_several_targets(crowd, how):
    verts, faces = crowd["verts"], crowd["faces"]
    assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", output_name="run",
                                       **how) == {"FINISHED"}
    for i, name in enumerate(NAMES):
        want = transfer(verts[0, 0], verts[0, 3], verts[i + 1, 0], faces)
        np.testing.assert_allclose(_positions(bpy.data.objects[f"{name}_run"]), want, atol=2e-6)


def test_shape_keys_onto_several_targets(crowd):
    rest = crowd["rest"]
    rest.shape_key_add(name="Basis", from_mix=False)
    key = rest.shape_key_add(name="smile", from_mix=False)
    for point, co in zip(key.data, crowd["verts"][0, 5]):
        point.co = co
    assert bpy.ops.liedt.transfer_shape_keys(source_rest="A", targets="B,C,D") == {"FINISHED"}
    for i, target in enumerate(crowd["targets"]):
        want = transfer(crowd["verts"][0, 0], crowd["verts"][0, 5], crowd["verts"][i + 1, 0],
                        crowd["faces"])
        got = np.array([p.co[:] for p in target.data.shape_keys.key_blocks["smile"].data])
        np.testing.assert_allclose(got, want, atol=2e-6)


def test_one_bad_target_changes_nothing(crowd, anny_low):
    build_mesh_object("Other", anny_low[0][1, 0][:100], [])  # another mesh, and no surface
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="'Other' has no faces"):
        bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", targets="B, Other")
    with pytest.raises(RuntimeError, match="Target 'B' is given twice"):
        bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", targets="B, C, B")
    with pytest.raises(RuntimeError, match="Targets ' , ' names no object"):
        bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose", targets=" , ")
    with pytest.raises(RuntimeError, match="no collection named 'Nope'"):
        bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose",
                                    target_collection="Nope")
    assert data_snapshot() == before


def test_bake_evaluates_the_source_once_per_frame(crowd, tmp_path):
    verts, faces = crowd["verts"], crowd["faces"]
    animated = build_mesh_object("A_anim", verts[0, 0], faces)
    rig_body(animated)
    evaluations = []
    handler = (lambda scene, *_: evaluations.append(scene.frame_current))
    bpy.app.handlers.frame_change_post.append(handler)
    try:
        assert bpy.ops.liedt.bake_animation(
            source_rest="A", source_pose="A_anim", targets="B, C, D", frame_start=FIRST,
            frame_end=LAST, filepath=str(tmp_path / "{target}.pc2"), batch_size=4,
        ) == {"FINISHED"}
    finally:
        bpy.app.handlers.frame_change_post.remove(handler)
    assert evaluations[:-1] == list(range(FIRST, LAST + 1))  # then back to the current frame
    scene = bpy.context.scene
    for i, target in enumerate(crowd["targets"]):
        samples, _header = pc2.read_pc2(tmp_path / f"{target.name}.pc2")
        for k, frame in enumerate(range(FIRST, LAST + 1)):
            scene.frame_set(frame)
            want = transfer(verts[0, 0], evaluated_positions(animated), verts[i + 1, 0], faces)
            np.testing.assert_allclose(samples[k], want, atol=2e-6)
            np.testing.assert_allclose(evaluated_positions(target), want, atol=2e-6)


def test_each_target_gets_its_own_default_cache(crowd, tmp_path):
    animated = build_mesh_object("A_anim", crowd["verts"][0, 0], crowd["faces"])
    rig_body(animated)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "crowd.blend"))
    assert bpy.ops.liedt.bake_animation(source_rest="A", source_pose="A_anim", targets="B, C",
                                        frame_start=1, frame_end=3) == {"FINISHED"}
    paths = [bpy.data.objects[n].modifiers["liedt Mesh Cache"].filepath for n in ("B", "C")]
    assert paths == ["//B_liedt.pc2", "//C_liedt.pc2"]
    assert (tmp_path / "B_liedt.pc2").exists() and (tmp_path / "C_liedt.pc2").exists()


def test_shared_cache_path_refused(crowd, tmp_path):
    animated = build_mesh_object("A_anim", crowd["verts"][0, 0], crowd["faces"])
    rig_body(animated)
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="would share the cache file"):
        bpy.ops.liedt.bake_animation(source_rest="A", source_pose="A_anim", targets="B, C",
                                     frame_start=1, frame_end=3,
                                     filepath=str(tmp_path / "one.pc2"))
    assert data_snapshot() == before
    assert not (tmp_path / "one.pc2").exists()


def test_from_selection_fills_several_targets(crowd):
    settings = bpy.context.scene.liedt
    settings.source_rest, settings.source_pose = crowd["rest"], crowd["pose"]
    for obj in bpy.data.objects:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = crowd["targets"][1]
    assert bpy.ops.liedt.from_selection() == {"FINISHED"}
    assert settings.targets == "B, C, D" and settings.target == crowd["targets"][1]
    assert (settings.source_rest, settings.source_pose) == (crowd["rest"], crowd["pose"])
    # The panel's targets drive the operator.
    assert bpy.ops.liedt.transfer_pose() == {"FINISHED"}
    assert all(f"{n}_A_pose" in bpy.data.objects for n in NAMES)
    # A script naming one target is not redirected to the panel's several.
    assert bpy.ops.liedt.transfer_pose(target="B", output_name="only_B") == {"FINISHED"}
    assert "only_B" in bpy.data.objects and "C_only_B" not in bpy.data.objects


def test_from_selection_many_needs_the_sources_picked(crowd):
    for obj in bpy.data.objects:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = crowd["targets"][0]
    with pytest.raises(RuntimeError, match="5 meshes selected: .* pick the source rest"):
        bpy.ops.liedt.from_selection()
    assert bpy.context.scene.liedt.targets == ""


def test_prepared_cache_keeps_ten_characters(addon, anny_low):
    verts, faces = anny_low
    obj = build_mesh_object("Body", verts[0, 0], faces)
    from liedt_addon.blender import mesh_io

    topology = mesh_io.mesh_topology(obj.data)
    transfer_cache.clear()
    firsts = [transfer_cache.prepared_transfer(topology, verts[s, p], "lie")
              for s in range(5) for p in (0, 1)]
    again = [transfer_cache.prepared_transfer(topology, verts[s, p], "lie")
             for s in range(5) for p in (0, 1)]
    assert all(a is b for a, b in zip(firsts, again))  # was: 4 kept, cycling 10 always cold
    # The limit is memory: a tiny budget keeps only the newest.
    limit = transfer_cache.MAX_BYTES
    try:
        transfer_cache.MAX_BYTES = 1
        transfer_cache.prepared_transfer(topology, verts[0, 2], "lie")
        assert transfer_cache.size() == 1
    finally:
        transfer_cache.MAX_BYTES = limit
        transfer_cache.clear()


def test_shape_key_bake_onto_several_targets(crowd):
    verts, faces = crowd["verts"], crowd["faces"]
    animated = build_mesh_object("A_anim", verts[0, 0], faces)
    rig_body(animated)
    assert bpy.ops.liedt.bake_animation(source_rest="A", source_pose="A_anim",
                                        target_collection="Crowd", frame_start=1, frame_end=4,
                                        output="SHAPE_KEYS") == {"FINISHED"}
    scene = bpy.context.scene
    for frame in (1, 4):
        scene.frame_set(frame)
        posed = evaluated_positions(animated)
        for i, target in enumerate(crowd["targets"]):
            want = transfer(verts[0, 0], posed, verts[i + 1, 0], faces)
            np.testing.assert_allclose(evaluated_positions(target), want, atol=2e-6)


def test_targets_sharing_one_mesh_get_no_keys_twice(crowd):
    """Two targets that are linked duplicates (one mesh): shape-key outputs would write every key
    twice into it (P and P.001), so they cancel with one message and nothing changed; new objects
    are copies, harmless."""
    twin = bpy.data.objects.new("B_twin", bpy.data.objects["B"].data)
    bpy.context.scene.collection.objects.link(twin)
    rest = crowd["rest"]
    rest.shape_key_add(name="Basis", from_mix=False)
    rest.shape_key_add(name="smile", from_mix=False)
    anim = build_mesh_object("A_anim", crowd["verts"][0, 0], crowd["faces"])
    anim.shape_key_add(name="Basis", from_mix=False)
    anim.shape_key_add(name="pose", from_mix=False).value = 1.0
    before = data_snapshot()
    message = ("Targets 'B' and 'B_twin' share the mesh 'B' (linked duplicates): their shape keys "
               "would be written twice into it")
    for op, kwargs in ((bpy.ops.liedt.transfer_shape_keys, {}),
                       (bpy.ops.liedt.transfer_pose, {"source_pose": "A_pose",
                                                      "output": "SHAPE_KEY"}),
                       (bpy.ops.liedt.bake_animation, {"source_pose": "A_anim",
                                                       "output": "SHAPE_KEYS", "frame_start": 1,
                                                       "frame_end": 2})):
        with pytest.raises(RuntimeError, match=re.escape(message)):
            op(source_rest="A", targets="B, C, B_twin", **kwargs)
        assert data_snapshot() == before
    assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_pose",
                                       targets="B, B_twin", output_name="run") == {"FINISHED"}
    assert {"B_run", "B_twin_run"} <= set(bpy.data.objects.keys())
