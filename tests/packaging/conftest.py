# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Fixtures for the packaging tests: the extension zips (built once per run, for every test that
reads one) and a bpy venv without SciPy."""

import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

# This folder on sys.path whatever pytest's import mode, for the helper module below, which puts
# tools/ (build_extension) on it too.
sys.path.insert(0, str(Path(__file__).resolve().parent))
import packaging_helpers


@pytest.fixture(scope="session")
def frozen_addon(tmp_path_factory):
    """A copy of the add-on sources, so that rebuilds compare the same input even while the
    checkout is being edited."""
    copy = tmp_path_factory.mktemp("src") / "liedt_addon"
    shutil.copytree(packaging_helpers.REPO_ROOT / "liedt_addon", copy,
                    ignore=shutil.ignore_patterns("__pycache__"))
    return copy


@pytest.fixture(scope="session")
def every_zip(tmp_path_factory, frozen_addon):
    """{platform: zip} of every platform in the manifest (wheels cached in wheels_cache/), each
    validated by this bpy's Blender tooling. One build of every platform serves every test that
    reads a zip: building them is most of the packaging tests' time."""
    import build_extension

    return build_extension.build(output_dir=tmp_path_factory.mktemp("dist"),
                                 staging_root=tmp_path_factory.mktemp("staging"),
                                 addon_dir=frozen_addon, blender_validation=True)


@pytest.fixture(scope="session")
def linux_zip(every_zip):
    """The linux-x64 extension zip (of :func:`every_zip`)."""
    return every_zip["linux-x64"]


# Hidden from the no-SciPy view of this venv: what the extension must bring itself, and the
# Makefile's liedt-checkout.pth (the add-on must come from the installed zip).
HIDDEN_PREFIXES = ("scipy", "threadpoolctl", "qdldl", "cholespy", "liedt")


@pytest.fixture(scope="session")
def no_scipy_python(tmp_path_factory):
    """Python of a throw-away venv that sees every package of this run's venv (bpy, numpy, their
    dependencies, the same files through symbolic links) except SciPy: each bpy is installed
    once."""
    venv = tmp_path_factory.mktemp("noscipy") / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = Path(sysconfig.get_paths()["purelib"])
    where = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    view = Path(subprocess.run([str(python), "-c", where],
                               check=True, capture_output=True, text=True).stdout.strip())
    for entry in purelib.iterdir():
        if not entry.name.lower().startswith(HIDDEN_PREFIXES) and not (view / entry.name).exists():
            (view / entry.name).symlink_to(entry)
    probe = ("import importlib.util as u; "
             "print(all(u.find_spec(m) is None for m in "
             "('scipy', 'threadpoolctl', 'qdldl', 'cholespy')), "
             "u.find_spec('bpy') is not None)")
    found = subprocess.run([str(python), "-c", probe],
                           check=True, capture_output=True, text=True).stdout.split()
    assert found == ["True", "True"], (
        f"{venv} must have bpy and no scipy/threadpoolctl/qdldl/cholespy: {found}")
    return python
