#!/usr/bin/env python3
# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Build the Liedt Blender extension: one zip per platform, each bundling SciPy and the wheels the
engine uses.

    python3 tools/build_extension.py                      # every platform in the manifest
    python3 tools/build_extension.py --platform linux-x64 # just one (the install test does this)

Needs only Python 3.11+ with pip (``make extension PLATFORM=linux-x64`` runs it so): the
repository's ``blender_manifest.toml`` lists every bundled wheel; this script downloads those exact
files from PyPI (``pip download --only-binary=:all: --no-deps``, only the platforms asked for) into
the git-ignored ``wheels_cache/``, repacks the few that carry files the add-on never uses
(``WHEEL_RULES``), writes one staging tree per platform with only that platform's wheels, the
licence and the third-party notices, and zips it the way Blender's ``blender_ext.py build`` does.
When the Python running it has the ``bpy`` module (the development venv, the tests), Blender's own
``blender_ext.py`` also validates the tree and the zip, with Blender's tags file. Output:
``dist/liedt-<version>-<platform>.zip``.

Reproducible and idempotent: entries in sorted order, a fixed time and mode, repacked wheels the
same way: the same sources and wheels give a byte-identical zip on any machine.
"""

from __future__ import annotations

import argparse
import base64
import csv
import fnmatch
import hashlib
import importlib.util
import io
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
ADDON_DIR = REPO_ROOT / "liedt_addon"
MANIFEST_PATH = REPO_ROOT / "blender_manifest.toml"
DEFAULT_CACHE = REPO_ROOT / "wheels_cache"
DEFAULT_STAGING = REPO_ROOT / "build" / "extension"
DEFAULT_OUTPUT = REPO_ROOT / "dist"

# The platform names Blender knows; a misspelled one passes Blender's validation and installs
# nothing.
BLENDER_PLATFORMS = ("linux-x64", "windows-x64", "windows-arm64", "macos-arm64", "macos-x64")
# Blender 4.2-5.0 run Python 3.11, Blender 5.1+ runs 3.13.
PYTHON_TAGS = ("cp311", "cp313")
# Blender ships numpy itself; bundling another copy would shadow it for every extension.
NEVER_BUNDLE = {"numpy"}
# Packages with no wheel for some platforms: their zips go without (the engine runs without them)
# and must not list one; every other platform needs one per Python, as for any package.
# cholespy (CHOLMOD): none for windows-arm64 on PyPI.
WITHOUT_WHEELS = {"cholespy": {"windows-arm64"}}
# Zip entries carry the file time; a fixed one keeps rebuilds byte-identical (zip times start in
# 1980).
DEFAULT_EPOCH = 1704067200  # 2024-01-01T00:00:00Z
# Not part of the extension: caches and editor leftovers.
EXCLUDED_DIR_NAMES = {"__pycache__"}
EXCLUDED_SUFFIXES = (".pyc", ".pyo", ".blend1", ".blend2", ".zip")
# Folders of liedt_addon/ that stay out of the zip: the Dask batch runner is a tool of the Python
# package (pip install .[batch]) and of the repository, not of Blender (it also rewrites sys.path
# in its worker processes, which an extension must not do).
EXCLUDED_ADDON_DIRS = ("batch",)
# Repository files every zip carries at its top level: the licence and the notices of what the
# bundled wheels contain and link (with the licence texts those wheels lack).
LICENCE_FILES = ("LICENSE", "THIRD_PARTY_NOTICES.md")
LICENCE_DIR = "licenses"


@dataclass(frozen=True)
class WheelRule:
    """What one bundled project's wheels may install. Blender extracts every file of a bundled wheel
    into the one site-packages folder all extensions share, so each wheel is held to the top-level
    names the engine imports (fnmatch patterns; its own dist-info is always allowed). ``drop``
    names top-level entries some of its wheels carry that the add-on never uses: those wheels are
    repacked without them (``repack_wheel``), the reason ``why`` written into the repacked wheel."""

    installs: tuple[str, ...]
    drop: tuple[str, ...] = ()
    why: str = ""


# One entry per bundled project (the wheel's normalised name); a new wheel joins with one entry
# (and its section in THIRD_PARTY_NOTICES.md).
WHEEL_RULES = {
    "scipy": WheelRule(
        ("scipy", "scipy.libs"), drop=("scipy-*.whl",),
        why="An empty file named after the wheel, left at the top level of SciPy's win_amd64 "
            "wheels by their build; it is not part of SciPy and would land in the shared folder."),
    "qdldl": WheelRule(("qdldl.*",)),
    "threadpoolctl": WheelRule(("threadpoolctl.py",)),
    "cholespy": WheelRule(
        ("cholespy", "cholespy.libs"), drop=("bin", "lib", "include"),
        why="METIS's command-line programs (bin/), its static library and import library (lib/) "
            "and its header (include/), installed by cholespy's build next to the module. "
            "cholespy's extension module has METIS linked in and never uses them; Blender would "
            "install them as bin/, lib/ and include/ in the site-packages folder every extension "
            "shares."),
}
# Repacked wheels get this local version label, so they are never mistaken for the PyPI files.
REPACK_LABEL = "liedt1"
REPACK_NOTE = "LIEDT_REPACKED.txt"


class BuildError(RuntimeError):
    pass


def log(message: str) -> None:
    print(message, flush=True)


# --- Blender's own tooling, when this Python has the bpy module ---------------------------------

def find_blender_tools() -> tuple[Path, Path] | None:
    """Blender's ``blender_ext.py`` and tags file from the installed bpy module, or None without
    bpy (a plain Python builds the same zip, unvalidated by Blender)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        return None
    candidates = sorted(
        Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not candidates:
        raise BuildError(f"blender_ext.py not found inside {Path(spec.origin).parent}")
    scripts_dir = candidates[-1].parents[3]
    blender_ext = scripts_dir / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    tags_file = scripts_dir / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    for path in (blender_ext, tags_file):
        if not path.is_file():
            raise BuildError(f"missing Blender file {path}")
    return blender_ext, tags_file


def run_blender_ext(blender_ext: Path, *args: str) -> None:
    result = subprocess.run(
        [sys.executable, str(blender_ext), *args],
        check=False, env=dict(os.environ, TZ="UTC"), capture_output=True, text=True,
    )
    output = (result.stdout + result.stderr).strip()
    if result.returncode != 0:
        raise BuildError(f"blender_ext.py {args[0]} failed:\n{output}")
    for line in output.splitlines():
        log(f"    blender_ext {args[0]}: {line}")


# Wheel platform tag -> Blender platforms, as blender_ext.py's
# blender_platforms_from_wheel_platform maps them (tests/packaging compares the two on every
# manifest wheel): the system prefix and the machine suffix, OS versions ignored.
_WHEEL_SYSTEMS = {"manylinux": "linux", "musllinux": "linux", "linux": "linux",
                  "macosx": "macos", "win": "windows"}
_WHEEL_MACHINES = {"x86_64": ["x64"], "amd64": ["x64"], "arm64": ["arm64"],
                   "aarch64": ["arm64"], "universal2": ["x64", "arm64"]}


def blender_platforms_from_wheel_platform(platform_field: str) -> list[str]:
    found = []
    for tag in platform_field.split("."):
        system = next((dst for src, dst in _WHEEL_SYSTEMS.items()
                       if tag.split("_", 1)[0].rstrip("0123456789") == src), None)
        machine = next((dst for src, dst in _WHEEL_MACHINES.items()
                        if tag == f"{tag.split('_', 1)[0]}_{src}" or tag.endswith("_" + src)),
                       None)
        if system is None or machine is None:
            raise BuildError(f"wheel platform tag {tag!r} maps to no Blender platform")
        found += [f"{system}-{m}" for m in machine if f"{system}-{m}" not in found]
    return found


# --- Manifest and wheels --------------------------------------------------------------------------

def parse_wheel_filename(filename: str) -> dict:
    if not filename.endswith(".whl"):
        raise BuildError(f"not a wheel file name: {filename}")
    parts = filename[:-4].split("-")
    if len(parts) not in (5, 6):
        raise BuildError(f"wheel file name does not follow the wheel spec: {filename}")
    return {
        "filename": filename,
        "name": parts[0].lower().replace("_", "-"),
        "version": parts[1],
        "python_tag": parts[-3],
        "abi_tag": parts[-2],
        "platform_tags": parts[-1].split("."),
        "platform_field": parts[-1],
    }


def is_pure_python(info: dict) -> bool:
    return (info["python_tag"] == "py3" and info["abi_tag"] == "none"
            and info["platform_field"] == "any")


def serves(info: dict) -> set[str]:
    """The ``PYTHON_TAGS`` a compiled wheel runs on: its own, or with the stable ABI (abi3) every
    later one (a cp312-abi3 wheel serves cp313)."""
    if info["abi_tag"] != "abi3":
        return {info["python_tag"]} & set(PYTHON_TAGS)
    own = int(info["python_tag"][2:]) if info["python_tag"][2:].isdigit() else 1 << 30
    return {tag for tag in PYTHON_TAGS if int(tag[2:]) >= own}


def read_manifest(path: Path) -> dict:
    with path.open("rb") as fh:
        manifest = tomllib.load(fh)
    for key in ("id", "version", "platforms", "wheels"):
        if key not in manifest:
            raise BuildError(f"{path.name}: missing '{key}'")
    unknown = [p for p in manifest["platforms"] if p not in BLENDER_PLATFORMS]
    if unknown:
        raise BuildError(f"{path.name}: unknown platform(s) {unknown}; "
                         f"Blender's are {BLENDER_PLATFORMS}")
    return manifest


def wheels_by_platform(manifest: dict) -> dict[str, list[dict]]:
    """Map each manifest platform to its wheels, checking there is exactly one wheel per
    (platform, Python version) and that nothing Blender already ships is bundled."""
    wheels = []
    for entry in manifest["wheels"]:
        if not entry.startswith("./wheels/") or entry.count("/") != 2:
            raise BuildError(f"wheel path must be ./wheels/<file>.whl, got {entry!r}")
        info = parse_wheel_filename(entry.rsplit("/", 1)[1])
        if info["name"] in NEVER_BUNDLE:
            raise BuildError(f"{info['filename']}: Blender ships {info['name']}; do not bundle it")
        if info["name"] not in WHEEL_RULES:
            raise BuildError(f"{info['filename']}: {info['name']} has no entry in WHEEL_RULES "
                             "(the top-level names its wheels may install)")
        if is_pure_python(info):
            # One pure-Python wheel (py3-none-any) serves every platform and Python.
            info["blender_platforms"] = list(manifest["platforms"])
            wheels.append(info)
            continue
        if not serves(info):
            raise BuildError(f"{info['filename']}: Python tag must be one of {PYTHON_TAGS}, "
                             "or a stable-ABI (abi3) wheel for one of them")
        info["blender_platforms"] = blender_platforms_from_wheel_platform(info["platform_field"])
        wheels.append(info)

    result = {}
    for platform in manifest["platforms"]:
        selected = [w for w in wheels if platform in w["blender_platforms"]]
        for name in sorted({w["name"] for w in wheels}):
            mine = [w for w in selected if w["name"] == name]
            if any(is_pure_python(w) for w in wheels if w["name"] == name):
                if len(mine) != 1:
                    raise BuildError(f"{platform}: expected 1 {name} wheel in the manifest, "
                                     f"found {len(mine)}")
                continue
            expected = 0 if platform in WITHOUT_WHEELS.get(name, ()) else 1
            for python_tag in PYTHON_TAGS:
                count = sum(python_tag in serves(w) for w in mine)
                if count != expected:
                    raise BuildError(f"{platform}: expected {expected} {python_tag} {name} wheel "
                                     f"in the manifest, found {count}")
        result[platform] = selected
    orphans = [w["filename"] for w in wheels if not set(w["blender_platforms"]) & set(result)]
    if orphans:
        raise BuildError(f"wheels for no listed platform: {orphans}")
    return result


def wheel_is_intact(path: Path, info: dict) -> bool:
    """Reuse a cached wheel only if it is readable and its WHEEL metadata matches its name."""
    try:
        with zipfile.ZipFile(path) as zf:
            wheel_meta = [n for n in zf.namelist() if n.endswith(".dist-info/WHEEL")]
            if len(wheel_meta) != 1:
                return False
            text = zf.read(wheel_meta[0]).decode("utf-8")
    except (OSError, zipfile.BadZipFile):
        return False
    tags = {line.split(":", 1)[1].strip() for line in text.splitlines() if line.startswith("Tag:")}
    expected = {f"{info['python_tag']}-{info['abi_tag']}-{p}" for p in info["platform_tags"]}
    return expected <= tags


def ensure_wheel(info: dict, cache_dir: Path, offline: bool) -> Path:
    cached = cache_dir / info["filename"]
    if cached.is_file() and wheel_is_intact(cached, info):
        return cached
    if offline:
        raise BuildError(f"{info['filename']} is not in {cache_dir} and --offline was given")
    cache_dir.mkdir(parents=True, exist_ok=True)
    # Download into a temporary folder and move, so an interrupted download never poisons the cache.
    with tempfile.TemporaryDirectory(dir=cache_dir, prefix=".download-") as tmp:
        command = [
            sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
            "--only-binary=:all:", "--no-deps",
            *([] if is_pure_python(info) else [
                "--python-version", info["python_tag"][2:],
                "--implementation", "cp", "--abi", info["abi_tag"],
                *[arg for tag in info["platform_tags"] for arg in ("--platform", tag)]]),
            "--dest", tmp,
            f"{info['name']}=={info['version']}",
        ]
        log(f"  downloading {info['filename']}")
        result = subprocess.run(command, check=False, capture_output=True, text=True)
        if result.returncode != 0:
            raise BuildError(f"pip download failed for {info['filename']}:\n"
                             f"{result.stderr.strip()}")
        downloaded = Path(tmp) / info["filename"]
        if not downloaded.is_file():
            got = sorted(p.name for p in Path(tmp).iterdir())
            raise BuildError(f"pip download gave {got}, expected {info['filename']}")
        if not wheel_is_intact(downloaded, info):
            raise BuildError(f"downloaded {info['filename']} is not a valid wheel for its tags")
        os.replace(downloaded, cached)
    return cached


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# --- What a wheel installs, and repacking ---------------------------------------------------------

def installed_paths(names: list[str]) -> list[str]:
    """Where each wheel entry lands in Blender's site-packages: as it is (Blender extracts the
    wheel there), ``<dist>.data/purelib|platlib/`` stripped (what Blender remaps); directories
    omitted."""
    paths = []
    for name in names:
        if name.endswith("/"):
            continue
        top, _, rest = name.partition("/")
        if top.endswith(".data") and rest.split("/", 1)[0] in ("purelib", "platlib"):
            name = rest.split("/", 1)[1]
        paths.append(name)
    return paths


def program_kind(data: bytes, mode: int = 0) -> str | None:
    """What kind of program ``data`` is (an ELF or Mach-O executable, a Windows .exe, an
    executable-mode script with ``#!``), or None for anything else, shared libraries and extension
    modules included."""
    if data[:2] == b"#!":
        return "script" if mode & 0o111 else None
    if data[:4] == b"\x7fELF" and len(data) >= 64:
        endian = "<" if data[5] == 1 else ">"
        wide = data[4] == 2
        e_type = struct.unpack_from(endian + "H", data, 16)[0]
        if e_type == 2:  # ET_EXEC
            return "ELF executable"
        if e_type == 3:  # ET_DYN: a position-independent executable has a program interpreter
            phoff = struct.unpack_from(endian + ("Q" if wide else "I"), data, 32 if wide else 28)[0]
            phentsize, phnum = struct.unpack_from(endian + "HH", data, 54 if wide else 42)
            for i in range(phnum):
                offset = phoff + i * phentsize
                if offset + 4 <= len(data) and struct.unpack_from(
                        endian + "I", data, offset)[0] == 3:  # PT_INTERP
                    return "ELF executable"
        return None
    magic = data[:4]
    if magic in (b"\xcf\xfa\xed\xfe", b"\xce\xfa\xed\xfe"):  # Mach-O, little-endian
        return "Mach-O executable" if struct.unpack_from("<I", data, 12)[0] == 2 else None
    if magic in (b"\xca\xfe\xba\xbe",) and len(data) >= 28:  # fat Mach-O: its first slice
        offset = struct.unpack_from(">I", data, 16)[0]
        return program_kind(data[offset:offset + 4096])
    if data[:2] == b"MZ" and len(data) >= 64:
        pe = struct.unpack_from("<I", data, 60)[0]
        if data[pe:pe + 4] == b"PE\0\0":
            characteristics = struct.unpack_from("<H", data, pe + 22)[0]
            return None if characteristics & 0x2000 else "Windows program"  # IMAGE_FILE_DLL
    return None


def dist_info_dir(names: list[str]) -> str:
    found = {n.split("/", 1)[0] for n in names
             if n.count("/") == 1 and n.split("/", 1)[0].endswith(".dist-info")}
    if len(found) != 1:
        raise BuildError(f"expected one .dist-info folder, found {sorted(found)}")
    return found.pop()


def unexpected_installs(info: dict, names: list[str]) -> list[str]:
    """Top-level names a wheel would install that its WHEEL_RULES entry does not allow."""
    rule = WHEEL_RULES[info["name"]]
    own = dist_info_dir(names)
    tops = sorted({p.split("/", 1)[0] for p in installed_paths(names)})
    return [t for t in tops
            if t != own and not any(fnmatch.fnmatchcase(t, pattern) for pattern in rule.installs)]


def record_hash(data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=")
    return "sha256=" + digest.decode("ascii")


def repacked_filename(info: dict) -> str:
    parts = info["filename"][:-4].split("-")
    parts[1] = f"{info['version']}+{REPACK_LABEL}"
    return "-".join(parts) + ".whl"


def repack_wheel(source: Path, info: dict, dest_dir: Path, epoch: int) -> tuple[dict, Path]:
    """``source`` without the top-level entries its WHEEL_RULES entry drops, under a local version
    label (``+liedt1``: its file name, dist-info folder and METADATA), with a note of what was
    removed and why in its dist-info and a RECORD of what it holds. Entries sorted, the dist-info
    last and RECORD at the very end, fixed time and modes (0644, 0755 for files the PyPI wheel has
    executable): reproducible. Every kept file is the PyPI wheel's, byte for byte (METADATA's
    version line aside). Returns the new wheel's info and path."""
    rule = WHEEL_RULES[info["name"]]
    with zipfile.ZipFile(source) as zf:
        members = [m for m in zf.infolist() if not m.is_dir()]
        old_dist_info = dist_info_dir([m.filename for m in members])
        contents = {m.filename: zf.read(m) for m in members}
        modes = {m.filename: (m.external_attr >> 16) & 0o777 for m in members}
    removed = sorted(n for n in contents
                     if any(fnmatch.fnmatchcase(n.split("/", 1)[0], pattern)
                            for pattern in rule.drop))
    new_version = f"{info['version']}+{REPACK_LABEL}"
    new_dist_info = old_dist_info.replace(f"-{info['version']}.dist-info",
                                          f"-{new_version}.dist-info")
    if new_dist_info == old_dist_info:
        raise BuildError(f"{source.name}: its dist-info {old_dist_info} does not carry the version")
    kept = {}
    for original, data in contents.items():
        if original in removed or original == f"{old_dist_info}/RECORD":
            continue
        name = original
        top, _, rest = name.partition("/")
        if top == old_dist_info:
            name = f"{new_dist_info}/{rest}"
            if rest == "METADATA":
                old_line = f"\nVersion: {info['version']}\n".encode()
                if old_line not in data:
                    raise BuildError(f"{source.name}: METADATA has no 'Version: "
                                     f"{info['version']}' line")
                data = data.replace(old_line, f"\nVersion: {new_version}\n".encode(), 1)
        kept[name] = (data, 0o755 if modes[original] & 0o111 else 0o644)
    note = (f"This is {info['name']} {info['version']} from PyPI ({source.name}, sha256 "
            f"{sha256(source)}), repacked for the liedt Blender extension by "
            "tools/build_extension.py.\n\n"
            "Removed, because the add-on never uses them and Blender installs every file of a "
            "bundled wheel into the site-packages folder that all extensions share:\n\n"
            + "".join(f"    {name}\n" for name in removed)
            + f"\nWhy: {rule.why}\n\n"
            "Everything else is the PyPI wheel's, byte for byte, licence included; the version "
            f"carries the local label +{REPACK_LABEL} (file name, this folder, METADATA), and "
            "RECORD lists what this wheel holds.\n")
    kept[f"{new_dist_info}/{REPACK_NOTE}"] = (note.encode("utf-8"), 0o644)
    record_name = f"{new_dist_info}/RECORD"
    order = sorted(kept, key=lambda n: (n.startswith(new_dist_info + "/"), n))
    record = io.StringIO()
    writer = csv.writer(record, lineterminator="\n")
    for name in order:
        writer.writerow([name, record_hash(kept[name][0]), len(kept[name][0])])
    writer.writerow([record_name, "", ""])
    kept[record_name] = (record.getvalue().encode("utf-8"), 0o644)
    order.append(record_name)

    new_info = dict(info, filename=repacked_filename(info), version=new_version)
    dest_dir.mkdir(parents=True, exist_ok=True)
    target = dest_dir / new_info["filename"]
    date_time = tuple(time.gmtime(epoch)[:6])
    tmp_path = target.with_name("." + target.name + ".tmp")
    with zipfile.ZipFile(tmp_path, "w") as dst:
        for name in order:
            data, mode = kept[name]
            entry = zipfile.ZipInfo(name, date_time=date_time)
            entry.compress_type = zipfile.ZIP_DEFLATED
            entry.create_system = 3
            entry.external_attr = (0o100000 | mode) << 16
            dst.writestr(entry, data, compresslevel=6)
    os.replace(tmp_path, target)
    return new_info, target


def prepare_wheel(info: dict, path: Path, dest_dir: Path, epoch: int) -> tuple[dict, Path]:
    """The wheel as it ships: the PyPI file itself, or repacked when it carries a top-level name
    its rule drops. Refuses a wheel that would still install an unexpected name or a program."""
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    rule = WHEEL_RULES[info["name"]]
    if any(fnmatch.fnmatchcase(p.split("/", 1)[0], pattern)
           for p in installed_paths(names) for pattern in rule.drop):
        info, path = repack_wheel(path, info, dest_dir, epoch)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        unexpected = unexpected_installs(info, names)
        if unexpected:
            raise BuildError(f"{info['filename']} would install {unexpected} into Blender's "
                             f"shared site-packages: not in WHEEL_RULES['{info['name']}']")
        for entry in zf.infolist():
            if entry.is_dir():
                continue
            kind = program_kind(zf.read(entry), entry.external_attr >> 16)
            name = entry.filename
            if kind is not None:
                raise BuildError(f"{info['filename']}: {name} is a program ({kind}); the "
                                 "add-on runs none: drop it in WHEEL_RULES")
    return info, path


# --- Staging tree ---------------------------------------------------------------------------------

def addon_source_files(addon_dir: Path) -> list[str]:
    """Relative paths (with '/') of the add-on's files, sorted, without caches, dot-files and the
    folders that are not part of the extension (``EXCLUDED_ADDON_DIRS``)."""
    files = []
    for root, dirs, names in os.walk(addon_dir):
        dirs[:] = sorted(d for d in dirs if d not in EXCLUDED_DIR_NAMES and not d.startswith(".")
                         and not (Path(root) == addon_dir and d in EXCLUDED_ADDON_DIRS))
        for name in names:
            if name.startswith(".") or name.endswith(EXCLUDED_SUFFIXES):
                continue
            files.append((Path(root) / name).relative_to(addon_dir).as_posix())
    if "__init__.py" not in files:
        raise BuildError(f"{addon_dir} has no __init__.py")
    return sorted(files)


def licence_files(repo_root: Path) -> list[str]:
    """The licence, the third-party notices and the licence texts under licenses/, relative to the
    repository, sorted."""
    files = list(LICENCE_FILES) + sorted(
        p.relative_to(repo_root).as_posix() for p in (repo_root / LICENCE_DIR).glob("*")
        if p.is_file())
    missing = [f for f in files if not (repo_root / f).is_file()]
    if missing:
        raise BuildError(f"missing licence file(s) {missing} in {repo_root}")
    return files


def check_notices(notices: Path, wheels: list[dict]) -> None:
    """Every bundled project has its section ("## <name> ...") in the third-party notices."""
    headings = {line[3:].split()[0].lower() for line in notices.read_text("utf-8").splitlines()
                if line.startswith("## ") and line[3:].strip()}
    missing = sorted({w["name"] for w in wheels} - headings)
    if missing:
        raise BuildError(f"{notices.name} has no section for the bundled {missing}")


def toml_value(value) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        if not value:
            return "[]"
        return "[\n" + "".join(f"  {toml_value(v)},\n" for v in value) + "]"
    raise BuildError(f"manifest value of type {type(value).__name__} is not supported: {value!r}")


def manifest_text(data: dict) -> str:
    """TOML for the flat manifest layout Blender uses: top-level keys, then one-level tables."""
    lines = ["# Generated by tools/build_extension.py from the repository's blender_manifest.toml."]
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    lines += [f"{k} = {toml_value(v)}" for k, v in data.items() if k not in tables]
    for table, content in tables.items():
        lines += ["", f"[{table}]"] + [f"{k} = {toml_value(v)}" for k, v in content.items()]
    text = "\n".join(lines) + "\n"
    if tomllib.loads(text) != data:
        raise BuildError("internal error: generated manifest does not round-trip")
    return text


def stage_platform(
    platform: str, manifest: dict, wheels: list[dict], wheel_paths: dict[str, Path],
    source_files: list[str], staging_root: Path, epoch: int, addon_dir: Path,
) -> Path:
    stage = staging_root / platform
    if stage.exists():
        shutil.rmtree(stage)
    (stage / "wheels").mkdir(parents=True)

    data = dict(manifest)
    data["platforms"] = [platform]
    data["wheels"] = [f"./wheels/{w['filename']}" for w in wheels]
    # No [build] paths list: Blender 4.2's build then adds every wheel twice. The staging tree holds
    # exactly what ships, so Blender's default scan is right.
    data.pop("build", None)

    staged = []
    for rel in source_files:
        target = stage / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(addon_dir / rel, target)
        staged.append(target)
    for rel in licence_files(REPO_ROOT):
        target = stage / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(REPO_ROOT / rel, target)
        staged.append(target)
    for w in wheels:
        target = stage / "wheels" / w["filename"]
        try:
            os.link(wheel_paths[w["filename"]], target)  # 35 MB each: link instead of copying
        except OSError:
            shutil.copyfile(wheel_paths[w["filename"]], target)
        staged.append(target)
    manifest_file = stage / "blender_manifest.toml"
    manifest_file.write_text(manifest_text(data), encoding="utf-8")
    staged.append(manifest_file)

    for path in staged:
        os.chmod(path, 0o644)
        os.utime(path, (epoch, epoch))
    return stage


def skip_compress(name: str) -> bool:
    """As blender_ext.py's build: wheels (already compressed) are stored."""
    return name.lower().endswith(".whl")


def write_zip(stage: Path, zip_path: Path, epoch: int) -> None:
    """The staging tree as an extension zip, as blender_ext.py's build writes it (deflate level 9,
    wheels stored), with entries sorted by name, fixed time and mode: reproducible."""
    date_time = tuple(time.gmtime(epoch)[:6])
    names = sorted(p.relative_to(stage).as_posix() for p in stage.rglob("*") if p.is_file())
    tmp_path = zip_path.with_name("." + zip_path.name + ".tmp")
    with zipfile.ZipFile(tmp_path, "w") as dst:
        for name in names:
            entry = zipfile.ZipInfo(name, date_time=date_time)
            entry.compress_type = (zipfile.ZIP_STORED if skip_compress(name)
                                   else zipfile.ZIP_DEFLATED)
            entry.create_system = 3  # Unix, so the mode below is read back the same everywhere
            entry.external_attr = 0o100644 << 16
            dst.writestr(entry, (stage / name).read_bytes(), compresslevel=9)
    os.replace(tmp_path, zip_path)


def check_zip(zip_path: Path, platform: str, wheels: list[dict], source_files: list[str]) -> None:
    with zipfile.ZipFile(zip_path) as zf:
        names = zf.namelist()
        bad = zf.testzip()
    if bad is not None:
        raise BuildError(f"{zip_path.name}: corrupt entry {bad}")
    expected = (set(source_files) | {"blender_manifest.toml"} | set(licence_files(REPO_ROOT))
                | {f"wheels/{w['filename']}" for w in wheels})
    if set(names) != expected:
        raise BuildError(
            f"{zip_path.name}: unexpected content; extra {sorted(set(names) - expected)}, "
            f"missing {sorted(expected - set(names))}"
        )
    if any(n.startswith("wheels/numpy") for n in names):
        raise BuildError(f"{zip_path.name} bundles numpy")


# --- Main -----------------------------------------------------------------------------------------

def build(
    platforms: list[str] | None = None,
    *,
    output_dir: Path = DEFAULT_OUTPUT,
    cache_dir: Path = DEFAULT_CACHE,
    staging_root: Path = DEFAULT_STAGING,
    offline: bool = False,
    epoch: int | None = None,
    addon_dir: Path = ADDON_DIR,
    manifest_path: Path = MANIFEST_PATH,
    blender_validation: bool | None = None,
) -> dict[str, Path]:
    """Build the requested platforms (default: all in the manifest); return {platform: zip path}.
    ``blender_validation``: None validates with Blender's blender_ext.py when this Python has bpy,
    True requires it, False skips it."""
    if epoch is None:
        epoch = int(os.environ.get("SOURCE_DATE_EPOCH", DEFAULT_EPOCH))
    tools = find_blender_tools() if blender_validation is not False else None
    if blender_validation and tools is None:
        raise BuildError("Blender validation asked for, but this Python has no bpy module")
    manifest = read_manifest(manifest_path)
    plan = wheels_by_platform(manifest)
    platforms = list(platforms or manifest["platforms"])
    unknown = [p for p in platforms if p not in plan]
    if unknown:
        raise BuildError(f"platform(s) {unknown} not in the manifest's platforms "
                         f"{manifest['platforms']}")
    for platform in platforms:
        check_notices(REPO_ROOT / "THIRD_PARTY_NOTICES.md", plan[platform])

    source_files = addon_source_files(addon_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    log(f"blender_ext.py: {tools[0]}" if tools else
        "blender_ext.py: not used (no bpy module in this Python): the zip is built the same way, "
        "without Blender's validation")
    results = {}
    for platform in platforms:
        log(f"{platform}:")
        wheels, wheel_paths = [], {}
        for w in plan[platform]:
            path = ensure_wheel(w, cache_dir, offline)
            log(f"  wheel {w['filename']}  {path.stat().st_size / 1e6:.1f} MB  "
                f"sha256 {sha256(path)}")
            shipped, shipped_path = prepare_wheel(w, path, staging_root / "repacked", epoch)
            if shipped_path != path:
                log(f"    repacked as {shipped['filename']}  sha256 {sha256(shipped_path)}")
            wheels.append(shipped)
            wheel_paths[shipped["filename"]] = shipped_path
        stage = stage_platform(
            platform, manifest, wheels, wheel_paths, source_files, staging_root, epoch, addon_dir
        )
        zip_path = output_dir / f"{manifest['id']}-{manifest['version']}-{platform}.zip"
        if tools:
            run_blender_ext(tools[0], "validate", f"--valid-tags={tools[1]}", str(stage))
        write_zip(stage, zip_path, epoch)
        if tools:
            run_blender_ext(tools[0], "validate", f"--valid-tags={tools[1]}", str(zip_path))
        check_zip(zip_path, platform, wheels, source_files)
        shown = zip_path.relative_to(REPO_ROOT) if zip_path.is_relative_to(REPO_ROOT) else zip_path
        log(f"  -> {shown}"
            f"  {zip_path.stat().st_size / 1e6:.1f} MB  sha256 {sha256(zip_path)}")
        results[platform] = zip_path
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--platform", action="append", choices=BLENDER_PLATFORMS,
                        help="platform to build "
                             "(repeatable; default: every platform in the manifest)")
    parser.add_argument("--output-dir", type=Path, default=DEFAULT_OUTPUT, help="where the zips go")
    parser.add_argument("--cache-dir", type=Path, default=DEFAULT_CACHE, help="downloaded wheels")
    parser.add_argument("--staging-dir", type=Path, default=DEFAULT_STAGING, help="staging trees")
    parser.add_argument("--offline", action="store_true", help="fail instead of downloading wheels")
    parser.add_argument("--require-blender-validation", action="store_true",
                        help="fail unless Blender's blender_ext.py (from a bpy module in this "
                        "Python) validates the zips")
    args = parser.parse_args(argv)
    try:
        build(args.platform, output_dir=args.output_dir.resolve(),
              cache_dir=args.cache_dir.resolve(), staging_root=args.staging_dir.resolve(),
              offline=args.offline,
              blender_validation=True if args.require_blender_validation else None)
    except BuildError as ex:
        print(f"build_extension: error: {ex}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
