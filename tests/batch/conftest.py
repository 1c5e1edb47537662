# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Fixtures of the batch tests: the job built from the low-res bodies, real Dask processes on
127.0.0.1 (a scheduler and worker processes started and stopped here), and the expected outputs
computed by direct core transfers.

These tests need Dask distributed (requirements-batch.txt): in an environment without it each test
module is skipped with that reason (the batch tool is optional; `make test` runs them on
.venv-bpy45).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import batch_job
import numpy as np
import pytest

from liedt_addon import core

NEEDS_DISTRIBUTED = ("the batch tool needs Dask distributed "
                     "(pip install -r requirements-batch.txt; "
                     "the development venv .venv-bpy45 has it)")

ROOT = Path(__file__).resolve().parents[2]
N_FRAMES = 24
# Only so that a hung batch run cannot hang the test run (each takes seconds): a run is
# killed after this many seconds.
TIMEOUT = 120
# Polls (POLL_SECONDS apart) of a cluster start whose processes are alive but neither ready nor
# ended: again only so that a hung start cannot hang the test run.
MAX_POLLS = 1200
POLL_SECONDS = 0.1


def process_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[name] = "1"
    return env


@pytest.fixture(scope="session")
def job_template(tmp_path_factory):
    """The job's inputs (built once); tests copy the folder so each has its own outputs."""
    folder = tmp_path_factory.mktemp("batch_job")
    batch_job.build(folder, n_frames=N_FRAMES)
    return folder


@pytest.fixture
def job_dir(job_template, tmp_path):
    folder = tmp_path / "job"
    shutil.copytree(job_template, folder)
    return folder


@pytest.fixture(scope="session")
def expected():
    """(clip, target) -> expected (K, V, 3) output from a direct core transfer of the bodies."""
    verts, faces = batch_job.anny()
    out = {}
    for target, subject in batch_job.TARGET_SUBJECTS.items():
        # The job file's default is joint-aware, like the panel and the CLI.
        transfer = core.Transfer(verts[0, 0], verts[subject, 0], faces, adaptive=True)
        for clip in ("anim", "keys", "files"):
            poses = verts[0, batch_job.source_poses(clip, N_FRAMES)]
            out[clip, target] = transfer(poses)
    return out


def run_batch(job_file, *args, timeout=TIMEOUT):
    return subprocess.run([sys.executable, "-m", "liedt_addon", "batch", str(job_file), *args],
                          cwd=ROOT, env=process_env(), capture_output=True, text=True,
                          timeout=timeout, check=False)


def start_batch(job_file, *args):
    return subprocess.Popen([sys.executable, "-m", "liedt_addon", "batch", str(job_file), *args],
                            cwd=ROOT, env=process_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def journal_records(out_dir):
    path = Path(out_dir) / "liedt_batch_journal.jsonl"
    if not path.exists():
        return []
    records = []
    for line in path.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            pass  # being written
    return records


class DaskProcesses:
    """`dask scheduler` and `dask worker` processes on 127.0.0.1 (no nanny: a killed worker
    process is a dead worker, nothing restarts it)."""

    def __init__(self, folder, n_workers):
        self.scheduler_file = str(Path(folder) / "scheduler.json")
        env = process_env()
        self.scheduler = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
             "--port", "0", "--no-dashboard", "--scheduler-file", self.scheduler_file],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.workers = []
        self._wait(lambda: os.path.exists(self.scheduler_file), "the scheduler file")
        with open(self.scheduler_file) as f:
            self.address = json.load(f)["address"]
        self.workers = [subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", self.address, "--nthreads", "1",
             "--no-nanny", "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{i}"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for i in range(n_workers)]
        from distributed import Client

        with Client(self.address) as client:
            self._wait(lambda: len(client.scheduler_info()["workers"]) >= n_workers,
                       f"{n_workers} workers")

    def _wait(self, condition, what):
        """Until ``condition()``; an error as soon as one of the processes has ended."""
        for _ in range(MAX_POLLS):
            if condition():
                return
            ended = [p.args[2] for p in [self.scheduler, *self.workers] if p.poll() is not None]
            if ended:
                raise RuntimeError(f"{', '.join(ended)} ended before {what} appeared")
            time.sleep(POLL_SECONDS)
        raise RuntimeError(f"{what} did not appear in {MAX_POLLS} polls, processes alive")

    def kill_worker(self, pid):
        worker = next(w for w in self.workers if w.pid == pid)
        worker.send_signal(signal.SIGKILL)
        worker.wait()  # a killed process ends

    def stop(self):
        # Workers hold no state worth a graceful close (their outputs are renamed into place).
        for process in self.workers:
            if process.poll() is None:
                process.kill()
        if self.scheduler.poll() is None:
            self.scheduler.terminate()
        for process in [*self.workers, self.scheduler]:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and two workers of one's own (for a test that kills a worker)."""
    cluster = DaskProcesses(tmp_path, n_workers=2)
    yield cluster
    cluster.stop()


@pytest.fixture(scope="module")
def shared_cluster(tmp_path_factory):
    """A scheduler and two workers shared by the tests that leave them alive."""
    cluster = DaskProcesses(tmp_path_factory.mktemp("dask"), n_workers=2)
    yield cluster
    cluster.stop()


def assert_outputs(out_dir, expected, tasks=None):
    from liedt_addon.core import pc2

    for (clip, target), want in expected.items():
        if tasks is not None and (clip, target) not in tasks:
            continue
        samples, header = pc2.read_pc2(Path(out_dir) / target / f"{clip}.pc2")
        assert samples.shape == want.shape, (clip, target)
        assert header.start_frame == (1.0 if clip == "anim" else 0.0)
        # float32 file and float32 shape-key evaluation: 10 micrometres on a 1.7 m body.
        np.testing.assert_allclose(samples, want, atol=1e-5, err_msg=f"{clip}@{target}")
