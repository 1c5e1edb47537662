# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""``liedt batch`` with pipeline files: an FBX clip and an Alembic cache as clips, an FBX target,
USD and Alembic outputs, end to end on a local Dask cluster.

The inputs are exported here with Blender's exporters from a rigged low-res body; the expected
frames are the core's transfer of the body as Blender evaluates it in the scene the files were
exported from. The outputs are read back with Blender's importers.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import batch_job
import numpy as np
import pytest
from conftest import NEEDS_DISTRIBUTED, journal_records, run_batch

from liedt_addon import core
from liedt_addon.batch import jobfile

# The job-file tests need no Dask; the runs do.
needs_distributed = pytest.mark.skipif(importlib.util.find_spec("distributed") is None,
                                       reason=NEEDS_DISTRIBUTED)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "blender"))  # rig_scene

FIRST, LAST, FPS = 1, 5, 30
TARGET_SUBJECTS = {"bob": 1, "eve": 2}

JOB = """\
[output]
folder = "out"
name = "{{target}}/{{clip}}.{suffix}"

[[clip]]
name = "walk"
file = "walk.fbx"

[[clip]]
name = "cache"
file = "walk.abc"
rest = "walker_rest.obj"
frames = [2, 4]
fps = 30  # Alembic keeps seconds: read them at the rate they were written at

[[target]]
name = "bob"
blend = "crowd.blend"
object = "Bob"

[[target]]
name = "eve"
mesh = "eve.fbx"
"""


def _select_only(*objects):
    import bpy

    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in objects)
    bpy.context.view_layer.objects.active = objects[0]


@pytest.fixture(scope="module")
def pipeline_job(tmp_path_factory):
    """The job folder (walk.fbx, walk.abc, walker_rest.obj, crowd.blend, eve.fbx) and the
    Walker's evaluated frames FIRST..LAST."""
    import bpy
    from bpy_helpers import build_mesh_object
    from rig_scene import rig_body

    folder = tmp_path_factory.mktemp("pipeline_job")
    verts, faces = batch_job.anny()
    batch_job.new_scene(LAST)
    scene = bpy.context.scene
    scene.render.fps = FPS
    walker = build_mesh_object("Walker", verts[0, 0], faces)
    rig = rig_body(walker, n_frames=LAST)
    posed = []
    for frame in range(FIRST, LAST + 1):
        scene.frame_set(frame)
        mesh = walker.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        posed.append(np.array([v.co[:] for v in mesh.vertices], np.float64))
    scene.frame_set(FIRST)
    _select_only(walker, rig)
    bpy.ops.export_scene.fbx(filepath=str(folder / "walk.fbx"), use_selection=True,
                             bake_anim=True, add_leaf_bones=False,
                             object_types={"ARMATURE", "MESH"}, bake_anim_simplify_factor=0.0)
    _select_only(walker)
    bpy.ops.wm.alembic_export(filepath=str(folder / "walk.abc"), start=FIRST, end=LAST,
                              selected=True, flatten=True, as_background_job=False)
    walker.modifiers["Armature"].show_viewport = False
    bpy.ops.wm.obj_export(filepath=str(folder / "walker_rest.obj"), export_selected_objects=True,
                          export_materials=False, export_uv=False, export_normals=False)
    batch_job.new_scene()
    bob = build_mesh_object("Bob", verts[1, 0], faces)
    bob.location, bob.rotation_euler = (2.0, 0.0, 0.0), (0.0, 0.0, 0.7)  # carried to the cache
    batch_job.save_blend(folder / "crowd.blend")
    batch_job.new_scene()
    build_mesh_object("Eve", verts[2, 0], faces)  # alone in the scene
    bpy.ops.export_scene.fbx(filepath=str(folder / "eve.fbx"), object_types={"MESH"},
                             bake_anim=False)
    batch_job.new_scene()
    return folder, np.stack(posed), verts, faces


def _expected(verts, faces, posed, target):
    transfer = core.Transfer(verts[0, 0], verts[TARGET_SUBJECTS[target], 0], faces,
                             adaptive=True)
    return transfer(posed)


def _imported_frames(path, frames):
    """(object name, world matrix, scene range, {frame: positions}) of a cache read back."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.render.fps = FPS  # Alembic keeps seconds
    if path.suffix == ".abc":
        bpy.ops.wm.alembic_import(filepath=str(path), set_frame_range=True)
    else:
        bpy.ops.wm.usd_import(filepath=str(path), set_frame_range=True)
    (obj,) = [o for o in bpy.data.objects if o.type == "MESH"]
    out = {}
    for frame in frames:
        scene.frame_set(frame)
        mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        co = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        out[frame] = co.reshape(-1, 3)
    result = (obj.name, np.array(obj.matrix_world), (scene.frame_start, scene.frame_end), out)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    return result


@needs_distributed
@pytest.mark.parametrize("suffix", ["usda", "abc"])
def test_fbx_clip_and_alembic_cache_bake_to_caches_on_a_local_cluster(pipeline_job, tmp_path,
                                                                     suffix):
    folder, posed, verts, faces = pipeline_job
    job = tmp_path / "job"
    job.mkdir()
    for name in os.listdir(folder):
        os.symlink(folder / name, job / name)
    (job / "job.toml").write_text(JOB.format(suffix=suffix))
    result = run_batch(job / "job.toml")  # no --scheduler: a local cluster on 127.0.0.1
    assert result.returncode == 0, result.stderr
    assert "4 done, 0 skipped, 0 failed of 4 tasks" in result.stdout
    clip_frames = {"walk": (FIRST, LAST), "cache": (2, 4)}  # the FBX's own range; the job's
    for target in TARGET_SUBJECTS:
        expected = _expected(verts, faces, posed, target)
        for clip, (first, last) in clip_frames.items():
            path = job / "out" / target / f"{clip}.{suffix}"
            name, matrix, frame_range, frames = _imported_frames(path, range(first, last + 1))
            assert frame_range == (first, last), path
            if suffix == "abc":
                assert name == target
            else:
                text = path.read_text()
                assert f'def Xform "{target}"' in text
                assert f"timeCodesPerSecond = {FPS}" in text  # the clip's rate
            want_matrix = np.eye(4)
            if target == "bob":  # the .blend target's placement
                from mathutils import Euler, Matrix

                want_matrix = np.array(Matrix.Translation((2.0, 0.0, 0.0))
                                       @ Euler((0.0, 0.0, 0.7)).to_matrix().to_4x4())
            np.testing.assert_allclose(matrix, want_matrix, atol=1e-6)
            for frame, positions in frames.items():
                # float32 files: 10 micrometres on a 1.7 m body, as the PC2 outputs.
                np.testing.assert_allclose(positions, expected[frame - FIRST], atol=1e-5,
                                           err_msg=f"{clip}@{target} frame {frame}")
    records = journal_records(job / "out")
    assert sorted(r["task"] for r in records) == ["cache@bob", "cache@eve", "walk@bob",
                                                  "walk@eve"]
    # No scratch folder, no temporary file (the exporters' and the PC2's names hold ".tmp").
    assert not [p for p in (job / "out").rglob(".liedt_*") if ".tmp" in p.name]


@needs_distributed
@pytest.mark.parametrize("clip, message", [
    ('name = "c"\nfile = "walk.abc"\n',
     "clip 'c': '{f}/walk.abc' is a point cache and holds no rest shape: give 'rest'"),
    ('name = "c"\nfile = "walk.abc"\nrest = "walker_rest.obj"\nframes = [0, 3]\nfps = 30\n',
     "clip 'c': '{f}/walk.abc' holds frames 1-5; frames 0-3 are outside it"),
    ('name = "c"\nfile = "eve.fbx"\n', "clip 'c': '{f}/eve.fbx' holds no animation"),
])
def test_file_clip_without_what_a_bake_needs_exits_2_before_anything_runs(pipeline_job,
                                                                           tmp_path, clip,
                                                                           message):
    folder = pipeline_job[0]
    job = tmp_path / "job"
    job.mkdir()
    for name in os.listdir(folder):
        os.symlink(folder / name, job / name)
    text = ('[output]\nfolder = "out"\nname = "{target}/{clip}.usdc"\n[[clip]]\n' + clip
            + '[[target]]\nname = "eve"\nmesh = "eve.fbx"\n')
    (job / "job.toml").write_text(text)
    result = run_batch(job / "job.toml")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert message.format(f=job) in lines[0]
    assert not (job / "out").exists() or not list((job / "out").rglob("*.usdc"))


def _parse(tmp_path, clip, name="{target}/{clip}.abc", target='mesh = "t.fbx"'):
    for file in ("walk.fbx", "walk.abc", "rest.obj", "t.fbx", "t.usdz"):
        (tmp_path / file).write_bytes(b"")
    text = (f'[output]\nname = "{name}"\n[[clip]]\nname = "c"\n{clip}\n'
            f'[[target]]\nname = "t"\n{target}\n')
    (tmp_path / "job.toml").write_text(text)
    return jobfile.load(str(tmp_path / "job.toml"))


def test_job_file_takes_file_clips_pipeline_targets_and_cache_outputs(tmp_path):
    job = _parse(tmp_path, 'file = "walk.abc"\nrest = "rest.obj"\nframes = [3, 9]\nfps = 25')
    (clip,) = job.clips
    assert (clip.kind, clip.frames, clip.fps) == ("file", (3, 9), 25.0)
    assert clip.files == (str(tmp_path / "walk.abc"), str(tmp_path / "rest.obj"))
    assert job.targets[0].mesh == str(tmp_path / "t.fbx")
    assert job.output.format == "abc"
    for suffix, format_ in (("usd", "usd"), ("usdc", "usd"), ("usda", "usd"), ("pc2", "pc2")):
        job = _parse(tmp_path, 'file = "walk.fbx"', name="{target}/{clip}." + suffix)
        assert job.output.format == format_


@pytest.mark.parametrize("clip, name, target, message", [
    ('file = "walk.fbx"\nposes = ["rest.obj"]', "{target}/{clip}.abc", 'mesh = "t.fbx"',
     "'file' takes 'rest' and 'frames', not 'poses'"),
    ('file = "rest.obj"', "{target}/{clip}.abc", 'mesh = "t.fbx"',
     "file 'rest.obj' is not a .fbx / .abc / .usd / .usdc / .usda file"),
    ('file = "walk.fbx"\nrest = "walk.fbx"', "{target}/{clip}.abc", 'mesh = "t.fbx"',
     "'rest' is the animated file itself"),
    ('file = "walk.fbx"', "{target}/{clip}.usdz", 'mesh = "t.fbx"',
     "must end in .pc2 (point cache), .blend (shape keys), .abc (Alembic) or .usd"),
    ('file = "walk.fbx"', "{target}/{clip}.abc", 'mesh = "t.usdz"', "mesh 't.usdz' is not a"),
    ('file = "walk.abc"\nfps = 0', "{target}/{clip}.abc", 'mesh = "t.fbx"',
     "'fps' must be a number of frames per second in (0, 1000]"),
    ('file = "walk.fbx"\nfps = 30', "{target}/{clip}.abc", 'mesh = "t.fbx"',
     "'fps' is for Alembic and USD files; an FBX file carries its own rate"),
])
def test_job_file_refuses_bad_file_entries_in_one_line(tmp_path, clip, name, target, message):
    with pytest.raises(jobfile.JobFileError) as err:
        _parse(tmp_path, clip, name=name, target=target)
    assert message in str(err.value)
    assert "\n" not in str(err.value)
