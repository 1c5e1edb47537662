# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Every command-line failure is exit 2 with one line on stderr, found before any transfer work, and
leaves no file: the real command (``python -m liedt_addon``) in a subprocess, as a user runs it."""

import os
import stat
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import run_liedt

# A glTF that Blender's importer accepts as JSON and then fails on with a Python traceback: the
# mesh's POSITION names an accessor the file does not have.
BROKEN_GLTF = ('{"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], '
               '"nodes": [{"mesh": 0}], "meshes": [{"primitives": [{"attributes": '
               '{"POSITION": 3}}]}]}')


def write_obj(path, verts, faces):
    with open(path, "w") as fh:
        fh.writelines(f"v {x:.9f} {y:.9f} {z:.9f}\n" for x, y, z in verts)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)
    return str(path)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    data = np.load(os.path.join(os.path.dirname(__file__), "..", "data", "anny_lowres_1229v.npz"))
    verts, faces = data["verts"].astype(np.float64), data["faces"]
    folder = tmp_path_factory.mktemp("inputs")
    return {"a_rest": write_obj(folder / "a_rest.obj", verts[0, 0], faces),
            "a_pose": write_obj(folder / "a_pose.obj", verts[0, 3], faces),
            "b_rest": write_obj(folder / "b_rest.obj", verts[1, 0], faces)}


def pose(inputs, output, *extra, source_rest=None, source_pose=None):
    return ["pose", "--source-rest", source_rest or inputs["a_rest"], "--source-pose",
            source_pose or inputs["a_pose"], "--target", inputs["b_rest"], "--output", output,
            *extra]


def snapshot(folder):
    """Every file under ``folder`` with its bytes and mode."""
    found = {}
    for root, _dirs, names in os.walk(folder):
        for name in names:
            path = os.path.join(root, name)
            with open(path, "rb") as fh:
                found[path] = (fh.read(), stat.S_IMODE(os.stat(path).st_mode))
    return found


def unwritable_folder(tmp_path, inputs):
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o555)
    return pose(inputs, folder / "out.obj"), "folder", "is not writable (Permission denied)"


def read_only_file_with_overwrite(tmp_path, inputs):
    existing = tmp_path / "out.obj"
    existing.write_text("keep me\n")
    existing.chmod(0o444)
    return (pose(inputs, existing, "--overwrite"), "out.obj",
            "cannot be replaced (Permission denied)")


def folder_as_output_with_overwrite(tmp_path, inputs):
    folder = tmp_path / "result"
    folder.mkdir()
    return pose(inputs, folder, "--overwrite"), "result", "is a folder; give a file name"


def folder_with_a_mesh_suffix_as_output(tmp_path, inputs):
    folder = tmp_path / "result.obj"
    folder.mkdir()
    return pose(inputs, folder, "--overwrite"), "result.obj", "is a folder; give a file name"


def proc_output(tmp_path, inputs):
    return pose(inputs, "/proc/x.obj"), "/proc", "folder '/proc' is not writable"


def invalid_gltf_input(tmp_path, inputs):
    broken = tmp_path / "broken.gltf"
    broken.write_text(BROKEN_GLTF)
    return (pose(inputs, tmp_path / "out.obj", source_rest=broken), "broken.gltf",
            "cannot be imported: TypeError")


def folder_as_input(tmp_path, inputs):
    folder = tmp_path / "meshes.obj"
    folder.mkdir()
    return (pose(inputs, tmp_path / "out.obj", source_rest=folder), "meshes.obj",
            "is a folder, not a file")


def unreadable_input(tmp_path, inputs):
    secret = tmp_path / "secret.obj"
    secret.write_text(Path(inputs["a_rest"]).read_text())
    secret.chmod(0o000)
    return (pose(inputs, tmp_path / "out.obj", source_rest=secret), "secret.obj",
            "cannot be read (Permission denied)")


def _obj_with_vertex_line(tmp_path, inputs, name, line):
    # Blender's OBJ importer reads these coordinates as 0: only the file's own text tells.
    lines = Path(inputs["a_pose"]).read_text().splitlines(keepends=True)
    lines[5] = line
    bad = tmp_path / name
    bad.write_text("".join(lines))
    return pose(inputs, tmp_path / "out.obj", source_pose=bad)


def nan_coordinates_in_an_obj(tmp_path, inputs):
    argv = _obj_with_vertex_line(tmp_path, inputs, "nan_pose.obj", "v nan nan nan\n")
    return argv, "nan_pose.obj", "vertex 5 (line 6) has the coordinate nan"


def infinite_coordinates_in_an_obj(tmp_path, inputs):
    argv = _obj_with_vertex_line(tmp_path, inputs, "inf_pose.obj", "v 0.1 -inf inf\n")
    return argv, "inf_pose.obj", "vertex 5 (line 6) has the coordinate -inf"


CASES = [unwritable_folder, read_only_file_with_overwrite, folder_as_output_with_overwrite,
         folder_with_a_mesh_suffix_as_output, proc_output, invalid_gltf_input, folder_as_input,
         unreadable_input, nan_coordinates_in_an_obj, infinite_coordinates_in_an_obj]


@pytest.mark.parametrize("case", CASES, ids=[case.__name__ for case in CASES])
def test_failure_is_exit_2_with_one_line_and_no_file(case, inputs, tmp_path):
    argv, subject, message = case(tmp_path, inputs)
    before = snapshot(tmp_path)
    run = run_liedt(argv, cwd=tmp_path, drop_file_rights=True)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2, run.stdout + run.stderr
    assert len(lines) == 1, run.stderr
    assert (lines[0].startswith("liedt pose: ") and subject in lines[0]
            and message in lines[0]), lines
    assert "Traceback" not in run.stdout + run.stderr
    assert "liedt: wrote" not in run.stdout
    assert snapshot(tmp_path) == before  # no file written, none changed, no probe left


def test_the_same_checks_let_a_good_run_through(inputs, tmp_path):
    """The control: the checks above refuse the bad cases, not every run without root's rights
    (an existing writable file is replaced with --overwrite)."""
    existing = tmp_path / "out.obj"
    existing.write_text("old\n")
    run = run_liedt(pose(inputs, existing, "--overwrite"), cwd=tmp_path, drop_file_rights=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "Traceback" not in run.stderr
    assert existing.read_text().count("\nv ") >= 1229
