#!/usr/bin/env python3
"""Build the Liedt Blender extension: one zip per platform, each bundling SciPy and threadpoolctl.

    python tools/build_extension.py                      # every platform in the manifest
    python tools/build_extension.py --platform linux-x64 # just one (the install test does this)

The repository's ``blender_manifest.toml`` lists every bundled wheel; this script downloads those
exact, unmodified files from PyPI (``pip download --only-binary=:all: --no-deps``) into a
git-ignored cache, writes one staging tree per platform with only that platform's wheels, and lets
Blender's own ``blender_ext.py`` (from the installed ``bpy`` wheel) validate the tree, build the
zip, and validate the zip, with Blender's tags file. Output:
``dist/liedt-<version>-<platform>.zip``.

Reproducible and idempotent: Blender's build adds files in directory-scan order, which depends on
the file system, so the zip is then rewritten with the same entries in sorted order, a fixed time
and mode (and validated again): the same sources and wheels give a byte-identical zip on any
machine.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
import zipfile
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
# sksparse-minimal (CHOLMOD, supernodal): none for macos-x64 and windows-arm64 on PyPI. cholespy
# (CHOLMOD, simplicial) only where sksparse-minimal is missing: the two cannot share a process, and
# windows-arm64 has neither.
WITHOUT_WHEELS = {"sksparse-minimal": {"macos-x64", "windows-arm64"},
                  "cholespy": {"linux-x64", "windows-x64", "macos-arm64", "windows-arm64"}}
# Zip entries carry the file time; a fixed one keeps rebuilds byte-identical (zip times start in
# 1980).
DEFAULT_EPOCH = 1704067200  # 2024-01-01T00:00:00Z
# Not part of the extension: caches and editor leftovers.
EXCLUDED_DIR_NAMES = {"__pycache__"}
EXCLUDED_SUFFIXES = (".pyc", ".pyo", ".blend1", ".blend2", ".zip")


class BuildError(RuntimeError):
    pass


def log(message: str) -> None:
    print(message, flush=True)


# --- Blender's own tooling, taken from the installed bpy module -----------------------------------

def find_bpy_scripts_dir() -> Path:
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise BuildError("the bpy module is not installed in this Python; "
                         "run from the project venv")
    candidates = sorted(
        Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not candidates:
        raise BuildError(f"blender_ext.py not found inside {Path(spec.origin).parent}")
    return candidates[-1].parents[3]


def blender_tools(scripts_dir: Path) -> tuple[Path, Path]:
    blender_ext = scripts_dir / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    tags_file = scripts_dir / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    for path in (blender_ext, tags_file):
        if not path.is_file():
            raise BuildError(f"missing Blender file {path}")
    return blender_ext, tags_file


def load_blender_ext_module(blender_ext: Path):
    """Import blender_ext.py to use Blender's own wheel-to-platform mapping (the one
    ``--split-platforms`` uses), so our per-platform split cannot drift from Blender's."""
    spec = importlib.util.spec_from_file_location("_liedt_blender_ext", blender_ext)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_blender_ext(blender_ext: Path, *args: str) -> None:
    env = dict(os.environ, TZ="UTC")  # zipfile stores local time: pin it for reproducible zips
    result = subprocess.run(
        [sys.executable, str(blender_ext), *args],
        check=False, env=env, capture_output=True, text=True,
    )
    output = (result.stdout + result.stderr).strip()
    if result.returncode != 0:
        raise BuildError(f"blender_ext.py {args[0]} failed:\n{output}")
    for line in output.splitlines():
        log(f"    blender_ext {args[0]}: {line}")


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


def wheels_by_platform(manifest: dict, blender_ext_module) -> dict[str, list[dict]]:
    """Map each manifest platform to its wheels, checking there is exactly one wheel per
    (platform, Python version) and that nothing Blender already ships is bundled."""
    wheels = []
    for entry in manifest["wheels"]:
        if not entry.startswith("./wheels/") or entry.count("/") != 2:
            raise BuildError(f"wheel path must be ./wheels/<file>.whl, got {entry!r}")
        info = parse_wheel_filename(entry.rsplit("/", 1)[1])
        if info["name"] in NEVER_BUNDLE:
            raise BuildError(f"{info['filename']}: Blender ships {info['name']}; do not bundle it")
        if is_pure_python(info):
            # One pure-Python wheel (py3-none-any) serves every platform and Python.
            info["blender_platforms"] = list(manifest["platforms"])
            wheels.append(info)
            continue
        if not serves(info):
            raise BuildError(f"{info['filename']}: Python tag must be one of {PYTHON_TAGS}, "
                             "or a stable-ABI (abi3) wheel for one of them")
        info["blender_platforms"] = blender_ext_module.blender_platforms_from_wheel_platform(
            info["platform_field"]
        )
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


# --- Staging tree ---------------------------------------------------------------------------------

def addon_source_files(addon_dir: Path) -> list[str]:
    """Relative paths (with '/') of the add-on's files, sorted, without caches and dot-files."""
    files = []
    for root, dirs, names in os.walk(addon_dir):
        dirs[:] = sorted(d for d in dirs if d not in EXCLUDED_DIR_NAMES and not d.startswith("."))
        for name in names:
            if name.startswith(".") or name.endswith(EXCLUDED_SUFFIXES):
                continue
            files.append((Path(root) / name).relative_to(addon_dir).as_posix())
    if "__init__.py" not in files:
        raise BuildError(f"{addon_dir} has no __init__.py")
    return sorted(files)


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


def normalise_zip(zip_path: Path, epoch: int) -> None:
    """Rewrite the zip with entries sorted by name, fixed time and mode; contents unchanged."""
    date_time = tuple(time.gmtime(epoch)[:6])
    tmp_path = zip_path.with_name("." + zip_path.name + ".tmp")
    with zipfile.ZipFile(zip_path) as src, zipfile.ZipFile(tmp_path, "w") as dst:
        for info in sorted(src.infolist(), key=lambda i: i.filename):
            out = zipfile.ZipInfo(info.filename, date_time=date_time)
            out.compress_type = info.compress_type
            out.create_system = 3  # Unix, so the mode below is read back the same everywhere
            out.external_attr = 0o100644 << 16
            dst.writestr(out, src.read(info), compresslevel=9)
    os.replace(tmp_path, zip_path)


def check_zip(zip_path: Path, platform: str, wheels: list[dict], source_files: list[str]) -> None:
    with zipfile.ZipFile(zip_path) as zf:
        names = zf.namelist()
        bad = zf.testzip()
    if bad is not None:
        raise BuildError(f"{zip_path.name}: corrupt entry {bad}")
    expected = (set(source_files) | {"blender_manifest.toml"}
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
) -> dict[str, Path]:
    """Build the requested platforms (default: all in the manifest); return {platform: zip path}."""
    if epoch is None:
        epoch = int(os.environ.get("SOURCE_DATE_EPOCH", DEFAULT_EPOCH))
    blender_ext, tags_file = blender_tools(find_bpy_scripts_dir())
    manifest = read_manifest(manifest_path)
    plan = wheels_by_platform(manifest, load_blender_ext_module(blender_ext))
    platforms = list(platforms or manifest["platforms"])
    unknown = [p for p in platforms if p not in plan]
    if unknown:
        raise BuildError(f"platform(s) {unknown} not in the manifest's platforms "
                         f"{manifest['platforms']}")

    source_files = addon_source_files(addon_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    log(f"blender_ext.py: {blender_ext}")
    results = {}
    for platform in platforms:
        log(f"{platform}:")
        wheels = plan[platform]
        wheel_paths = {w["filename"]: ensure_wheel(w, cache_dir, offline) for w in wheels}
        for w in wheels:
            path = wheel_paths[w["filename"]]
            log(f"  wheel {w['filename']}  {path.stat().st_size / 1e6:.1f} MB  "
                f"sha256 {sha256(path)}")
        stage = stage_platform(
            platform, manifest, wheels, wheel_paths, source_files, staging_root, epoch, addon_dir
        )
        zip_path = output_dir / f"{manifest['id']}-{manifest['version']}-{platform}.zip"
        valid_tags = f"--valid-tags={tags_file}"
        run_blender_ext(blender_ext, "validate", valid_tags, str(stage))
        run_blender_ext(
            blender_ext, "build", "--source-dir", str(stage), "--output-filepath", str(zip_path),
            valid_tags,
        )
        normalise_zip(zip_path, epoch)
        run_blender_ext(blender_ext, "validate", valid_tags, str(zip_path))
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
    args = parser.parse_args(argv)
    try:
        build(args.platform, output_dir=args.output_dir.resolve(),
              cache_dir=args.cache_dir.resolve(), staging_root=args.staging_dir.resolve(),
              offline=args.offline)
    except BuildError as ex:
        print(f"build_extension: error: {ex}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
