# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The command line's help: every command listed with an example, required options shown as
required, the batch runner's example job file valid as it is, and one line (no traceback) when
the batch runner is not there (the extension zip goes without it)."""

import re
import shutil
import subprocess
import sys

import numpy as np
from cli_helpers import REPO_ROOT

from liedt_addon import cli, core
from liedt_addon.batch import jobfile, runner


def help_text(capsys, *argv):
    assert cli.main(list(argv)) == 0
    return capsys.readouterr().out


def test_help_lists_every_command_with_an_example(capsys):
    text = help_text(capsys, "--help")
    listed = text.split("positional arguments:")[1].split("options:")[0]
    examples = text.split("examples")[1].split("exit codes")[0]
    for command in ("pose", "shape-keys", "bake", "batch"):
        assert f"    {command}" in listed, command
        assert (f"liedt {command} --" in examples or f"liedt_addon {command} " in examples), command
    assert "installed and enabled" in text  # blender -c liedt needs the extension


def test_required_options_are_shown_as_required(capsys):
    for command, required in (("pose", ["--source-rest", "--source-pose", "--target", "--output"]),
                              ("shape-keys", ["--source", "--target", "--output"]),
                              ("bake", ["--source", "--target", "--output"])):
        text = help_text(capsys, command, "--help")
        usage = " ".join(text.split("\n\n")[0].split())
        group = text.split("required options:")[1]
        for option in required:
            assert not re.search(rf"\[{option}[ \]]", usage), (command, option)
            assert f" {option} " in usage, (command, option)
            assert f"  {option}" in group, (command, option)
        assert "example" in text.split("required options:")[0] + text.split("options:")[-1]
    for command in ("pose", "bake"):  # bake takes a .blend, or animated FBX / Alembic / USD files
        optional = " ".join(help_text(capsys, command, "--help").split("\n\n")[0].split())
        assert "[--blend FILE]" in optional, command


def test_batch_help_points_to_an_example_job_file(capsys):
    assert cli.main(["batch", "--help"]) == 0
    text = capsys.readouterr().out
    assert runner.EXAMPLE_JOB in text
    assert runner.EXAMPLE_JOB.startswith(str(REPO_ROOT / "liedt_addon"))


def test_the_example_job_file_loads_and_passes_the_pre_flight(addon):
    job = jobfile.load(runner.EXAMPLE_JOB)
    tasks = runner.preflight(job)
    assert sorted((t.clip.name, t.target.name) for t in tasks) == [("poses", "a"),
                                                                     ("poses", "b")]
    # Its bodies are the repository's low-res Anny (subject 0 rest and poses 3, 5; subjects 1, 2).
    data = np.load(REPO_ROOT / "tests" / "data" / "anny_lowres_1229v.npz")
    rest = np.loadtxt(REPO_ROOT / "liedt_addon/batch/example_job/source_rest.obj",
                      usecols=(1, 2, 3), max_rows=data["verts"].shape[2])
    assert np.abs(rest - data["verts"][0, 0]).max() < 1e-4
    assert job.output.method in core.METHODS


def test_batch_without_the_batch_runner_says_so_in_one_line(tmp_path):
    """What `blender -c liedt batch` does in the extension, whose zip has no batch/."""
    shutil.copytree(REPO_ROOT / "liedt_addon", tmp_path / "liedt_addon",
                    ignore=shutil.ignore_patterns("__pycache__", "batch"))
    for argv in (["batch", "--help"], ["batch", "jobs.toml"]):
        code = f"import sys; from liedt_addon import cli; sys.exit(cli.main({argv!r}))"
        run = subprocess.run([sys.executable, "-c", code],
                             cwd=tmp_path, capture_output=True, text=True, timeout=120,
                             env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(tmp_path)},
                             check=False)
        assert run.returncode == cli.EXIT_USAGE, run.stderr
        lines = run.stderr.strip().splitlines()
        assert lines == [cli.BATCH_MISSING], run.stderr
        assert "not with the Blender extension" in lines[0]
