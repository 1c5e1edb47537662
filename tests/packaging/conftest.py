"""Fixtures for the packaging tests: the built Linux extension zip, a bpy venv without SciPy, and a
fresh factory scene with the add-on registered (for the command-line tests)."""

import importlib.metadata
import subprocess
import sys
from pathlib import Path

import pytest

# This folder on sys.path whatever pytest's import mode, for the helper module below.
sys.path.insert(0, str(Path(__file__).resolve().parent))
from packaging_helpers import DATA, REPO_ROOT

# What the no-SciPy venv gets: the running bpy, its numpy and bpy's own dependencies, same versions.
NO_SCIPY_PACKAGES = ("bpy", "numpy", "cython", "requests", "zstandard")


@pytest.fixture(scope="session")
def linux_zip(tmp_path_factory):
    """The linux-x64 extension zip built from this checkout (wheels cached in wheels_cache/)."""
    import build_extension

    out = tmp_path_factory.mktemp("dist")
    zips = build_extension.build(["linux-x64"], output_dir=out,
                                 staging_root=tmp_path_factory.mktemp("staging"))
    return zips["linux-x64"]


def _pins():
    return [f"{name}=={importlib.metadata.version(name)}" for name in NO_SCIPY_PACKAGES]


@pytest.fixture(scope="session")
def no_scipy_python():
    """Python of a venv with this run's bpy (same pins) and no SciPy, kept in a git-ignored folder
    of the checkout so that later runs reuse it."""
    pins = _pins()
    venv = REPO_ROOT / f".venv-noscipy-{pins[0].replace('==', '')}"
    python = venv / "bin" / "python"
    stamp = venv / ".pins"
    if not (stamp.is_file() and stamp.read_text() == "\n".join(pins) and python.exists()):
        subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet",
                        "--disable-pip-version-check", *pins], check=True)
        stamp.write_text("\n".join(pins))
    probe = ("import importlib.util as u; "
             "print(u.find_spec('scipy') is None, u.find_spec('bpy') is not None)")
    found = subprocess.run([str(python), "-c", probe],
                           check=True, capture_output=True, text=True).stdout.split()
    assert found == ["True", "True"], f"{venv} must have bpy and no scipy: {found}"
    return python


@pytest.fixture
def addon():
    import bpy

    import liedt_addon

    bpy.ops.wm.read_factory_settings(use_empty=True)
    liedt_addon.register()
    yield
    liedt_addon.unregister()


@pytest.fixture(scope="session")
def anny_low():
    import numpy as np

    data = np.load(DATA / "anny_lowres_1229v.npz")
    return data["verts"].astype(np.float64), data["faces"]
