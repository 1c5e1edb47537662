# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Job file: TOML parsed into plain dataclasses (no bpy, no Dask); see the package docstring.

Everything that can be checked without opening a .blend is checked here: keys, types, names, file
existence, the output naming. Every problem is a ``JobFileError`` whose message names the entry
(``clip 'walk'``, ``target #3``), so the command prints one line and exits 2.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field

from ..core import METHODS, STRENGTH_RANGE
from ..scene_import import ANIMATED_SUFFIXES, TARGET_SUFFIXES

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf")
# Output suffix -> format: PC2, a .blend of shape keys, Alembic, USD.
OUTPUT_FORMATS = {".pc2": "pc2", ".blend": "blend", ".abc": "abc", ".usd": "usd", ".usdc": "usd",
                  ".usda": "usd"}
OUTPUT_SUFFIXES = tuple(OUTPUT_FORMATS)
DEFAULT_NAME = "{target}/{clip}.pc2"
DEFAULT_FOLDER = "liedt_batch_out"
DEFAULT_KEY_PREFIX = "liedt_f"
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")  # clip and target names become parts of file names


class JobFileError(Exception):
    """A job file entry is wrong; the message is one line naming the entry."""


@dataclass(frozen=True)
class Clip:
    """One source clip: an animated object over frames, a set of shape keys, or mesh files."""

    name: str
    kind: str  # "animation" | "shape_keys" | "meshes" | "file" (FBX, Alembic, USD)
    blend: str = ""  # absolute paths from here on
    object: str = ""
    rest_object: str = ""  # animation: object whose undeformed mesh is the rest (default: object)
    frames: tuple[int, int] | None = None  # animation: inclusive range; None = the scene's
    shape_keys: str = ""  # fnmatch pattern of key names
    keys: tuple[str, ...] = ()  # the matching key names, filled in by the pre-flight
    rest: str = ""  # meshes: rest-shape file
    poses: tuple[str, ...] = ()  # meshes: one file per frame
    file: str = ""  # file: the animated FBX / Alembic / USD file (rest: optional rest file)
    fps: float | None = None  # file: the clip's frames per second (None: the importer's)

    @property
    def label(self):
        return f"clip '{self.name}'"

    @property
    def files(self):
        if self.file:
            return (self.file, self.rest) if self.rest else (self.file,)
        return (self.blend,) if self.blend else (self.rest, *self.poses)


@dataclass(frozen=True)
class Target:
    name: str
    blend: str = ""
    object: str = ""
    mesh: str = ""
    # Another mesh than a clip's, already placed on its rest (a garment): bound in place, not
    # fitted (core.correspond(in_place=True)).
    bind_in_place: bool = False

    @property
    def label(self):
        return f"target '{self.name}'"

    @property
    def files(self):
        return (self.blend,) if self.blend else (self.mesh,)


@dataclass(frozen=True)
class Output:
    folder: str
    name: str = DEFAULT_NAME
    method: str = "lie"
    strength: float = 1.0
    key_prefix: str = DEFAULT_KEY_PREFIX
    joint_aware: bool = True  # the core's adaptive joint weights, as in the panel and the CLI

    @property
    def format(self):
        return OUTPUT_FORMATS[os.path.splitext(self.name)[1].lower()]

    def path(self, clip: str, target: str) -> str:
        return os.path.normpath(
            os.path.join(self.folder, self.name.format(clip=clip, target=target)))


@dataclass(frozen=True)
class Job:
    path: str
    clips: tuple[Clip, ...]
    targets: tuple[Target, ...]
    output: Output
    options: dict = field(default_factory=dict)


_CLIP_KEYS = {"name", "blend", "object", "rest_object", "frames", "shape_keys", "rest", "poses",
              "file", "fps"}
_TARGET_KEYS = {"name", "blend", "object", "mesh", "bind_in_place"}
_OUTPUT_KEYS = {"folder", "name", "method", "strength", "key_prefix", "joint_aware"}


def load(path: str) -> Job:
    """Parse and check the job file at ``path``; raise JobFileError."""
    path = os.path.abspath(path)
    if not os.path.isfile(path):
        raise JobFileError(f"job file '{path}': no such file")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise JobFileError(f"job file '{path}' is not valid TOML: {err}") from None
    return parse(data, os.path.dirname(path), path)


def parse(data: dict, base: str, path: str = "<job>") -> Job:
    unknown = set(data) - {"clip", "target", "output"}
    if unknown:
        raise JobFileError(f"job file: unknown section '{min(unknown)}' "
                           "(expected [[clip]], [[target]], [output])")
    clips = _entries(data, "clip", base, _clip)
    targets = _entries(data, "target", base, _target)
    output = _output(data.get("output", {}), base)
    names = {}
    for clip in clips:
        for target in targets:
            out = output.path(clip.name, target.name)
            if out in names:
                raise JobFileError(f"[output] name '{output.name}' gives the same file for "
                                   f"{names[out]} and (clip '{clip.name}', target '{target.name}')")
            names[out] = f"(clip '{clip.name}', target '{target.name}')"
            inputs = {os.path.normpath(p) for p in (*clip.files, *target.files)}
            if out in inputs:
                raise JobFileError(f"[output] would overwrite the input file '{out}'")
    return Job(path, tuple(clips), tuple(targets), output)


def _entries(data, section, base, build):
    raw = data.get(section)
    if not raw:
        raise JobFileError(f"job file: no [[{section}]] entry")
    if not isinstance(raw, list):
        raise JobFileError(f"job file: '{section}' must be an array of tables ([[{section}]])")
    entries, seen = [], set()
    for index, table in enumerate(raw, 1):
        label = f"{section} #{index}"
        if not isinstance(table, dict):
            raise JobFileError(f"{label}: expected a table")
        name = table.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise JobFileError(f"{label}: 'name' must be a string of letters, digits, "
                               "'_', '-', '.'")
        label = f"{section} '{name}'"
        if name in seen:
            raise JobFileError(f"{label}: the name is used twice")
        seen.add(name)
        entries.append(build(table, label, base))
    return entries


def _unknown(table, allowed, label):
    extra = sorted(set(table) - allowed)
    if extra:
        raise JobFileError(f"{label}: unknown key '{extra[0]}'")


def _string(table, key, label, required=False):
    value = table.get(key, "")
    if not isinstance(value, str):
        raise JobFileError(f"{label}: '{key}' must be a string")
    if required and not value:
        raise JobFileError(f"{label}: '{key}' is missing")
    return value


def _file(value, label, key, base, suffixes):
    path = os.path.normpath(os.path.join(base, value))
    if os.path.splitext(path)[1].lower() not in suffixes:
        raise JobFileError(f"{label}: {key} '{value}' is not a {' / '.join(suffixes)} file")
    if not os.path.isfile(path):
        raise JobFileError(f"{label}: {key} '{value}': no such file ({path})")
    return path


def _frames(table, label):
    frames = table.get("frames")
    if frames is not None:
        if (not isinstance(frames, list) or len(frames) != 2
                or not all(isinstance(f, int) and not isinstance(f, bool) for f in frames)):
            raise JobFileError(f"{label}: 'frames' must be [first, last] (integers)")
        if frames[1] < frames[0]:
            raise JobFileError(f"{label}: frames end {frames[1]} is before start {frames[0]}")
        frames = (frames[0], frames[1])
    return frames


def _file_clip(table, label, base):
    """An animated file: an FBX clip, an Alembic or USD cache (its rest from 'rest')."""
    extra = sorted(set(table) & {"blend", "object", "rest_object", "shape_keys", "poses"})
    if extra:
        raise JobFileError(f"{label}: 'file' takes 'rest' and 'frames', not '{extra[0]}'")
    path = _file(_string(table, "file", label, required=True), label, "file", base,
                 ANIMATED_SUFFIXES)
    rest = ""
    if "rest" in table:
        rest = _file(_string(table, "rest", label, required=True), label, "rest", base,
                     TARGET_SUFFIXES)
        if rest == path:
            raise JobFileError(f"{label}: 'rest' is the animated file itself")
    fps = table.get("fps")
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float))
                            or not 0 < fps <= 1000):
        raise JobFileError(f"{label}: 'fps' must be a number of frames per second in (0, 1000]")
    if fps is not None and path.lower().endswith(".fbx"):
        raise JobFileError(f"{label}: 'fps' is for Alembic and USD files; an FBX file carries "
                           "its own rate")
    return Clip(table["name"], "file", file=path, rest=rest, frames=_frames(table, label),
                fps=None if fps is None else float(fps))


def _clip(table, label, base):
    _unknown(table, _CLIP_KEYS, label)
    name = table["name"]
    if "file" in table:
        return _file_clip(table, label, base)
    if "fps" in table:
        raise JobFileError(f"{label}: 'fps' needs 'file' (a .blend or mesh files carry the "
                           "scene's rate)")
    if "blend" in table:
        if "rest" in table or "poses" in table:
            raise JobFileError(f"{label}: give either 'blend' + 'object' or 'rest' + 'poses'")
        blend = _file(_string(table, "blend", label), label, "blend", base, (".blend",))
        obj = _string(table, "object", label, required=True)
        if "shape_keys" in table:
            if "frames" in table or "rest_object" in table:
                raise JobFileError(f"{label}: 'shape_keys' takes no 'frames' or 'rest_object'")
            pattern = _string(table, "shape_keys", label, required=True)
            return Clip(name, "shape_keys", blend=blend, object=obj, shape_keys=pattern)
        return Clip(name, "animation", blend=blend, object=obj,
                    rest_object=_string(table, "rest_object", label),
                    frames=_frames(table, label))
    if "rest" in table:
        extra = sorted(set(table) & {"object", "rest_object", "frames", "shape_keys"})
        if extra:
            raise JobFileError(f"{label}: '{extra[0]}' needs 'blend'; "
                               "mesh clips take 'rest' + 'poses'")
        rest = _file(_string(table, "rest", label), label, "rest", base, MESH_SUFFIXES)
        poses = table.get("poses")
        if not isinstance(poses, list) or not poses or not all(isinstance(p, str) for p in poses):
            raise JobFileError(f"{label}: 'poses' must be a non-empty list of mesh files")
        paths = tuple(_file(p, label, "pose", base, MESH_SUFFIXES) for p in poses)
        if len(set(paths + (rest,))) != len(paths) + 1:
            raise JobFileError(f"{label}: the same mesh file is listed twice")
        return Clip(name, "meshes", rest=rest, poses=paths)
    raise JobFileError(f"{label}: give 'blend' + 'object' (animation or shape keys), "
                       "'rest' + 'poses' (mesh files) or 'file' (FBX, Alembic, USD)")


def _target(table, label, base):
    _unknown(table, _TARGET_KEYS, label)
    name = table["name"]
    in_place = table.get("bind_in_place", False)
    if not isinstance(in_place, bool):
        raise JobFileError(f"{label} bind_in_place must be true or false")
    if "blend" in table:
        if "mesh" in table:
            raise JobFileError(f"{label}: give either 'blend' + 'object' or 'mesh'")
        blend = _file(_string(table, "blend", label), label, "blend", base, (".blend",))
        return Target(name, blend=blend, object=_string(table, "object", label, required=True),
                      bind_in_place=in_place)
    if "mesh" in table:
        if "object" in table:
            raise JobFileError(f"{label}: 'object' needs 'blend'")
        return Target(name, mesh=_file(_string(table, "mesh", label), label, "mesh", base,
                                       TARGET_SUFFIXES), bind_in_place=in_place)
    raise JobFileError(f"{label}: give 'blend' + 'object' or 'mesh'")


def _output(table, base):
    label = "[output]"
    if not isinstance(table, dict):
        raise JobFileError(f"{label} must be a table")
    _unknown(table, _OUTPUT_KEYS, label)
    folder = os.path.normpath(os.path.join(base, _string(table, "folder", label) or DEFAULT_FOLDER))
    name = _string(table, "name", label) or DEFAULT_NAME
    if "{clip}" not in name or "{target}" not in name:
        raise JobFileError(f"{label} name '{name}' must contain both {{clip}} and {{target}}")
    try:
        name.format(clip="c", target="t")
    except (KeyError, IndexError, ValueError):
        raise JobFileError(f"{label} name '{name}': only {{clip}} and {{target}} can be "
                           "filled in") from None
    if os.path.isabs(name) or ".." in name.replace("\\", "/").split("/"):
        raise JobFileError(f"{label} name '{name}' must stay inside the output folder")
    if os.path.splitext(name)[1].lower() not in OUTPUT_SUFFIXES:
        raise JobFileError(f"{label} name '{name}' must end in .pc2 (point cache), .blend "
                           "(shape keys), .abc (Alembic) or .usd / .usdc / .usda (USD)")
    method = _string(table, "method", label) or "lie"
    if method not in METHODS:
        raise JobFileError(f"{label} method '{method}': use one of {', '.join(METHODS)}")
    strength = table.get("strength", 1.0)
    if isinstance(strength, bool) or not isinstance(strength, (int, float)):
        raise JobFileError(f"{label} strength must be a number")
    low, high = STRENGTH_RANGE
    if not low <= strength <= high:
        raise JobFileError(f"{label} strength {strength:g} is outside [{low:g}, {high:g}]")
    prefix = _string(table, "key_prefix", label) or DEFAULT_KEY_PREFIX
    joint_aware = table.get("joint_aware", True)
    if not isinstance(joint_aware, bool):
        raise JobFileError(f"{label} joint_aware must be true or false")
    return Output(folder, name, method, float(strength), prefix, joint_aware)
