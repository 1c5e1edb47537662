# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake Animation into Alembic and USD caches, written with Blender's exporters.

Every cache is imported again in a fresh scene with Blender's importers and compared, frame by
frame, with the core's transfer of the source as Blender evaluates it (Alembic and USD store
float32 points): the target's name, world transform, frame range and frame rate must come through,
and the scene the bake ran in must be left exactly as it was.
"""

import os
import re
from types import SimpleNamespace

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, data_snapshot
from bpy_helpers import default_transfer as transfer
from rig_scene import rig_body

from liedt_addon.blender import cache_export
from liedt_addon.blender.operators import bake_animation
from liedt_addon.blender.operators.bake_animation import BakeRun, LIEDT_OT_bake_animation

FIRST, LAST = 3, 8
FPS = 30  # not Blender's default 24: the rate must reach the file
RTOL = 1e-5  # float32 storage, relative to the body's size


def evaluated_positions(obj):
    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    buf = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", buf)
    return buf.reshape(-1, 3).astype(np.float64)


@pytest.fixture
def rigged(addon, anny_low):
    """An armature-driven source and a target placed, turned and scaled in the world, with a
    modifier of its own (switched off for the export, then back on)."""
    verts = anny_low[0][:, 0].astype(np.float64)
    faces = anny_low[1].astype(np.int64)
    build_mesh_object("source_rest", verts[0], faces)
    animated = build_mesh_object("source_anim", verts[0], faces)
    target = build_mesh_object("target", verts[1], faces)
    target.location, target.rotation_euler, target.scale = (1.0, -2.0, 0.5), (0.2, 0.0, 1.1), \
        (1.5, 1.5, 1.5)
    target.modifiers.new("smooth", "SMOOTH")
    rig_body(animated)
    scene = bpy.context.scene
    scene.render.fps = FPS
    scene.frame_start, scene.frame_end = 1, 40
    scene.frame_set(6)
    # A selection and an active object the bake must leave as they are.
    animated.select_set(True)
    bpy.context.view_layer.objects.active = animated
    return {"animated": animated, "target": target, "verts": verts, "faces": faces}


def expected_frames(setup):
    scene = bpy.context.scene
    keep = scene.frame_current
    out = {}
    for frame in range(FIRST, LAST + 1):
        scene.frame_set(frame)
        posed = evaluated_positions(setup["animated"])
        out[frame] = transfer(setup["verts"][0], posed, setup["verts"][1], setup["faces"])
    scene.frame_set(keep)
    return out


def bake(path, output, **options):
    return bpy.ops.liedt.bake_animation(
        source_rest="source_rest", source_pose="source_anim", target="target", space="LOCAL",
        frame_start=FIRST, frame_end=LAST, output=output, filepath=str(path), batch_size=2,
        **options)


def reimported(path):
    """The mesh object of a cache imported into a fresh scene at the bake's frame rate."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = FPS  # Alembic keeps seconds: frames at the file's rate
    if path.suffix == ".abc":
        bpy.ops.wm.alembic_import(filepath=str(path), set_frame_range=True)
    else:
        bpy.ops.wm.usd_import(filepath=str(path), set_frame_range=True)
    meshes = [obj for obj in bpy.data.objects if obj.type == "MESH"]
    assert len(meshes) == 1
    return meshes[0]


@pytest.mark.parametrize("name, output", [("bob.abc", "ALEMBIC"), ("bob.usd", "USD"),
                                          ("bob.usdc", "USD"), ("bob.usda", "USD")])
def test_cache_round_trips_every_frame_and_leaves_the_scene(rigged, tmp_path, name, output):
    expected = expected_frames(rigged)
    target = rigged["target"]
    matrix = np.array(target.matrix_world)
    before = data_snapshot()
    scene = bpy.context.scene
    path = tmp_path / name
    assert bake(path, output) == {"FINISHED"}
    # The scene as it was: frame, range, selection, active object, the target's own modifier.
    assert data_snapshot() == before
    assert (scene.frame_current, scene.frame_start, scene.frame_end) == (6, 1, 40)
    assert [o.name for o in bpy.context.selected_objects] == ["source_anim"]
    assert bpy.context.view_layer.objects.active.name == "source_anim"
    assert [(m.name, m.show_viewport, m.show_render) for m in target.modifiers] == \
        [("smooth", True, True)]
    assert os.listdir(tmp_path) == [name]  # no scratch folder, no temporary file
    if name.endswith(".usda"):
        text = path.read_text()
        assert f"timeCodesPerSecond = {FPS}" in text
        assert f"startTimeCode = {FIRST}" in text and f"endTimeCode = {LAST}" in text
        assert 'def Xform "target"' in text

    obj = reimported(path)
    # USD: Blender names the imported object after the mesh prim (here also "target").
    assert obj.name == "target"
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (FIRST, LAST)
    np.testing.assert_allclose(np.array(obj.matrix_world), matrix, atol=1e-6)
    size = np.ptp(rigged["verts"][1], axis=0).max()
    for frame, positions in expected.items():
        scene.frame_set(frame)
        np.testing.assert_allclose(evaluated_positions(obj), positions, rtol=0,
                                   atol=RTOL * size, err_msg=f"frame {frame}")


def test_wrong_suffix_or_existing_file_is_refused_with_nothing_written(rigged, tmp_path):
    before = data_snapshot()
    with pytest.raises(RuntimeError, match=r"an Alembic cache needs a \.abc file name"):
        bake(tmp_path / "bob.usd", "ALEMBIC")
    with pytest.raises(RuntimeError, match=r"a USD cache needs a \.usd / \.usdc / \.usda"):
        bake(tmp_path / "bob.pc2", "USD")
    (tmp_path / "bob.abc").write_bytes(b"older")
    with pytest.raises(RuntimeError, match="already exists: enable Overwrite"):
        bake(tmp_path / "bob.abc", "ALEMBIC")
    assert (tmp_path / "bob.abc").read_bytes() == b"older"
    assert os.listdir(tmp_path) == ["bob.abc"]
    assert data_snapshot() == before


def test_a_failing_export_leaves_no_file_and_the_scene(rigged, tmp_path, monkeypatch):
    """Two targets: the second export fails after the first one was written to its temporary
    file, so neither cache appears, and the modifiers and selection are put back."""
    faces, verts = rigged["faces"], rigged["verts"]
    build_mesh_object("target2", verts[2], faces)
    real, calls = cache_export._alembic, []

    def second_fails(path, first, last):
        calls.append(path)
        if len(calls) == 2:
            raise RuntimeError("Error: disk on fire")
        real(path, first, last)

    monkeypatch.setattr(cache_export, "_alembic", second_fails)
    (tmp_path / "target.abc").write_bytes(b"older")
    before = data_snapshot()
    with pytest.raises(RuntimeError, match="Cannot write the Alembic cache .*target2.abc: "
                                           "disk on fire"):
        bpy.ops.liedt.bake_animation(
            source_rest="source_rest", source_pose="source_anim", targets="target, target2",
            frame_start=FIRST, frame_end=LAST, output="ALEMBIC", overwrite=True,
            filepath=str(tmp_path / "{target}.abc"))
    assert len(calls) == 2
    assert os.listdir(tmp_path) == ["target.abc"]
    assert (tmp_path / "target.abc").read_bytes() == b"older"
    assert data_snapshot() == before
    assert [m.name for m in rigged["target"].modifiers] == ["smooth"]
    assert [o.name for o in bpy.context.selected_objects] == ["source_anim"]


def test_esc_half_way_leaves_no_scratch_and_no_cache(rigged, tmp_path, monkeypatch):
    monkeypatch.setattr(bake_animation, "STEP_SECONDS", 0.0)  # one step per tick
    captured = {}
    real_init = BakeRun.__init__

    def capture(run, context, jobs, setup_thread=False):
        captured["jobs"] = jobs
        raise LookupError("job captured")

    monkeypatch.setattr(BakeRun, "__init__", capture)
    with pytest.raises(RuntimeError, match="LookupError: job captured"):
        bake(tmp_path / "bob.usdc", "USD")
    monkeypatch.setattr(BakeRun, "__init__", real_init)
    before = data_snapshot()
    run = BakeRun(bpy.context, captured["jobs"])
    scratch = run.jobs[0].scratch
    assert os.path.isdir(scratch) and os.path.dirname(scratch) == str(tmp_path)

    class Op:
        modal = LIEDT_OT_bake_animation.modal
        _write_all = LIEDT_OT_bake_animation._write_all

        def __init__(self):
            self._run, self._timer, self.reports = run, object(), []

        def report(self, kind, message):
            self.reports.append(message)

        def _stop_modal(self, _context):
            self._timer = None

        def _status(self, _context, _run):
            pass

    op = Op()
    tick = SimpleNamespace(type="TIMER", timer=op._timer)
    while run.done == 0:
        assert op.modal(bpy.context, tick) == {"RUNNING_MODAL"}
    assert run.done < run.total
    assert [n for n in os.listdir(scratch) if n.endswith(".pc2.tmp")]  # really half-way
    assert op.modal(bpy.context, SimpleNamespace(type="ESC", timer=None)) == {"CANCELLED"}
    assert os.listdir(tmp_path) == []
    assert data_snapshot() == before
    assert bpy.context.scene.frame_current == 6


@pytest.mark.parametrize("output, name", [("ALEMBIC", "huge.abc"), ("USD", "huge.usdc"),
                                          ("USD", "huge.usda")])
def test_a_cache_too_big_for_the_disk_is_refused_before_the_first_frame(rigged, tmp_path,
                                                                        monkeypatch, output,
                                                                        name):
    """The estimate counts the scratch PC2 (12 bytes a vertex) and the cache, whose exporters
    write a float32 normal per face corner besides the points (the body has no UV map; text USD
    is 3.5 times as large): 10^7 frames of 1229 vertices and 2454 triangles."""
    n_corners = 3 * len(rigged["faces"])
    assert n_corners == 7362
    per_frame = 1229 * 12 + n_corners * 12
    need = 10**7 * (1229 * 12 + per_frame * (3.5 if name.endswith(".usda") else 1)) + 2**20
    assert need > os.statvfs(tmp_path).f_bavail * os.statvfs(tmp_path).f_frsize
    evaluated = []
    real = bake_animation.BakeRun
    monkeypatch.setattr(bake_animation, "BakeRun", lambda *a, **k: evaluated.append(a) or real(
        *a, **k))
    before = data_snapshot()
    what = {"ALEMBIC": "an Alembic", "USD": "a USD"}[output]
    with pytest.raises(RuntimeError, match=rf"Baking 10000000 frames of 1229 vertices as {what} "
                                           + re.escape(f"cache needs about {need / 1e9:.1f} GB "
                                                       "on disk but ")):
        bpy.ops.liedt.bake_animation(
            source_rest="source_rest", source_pose="source_anim", target="target",
            frame_start=1, frame_end=10**7, output=output, filepath=str(tmp_path / name))
    assert evaluated == []  # refused in the checks: no frame was evaluated
    assert os.listdir(tmp_path) == []
    assert data_snapshot() == before
    assert bpy.context.scene.frame_current == 6


def test_a_hidden_target_is_exported_and_stays_hidden(rigged, tmp_path):
    target = rigged["target"]
    target.hide_set(True)
    before = data_snapshot()
    assert bake(tmp_path / "bob.abc", "ALEMBIC") == {"FINISHED"}
    assert target.hide_get() and data_snapshot() == before
    assert reimported(tmp_path / "bob.abc").name == "target"
