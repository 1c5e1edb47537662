# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""A job file target with ``bind_in_place = true`` (a shirt placed on the clip's rest body): its
tasks bind it where it is instead of fitting it, giving the engine's in-place result; the key is
checked as a boolean and is part of the target's cache key. Run in this process (the pre-flight
and the worker's task function; the Dask runs are in test_batch_run.py)."""

from __future__ import annotations

import batch_job
import numpy as np
import pytest

from liedt_addon import core
from liedt_addon.batch import jobfile, runner, worker
from liedt_addon.core import pc2
from liedt_addon.core.closest_point import vertex_normals

POSES = (3, 5)


def _shirt(verts, faces):
    z = verts[:, 2]
    centre = verts[faces].mean(axis=1)[:, 2]
    kept = faces[(centre > z.min() + 0.45 * np.ptp(z)) & (centre < z.min() + 0.75 * np.ptp(z))]
    used, corners = np.unique(kept, return_inverse=True)
    return (verts + 0.02 * vertex_normals(verts, faces))[used], corners.reshape(kept.shape)


@pytest.fixture
def shirt_job(tmp_path):
    verts, faces = batch_job.anny()
    verts, faces = verts.astype(np.float64), faces.astype(np.int64)
    # PLY files keep their coordinates (Blender's OBJ importer turns Y-up files Z-up).
    batch_job.write_ply(tmp_path / "rest.ply", verts[0, 0], faces)
    for q in POSES:
        batch_job.write_ply(tmp_path / f"p{q}.ply", verts[0, q], faces)
    rest, shirt_faces = _shirt(verts[0, 0], faces)
    batch_job.write_ply(tmp_path / "shirt.ply", rest, shirt_faces)
    poses = ", ".join(f'"p{q}.ply"' for q in POSES)
    (tmp_path / "job.toml").write_text(
        f'[output]\nfolder = "out"\n\n[[clip]]\nname = "walk"\nrest = "rest.ply"\n'
        f"poses = [{poses}]\n\n"
        '[[target]]\nname = "shirt"\nmesh = "shirt.ply"\nbind_in_place = true\n')
    return tmp_path


def test_a_target_bound_in_place_is_transferred_bound_not_fitted(shirt_job):
    job = jobfile.load(str(shirt_job / "job.toml"))
    assert job.targets[0].bind_in_place
    (task,) = runner.preflight(job)
    worker.run_task(task)
    baked, _start = pc2.read_pc2(task.output)
    # The engine bound in place, on the positions as the files hold them (float32).
    verts, faces = batch_job.anny()
    source_rest = verts[0, 0].astype(np.float32).astype(np.float64)
    shirt_rest, shirt_faces = _shirt(verts[0, 0].astype(np.float64), faces.astype(np.int64))
    shirt_rest = shirt_rest.astype(np.float32).astype(np.float64)
    corr = core.correspond(source_rest, faces, shirt_rest, shirt_faces, in_place=True)
    transfer = core.CrossTopologyTransfer(source_rest, faces, shirt_rest, shirt_faces,
                                          adaptive=True, correspondence=corr)
    want = transfer(np.stack([verts[0, q].astype(np.float32).astype(np.float64)
                              for q in POSES]))
    np.testing.assert_allclose(baked, want, atol=1e-5)


def test_bind_in_place_must_be_a_boolean_and_keys_the_target(shirt_job, capsys):
    job_file = shirt_job / "job.toml"
    text = job_file.read_text()
    keys = {}
    for value in ("true", "false"):
        job_file.write_text(text.replace("bind_in_place = true", f"bind_in_place = {value}"))
        (task,) = runner.preflight(jobfile.load(str(job_file)))
        keys[value] = task.target_key
    assert keys["true"] != keys["false"]  # a worker never reuses the other one's transfer
    job_file.write_text(text.replace("bind_in_place = true", 'bind_in_place = "yes"'))
    assert runner.main([str(job_file)]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert lines == ["liedt batch: target 'shirt' bind_in_place must be true or false"]
