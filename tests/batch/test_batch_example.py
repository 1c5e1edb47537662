# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The example job that `liedt batch --help` points to runs as it is (copied, so that its outputs
land in a temporary folder), and bakes what the core computes for its poses."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import NEEDS_DISTRIBUTED, ROOT, run_batch

from liedt_addon import core
from liedt_addon.core import pc2

pytest.importorskip("distributed", reason=NEEDS_DISTRIBUTED)

EXAMPLE = ROOT / "liedt_addon" / "batch" / "example_job"


def read_obj(path):
    verts, faces = [], []
    for line in path.read_text().splitlines():
        kind, *values = line.split()
        if kind == "v":
            verts.append([float(v) for v in values])
        elif kind == "f":
            faces.append([int(v) - 1 for v in values])
    return np.array(verts), np.array(faces)


def test_the_example_job_runs_as_it_is(tmp_path):
    job = tmp_path / "example_job"
    shutil.copytree(EXAMPLE, job)
    run = run_batch(job / "job.toml", "--workers", "1")
    assert run.returncode == 0, run.stdout + run.stderr
    rest, faces = read_obj(job / "source_rest.obj")
    poses = np.stack([read_obj(job / f"source_pose_{i}.obj")[0] for i in (1, 2)])
    for target in ("a", "b"):
        baked, _header = pc2.read_pc2(job / "liedt_batch_out" / target / "poses.pc2")
        expected = core.Transfer(rest, read_obj(job / f"target_{target}.obj")[0], faces,
                                 adaptive=True)(poses)
        assert baked.shape == expected.shape == (2, len(rest), 3)
        assert np.abs(baked - expected).max() < 1e-4, target  # PC2 stores float32
