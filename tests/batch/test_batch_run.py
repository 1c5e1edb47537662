# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""`liedt batch` on real Dask processes (127.0.0.1): 3 clips x 4 targets of the low-res bodies."""

from __future__ import annotations

import collections
import os
import time
from pathlib import Path

import batch_job
import numpy as np
import pytest
from conftest import (
    N_FRAMES,
    NEEDS_DISTRIBUTED,
    TIMEOUT,
    assert_outputs,
    journal_records,
    run_batch,
    start_batch,
)

from liedt_addon import core

pytest.importorskip("distributed", reason=NEEDS_DISTRIBUTED)

ALL_TASKS = {(c, t) for c in ("anim", "keys", "files") for t in ("t1", "t2", "t3", "t4")}


def _stamps(out_dir):
    return {p: p.stat().st_mtime_ns for p in Path(out_dir).glob("t*/*.pc2")}


def _leftover_temporaries(out_dir):
    return [p for p in Path(out_dir).rglob(".liedt_*") if ".tmp" in p.name]


def test_cluster_outputs_rerun_and_changed_input(job_dir, expected, shared_cluster):
    job, out = job_dir / "job.toml", job_dir / "out"
    first = run_batch(job, "--scheduler", shared_cluster.address)
    assert first.returncode == 0, first.stderr
    assert "12 done, 0 skipped, 0 failed of 12 tasks" in first.stdout
    assert_outputs(out, expected)
    records = journal_records(out)
    assert sorted(r["task"] for r in records) == sorted(f"{c}@{t}" for c, t in ALL_TASKS)
    assert len({r["pid"] for r in records}) == 2  # both workers took part
    # Each worker factorises a target at most once (its first task of that target) and reuses it
    # for the target's other clips; placement sends a target's tasks to one worker, so only work
    # stealing (an idle worker taking queued tasks) adds factorisations beyond the 4 targets.
    per_worker = collections.defaultdict(list)
    for r in records:
        per_worker[r["pid"], r["task"].split("@")[1]].append(r["factorised"])
    assert all(flags.count(True) == 1 for flags in per_worker.values())
    assert sum(r["factorised"] for r in records) <= 6  # of 12 bakes

    # A re-run skips every task and touches no output.
    stamps = _stamps(out)
    again = run_batch(job, "--scheduler", shared_cluster.address)
    assert again.returncode == 0, again.stderr
    assert "0 done, 12 skipped, 0 failed" in again.stdout
    assert _stamps(out) == stamps

    # A changed target file re-runs that target's three tasks only.
    verts, faces = batch_job.anny()
    new_rest = verts[4, 0] * 1.05
    batch_job.write_ply(job_dir / "t4.ply", new_rest, faces)
    changed = run_batch(job, "--scheduler", shared_cluster.address)
    assert changed.returncode == 0, changed.stderr
    assert "3 done, 9 skipped, 0 failed" in changed.stdout
    after = _stamps(out)
    assert {p.parent.name for p in after if after[p] != stamps[p]} == {"t4"}
    transfer = core.Transfer(verts[0, 0], new_rest, faces, adaptive=True)
    new_expected = {(clip, "t4"): transfer(verts[0, batch_job.source_poses(clip, N_FRAMES)])
                    for clip in ("anim", "keys", "files")}
    assert_outputs(out, new_expected)
    assert not _leftover_temporaries(out)


def test_killed_worker_tasks_complete_exactly_once(job_dir, expected, dask_cluster):
    out = job_dir / "out"
    batch = start_batch(job_dir / "job.toml", "--scheduler", dask_cluster.address)
    try:
        while not journal_records(out):  # until the first task is done (the batch cannot end first)
            assert batch.poll() is None, batch.communicate()
            time.sleep(0.02)
        victim = journal_records(out)[0]["pid"]
        dask_cluster.kill_worker(victim)
        done_at_kill = len(journal_records(out))
        stdout, stderr = batch.communicate(timeout=TIMEOUT)
    finally:
        if batch.poll() is None:
            batch.kill()
            batch.wait()
    assert done_at_kill < 12  # the worker died with tasks still to do
    assert batch.returncode == 0, stderr
    assert "12 done, 0 skipped, 0 failed of 12 tasks" in stdout
    records = journal_records(out)
    counts = collections.Counter(r["task"] for r in records)
    assert set(counts) == {f"{c}@{t}" for c, t in ALL_TASKS}
    assert set(counts.values()) == {1}  # every task recorded exactly once
    assert all(r["status"] == "done" for r in records)
    survivor_tasks = [r for r in records if r["pid"] != victim]
    assert len(survivor_tasks) >= 12 - done_at_kill  # the survivor took over the rest
    assert_outputs(out, expected)
    assert not _leftover_temporaries(out)


def test_embedded_local_cluster_runs_the_same_job(job_dir, expected):
    result = run_batch(job_dir / "job.toml")  # no --scheduler: LocalCluster sized to the machine
    assert result.returncode == 0, result.stderr
    n_workers = os.cpu_count()
    assert "12 done, 0 skipped, 0 failed of 12 tasks" in result.stdout
    assert f"{n_workers} workers" in result.stdout
    assert "dashboard" in result.stdout
    assert_outputs(job_dir / "out", expected)
    # One process per core: the engine's work threads do not add threads on top.
    assert {r["work_threads"] for r in journal_records(job_dir / "out")} == {1}


def test_failing_task_is_retried_then_reported_while_the_rest_finish(job_dir, expected,
                                                                    shared_cluster):
    """A clip whose modifier changes the topology from frame 3 on passes the pre-flight (which
    evaluates its first frame) and fails on the workers: retried, then reported."""
    batch_job.add_topology_changing_clip(job_dir / "bad.blend", n_frames=4)
    job = job_dir / "job.toml"
    job.write_text(job.read_text() + '\n[[clip]]\nname = "bad"\nblend = "bad.blend"\n'
                   'object = "Src"\nframes = [1, 4]\n')
    result = run_batch(job, "--scheduler", shared_cluster.address, "--retries", "2")
    assert result.returncode == 1, result.stderr
    assert "12 done, 0 skipped, 4 failed of 16 tasks" in result.stdout
    failed = [line for line in result.stdout.splitlines() if line.startswith("  failed ")]
    assert len(failed) == 4
    for line in failed:
        assert line.startswith("  failed bad@t")
        assert "at frame 3" in line and "(3 attempts)" in line
    assert_outputs(job_dir / "out", expected)
    assert not list((job_dir / "out").glob("t*/bad.pc2"))
    records = {r["task"]: r for r in journal_records(job_dir / "out")}
    assert all(records[f"bad@t{i}"]["status"] == "failed" for i in range(1, 5))
    # The next run retries only the failed tasks.
    again = run_batch(job, "--scheduler", shared_cluster.address, "--retries", "0")
    assert again.returncode == 1
    assert "0 done, 12 skipped, 4 failed of 16 tasks" in again.stdout
    assert again.stdout.count("(1 attempt)") == 4  # counted per run, on a long-lived cluster


def test_blend_output_holds_one_shape_key_per_frame(job_dir, expected, shared_cluster):
    import bpy

    job = job_dir / "job.toml"
    job.write_text(job.read_text().replace('name = "{target}/{clip}.pc2"',
                                           'name = "{target}_{clip}.blend"\nkey_prefix = "k_"'))
    result = run_batch(job, "--scheduler", shared_cluster.address)
    assert result.returncode == 0, result.stderr
    bpy.ops.wm.open_mainfile(filepath=str(job_dir / "out" / "t3_keys.blend"))
    obj = bpy.data.objects["t3"]
    keys = obj.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", "k_p05", "k_p06", "k_p07", "k_p08"]
    for key, want in zip(list(keys)[1:], expected["keys", "t3"]):
        got = np.empty(len(key.points) * 3, np.float32)
        key.points.foreach_get("co", got)
        np.testing.assert_allclose(got.reshape(-1, 3), want, atol=1e-5)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


def test_target_of_another_mesh(job_dir, expected, shared_cluster):
    """t3 replaced by Blender's decimation of its body: its tasks go through a correspondence of the
    clip's rest onto it (the engine's result with that correspondence), the others stay direct."""
    import bpy

    from liedt_addon.blender import mesh_io

    verts, faces = batch_job.anny()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    body = batch_job._mesh_object("t3", verts[3, 0], faces)
    body.modifiers.new("decimate", "DECIMATE").ratio = 0.5
    mesh = body.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
    polygons = np.array([list(p.vertices) for p in mesh.polygons])
    assert polygons.shape[1] == 3
    batch_job.write_obj(job_dir / "t3.obj", mesh_io.read_positions(mesh), polygons)
    body.to_mesh_clear()
    # The target as the batch reads it (Blender's OBJ importer).
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.wm.obj_import(filepath=str(job_dir / "t3.obj"))
    obj = bpy.data.objects[0]
    target_rest = mesh_io.read_positions(obj.data).astype(np.float64)
    target_faces = mesh_io.triangulate(mesh_io.mesh_topology(obj.data), target_rest)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)

    job = job_dir / "job.toml"  # t1 (direct) and t3 only: 6 tasks
    text = job.read_text()
    for name, source in (("t2", 'blend = "crowd.blend"\nobject = "T2"'),
                         ("t4", 'mesh = "t4.ply"')):
        entry = f'\n[[target]]\nname = "{name}"\n{source}\n'
        assert entry in text
        text = text.replace(entry, "\n")
    job.write_text(text)
    result = run_batch(job, "--scheduler", shared_cluster.address)
    assert result.returncode == 0, result.stderr
    assert "6 done, 0 skipped, 0 failed of 6 tasks" in result.stdout
    out = job_dir / "out"
    assert_outputs(out, {k: v for k, v in expected.items() if k[1] == "t1"})
    records = {r["task"]: r for r in journal_records(out)}
    assert all("correspondence" not in records[f"{c}@t1"] for c in ("anim", "keys", "files"))
    # Fitted as on the workers, whose BLAS runs one thread (process_env): with two, rounding of
    # the order of 1e-13 m can move a triangle's match and the result by millimetres.
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        corr = core.correspond(verts[0, 0], faces, target_rest, target_faces)
    transfer = core.CrossTopologyTransfer(verts[0, 0], faces, target_rest, target_faces,
                                          adaptive=True, correspondence=corr)
    from liedt_addon.core import pc2

    for clip in ("anim", "keys", "files"):
        record = records[f"{clip}@t3"]["correspondence"]
        assert record["mean_fit_mm"] == pytest.approx(np.mean(corr.distance) * 1e3, rel=1e-3)
        samples, _header = pc2.read_pc2(out / "t3" / f"{clip}.pc2")
        want = transfer(verts[0, batch_job.source_poses(clip, N_FRAMES)])
        assert samples.shape == want.shape == (len(want), len(target_rest), 3)
        np.testing.assert_allclose(samples, want, atol=1e-5, err_msg=clip)
