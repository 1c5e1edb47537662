# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""tools/build_extension.py: every platform zip passes Blender's validator, bundles exactly its
SciPy wheels (Python 3.11 and 3.13, nothing Blender ships), and rebuilding gives the same bytes."""

import hashlib
import tomllib
import zipfile
from pathlib import Path

import build_extension
import pytest
from packaging_helpers import REPO_ROOT

# The build tool and the manifest: not again in the 4.2 run (the Python 3.11 of 4.5's). Each
# zip's validation by this Blender's tooling is the every_zip fixture's, which 4.2 runs too.
pytestmark = pytest.mark.bpy_independent

PLATFORM_WHEEL_SUFFIX = {
    "linux-x64": "manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
    "windows-x64": "win_amd64.whl",
    "windows-arm64": "win_arm64.whl",
    "macos-arm64": "macosx_12_0_arm64.whl",
    "macos-x64": "macosx_10_14_x86_64.whl",
}
# qdldl's platform tags (cp311, cp313) where they differ from SciPy's.
QDLDL_WHEEL_SUFFIX = {
    "linux-x64": ("manylinux_2_24_x86_64.manylinux_2_28_x86_64.whl",) * 2,
    "windows-x64": ("win_amd64.whl",) * 2,
    "windows-arm64": ("win_arm64.whl",) * 2,
    "macos-arm64": ("macosx_11_0_arm64.whl",) * 2,
    "macos-x64": ("macosx_10_9_x86_64.whl", "macosx_10_13_x86_64.whl"),
}

# cholespy's (cp311, cp312-abi3 for Python 3.13); windows-arm64 has none on PyPI.
CHOLESPY_WHEEL_SUFFIX = {
    "linux-x64": "manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
    "windows-x64": "win_amd64.whl",
    "macos-arm64": "macosx_11_0_arm64.whl",
    "macos-x64": "macosx_10_14_x86_64.whl",
}


def sha256(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_repository_manifest():
    manifest = tomllib.loads((REPO_ROOT / "blender_manifest.toml").read_text())
    assert manifest["id"] == "liedt"
    assert manifest["type"] == "add-on"
    # 4.2.0 installs the cp313 SciPy wheel into Python 3.11 (see the manifest's comment).
    assert manifest["blender_version_min"] == "4.2.13"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert manifest["permissions"] == {"files": "Export point caches (PC2) and import meshes"}
    assert sorted(manifest["platforms"]) == sorted(PLATFORM_WHEEL_SUFFIX)
    assert not any("numpy" in w for w in manifest["wheels"])


def test_one_zip_per_platform_with_its_scipy_qdldl_cholespy_and_threadpoolctl_wheels(every_zip):
    assert sorted(every_zip) == sorted(PLATFORM_WHEEL_SUFFIX)
    version = tomllib.loads((REPO_ROOT / "blender_manifest.toml").read_text())["version"]
    for platform, zip_path in every_zip.items():
        assert zip_path.name == f"liedt-{version}-{platform}.zip"
        with zipfile.ZipFile(zip_path) as zf:
            names = zf.namelist()
            manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
        wheels = sorted(n for n in names if n.endswith(".whl"))
        suffix = PLATFORM_WHEEL_SUFFIX[platform]
        q311, q313 = QDLDL_WHEEL_SUFFIX[platform]
        chol = CHOLESPY_WHEEL_SUFFIX.get(platform)
        # Repacked (+liedt1): every cholespy wheel (METIS programs, library, header) and SciPy's
        # win_amd64 wheels (an empty top-level file).
        cholespy = ([f"wheels/cholespy-2.2.0+liedt1-cp311-cp311-{chol}",
                     f"wheels/cholespy-2.2.0+liedt1-cp312-abi3-{chol}"] if chol else [])
        scipy = "scipy-1.17.1+liedt1" if platform == "windows-x64" else "scipy-1.17.1"
        assert wheels == cholespy + [f"wheels/qdldl-0.1.9.post1-cp311-cp311-{q311}",
                          f"wheels/qdldl-0.1.9.post1-cp313-cp313-{q313}",
                          f"wheels/{scipy}-cp311-cp311-{suffix}",
                          f"wheels/{scipy}-cp313-cp313-{suffix}",
                          "wheels/threadpoolctl-3.8.0-py3-none-any.whl"], platform
        assert manifest["platforms"] == [platform]
        assert sorted(manifest["wheels"]) == [f"./{w}" for w in wheels]
        assert "__init__.py" in names and "core/transfer.py" in names and "cli.py" in names
        assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)
        with zipfile.ZipFile(zip_path) as zf:
            assert zf.read("LICENSE") == (REPO_ROOT / "LICENSE").read_bytes()
            assert zf.read("THIRD_PARTY_NOTICES.md") == (
                REPO_ROOT / "THIRD_PARTY_NOTICES.md").read_bytes()
        licence_texts = sorted(p.name for p in (REPO_ROOT / "licenses").iterdir())
        assert sorted(n[len("licenses/"):] for n in names
                      if n.startswith("licenses/")) == licence_texts
        assert {"LGPL-2.1.txt", "Apache-2.0.txt", "SuiteSparse-CHOLMOD-METIS.txt"} <= set(
            licence_texts)


def test_rebuild_is_byte_identical(every_zip, frozen_addon, tmp_path):
    again = build_extension.build(["macos-arm64", "linux-x64"], output_dir=tmp_path / "out",
                                  staging_root=tmp_path / "stage", addon_dir=frozen_addon)
    for platform, zip_path in again.items():
        assert sha256(zip_path) == sha256(every_zip[platform]), platform
    # Idempotent in place: building over an existing output gives the same file again.
    first = sha256(again["linux-x64"])
    build_extension.build(["linux-x64"], output_dir=tmp_path / "out", staging_root=tmp_path / "st",
                          addon_dir=frozen_addon)
    assert sha256(again["linux-x64"]) == first


def manifest_variant(tmp_path, old, new):
    text = (REPO_ROOT / "blender_manifest.toml").read_text()
    assert old in text
    path = tmp_path / "blender_manifest.toml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(("old", "new", "message"), [
    ('tags = ["Animation", "Mesh", "Rigging"]', 'tags = ["Animation", "Posing"]', "Posing"),
    ('"linux-x64", "windows-x64"', '"linux-x86_64", "windows-x64"', "unknown platform"),
    ("./wheels/scipy-1.17.1-cp313-cp313-win_amd64.whl",
     "./wheels/numpy-1.26.4-cp313-cp313-win_amd64.whl", "Blender ships numpy"),
    ("./wheels/scipy-1.17.1-cp313-cp313-win_arm64.whl",
     "./wheels/scipy-1.17.1-cp312-cp312-win_arm64.whl", "Python tag must be one of"),
    ('"./wheels/threadpoolctl-3.8.0-py3-none-any.whl",',
     ('"./wheels/threadpoolctl-3.8.0-py3-none-any.whl", '
      '"./wheels/threadpoolctl-3.7.0-py3-none-any.whl",'), "expected 1 threadpoolctl wheel"),
    ("./wheels/cholespy-2.2.0-cp312-abi3-win_amd64.whl",
     "./wheels/cholespy-2.2.0-cp312-abi3-win_arm64.whl",
     "windows-x64: expected 1 cp313 cholespy wheel in the manifest, found 0"),
    ("./wheels/cholespy-2.2.0-cp312-abi3-win_amd64.whl",
     "./wheels/cholespy-2.2.0-cp314-abi3-win_amd64.whl", "or a stable-ABI"),
    ('files = "Export point caches (PC2) and import meshes"',
     'files = "Export point caches (PC2) and import meshes."', "permissions"),
])
def test_bad_manifest_is_refused(tmp_path, old, new, message):
    manifest = manifest_variant(tmp_path, old, new)
    with pytest.raises(build_extension.BuildError, match=message.replace("(", r"\(")) as info:
        build_extension.build(["linux-x64"], output_dir=tmp_path / "out",
                              staging_root=tmp_path / "stage", manifest_path=manifest)
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").glob("*.zip")), info
