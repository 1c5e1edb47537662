# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The built Linux zip installs into a Blender without SciPy, works with its bundled SciPy, and
uninstalls cleanly (the checks themselves run in install_check.py, in the no-SciPy venv)."""

import subprocess
import zipfile

from packaging_helpers import DATA, clean_env

INSTALL_CHECK = __file__.replace("test_install.py", "install_check.py")


def test_zip_bundles_scipy_qdldl_cholespy_for_both_pythons_threadpoolctl_and_no_numpy(linux_zip):
    with zipfile.ZipFile(linux_zip) as zf:
        wheels = sorted(n for n in zf.namelist() if n.startswith("wheels/"))
        manifest = zf.read("blender_manifest.toml").decode()
    compiled = []
    for name, tags in (("scipy", ["cp311", "cp313"]), ("qdldl", ["cp311", "cp313"]),
                       ("cholespy", ["cp311", "cp312"])):  # cp312-abi3: Python 3.12 and later
        found = [w for w in wheels if w.startswith(f"wheels/{name}-")]
        assert [w.split("-")[2] for w in found] == tags, name
        assert all("x86_64" in w for w in found)
        compiled += found
    assert [w for w in wheels if w not in compiled] == [
        "wheels/threadpoolctl-3.8.0-py3-none-any.whl"]
    assert 'platforms = [\n  "linux-x64",\n]' in manifest
    assert not any("numpy" in w for w in wheels)


def test_install_enable_transfer_uninstall(linux_zip, no_scipy_python, tmp_path):
    user = tmp_path / "blender_user"
    user.mkdir()
    run = subprocess.run(
        [str(no_scipy_python), INSTALL_CHECK, str(linux_zip), str(DATA / "anny_lowres_1229v.npz")],
        cwd=tmp_path, env=clean_env(BLENDER_USER_RESOURCES=str(user)),
        capture_output=True, text=True, timeout=300, check=False,
    )
    output = run.stdout + run.stderr
    assert run.returncode == 0, output
    assert "Traceback" not in output, output
    assert output.rstrip().endswith("INSTALL_CHECK_OK") or "INSTALL_CHECK_OK" in run.stdout, output
