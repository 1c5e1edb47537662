# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""What the command line reads and writes: paths checked before any work, meshes imported or a
.blend opened, operators run with their refusals turned into one-line usage errors, results
exported or saved. Every refusal is a ``UsageError`` whose message is the one line on stderr."""

import contextlib
import math
import os
import re
import sys
import tempfile

from . import scene_import
from .core import STRENGTH_RANGE
from .scene_import import operator_message

MESH_IMPORT_SUFFIXES = scene_import.TARGET_SUFFIXES


class UsageError(Exception):
    """Bad usage or input; the message is the one line printed on stderr."""


# -- checks that need no Blender data -------------------------------------------------------------


def file_suffix(path):
    return os.path.splitext(path)[1].lower()


def check_output(path, allowed, overwrite, label="--output"):
    """Refuse, before any work, an output that could not be written at the end."""
    if os.path.isdir(path):
        raise UsageError(f"{label} '{path}' is a folder; give a file name")
    if file_suffix(path) not in allowed:
        raise UsageError(f"{label} '{path}': unsupported file type; "
                         f"use one of {', '.join(allowed)}")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"{label} '{path}': folder '{folder}' does not exist")
    exists = os.path.lexists(path)
    if exists and not overwrite:
        raise UsageError(f"{label} '{path}' already exists; pass --overwrite to replace it")
    # Really try, as the writers will: permission bits do not tell about read-only mounts, ACLs,
    # /proc or a process without the rights of the file's owner. Nothing is left behind.
    try:
        fd, probe = tempfile.mkstemp(prefix=".liedt-probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise UsageError(f"{label} '{path}': folder '{folder}' is not writable "
                         f"({err.strerror})") from None
    if exists:
        try:
            os.close(os.open(path, os.O_WRONLY))  # no O_TRUNC: the file is not changed
        except OSError as err:
            raise UsageError(f"{label} '{path}' cannot be replaced ({err.strerror})") from None


def check_input(path, label):
    if not os.path.lexists(path):
        raise UsageError(f"{label} '{path}': no such file")
    if os.path.isdir(path):
        raise UsageError(f"{label} '{path}' is a folder, not a file")
    try:
        with open(path, "rb"):
            pass
    except OSError as err:
        raise UsageError(f"{label} '{path}' cannot be read ({err.strerror})") from None


def check_strength(strength):
    low, high = STRENGTH_RANGE
    # The operator property clamps silently; a pipeline must hear that its value was refused.
    if not low <= strength <= high:
        raise UsageError(f"--strength {strength:g} is outside [{low:g}, {high:g}]")


def check_blend(path):
    if file_suffix(path) != ".blend":
        raise UsageError(f"--blend '{path}' is not a .blend file")
    check_input(path, "--blend")


# -- loading --------------------------------------------------------------------------------------


def open_blend(path):
    import bpy

    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path))
    except RuntimeError as err:
        raise UsageError(f"cannot open '{path}': {operator_message(err)}") from None


def start_empty():
    import bpy

    # Empty scene, preferences (and so the enabled add-on) kept.
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


_NON_FINITE = re.compile(rb"nan|inf", re.IGNORECASE)


def check_obj_coordinates(path, label):
    """Refuse an OBJ whose vertex lines hold NaN or infinite coordinates: Blender's importer reads
    them as 0, which the checks after it cannot tell from a real 0. The file's own text is read
    (a quick scan for "nan"/"inf" first; the lines only when it finds one)."""
    with open(path, "rb") as fh:
        text = fh.read()
    if _NON_FINITE.search(text) is None:
        return
    vertex = 0
    for number, line in enumerate(text.splitlines(), 1):
        fields = line.split()
        if not fields or fields[0] != b"v":
            continue
        try:
            values = [float(f) for f in fields[1:4]]
        except ValueError:
            continue  # the importer's own message covers a malformed line
        bad = next((v for v in values if not math.isfinite(v)), None)
        if bad is not None:
            raise UsageError(f"{label} '{path}': vertex {vertex} (line {number}) has the "
                             f"coordinate {bad}: every coordinate must be a finite number")
        vertex += 1


def import_mesh(path, label):
    """Import one mesh file with Blender's importer; return the name of its single mesh object."""
    suffix = file_suffix(path)
    if suffix not in MESH_IMPORT_SUFFIXES:
        raise UsageError(f"{label} '{path}': unsupported file type; use "
                         f"{', '.join(MESH_IMPORT_SUFFIXES)}, or --blend FILE with object names")
    check_input(path, label)
    if suffix == ".obj":
        check_obj_coordinates(path, label)
    try:
        with held_output():
            obj = scene_import.import_mesh(path)
    except scene_import.ImportProblem as err:
        raise UsageError(f"{label} {err}") from None
    return _named_after(obj, path)


def _named_after(obj, path):
    # Names tell the inputs apart in a saved .blend and in messages.
    obj.name = os.path.splitext(os.path.basename(path))[0]
    return obj.name


def import_bake_files(args, targets):
    """The command line's file inputs of a bake (no --blend): the animated source (FBX, Alembic,
    USD), an optional rest file and the target files, imported into an empty scene. Returns
    ({"source", "source_rest", "target"} object names, target object names, (first, last))."""
    import bpy

    check_input(args.source, "--source")
    if file_suffix(args.source) not in scene_import.ANIMATED_SUFFIXES:
        raise UsageError(f"--source '{args.source}': bake needs --blend FILE (object names) or "
                         "an animated file: "
                         f"{', '.join(scene_import.ANIMATED_SUFFIXES)}")
    paths = [args.source, args.source_rest, *targets]
    paths = [os.path.abspath(p) for p in paths if p]
    if len(set(paths)) != len(paths):
        raise UsageError("the same file is given twice; each input needs its own file")
    start_empty()
    try:
        with held_output():
            source = scene_import.import_animated(args.source, args.fps)
    except scene_import.ImportProblem as err:
        raise UsageError(f"--source {err}") from None
    names = {"source": _named_after(source.obj, args.source), "source_rest": ""}
    # The source's rate and range: importing an FBX or USD rest or target would set its own.
    scene = bpy.context.scene
    timing = (scene.render.fps, scene.render.fps_base, scene.frame_start, scene.frame_end)
    if args.source_rest:
        names["source_rest"] = import_mesh(args.source_rest, "--source-rest")
    elif not source.has_rest:
        raise UsageError(f"--source '{args.source}' is a point cache and holds no rest shape: "
                         "give --source-rest (the same character at rest)")
    target_names = [import_mesh(path, "--target") for path in targets]
    scene.render.fps, scene.render.fps_base, scene.frame_start, scene.frame_end = timing
    first = source.frames[0] if args.frame_start is None else args.frame_start
    last = source.frames[1] if args.frame_end is None else args.frame_end
    if last < first:
        raise UsageError(f"--frame-end {last} is before --frame-start {first}")
    try:
        source.check_frames(args.source, first, last)
    except scene_import.ImportProblem as err:
        raise UsageError(f"--source {err}") from None
    names["target"] = target_names[0]
    return names, target_names, (first, last)


@contextlib.contextmanager
def held_output(replay=lambda captured: captured):
    """Hold back what Blender prints inside the block (file descriptors 1 and 2: its log, reports,
    the tracebacks of Python importers) and print ``replay(captured bytes)`` of each stream only if
    the block succeeds. The command line uses it so that a file an importer cannot read gets one
    line, not the importer's traceback; the demo to filter known harmless noise."""
    with tempfile.TemporaryFile() as held_out, tempfile.TemporaryFile() as held_err:
        held = ((1, sys.stdout, held_out), (2, sys.stderr, held_err))
        originals = []
        for fd, stream, temporary in held:
            stream.flush()
            originals.append(os.dup(fd))
            os.dup2(temporary.fileno(), fd)
        succeeded = False
        try:
            yield
            succeeded = True
        finally:
            for (fd, stream, temporary), original in zip(held, originals):
                stream.flush()
                os.dup2(original, fd)
                os.close(original)
                if succeeded:
                    temporary.seek(0)
                    stream.buffer.write(replay(temporary.read()))
                    stream.flush()


def shape_key(obj, name):
    keys = getattr(obj.data, "shape_keys", None) if obj is not None else None
    return None if keys is None else keys.key_blocks.get(name)


def object_names(args, pairs, pose_may_be_key=False):
    """Object names for ``pairs`` of (attribute, label): looked up in --blend, or imported.

    With ``pose_may_be_key``, a --source-pose that is no object of the .blend may name a shape key
    of the source rest object (the panel's "Shape Key" source pose); it is then returned as
    ``source_shape_key`` instead of ``source_pose``. An object of that name wins."""
    import bpy

    if args.blend:
        check_blend(args.blend)
        open_blend(args.blend)
        names = {}
        for attr, label in pairs:
            value = getattr(args, attr)
            if value and bpy.data.objects.get(value) is None:
                rest = bpy.data.objects.get(args.source_rest)
                if attr == "source_pose" and pose_may_be_key:
                    if shape_key(rest, value) is None:
                        raise UsageError(f"{label}: '{args.blend}' has no object named '{value}' "
                                         f"and '{args.source_rest}' no shape key of that name")
                    names["source_shape_key"] = value
                    continue
                raise UsageError(f"{label}: '{args.blend}' has no object named '{value}'")
            names[attr] = value
        return names
    start_empty()
    paths = [getattr(args, attr) for attr, _ in pairs if getattr(args, attr)]
    if len(set(map(os.path.abspath, paths))) != len(paths):
        raise UsageError("the same file is given twice; each input needs its own file")
    return {attr: (import_mesh(getattr(args, attr), label) if getattr(args, attr) else "")
            for attr, label in pairs}


# -- running operators and writing ----------------------------------------------------------------


class OperatorCrash(RuntimeError):
    """An operator raised (a bug, not bad input): exit code 1 with the traceback."""


def run_operator(operator, **kwargs):
    try:
        result = operator(**kwargs)
    except RuntimeError as err:
        # Blender turns an exception inside execute() into "Error: Python: Traceback ...";
        # any other error report is the operator refusing bad input with nothing changed.
        if "Python: Traceback" in str(err):
            raise OperatorCrash(str(err)) from None
        raise UsageError(operator_message(err)) from None
    if "FINISHED" not in result:
        raise UsageError(f"{operator.idname_py()} did not run ({', '.join(sorted(result))})")


def new_objects(before):
    import bpy

    return [obj for obj in bpy.data.objects if obj not in before]


def select_only(obj):
    import bpy

    view_layer = bpy.context.view_layer
    for other in view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    view_layer.objects.active = obj


def export_object(obj, path):
    """Write ``obj`` alone with Blender's exporter for the file type of ``path``."""
    import bpy

    select_only(obj)
    filepath = os.path.abspath(path)
    suffix = file_suffix(path)
    # Modifiers are not applied: a rigged target's armature would pose the result a second time.
    if suffix == ".obj":
        bpy.ops.wm.obj_export(filepath=filepath, export_selected_objects=True,
                              apply_modifiers=False, export_materials=False)
    elif suffix == ".ply":
        bpy.ops.wm.ply_export(filepath=filepath, export_selected_objects=True,
                              apply_modifiers=False)
    else:
        bpy.ops.export_scene.gltf(filepath=filepath, use_selection=True, export_apply=False,
                                  export_format="GLB" if suffix == ".glb" else "GLTF_SEPARATE")


def save_blend(path):
    import bpy

    # copy=True: the session keeps its own file name, the output is just a snapshot.
    bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(path), copy=True)


def write(obj, path):
    if file_suffix(path) == ".blend":
        save_blend(path)
    else:
        export_object(obj, path)
