# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Targets whose mesh differs from the source's: every operator that takes a target goes through
the one cached correspondence and gives the engine's result (a direct core call with the same
correspondence), says so in its report, and leaves nothing behind when the fit fails. The target is
the low-resolution Anny body of another subject, decimated by Blender's own modifier; a shared mesh
keeps the direct path."""

import re

import bpy
import numpy as np
import pytest
from bpy_helpers import animate_by_shape_key, build_mesh_object, data_snapshot, key_co, positions_of

from liedt_addon import core
from liedt_addon.blender import drivers, markers, mesh_io, transfer_cache
from liedt_addon.core import pc2

ATOL = 1e-5  # float32 storage of the results
CROSS_INFO = re.compile(r"'Target': different mesh: transferred through a correspondence "
                        r"fitted in \d+\.\d\d s( \(reused\))?, "
                        r"mean fit distance \d+\.\d\d mm")


def decimated(name, verts, faces, ratio=0.5):
    """A mesh object of ``verts``/``faces`` with Blender's Decimate (collapse) applied: the same
    body on another mesh."""
    base = build_mesh_object(f"{name}_full", verts, faces)
    modifier = base.modifiers.new("decimate", "DECIMATE")
    modifier.ratio = ratio
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = bpy.data.meshes.new_from_object(base.evaluated_get(depsgraph))
    bpy.data.objects.remove(base)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def unit_cube(name):
    """A mesh object of a unit cube (six quads): no body fits onto it."""
    cube = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    return build_mesh_object(name, cube, quads)


@pytest.fixture
def scene(addon, anny_low):
    """SrcRest/SrcPose (subject 0 at rest and pose 3, shape keys P1, P2), Target (subject 1,
    decimated), Same (subject 1 on the source's mesh)."""
    verts, faces = anny_low
    rest = build_mesh_object("SrcRest", verts[0, 0], faces)
    build_mesh_object("SrcPose", verts[0, 3], faces)
    build_mesh_object("Same", verts[1, 0], faces)
    rest.shape_key_add(name="Basis", from_mix=False)
    for i, pose in ((1, 1), (2, 5)):
        key = rest.shape_key_add(name=f"P{i}", from_mix=False)
        key.points.foreach_set("co", verts[0, pose].astype(np.float32).ravel())
    target = decimated("Target", verts[1, 0], faces)
    assert 0 < len(target.data.vertices) < len(verts[1, 0]) - 100
    transfer_cache.clear()
    return verts, faces


def engine(source, target, poses, **kwargs):
    """The engine's transfer of ``poses`` through the cached correspondence (the operators' own
    fit), called directly with the operators' default options."""
    source_topo, target_topo = (mesh_io.mesh_topology(o.data) for o in (source, target))
    source_rest = mesh_io.rest_positions(source).astype(np.float64)
    target_rest = mesh_io.rest_positions(target).astype(np.float64)
    fit = transfer_cache.correspondence(source_topo, source_rest, target_topo, target_rest,
                                        kwargs.pop("markers", None))
    assert fit.origin == "cached"  # the operator fitted it: this call only looks it up
    transfer = core.CrossTopologyTransfer(
        source_rest, mesh_io.triangulate(source_topo, source_rest), target_rest,
        mesh_io.triangulate(target_topo, target_rest), method=kwargs.pop("method", "lie"),
        adaptive=kwargs.pop("adaptive", True), correspondence=fit.correspondence)
    return transfer(np.asarray(poses, np.float64), **kwargs)


class FitCounter:
    """Counts the engine's correspondence fits (the real engine runs)."""

    def __init__(self, monkeypatch):
        self.calls = 0
        real = core.correspond

        def counted(*args, **kwargs):
            self.calls += 1
            return real(*args, **kwargs)

        monkeypatch.setattr(core, "correspond", counted)


def test_the_same_body_at_another_resolution_is_bound_to_it_and_the_report_says_so(scene,
                                                                                   capsys):
    verts, faces = scene
    decimated("LOD", verts[0, 0], faces)  # the source's own body, decimated
    for target, same in (("LOD", True), ("Target", False)):
        assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                           target=target, output_name=f"{target}_posed") \
            == {"FINISHED"}
        out = capsys.readouterr().out
        assert re.search(rf"'{target}': different mesh: transferred through a correspondence", out)
        assert ("one surface at two resolutions: bound to it directly, not fitted" in out) == same
        want = engine(bpy.data.objects["SrcRest"], bpy.data.objects[target], verts[0, 3])
        np.testing.assert_allclose(positions_of(bpy.data.objects[f"{target}_posed"]), want,
                                   atol=ATOL)
        # Correspondence (the viewport's look at it) says the same, in its report and summary.
        assert bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target=target) \
            == {"FINISHED"}
        out = capsys.readouterr().out
        assert ("one surface at two resolutions: bound to it directly, not fitted" in out) == same
        summary = bpy.data.objects[target]["liedt_correspondence"]
        assert bool(summary["same_surface"]) == same


def test_pose_onto_another_mesh_then_reused(scene, capsys, monkeypatch):
    verts, _faces = scene
    fits = FitCounter(monkeypatch)
    source, target = bpy.data.objects["SrcRest"], bpy.data.objects["Target"]
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target", output_name="posed") == {"FINISHED"}
    out = capsys.readouterr().out
    assert CROSS_INFO.search(out) and "reused" not in out
    assert fits.calls == 1
    want = engine(source, target, verts[0, 3])
    np.testing.assert_allclose(positions_of(bpy.data.objects["posed"]), want, atol=ATOL)
    assert positions_of(bpy.data.objects["posed"]).shape == positions_of(target).shape
    # A second transfer (another method, as a shape key) reuses the correspondence.
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target", output="SHAPE_KEY", method="SUMNER",
                                       joint_aware=False, strength=0.5) == {"FINISHED"}
    assert re.search(r"'Target': different mesh: transferred through a correspondence fitted in "
                     r"\d+\.\d\d s \(reused\)", capsys.readouterr().out)
    assert fits.calls == 1
    want = engine(source, target, verts[0, 3], method="sumner", adaptive=False, strength=0.5)
    key = target.data.shape_keys.key_blocks["SrcPose"]
    np.testing.assert_allclose(key_co(key), want, atol=ATOL)


def test_edited_rest_fits_again(scene, monkeypatch):
    verts, _faces = scene
    fits = FitCounter(monkeypatch)
    kwargs = {"source_rest": "SrcRest", "source_pose": "SrcPose", "target": "Target"}
    assert bpy.ops.liedt.transfer_pose(**kwargs) == {"FINISHED"}
    target = bpy.data.objects["Target"]
    co = positions_of(target) * 1.01  # the target's rest shape edited (scaled up)
    target.data.vertices.foreach_set("co", co.astype(np.float32).ravel())
    target.data.update()
    assert bpy.ops.liedt.transfer_pose(**kwargs, output_name="again") == {"FINISHED"}
    assert fits.calls == 2
    np.testing.assert_allclose(positions_of(bpy.data.objects["again"]),
                               engine(bpy.data.objects["SrcRest"], target, verts[0, 3]),
                               atol=ATOL)


def test_same_mesh_keeps_the_direct_path(scene, capsys, monkeypatch):
    verts, faces = scene
    fits = FitCounter(monkeypatch)
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Same", output_name="direct") == {"FINISHED"}
    assert "different mesh" not in capsys.readouterr().out
    assert fits.calls == 0
    entries = [value for value, _ in transfer_cache._cache.values()]
    assert len(entries) == 1 and type(entries[0]) is core.Transfer
    want = core.Transfer(verts[0, 0], verts[1, 0], faces, adaptive=True)(verts[0, 3])
    np.testing.assert_array_equal(positions_of(bpy.data.objects["direct"]),
                                  want.astype(np.float32))


def test_shape_keys_onto_another_mesh(scene, capsys, monkeypatch):
    """Keys, a relative key (P2 on P1: its bases passed per call) and the key action, carried as
    on a shared mesh."""
    verts, _faces = scene
    fits = FitCounter(monkeypatch)
    source, target = bpy.data.objects["SrcRest"], bpy.data.objects["Target"]
    source_keys = source.data.shape_keys.key_blocks
    source_keys["P2"].relative_key = source_keys["P1"]
    source_keys["P1"].keyframe_insert("value", frame=1)
    assert bpy.ops.liedt.transfer_shape_keys(source_rest="SrcRest",
                                             target="Target") == {"FINISHED"}
    out = capsys.readouterr().out
    assert CROSS_INFO.search(out) and "carried 0 drivers and 1 key-action curves" in out
    keys = target.data.shape_keys.key_blocks
    assert [kb.name for kb in keys] == ["Basis", "P1", "P2"]
    assert keys["P2"].relative_key == keys["P1"]
    p1 = engine(source, target, verts[0, 1])
    np.testing.assert_allclose(key_co(keys["P1"]), p1, atol=ATOL)
    p2 = engine(source, target, verts[0, 5], source_rest=verts[0, 1].astype(np.float64),
                target_rest=key_co(keys["P1"]))
    np.testing.assert_allclose(key_co(keys["P2"]), p2, atol=ATOL)
    assert [c.data_path for c in drivers.action_fcurves(target.data.shape_keys)] == [
        'key_blocks["P1"].value']
    assert fits.calls == 1


def test_bake_pc2_and_shape_keys_onto_another_mesh(scene, tmp_path, capsys, monkeypatch):
    verts, faces = scene
    fits = FitCounter(monkeypatch)
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (3, 1.0)))
    source, target = bpy.data.objects["SrcRest"], bpy.data.objects["Target"]
    path = tmp_path / "target.pc2"
    assert bpy.ops.liedt.bake_animation(source_rest="SrcRest", source_pose="Anim",
                                        target="Target", frame_start=1, frame_end=3,
                                        filepath=str(path)) == {"FINISHED"}
    assert CROSS_INFO.search(capsys.readouterr().out)
    frames = []
    for frame in (1, 2, 3):
        bpy.context.scene.frame_set(frame)
        frames.append(mesh_io.read_positions(
            anim.evaluated_get(bpy.context.evaluated_depsgraph_get()).data))
    bpy.context.scene.frame_set(1)
    want = engine(source, target, np.stack(frames))
    baked, _start = pc2.read_pc2(path)
    assert baked.shape == (3, len(target.data.vertices), 3)
    np.testing.assert_allclose(baked, want, atol=ATOL)
    assert bpy.ops.liedt.bake_animation(source_rest="SrcRest", source_pose="Anim",
                                        target="Target", frame_start=1, frame_end=3,
                                        output="SHAPE_KEYS") == {"FINISHED"}
    keys = target.data.shape_keys.key_blocks
    for k, frame in enumerate((1, 2, 3)):
        np.testing.assert_allclose(key_co(keys[f"liedt_f{frame:04d}"]), want[k], atol=ATOL)
    assert fits.calls == 1


def test_several_targets_one_of_another_mesh(scene, capsys):
    verts, faces = scene
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       targets="Target, Same", output_name="p") == {"FINISHED"}
    out = capsys.readouterr().out
    assert CROSS_INFO.search(out) and "'Same': different mesh" not in out
    np.testing.assert_allclose(
        positions_of(bpy.data.objects["Target_p"]),
        engine(bpy.data.objects["SrcRest"], bpy.data.objects["Target"], verts[0, 3]), atol=ATOL)
    direct = core.Transfer(verts[0, 0], verts[1, 0], faces, adaptive=True)(verts[0, 3])
    np.testing.assert_allclose(positions_of(bpy.data.objects["Same_p"]), direct, atol=ATOL)


def test_live_preview_onto_another_mesh(scene, capsys, monkeypatch):
    verts, faces = scene
    fits = FitCounter(monkeypatch)
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (3, 1.0)))
    target = bpy.data.objects["Target"]
    mask = target.vertex_groups.new(name="upper")
    upper = np.flatnonzero(positions_of(target)[:, 2] > np.median(positions_of(target)[:, 2]))
    mask.add(upper.tolist(), 0.75, "REPLACE")
    assert bpy.ops.liedt.live_preview(source_rest="SrcRest", source_pose="Anim",
                                      target="Target", mask_vertex_group="upper",
                                      action="ON") == {"FINISHED"}
    assert CROSS_INFO.search(capsys.readouterr().out)
    bpy.context.scene.frame_set(2)
    posed = mesh_io.read_positions(anim.evaluated_get(bpy.context.evaluated_depsgraph_get()).data)
    weights = np.zeros(len(target.data.vertices))
    weights[upper] = 0.75
    # The preview transfers with Joint-Aware, the panel's default, as Transfer Pose does.
    want = engine(bpy.data.objects["SrcRest"], target, posed, adaptive=True, weights=weights)
    np.testing.assert_allclose(key_co(target.data.shape_keys.key_blocks["liedt preview"]), want,
                               atol=ATOL)
    bpy.context.scene.frame_set(3)  # every frame through the one fitted correspondence
    posed = mesh_io.read_positions(anim.evaluated_get(bpy.context.evaluated_depsgraph_get()).data)
    # The preview transfers with Joint-Aware, the panel's default, as Transfer Pose does.
    want = engine(bpy.data.objects["SrcRest"], target, posed, adaptive=True, weights=weights)
    np.testing.assert_allclose(key_co(target.data.shape_keys.key_blocks["liedt preview"]), want,
                               atol=ATOL)
    assert fits.calls == 1
    assert bpy.ops.liedt.live_preview(target="Target", action="OFF") == {"FINISHED"}
    assert target.data.shape_keys is None


def test_failed_fit_is_one_error_with_nothing_created(scene, tmp_path, monkeypatch):
    """A body onto a cube: every entry point gives the engine's one message, and nothing is made
    (no object, key, attribute, preview, cache file or correspondence file). The failure is
    remembered for these meshes: the later operators do not fit again."""
    fits = FitCounter(monkeypatch)
    verts, faces = scene
    unit_cube("Cube")
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (3, 1.0)))
    corr = {"correspondence_file": str(tmp_path / "corr.npz")}
    before = data_snapshot()
    messages = set()
    for op, kwargs in ((bpy.ops.liedt.transfer_pose, {"source_pose": "SrcPose", **corr}),
                       (bpy.ops.liedt.transfer_shape_keys, corr),
                       (bpy.ops.liedt.bake_animation,
                        {"source_pose": "Anim", "frame_start": 1, "frame_end": 3,
                         "filepath": str(tmp_path / "cube.pc2"), **corr}),
                       (bpy.ops.liedt.live_preview, {"source_pose": "Anim", "action": "ON"}),
                       (bpy.ops.liedt.show_correspondence, corr)):
        with pytest.raises(RuntimeError) as error:
            op(source_rest="SrcRest", target="Cube", **kwargs)
        lines = [line for line in str(error.value).splitlines() if line.strip()]
        assert len(lines) == 1 and "Traceback" not in lines[0]
        assert lines[0].startswith("Error: No correspondence from source rest 'SrcRest' onto "
                                   "target 'Cube' (another mesh): ")
        messages.add(lines[0])
        assert data_snapshot() == before
        assert list(tmp_path.iterdir()) == []
    assert len(messages) == 1  # the engine's own reason, whichever operator asked
    assert transfer_cache.size() == 0
    assert fits.calls == 1
    cube = bpy.data.objects["Cube"]
    cube.data.vertices[0].co.x -= 0.1  # an edited mesh is fitted (and refused) again
    with pytest.raises(RuntimeError, match="No correspondence"):
        bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target="Cube")
    assert fits.calls == 2


def test_markers_pair_vertex_groups(scene, monkeypatch):
    verts, _faces = scene
    source, target = bpy.data.objects["SrcRest"], bpy.data.objects["Target"]
    head = int(np.argmax(verts[0, 0][:, 2]))
    source.vertex_groups.new(name="liedt_marker_head").add([head], 1.0, "REPLACE")
    # On the target: the decimated vertices around the same point of subject 1's body, weighted;
    # the one nearest the weighted centroid stands for the group.
    target_co = positions_of(target)
    near = np.argsort(((target_co - verts[1, 0][head]) ** 2).sum(1))[:4]
    weights = np.array([1.0, 0.5, 0.5, 0.25])
    group = target.vertex_groups.new(name="liedt_marker_head")
    for vertex, weight in zip(near, weights):
        group.add([int(vertex)], float(weight), "REPLACE")
    centroid = (target_co[near] * weights[:, None]).sum(0) / weights.sum()
    expected = int(near[np.argmin(((target_co[near] - centroid) ** 2).sum(1))])
    pairs = markers.marker_pairs(source, target)
    np.testing.assert_array_equal(pairs, [[head, expected]])
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target", output_name="m") == {"FINISHED"}
    np.testing.assert_allclose(positions_of(bpy.data.objects["m"]),
                               engine(source, target, verts[0, 3], markers=pairs), atol=ATOL)
    # A marker group on one side only: one clear message, nothing created.
    source.vertex_groups.new(name="liedt_marker_chin").add([0], 1.0, "REPLACE")
    before = data_snapshot()
    message = ("Marker vertex group 'liedt_marker_chin' is on source rest 'SrcRest' but not on "
               "target 'Target': add it there or rename it (groups named 'liedt_marker_...' pair "
               "the two meshes)")
    with pytest.raises(RuntimeError, match=re.escape(message)):
        bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                    target="Target", output_name="m2")
    assert data_snapshot() == before


def test_show_correspondence_and_file(scene, tmp_path, capsys, monkeypatch):
    fits = FitCounter(monkeypatch)
    target = bpy.data.objects["Target"]
    path = tmp_path / "corr.npz"
    assert bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target="Target",
                                             correspondence_file=str(path)) == {"FINISHED"}
    out = capsys.readouterr().out
    assert re.search(r"Correspondence 'SrcRest' -> 'Target' \(fitted in \d+\.\d\d s, saved to "
                     r".*corr\.npz\): fit distance mean \d+\.\d\d mm, max \d+\.\d\d mm", out)
    assert path.exists() and fits.calls == 1
    fit = transfer_cache.correspondence(
        mesh_io.mesh_topology(bpy.data.objects["SrcRest"].data),
        mesh_io.rest_positions(bpy.data.objects["SrcRest"]).astype(np.float64),
        mesh_io.mesh_topology(target.data), mesh_io.rest_positions(target).astype(np.float64))
    stored = np.empty(len(target.data.vertices), np.float32)
    target.data.attributes["liedt_fit_distance_mm"].data.foreach_get("value", stored)
    np.testing.assert_allclose(stored, fit.correspondence.distance * 1e3, rtol=1e-6)
    assert target.data.color_attributes.active_color_name == "liedt_fit_distance_color"
    assert target["liedt_correspondence"]["mean_mm"] == pytest.approx(fit.mean_mm)
    # A fresh session (cache empty) loads the file instead of fitting.
    transfer_cache.clear()
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target", correspondence_file=str(path)) \
        == {"FINISHED"}
    assert f"correspondence loaded from {path}" in capsys.readouterr().out
    assert fits.calls == 1
    # Same mesh: nothing to show.
    with pytest.raises(RuntimeError, match="have the same mesh: transfers between them are "
                       "direct"):
        bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target="Same")


def test_modal_bake_fits_on_its_setup_thread(scene, tmp_path, monkeypatch):
    """The UI bake prepares on a worker thread: for a target of another mesh that is the fit too,
    reported by stage, and the frames are the engine's through it."""
    from liedt_addon.blender.operators import bake_animation

    verts, faces = scene
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (3, 1.0)))
    captured = {}

    def capture(run, context, jobs, setup_thread=False):
        captured["jobs"] = jobs
        raise LookupError("jobs captured")  # the checked jobs of execute, before any frame

    monkeypatch.setattr(bake_animation.BakeRun, "__init__", capture)
    path = tmp_path / "target.pc2"
    with pytest.raises(RuntimeError, match="LookupError: jobs captured"):
        bpy.ops.liedt.bake_animation(source_rest="SrcRest", source_pose="Anim", target="Target",
                                     frame_start=1, frame_end=3, filepath=str(path))
    monkeypatch.undo()
    jobs = captured["jobs"]
    jobs[0].inputs.fit = None
    transfer_cache.clear()  # as the modal bake finds it: nothing fitted or factorised
    fits = FitCounter(monkeypatch)
    shown = []  # (stage started on the setup thread, the run's stage for the panel just after)
    on_stage = bake_animation.BakeRun._on_stage

    def recorded(run, name, fraction):
        on_stage(run, name, fraction)
        shown.append((name, run.stage))
    monkeypatch.setattr(bake_animation.BakeRun, "_on_stage", recorded)
    run = bake_animation.BakeRun(bpy.context, jobs, setup_thread=True)
    assert run._setup.exception() is None  # the fit and factorisation end by themselves
    # Then one step takes the finished setup and one per frame (3) or written batch.
    assert any(run.step() for _ in range(20)), "the bake did not finish in 20 steps"
    assert fits.calls == 1
    assert [name for name, _ in shown][:2] == ["alignment", "fit"]  # the fit's stages, then
    assert "factorisation" in [name for name, _ in shown]  # the target's factorisation
    assert all(name == stage for name, stage in shown), shown
    assert "fitted in" in jobs[0].inputs.cross_report()
    frames = []
    for frame in (1, 2, 3):
        bpy.context.scene.frame_set(frame)
        frames.append(mesh_io.read_positions(
            anim.evaluated_get(bpy.context.evaluated_depsgraph_get()).data))
    want = engine(bpy.data.objects["SrcRest"], bpy.data.objects["Target"], np.stack(frames))
    np.testing.assert_allclose(pc2.read_pc2(path)[0], want, atol=ATOL)


def test_auto_space_with_a_turned_object_of_another_mesh(scene, capsys):
    """A target of another mesh whose object is turned 90 degrees and its mesh turned back (a Y-up
    import): Space Auto compares the two rest shapes without a shared vertex order (it raised a
    ValueError on the vertex counts before), picks world space, and the result in the scene is the
    one with neither turned."""
    from mathutils import Matrix

    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target", output_name="plain") == {"FINISHED"}
    plain = positions_of(bpy.data.objects["plain"])
    target = bpy.data.objects["Target"]
    turn = Matrix.Rotation(np.pi / 2, 4, "X")
    target.data.transform(turn.inverted())
    target.matrix_world = turn
    bpy.context.view_layer.update()
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target", output_name="turned") == {"FINISHED"}
    capsys.readouterr()
    turned = positions_of(bpy.data.objects["turned"]) @ np.array(turn)[:3, :3].T
    np.testing.assert_allclose(turned, plain, atol=1e-5)


def test_the_same_body_at_another_resolution_is_reported_as_bound_not_fitted(scene, capsys):
    """Not fitted, so neither "fitted in" nor "fit distance", and markers are said to be unused
    (the engine does not use them there)."""
    verts, faces = scene
    source, lod = bpy.data.objects["SrcRest"], decimated("LOD", verts[0, 0], faces)
    head = int(np.argmax(verts[0, 0][:, 2]))
    source.vertex_groups.new(name="liedt_marker_head").add([head], 1.0, "REPLACE")
    nearest = int(np.argmin(((positions_of(lod) - verts[0, 0][head]) ** 2).sum(1)))
    lod.vertex_groups.new(name="liedt_marker_head").add([nearest], 1.0, "REPLACE")
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="LOD") == {"FINISHED"}
    out = capsys.readouterr().out
    assert re.search(r"'LOD': different mesh: transferred through a correspondence bound in "
                     r"\d+\.\d\d s, mean distance \d+\.\d\d mm; one surface", out)
    assert bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target="LOD") == {"FINISHED"}
    out = capsys.readouterr().out
    assert re.search(r"\(bound in \d+\.\d\d s \(reused\)\): distance mean .* 1 markers not used",
                     out)
    assert "fit distance" not in out and lod["liedt_correspondence"]["markers"] == 0


def test_distances_are_reported_in_metres_whatever_the_object_scale(scene, capsys):
    """A target imported in centimetres (object scale 0.01, the mesh 100x: FBX's way) is the same
    character: the fit distance in the report, the attribute and the summary are the same
    millimetres as for the target in metres, with the scene's Unit Scale applied too."""
    target = bpy.data.objects["Target"]
    assert bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target="Target") \
        == {"FINISHED"}
    metres = dict(target["liedt_correspondence"])
    capsys.readouterr()
    cm = bpy.data.objects.new("TargetCM", target.data.copy())
    bpy.context.scene.collection.objects.link(cm)
    cm.data.transform(np.diag([100.0, 100.0, 100.0, 1.0]).tolist())
    cm.scale = (0.01, 0.01, 0.01)
    bpy.context.view_layer.update()
    assert bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target="TargetCM",
                                             space="LOCAL") == {"FINISHED"}
    summary = cm["liedt_correspondence"]
    # The fit of a 100x target is not bit for bit the same fit: within 2%.
    assert summary["mean_mm"] == pytest.approx(metres["mean_mm"], rel=0.02)
    stored = np.empty(len(cm.data.vertices), np.float32)
    cm.data.attributes["liedt_fit_distance_mm"].data.foreach_get("value", stored)
    assert stored.mean() == pytest.approx(metres["mean_mm"], rel=0.02)
    out = capsys.readouterr().out
    mean = float(re.search(r"fit distance mean (\d+\.\d\d) mm", out).group(1))
    assert mean == pytest.approx(metres["mean_mm"], rel=0.02)
    bpy.context.scene.unit_settings.scale_length = 0.5  # one unit is half a metre
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target") == {"FINISHED"}
    mean = float(re.search(r"mean fit distance (\d+\.\d\d) mm",
                           capsys.readouterr().out).group(1))
    assert mean == pytest.approx(0.5 * metres["mean_mm"], abs=0.01)


def test_show_correspondence_leaves_the_render_colours_and_posed_copies_clean(scene):
    """The fit distance is shown in the viewport (the active colour attribute); a material reading
    the character's own vertex colours still renders them, and a posed copy made afterwards does
    not carry the target's measurements."""
    target = bpy.data.objects["Target"]
    own = target.data.color_attributes.new("Col", "FLOAT_COLOR", "POINT")
    target.data.color_attributes.active_color = own
    target.data.color_attributes.render_color_index = 0
    assert bpy.ops.liedt.show_correspondence(source_rest="SrcRest", target="Target") \
        == {"FINISHED"}
    colors = target.data.color_attributes
    assert colors.active_color_name == "liedt_fit_distance_color"
    assert colors[colors.render_color_index].name == "Col"
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose="SrcPose",
                                       target="Target", output_name="posed") == {"FINISHED"}
    posed = bpy.data.objects["posed"]
    assert [a.name for a in posed.data.color_attributes] == ["Col"]
    assert "liedt_fit_distance_mm" not in posed.data.attributes
    assert "liedt_correspondence" not in posed and "liedt_correspondence" in target


def test_a_file_made_with_other_markers_is_not_reused(scene, tmp_path, capsys, monkeypatch):
    """Markers added after a correspondence file was written: the next transfer fits with them
    (the file says what it was made with), says it replaced the file, and the fit without them is
    not taken for one with them afterwards either."""
    verts, _faces = scene
    fits = FitCounter(monkeypatch)
    source, target = bpy.data.objects["SrcRest"], bpy.data.objects["Target"]
    path = tmp_path / "corr.npz"
    kwargs = {"source_rest": "SrcRest", "source_pose": "SrcPose", "target": "Target"}
    assert bpy.ops.liedt.transfer_pose(**kwargs, correspondence_file=str(path)) == {"FINISHED"}
    head = int(np.argmax(verts[0, 0][:, 2]))
    source.vertex_groups.new(name="liedt_marker_head").add([head], 1.0, "REPLACE")
    nearest = int(np.argmin(((positions_of(target) - verts[1, 0][head]) ** 2).sum(1)))
    target.vertex_groups.new(name="liedt_marker_head").add([nearest], 1.0, "REPLACE")
    pairs = markers.marker_pairs(source, target)
    transfer_cache.clear()  # a new session
    capsys.readouterr()
    assert bpy.ops.liedt.transfer_pose(**kwargs, correspondence_file=str(path),
                                       output_name="marked") == {"FINISHED"}
    assert fits.calls == 2
    assert f"saved to {path} (replacing a correspondence made for other markers)" \
        in capsys.readouterr().out
    assert core.Correspondence.load(path).made_with(pairs)
    want = engine(source, target, verts[0, 3], markers=pairs)
    np.testing.assert_allclose(positions_of(bpy.data.objects["marked"]), want, atol=ATOL)
    assert bpy.ops.liedt.transfer_pose(**kwargs, output_name="again") == {"FINISHED"}
    np.testing.assert_allclose(positions_of(bpy.data.objects["again"]), want, atol=ATOL)
    assert fits.calls == 2


def test_a_matching_file_is_used_over_the_fit_the_session_holds(scene, tmp_path, capsys,
                                                                monkeypatch):
    """A correspondence file for these very meshes written elsewhere (another machine's fit,
    here a shorter stiffness schedule): given as the file, it is what the transfer uses, though
    the session fitted the pair already."""
    from liedt_addon.core import surface_fit

    verts, _faces = scene
    source, target = bpy.data.objects["SrcRest"], bpy.data.objects["Target"]
    kwargs = {"source_rest": "SrcRest", "source_pose": "SrcPose", "target": "Target"}
    assert bpy.ops.liedt.transfer_pose(**kwargs, output_name="session") == {"FINISHED"}
    source_topo, target_topo = (mesh_io.mesh_topology(o.data) for o in (source, target))
    source_rest = mesh_io.rest_positions(source).astype(np.float64)
    target_rest = mesh_io.rest_positions(target).astype(np.float64)
    meshes = (source_rest, mesh_io.triangulate(source_topo, source_rest), target_rest,
              mesh_io.triangulate(target_topo, target_rest))
    with monkeypatch.context() as patch:
        patch.setattr(surface_fit, "STIFFNESS", surface_fit.STIFFNESS[:4])
        elsewhere = core.correspond(*meshes)
    path = elsewhere.save(tmp_path / "elsewhere.npz")
    capsys.readouterr()
    assert bpy.ops.liedt.transfer_pose(**kwargs, correspondence_file=path,
                                       output_name="from_file") == {"FINISHED"}
    assert f"correspondence loaded from {path}" in capsys.readouterr().out
    want = core.CrossTopologyTransfer(*meshes, adaptive=True, correspondence=elsewhere)(
        verts[0, 3])
    got = positions_of(bpy.data.objects["from_file"])
    np.testing.assert_allclose(got, want, atol=ATOL)
    assert np.abs(got - positions_of(bpy.data.objects["session"])).max() > 10 * ATOL


@pytest.mark.parametrize("operator", ["transfer_pose", "transfer_shape_keys", "bake_animation"])
def test_a_refused_operation_writes_no_correspondence_file(scene, tmp_path, operator):
    """Several targets, the second refused: the first target's correspondence file is not written
    (nor an existing one replaced); the same operation without the refused target writes it."""
    verts, faces = scene
    unit_cube("Cube")
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (2, 1.0)))
    kwargs = {"transfer_pose": {"source_pose": "SrcPose"}, "transfer_shape_keys": {},
              "bake_animation": {"source_pose": "Anim", "frame_start": 1, "frame_end": 2,
                                 "output": "SHAPE_KEYS"}}[operator]
    op = getattr(bpy.ops.liedt, operator)
    files = str(tmp_path / "{target}.npz")
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="No correspondence from source rest 'SrcRest' onto "
                       "target 'Cube'"):
        op(source_rest="SrcRest", targets="Target, Cube", correspondence_file=files, **kwargs)
    assert list(tmp_path.iterdir()) == [] and data_snapshot() == before
    assert op(source_rest="SrcRest", targets="Target", correspondence_file=files, **kwargs) \
        == {"FINISHED"}
    assert [p.name for p in tmp_path.iterdir()] == ["Target.npz"]


def _preview_against_transfer_pose(verts, faces, anim, target, **kwargs):
    """(the preview key now, what Transfer Pose writes from the same evaluated pose)."""
    shown = key_co(target.data.shape_keys.key_blocks["liedt preview"])
    posed = mesh_io.read_positions(anim.evaluated_get(bpy.context.evaluated_depsgraph_get()).data)
    name = f"Pose{bpy.context.scene.frame_current}"
    build_mesh_object(name, posed, faces)
    assert bpy.ops.liedt.transfer_pose(source_rest="SrcRest", source_pose=name, target="Target",
                                       output_name=f"{name}_now", **kwargs) == {"FINISHED"}
    return shown, positions_of(bpy.data.objects[f"{name}_now"])


def test_the_live_preview_notices_a_turned_object_in_world_space(scene):
    """In world space the objects' rotations are inputs of the read: the target turned while the
    preview runs is read again on the next frame, as Transfer Pose reads it then."""
    verts, faces = scene
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (3, 1.0)))
    target = bpy.data.objects["Target"]
    bpy.context.scene.frame_set(1)
    assert bpy.ops.liedt.live_preview(source_rest="SrcRest", source_pose="Anim", target="Target",
                                      space="WORLD", action="ON") == {"FINISHED"}
    bpy.context.scene.frame_set(2)
    target.rotation_euler.z = 0.8
    bpy.context.view_layer.update()
    bpy.context.scene.frame_set(3)
    shown, now = _preview_against_transfer_pose(verts, faces, anim, target, space="WORLD")
    np.testing.assert_allclose(shown, now, atol=ATOL)
    assert bpy.ops.liedt.live_preview(target="Target", action="OFF") == {"FINISHED"}


def test_the_live_preview_fits_again_with_a_marker_added_while_it_runs(scene):
    """Add Marker during a preview of the pair: the next frame is the fit with the marker, as
    Transfer Pose makes it; so is a marker pair made by hand (vertex groups)."""
    verts, faces = scene
    anim = build_mesh_object("Anim", verts[0, 0], faces)
    animate_by_shape_key(anim, verts[0, 3], keys=((1, 0.0), (4, 1.0)))
    source, target = bpy.data.objects["SrcRest"], bpy.data.objects["Target"]
    bpy.context.scene.frame_set(1)
    assert bpy.ops.liedt.live_preview(source_rest="SrcRest", source_pose="Anim", target="Target",
                                      action="ON") == {"FINISHED"}
    head = int(np.argmax(verts[0, 0][:, 2]))
    for obj, vertex in ((source, head), (target, int(np.argmin(
            ((positions_of(target) - verts[1, 0][head]) ** 2).sum(1))))):
        for v in obj.data.vertices:
            v.select = v.index == vertex
    assert bpy.ops.liedt.add_marker(source_rest="SrcRest", target="Target",
                                    marker_name="head") == {"FINISHED"}
    bpy.context.scene.frame_set(2)
    shown, now = _preview_against_transfer_pose(verts, faces, anim, target)
    np.testing.assert_allclose(shown, now, atol=ATOL)
    hand = int(np.argmax(verts[0, 0][:, 0]))
    source.vertex_groups.new(name="liedt_marker_hand").add([hand], 1.0, "REPLACE")
    target.vertex_groups.new(name="liedt_marker_hand").add(
        [int(np.argmin(((positions_of(target) - verts[1, 0][hand]) ** 2).sum(1)))], 1.0,
        "REPLACE")
    bpy.context.scene.frame_set(3)
    shown, now = _preview_against_transfer_pose(verts, faces, anim, target)
    np.testing.assert_allclose(shown, now, atol=ATOL)
    assert len(markers.marker_pairs(source, target)) == 2
    assert bpy.ops.liedt.live_preview(target="Target", action="OFF") == {"FINISHED"}
