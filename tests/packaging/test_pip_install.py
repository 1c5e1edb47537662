# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""`pip install .` (offline, from wheels_cache/): the core, the `liedt` console script and the
example job from an installed wheel, run in a fresh venv outside the checkout; its metadata pins
the versions the venvs and the zips bundle."""

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging_helpers import DATA, REPO_ROOT, clean_env

# pip, the core and the metadata, no bpy: not again in the 4.2 run (the Python 3.11 of 4.5's).
pytestmark = pytest.mark.bpy_independent

CACHE = REPO_ROOT / "wheels_cache"


def test_the_version_and_pins_are_the_manifests_and_requirements():
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    manifest = tomllib.loads((REPO_ROOT / "blender_manifest.toml").read_text())
    assert project["version"] == manifest["version"]
    pins = dict(re.match(r"([a-z_]+)==(\S+)", d).groups() for d in project["dependencies"]
                if "==" in d)
    requirements = (REPO_ROOT / "requirements-bpy45.txt").read_text()
    for name, version in pins.items():
        assert f"\n{name}=={version}\n" in requirements, name
        assert any(f"/{name}-{version}-" in w for w in manifest["wheels"]), name
    assert sorted(pins) == ["cholespy", "qdldl", "scipy", "threadpoolctl"]


def test_pip_install_gives_the_core_and_the_console_script(tmp_path):
    venv = tmp_path / "venv"
    # The new venv sees this run's numpy/SciPy/qdldl/cholespy through a .pth naming this venv's
    # site-packages (whose own .pth, the checkout's path, is not processed): nothing downloaded.
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    code = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    site = subprocess.run([str(python), "-c", code],
                          check=True, capture_output=True, text=True).stdout.strip()
    import scipy

    ours = str(Path(scipy.__file__).parents[1])
    with open(f"{site}/run-deps.pth", "w") as fh:
        fh.write(ours + "\n")
    run = subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
         "--no-index", "--find-links", str(CACHE), "--no-deps", str(REPO_ROOT)],
        cwd=tmp_path, env=clean_env(), capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    probe = (
        "import sys, numpy as np, liedt_addon, liedt_addon.batch.runner as r\n"
        "from liedt_addon import core\n"
        f"d = np.load({str(DATA / 'anny_lowres_1229v.npz')!r})\n"
        "v, f = d['verts'].astype(float), d['faces']\n"
        "out = core.transfer(v[0, 0], v[0, 3], v[0, 0], f)\n"
        "print(liedt_addon.__file__)\n"
        "print(float(np.abs(out - v[0, 3]).max()))\n"
        "print(r.EXAMPLE_JOB)\n"
    )
    run = subprocess.run([str(python), "-c", probe], cwd=tmp_path, env=clean_env(),
                         capture_output=True, text=True, timeout=300, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    where, error, job = run.stdout.split("\n")[:3]
    assert where.startswith(site) and not where.startswith(str(REPO_ROOT)), where
    assert float(error) < 1e-6  # target = source rest: the source pose itself
    assert job.startswith(site) and tomllib.loads(Path(job).read_text())["clip"]
    help_run = subprocess.run([str(venv / "bin" / "liedt"), "--help"], cwd=tmp_path,
                              env=clean_env(), capture_output=True, text=True, timeout=300,
                              check=False)
    assert help_run.returncode == 0, help_run.stderr
    for command in ("pose", "shape-keys", "bake", "batch"):
        assert f"    {command}" in help_run.stdout
