# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Bad job files: one line naming the entry, exit 2, nothing scheduled or written."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import batch_job
import pytest
from conftest import NEEDS_DISTRIBUTED, ROOT

from liedt_addon.batch import runner

pytest.importorskip("distributed", reason=NEEDS_DISTRIBUTED)


def _edit(job_dir, old, new):
    job = job_dir / "job.toml"
    text = job.read_text()
    assert old in text
    job.write_text(text.replace(old, new, 1))
    return job


def _make_faceless_target(job_dir):
    # Another mesh is taken (through a correspondence, test_batch_run.py); no surface is not.
    verts, _faces = batch_job.anny()
    batch_job.write_obj(job_dir / "t3.obj", verts[3, 0], [])


def _make_other_vertex_count(job_dir):
    verts, faces = batch_job.anny()
    batch_job.write_obj(job_dir / "rest.obj", verts[0, 0, :-1], faces[(faces < 1228).all(1)])


CASES = {
    "missing file": (('mesh = "t4.ply"', 'mesh = "t5.ply"'), None,
                     "target 't4': mesh 't5.ply': no such file"),
    "unknown object": (('object = "T2"', 'object = "Bob"'), None,
                       "target 't2': '", "has no object named 'Bob'"),
    "target without faces": (None, _make_faceless_target, "target 't3': '", "has no faces"),
    "vertex count": (None, _make_other_vertex_count,
                     "clip 'files': pose 'p02.obj' has 1229 vertices, rest 'rest.obj' has 1228"),
    "shape-key filter": (('shape_keys = "p0[5-8]"', 'shape_keys = "smile*"'), None,
                         "clip 'keys': no shape key of 'Src' matches 'smile*'"),
    "frames reversed": (("frames = [1, 24]", "frames = [9, 3]"), None,
                        "clip 'anim': frames end 3 is before start 9"),
    "duplicate name": (('name = "t2"', 'name = "t1"'), None, "target 't1': the name is used twice"),
    "unknown key": (('object = "T1"', 'object = "T1"\ncolour = "red"'), None,
                    "target 't1': unknown key 'colour'"),
    "bad method": (("[output]", '[output]\nmethod = "magic"'), None,
                   "[output] method 'magic': use one of lie, sumner, offset"),
    "naming without target": (('name = "{target}/{clip}.pc2"', 'name = "{clip}.pc2"'), None,
                              "[output] name '{clip}.pc2' must contain both {clip} and {target}"),
    "not toml": (("[output]", "[output"), None, "is not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_job_file_gets_one_line_naming_the_entry(case, job_dir, capsys):
    edit, prepare, *expected = CASES[case]
    job = job_dir / "job.toml"
    if edit:
        _edit(job_dir, *edit)
    if prepare:
        prepare(job_dir)
    before = sorted(p.name for p in job_dir.iterdir())
    code = runner.main([str(job)])
    err = capsys.readouterr().err
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("liedt batch: ")
    for part in expected:
        assert part in lines[0]
    assert sorted(p.name for p in job_dir.iterdir()) == before  # no output folder, no journal


def test_missing_job_file(tmp_path, capsys):
    assert runner.main([str(tmp_path / "nope.toml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_without_distributed_exit_2_with_install_line(job_dir):
    """Where Dask is not installed (Blender's own Python), one line says how to install it: the
    real command in a subprocess whose import of distributed is blocked."""
    blocked = ("import runpy, sys; sys.modules['distributed'] = None; "
               f"sys.argv = ['liedt_addon', 'batch', {str(job_dir / 'job.toml')!r}]; "
               "runpy.run_module('liedt_addon', run_name='__main__', alter_sys=True)")
    result = subprocess.run([sys.executable, "-c", blocked], cwd=ROOT, capture_output=True,
                            text=True, timeout=120, check=False)
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines == [runner.INSTALL_HINT]
    assert not (Path(job_dir) / "out").exists()


def test_cli_dispatches_batch(job_dir):
    result = subprocess.run([sys.executable, "-m", "liedt_addon", "batch", "--help"], cwd=ROOT,
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0
    assert "--scheduler" in result.stdout and "--retries" in result.stdout


def test_unreachable_scheduler_is_one_line(job_dir, capsys):
    with socket.socket() as probe:  # a free port on 127.0.0.1 that nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    code = runner.main([str(job_dir / "job.toml"), "--scheduler", f"tcp://127.0.0.1:{port}",
                        "--wait-workers", "2"])
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2
    assert len(lines) == 1
    assert lines[0].startswith(f"liedt batch: cannot reach the scheduler tcp://127.0.0.1:{port}")


def test_bad_thread_count_in_the_environment_is_one_line(job_dir, capsys, monkeypatch):
    monkeypatch.setenv("LIEDT_THREADS", "lots")
    assert runner.main([str(job_dir / "job.toml")]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert lines == [("liedt batch: LIEDT_THREADS must be a positive whole number of threads, "
                      "got 'lots'")]
    assert not (Path(job_dir) / "out").exists()
