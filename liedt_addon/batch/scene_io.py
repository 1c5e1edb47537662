# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Reading clips and targets with the bpy module (client pre-flight and workers).

The only module of the batch package that touches Blender data. Every use of the Blender layer's
mesh readers is imported in the one block below, so a rename there is fixed in one place.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fnmatch
import os
import sys
from dataclasses import dataclass

import numpy as np

from .. import scene_import
from ..blender.mesh_io import (  # the Blender layer's readers, used read-only
    first_differing_polygon,
    mesh_topology,
    read_positions,
    read_shape_key,
    rest_positions,
    same_mesh,  # noqa: F401 (the worker's test for the direct path)
    triangulate,
)
from .jobfile import Clip, JobFileError, Target


class EntryError(JobFileError):
    """A clip or target cannot be read as the job file says (unknown object, topology, ...)."""


@dataclass
class ClipData:
    source_rest: np.ndarray  # (V, 3) float64
    frames: np.ndarray  # (K, V, 3) float32 posed source, one per output frame
    labels: tuple[str, ...]  # shape-key names for .blend output: frame numbers, key or file names
    start_frame: int  # PC2 start frame (the first scene frame of an animation, else 0)
    topology: object
    fps: float = 24.0  # Alembic / USD outputs: frames per second of the clip's scene

    @property
    def nbytes(self):
        return self.frames.nbytes + self.source_rest.nbytes


@dataclass
class TargetData:
    rest: np.ndarray  # (V, 3) float64
    topology: object
    faces: np.ndarray  # triangles from the target's rest geometry
    matrix: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))  # world transform


@contextlib.contextmanager
def quiet():
    """Silence Blender's C-level prints on stdout ("Read blend: ...") around file operations, so
    the batch's progress line stays readable. Process-wide (file descriptor 1)."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


_open_blend = [None]  # (path, mtime_ns) of the .blend loaded now, to skip reopening it


def open_blend(path, label):
    import bpy

    stamp = (path, os.stat(path).st_mtime_ns)
    if _open_blend[0] == stamp:
        return
    _open_blend[0] = None
    try:
        with quiet():
            bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
    except RuntimeError as err:
        raise EntryError(f"{label}: cannot open '{path}': {_first_line(err)}") from None
    _open_blend[0] = stamp


def empty_scene():
    import bpy

    _open_blend[0] = None
    with quiet():
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


def import_mesh(path, label, empty=True):
    """Import one mesh file (into an empty scene unless ``empty`` is False); return its single
    mesh object."""
    if empty:
        empty_scene()
    try:
        with quiet():
            return scene_import.import_mesh(path)
    except scene_import.ImportProblem as err:
        raise EntryError(f"{label}: {err}") from None


def _first_line(err):
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return (lines[0] if lines else "unknown error").removeprefix("Error: ")


def blend_object(name, blend, label):
    import bpy

    obj = bpy.data.objects.get(name)
    if obj is None:
        raise EntryError(f"{label}: '{blend}' has no object named '{name}'")
    if obj.type != "MESH":
        raise EntryError(f"{label}: object '{name}' in '{blend}' is not a mesh "
                         f"(it is {'an' if obj.type[0] in 'AEIOU' else 'a'} {obj.type.lower()})")
    return obj


# -- targets ---------------------------------------------------------------------------------------


def read_target(target: Target) -> TargetData:
    if target.blend:
        open_blend(target.blend, target.label)
        obj = blend_object(target.object, target.blend, target.label)
    else:
        obj = import_mesh(target.mesh, target.label)
    topology = mesh_topology(obj.data)
    if topology.n_polygons == 0:
        raise EntryError(f"{target.label}: '{obj.name}' has no faces")
    rest = rest_positions(obj).astype(np.float64)
    return TargetData(rest, topology, triangulate(topology, rest),
                      np.array(obj.matrix_world, np.float64))


# -- clips -----------------------------------------------------------------------------------------


def resolve_clip(clip: Clip) -> tuple[Clip, object]:
    """Check a clip against its files without evaluating it; return it with its frame range and
    key names filled in, and its topology. Used by the pre-flight, before anything is scheduled."""
    import bpy

    if clip.kind == "file":
        source, rest_obj = _imported_file_clip(clip)
        frames = clip.frames or source.frames
        try:
            source.check_frames(clip.file, *frames)
        except scene_import.ImportProblem as err:
            raise EntryError(f"{clip.label}: {err}") from None
        bpy.context.scene.frame_set(frames[0])
        topology = mesh_topology(rest_obj.data)
        _check_evaluated(clip, source.obj, topology, frames[0])
        empty_scene()
        return dataclasses.replace(clip, frames=frames), topology
    if clip.kind == "meshes":
        topology = mesh_topology(import_mesh(clip.rest, clip.label).data)
        for pose in clip.poses:
            other = mesh_topology(import_mesh(pose, clip.label).data)
            check_topology(topology, other, f"{clip.label}: pose '{os.path.basename(pose)}'",
                           f"rest '{os.path.basename(clip.rest)}'")
        return clip, topology
    open_blend(clip.blend, clip.label)
    obj = blend_object(clip.object, clip.blend, clip.label)
    topology = mesh_topology(obj.data)
    if clip.kind == "shape_keys":
        names = _matching_keys(obj, clip)
        return dataclasses.replace(clip, keys=tuple(names)), topology
    if clip.rest_object:
        rest_obj = blend_object(clip.rest_object, clip.blend, clip.label)
        check_topology(topology, mesh_topology(rest_obj.data),
                       f"{clip.label}: rest object '{clip.rest_object}'", f"object '{clip.object}'")
    scene = bpy.context.scene
    if obj.name not in bpy.context.view_layer.objects:
        raise EntryError(f"{clip.label}: object '{clip.object}' is not in the view layer of "
                         f"scene '{scene.name}', so it cannot be evaluated")
    frames = clip.frames or (scene.frame_start, scene.frame_end)
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    if len(evaluated.vertices) != topology.n_vertices:
        raise EntryError(f"{clip.label}: the evaluated '{clip.object}' has "
                         f"{len(evaluated.vertices)} vertices instead of {topology.n_vertices}: "
                         "a modifier changes the topology")
    return dataclasses.replace(clip, frames=frames), topology


def _imported_file_clip(clip):
    """An FBX / Alembic / USD clip imported into an empty scene: (AnimatedSource, rest object);
    the rest object is the animated one unless the clip names a rest file."""
    empty_scene()
    try:
        with quiet():
            source = scene_import.import_animated(clip.file, clip.fps)
    except scene_import.ImportProblem as err:
        raise EntryError(f"{clip.label}: {err}") from None
    if clip.rest:
        rest_obj = import_mesh(clip.rest, clip.label, empty=False)
        check_topology(mesh_topology(rest_obj.data), mesh_topology(source.obj.data),
                       f"{clip.label}: '{os.path.basename(clip.file)}'",
                       f"rest '{os.path.basename(clip.rest)}'")
    elif not source.has_rest:
        raise EntryError(f"{clip.label}: '{clip.file}' is a point cache and holds no rest shape: "
                         "give 'rest' (the same character at rest)")
    else:
        rest_obj = source.obj
    return source, rest_obj


def _check_evaluated(clip, obj, topology, frame):
    import bpy

    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    if len(mesh.vertices) != topology.n_vertices:
        raise EntryError(f"{clip.label}: at frame {frame} the evaluated '{obj.name}' has "
                         f"{len(mesh.vertices)} vertices instead of {topology.n_vertices}")
    return mesh


def _linear(obj):
    return np.array(obj.matrix_world, np.float64)[:3, :3]


def _read_file_clip(clip):
    """Frames of an FBX / Alembic / USD clip, in world orientation: each importer converts axes
    its own way (an OBJ rest file's object is turned, FBX and caches convert the points), so the
    rest and the animation agree only there (the source's orientation at the first frame, as the
    Bake operator's world space)."""
    import bpy

    source, rest_obj = _imported_file_clip(clip)
    first, last = clip.frames
    topology = mesh_topology(rest_obj.data)
    rest = rest_positions(rest_obj).astype(np.float64) @ _linear(rest_obj).T
    scene = bpy.context.scene
    frames = np.empty((last - first + 1, topology.n_vertices, 3), np.float32)
    linear = None
    for k, frame in enumerate(range(first, last + 1)):
        scene.frame_set(frame)
        mesh = _check_evaluated(clip, source.obj, topology, frame)
        linear = _linear(source.obj) if linear is None else linear
        frames[k] = read_positions(mesh) @ linear.T
    fps = scene.render.fps / scene.render.fps_base
    empty_scene()
    labels = tuple(f"{f:04d}" for f in range(first, last + 1))
    return ClipData(rest, frames, labels, first, topology, fps)


def _matching_keys(obj, clip):
    keys = obj.data.shape_keys
    if keys is None:
        raise EntryError(f"{clip.label}: object '{clip.object}' has no shape keys")
    names = [k.name for k in keys.key_blocks
             if k != keys.reference_key and fnmatch.fnmatchcase(k.name, clip.shape_keys)]
    if not names:
        raise EntryError(f"{clip.label}: no shape key of '{clip.object}' matches "
                         f"'{clip.shape_keys}'")
    return names


def read_clip(clip: Clip) -> ClipData:
    """Evaluate a resolved clip: the source rest and every posed frame."""
    import bpy

    if clip.kind == "file":
        return _read_file_clip(clip)
    if clip.kind == "meshes":
        rest_obj = import_mesh(clip.rest, clip.label)
        topology = mesh_topology(rest_obj.data)
        rest = read_positions(rest_obj.data).astype(np.float64)
        frames = np.stack([read_positions(import_mesh(p, clip.label).data) for p in clip.poses])
        labels = tuple(os.path.splitext(os.path.basename(p))[0] for p in clip.poses)
        return ClipData(rest, frames, labels, 0, topology)
    open_blend(clip.blend, clip.label)
    obj = blend_object(clip.object, clip.blend, clip.label)
    topology = mesh_topology(obj.data)
    if clip.kind == "shape_keys":
        keys = obj.data.shape_keys
        basis = read_shape_key(keys.reference_key)
        names = clip.keys or _matching_keys(obj, clip)
        poses = []
        for name in names:
            key = keys.key_blocks[name]
            # As Blender shows the key alone at 1: its offset from its relative key, on the basis.
            poses.append(basis + (read_shape_key(key) - read_shape_key(key.relative_key)))
        return ClipData(basis.astype(np.float64), np.stack(poses).astype(np.float32),
                        tuple(names), 0, topology)
    rest_obj = blend_object(clip.rest_object, clip.blend, clip.label) if clip.rest_object else obj
    rest = rest_positions(rest_obj).astype(np.float64)
    scene = bpy.context.scene
    first, last = clip.frames or (scene.frame_start, scene.frame_end)
    frames = np.empty((last - first + 1, topology.n_vertices, 3), np.float32)
    for k, frame in enumerate(range(first, last + 1)):
        scene.frame_set(frame)
        mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        if len(mesh.vertices) != topology.n_vertices:
            raise EntryError(f"{clip.label}: at frame {frame} the evaluated '{clip.object}' has "
                             f"{len(mesh.vertices)} vertices instead of {topology.n_vertices}")
        frames[k] = read_positions(mesh)
    # The file is unchanged on disk, but its current frame moved: reopen it next time.
    _open_blend[0] = None
    labels = tuple(f"{f:04d}" for f in range(first, last + 1))
    return ClipData(rest, frames, labels, first, topology,
                    scene.render.fps / scene.render.fps_base)


def check_topology(reference, other, other_label, reference_label):
    if other.n_vertices != reference.n_vertices:
        raise EntryError(f"{other_label} has {other.n_vertices} vertices, {reference_label} has "
                         f"{reference.n_vertices}: they need the same mesh connectivity")
    polygon = first_differing_polygon(reference, other)
    if polygon is not None:
        raise EntryError(f"{other_label}: polygon {polygon} differs from {reference_label} "
                         "(same vertex count, different connectivity)")


# -- .blend output ---------------------------------------------------------------------------------


def write_shape_key_blend(path, name, topology, rest, results, labels, prefix):
    """A .blend holding one mesh object ``name`` (the target's polygons and rest shape) with one
    shape key per result, written to a temporary file in the same folder and renamed over
    ``path``. Resets the bpy session to an empty scene."""
    import tempfile

    import bpy

    empty_scene()
    obj = _mesh_object(name, topology, rest)
    obj.shape_key_add(name="Basis", from_mix=False)
    for label, positions in zip(labels, results):
        key = obj.shape_key_add(name=f"{prefix}{label}", from_mix=False)
        key.points.foreach_set("co", np.ascontiguousarray(positions, np.float32).ravel())
    folder = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(prefix=".liedt_", suffix=".tmp.blend", dir=folder)
    os.close(fd)
    try:
        with quiet():
            bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, compress=False)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    empty_scene()


def _mesh_object(name, topology, rest):
    """A mesh object ``name`` of the target's polygons and rest shape, in the scene."""
    import bpy

    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(topology.n_vertices)
    mesh.vertices.foreach_set("co", np.ascontiguousarray(rest, np.float32).ravel())
    mesh.loops.add(len(topology.corner_vert))
    mesh.loops.foreach_set("vertex_index", topology.corner_vert)
    mesh.polygons.add(topology.n_polygons)
    mesh.polygons.foreach_set("loop_start", topology.loop_start)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


# -- Alembic / USD output --------------------------------------------------------------------------


def write_cache(path, name, target, results, start_frame, fps):
    """An Alembic or USD cache (by the suffix of ``path``) of one mesh object ``name`` with the
    target's polygons, world transform and ``results`` as frames from ``start_frame`` at ``fps``,
    written by Blender's exporter to a temporary file and renamed over ``path``; the frames reach
    the exporter through a scratch PC2 beside it, removed after. Resets the bpy session to an
    empty scene."""
    import bpy
    import mathutils

    from ..blender import cache_export
    from ..blender.checks import InputError
    from ..core import pc2

    empty_scene()
    scene = bpy.context.scene
    obj = _mesh_object(name, target.topology, target.rest)
    obj.matrix_world = mathutils.Matrix(target.matrix.tolist())  # rows, as np.array() reads them
    scene_import.set_scene_fps(scene, float(fps) if fps > 0 else 24.0)
    scratch = cache_export.new_scratch_folder(path)
    try:
        scratch_pc2 = os.path.join(scratch, "bake.pc2")
        pc2.write_pc2(scratch_pc2, results, start_frame=start_frame)
        output = cache_export.output_of_path(path)
        with quiet():
            cache_export.write_caches(bpy.context, [cache_export.CacheExport(
                obj, scratch_pc2, start_frame, start_frame + len(results) - 1, path, output)])
    except InputError as err:
        raise EntryError(str(err)) from None
    finally:
        cache_export.remove_scratch_folder(scratch)
        empty_scene()
