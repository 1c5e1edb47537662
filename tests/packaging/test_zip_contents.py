# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""What each extension zip would put into Blender's shared site-packages: only the top-level names
the engine imports (an allow-list per bundled project), no program; no batch runner and nothing
that rewrites sys.path; repacked wheels that are valid wheels (RECORD right, licence kept, a note
of what was removed); and a zip built by a plain Python, without bpy, byte-identical to the one
Blender's tooling validated.

The listing and the program check here are this file's own (what Blender's wheel manager does:
extract every entry, ``<dist>.data/purelib|platlib`` remapped); the allowed names per project come
from the build's table (``WHEEL_RULES``), the one place another wheel joins."""

import base64
import csv
import fnmatch
import hashlib
import io
import re
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import build_extension
import pytest
from packaging_helpers import REPO_ROOT, clean_env

CACHE = REPO_ROOT / "wheels_cache"


def installed(wheel_bytes):
    """(path in site-packages, data, mode) of every file Blender would extract from a wheel."""
    with zipfile.ZipFile(io.BytesIO(wheel_bytes)) as zf:
        for entry in zf.infolist():
            if entry.is_dir():
                continue
            path = entry.filename
            top, _, rest = path.partition("/")
            if top.endswith(".data") and rest.split("/", 1)[0] in ("purelib", "platlib"):
                path = rest.split("/", 1)[1]
            yield path, zf.read(entry), (entry.external_attr >> 16) & 0o777


def is_program(data, mode):
    """An executable (ELF with ET_EXEC or a program interpreter, Mach-O MH_EXECUTE, a PE image
    that is not a DLL) or an executable #! script. Shared libraries and modules are not."""
    if data[:2] == b"#!":
        return bool(mode & 0o111)
    if data[:4] == b"\x7fELF":
        e_type = struct.unpack_from("<H", data, 16)[0]
        phoff = struct.unpack_from("<Q", data, 32)[0]
        phentsize, phnum = struct.unpack_from("<HH", data, 54)
        interp = any(struct.unpack_from("<I", data, phoff + i * phentsize)[0] == 3
                     for i in range(phnum))
        return e_type == 2 or interp
    if data[:4] == b"\xcf\xfa\xed\xfe":
        return struct.unpack_from("<I", data, 12)[0] == 2
    if data[:2] == b"MZ":
        pe = struct.unpack_from("<I", data, 60)[0]
        return not struct.unpack_from("<H", data, pe + 22)[0] & 0x2000
    return False


def wheel_project(filename):
    return filename.split("-", 1)[0].lower().replace("_", "-")


def zip_wheels(zip_path):
    with zipfile.ZipFile(zip_path) as zf:
        return {n[len("wheels/"):]: zf.read(n) for n in zf.namelist() if n.endswith(".whl")}


@pytest.mark.bpy_independent
def test_the_program_check_sees_the_metis_programs_of_the_pypi_wheels():
    """The check can fail: the PyPI cholespy wheels' bin/ holds programs (ELF, Mach-O), their
    extension modules and shared libraries are not programs."""
    for name in ("cholespy-2.2.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
                 "cholespy-2.2.0-cp311-cp311-macosx_11_0_arm64.whl"):
        files = {path: is_program(data, mode)
                 for path, data, mode in installed((CACHE / name).read_bytes())}
        assert files["bin/gpmetis"] and files["bin/ndmetis"], name
        assert not any(flag for path, flag in files.items() if path.startswith("cholespy/")), name
        assert {"bin", "lib", "include"} <= {p.split("/")[0] for p in files}


@pytest.mark.bpy_independent
def test_each_zip_installs_only_allowed_names_and_no_program(every_zip):
    assert sorted(every_zip) == sorted(build_extension.BLENDER_PLATFORMS)
    for platform, zip_path in every_zip.items():
        for filename, data in zip_wheels(zip_path).items():
            rule = build_extension.WHEEL_RULES[wheel_project(filename)]
            files = list(installed(data))
            tops = {path.split("/", 1)[0] for path, _, _ in files}
            dist_info = [t for t in tops if t.endswith(".dist-info")]
            assert len(dist_info) == 1, (filename, dist_info)
            stray = sorted(t for t in tops - set(dist_info)
                           if not any(fnmatch.fnmatchcase(t, p) for p in rule.installs))
            assert not stray, (platform, filename, stray)
            assert not tops & {"bin", "lib", "include", "scripts", "share"}, (platform, filename)
            programs = [path for path, data, mode in files if is_program(data, mode)]
            assert not programs, (platform, filename, programs)


@pytest.mark.bpy_independent
def test_repacked_wheels_are_valid_and_say_what_was_removed(every_zip):
    repacked = {name: data for zip_path in every_zip.values()
                for name, data in zip_wheels(zip_path).items() if "+liedt1-" in name}
    # 8 cholespy wheels (4 platforms x 2 Pythons) and SciPy's 2 win_amd64 wheels.
    assert sorted({wheel_project(n) for n in repacked}) == ["cholespy", "scipy"]
    assert len(repacked) == 10
    for name, data in repacked.items():
        project, version = name.split("-")[:2]
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            names = zf.namelist()
            dist_info = f"{project}-{version}.dist-info"
            record = list(csv.reader(io.StringIO(zf.read(f"{dist_info}/RECORD").decode())))
            assert names[-1] == f"{dist_info}/RECORD"
            assert sorted(row[0] for row in record) == sorted(names)
            for path, digest, size in record:
                if path.endswith("/RECORD"):
                    continue
                content = zf.read(path)
                expected = base64.urlsafe_b64encode(hashlib.sha256(content).digest())
                assert digest == "sha256=" + expected.rstrip(b"=").decode(), (name, path)
                assert int(size) == len(content)
            metadata = zf.read(f"{dist_info}/METADATA").decode()
            assert f"\nVersion: {version}\n" in metadata and version.endswith("+liedt1")
            note = zf.read(f"{dist_info}/LIEDT_REPACKED.txt").decode()
            assert any(n.startswith(f"{dist_info}/") and "LICENSE" in n.upper() for n in names)
            assert len({i.date_time for i in zf.infolist()}) == 1
        if project == "cholespy":
            assert "include/metis.h" in note and "lib/" in note, name
            if "win" not in name:
                assert "bin/gpmetis" in note and "lib/libmetis.a" in note, name


@pytest.mark.bpy_independent
def test_no_batch_runner_and_nothing_rewrites_sys_path(every_zip):
    rewrites = re.compile(r"sys\.path\s*(\[[^\]]*\]\s*=|=|\.(insert|append|extend|remove|pop|"
                          r"clear)\b|\+=)|site\.addsitedir")
    # The pattern does catch the batch runner's worker set-up, which the repository keeps.
    assert rewrites.search((REPO_ROOT / "liedt_addon/batch/worker_setup.py").read_text())
    for platform, zip_path in every_zip.items():
        with zipfile.ZipFile(zip_path) as zf:
            names = zf.namelist()
            assert not [n for n in names if n.startswith("batch/") or "/batch/" in n], platform
            assert not [n for n in names if n.endswith(".pth")], platform
            for name in names:
                if name.endswith(".py"):
                    assert not rewrites.search(zf.read(name).decode()), (platform, name)


def test_our_platform_mapping_is_blenders(every_zip):
    tools = build_extension.find_blender_tools()
    spec = __import__("importlib.util").util.spec_from_file_location("_bext", tools[0])
    blender_ext = __import__("importlib.util").util.module_from_spec(spec)
    spec.loader.exec_module(blender_ext)
    manifest = build_extension.read_manifest(build_extension.MANIFEST_PATH)
    for entry in manifest["wheels"]:
        platform_field = build_extension.parse_wheel_filename(entry.rsplit("/", 1)[1])[
            "platform_field"]
        if platform_field != "any":
            assert (build_extension.blender_platforms_from_wheel_platform(platform_field)
                    == blender_ext.blender_platforms_from_wheel_platform(platform_field)), entry


@pytest.mark.bpy_independent
def test_a_plain_python_builds_the_same_zip(linux_zip, tmp_path):
    """`make extension` without the development venv: the interpreter this venv was made from
    (no bpy) builds the Linux zip from the cached wheels, byte for byte the validated one."""
    plain = Path(sys._base_executable)
    code = "import importlib.util as u; print(u.find_spec('bpy') is None)"
    probe = subprocess.run([str(plain), "-c", code],
                           capture_output=True, text=True, env=clean_env(), check=True)
    assert probe.stdout.strip() == "True", f"{plain} has bpy"
    run = subprocess.run(
        [str(plain), str(REPO_ROOT / "tools" / "build_extension.py"), "--platform", "linux-x64",
         "--offline", "--output-dir", str(tmp_path / "out"), "--staging-dir",
         str(tmp_path / "stage")],
        capture_output=True, text=True, env=clean_env(), cwd=tmp_path, timeout=600, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "not used (no bpy module" in run.stdout
    built = tmp_path / "out" / linux_zip.name
    assert hashlib.sha256(built.read_bytes()).digest() == hashlib.sha256(
        linux_zip.read_bytes()).digest()
