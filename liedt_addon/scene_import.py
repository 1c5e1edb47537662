# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Characters read from files with Blender's own importers: the one place the command line and the
batch runner import meshes (OBJ, PLY, glTF, FBX, USD) and animated sources (FBX clips driven by an
armature, Alembic and USD caches played by a Mesh Sequence Cache modifier, USD skeletons).

Every refusal is an :class:`ImportProblem` whose message is one line naming the file and what is
missing; the callers prefix their own label (``--source``, ``clip 'walk'``) and turn it into their
error type. The functions import into the current scene and leave what they imported there.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf")
FBX_SUFFIXES = (".fbx",)
ALEMBIC_SUFFIXES = (".abc",)
USD_SUFFIXES = (".usd", ".usdc", ".usda")
# Files a rest shape or a target can come from (an Alembic file holds no rest shape).
TARGET_SUFFIXES = MESH_SUFFIXES + FBX_SUFFIXES + USD_SUFFIXES
# Files an animated source can come from.
ANIMATED_SUFFIXES = FBX_SUFFIXES + ALEMBIC_SUFFIXES + USD_SUFFIXES


class ImportProblem(Exception):
    """A file cannot give what is asked of it; the message is one line naming the file."""


def suffix(path):
    return os.path.splitext(path)[1].lower()


def operator_message(err):
    """The first report line of an operator error, without Blender's 'Error: ' prefix; for an
    exception inside a Python operator (an importer), the exception's own last line."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    if not lines:
        return "unknown error"
    if "Python: Traceback" in lines[0]:
        # Blender 5.x appends "Location: <caller>" after the exception's own line.
        return [line for line in lines if not line.startswith("Location:")][-1]
    return lines[0].removeprefix("Error: ")


def import_file(path):
    """Run Blender's importer for ``path`` by its suffix; return the objects it created."""
    import bpy

    from .blender import mesh_io

    kind = suffix(path)
    filepath = os.path.abspath(path)
    before = set(bpy.data.objects)
    try:
        if kind in MESH_SUFFIXES:
            mesh_io.import_mesh_file(filepath)
        elif kind in FBX_SUFFIXES:
            # The importer's default frame offset: a clip's time 0 is frame 1, as Blender's own
            # FBX export of an action writes it and as the interactive import shows it.
            bpy.ops.import_scene.fbx(filepath=filepath, use_anim=True)
        elif kind in ALEMBIC_SUFFIXES:
            bpy.ops.wm.alembic_import(filepath=filepath, set_frame_range=True,
                                      as_background_job=False)
        elif kind in USD_SUFFIXES:
            bpy.ops.wm.usd_import(filepath=filepath, set_frame_range=True, import_materials=False)
        else:
            raise ImportProblem(f"'{path}': unsupported file type")
    except RuntimeError as err:
        raise ImportProblem(f"'{path}' cannot be imported: {operator_message(err)}") from None
    created = [obj for obj in bpy.data.objects if obj not in before]
    if not created:
        # Alembic and USD importers report a file they cannot read only on the console.
        raise ImportProblem(f"'{path}' cannot be imported: no object in it (corrupt or empty "
                            "file?)")
    return created


def single_mesh(path, objects):
    meshes = [obj for obj in objects if obj.type == "MESH"]
    if len(meshes) != 1:
        raise ImportProblem(f"'{path}' holds {len(meshes)} mesh objects; one is needed")
    return meshes[0]


def import_mesh(path):
    """The single mesh object of a mesh file (OBJ, PLY, glTF, FBX, USD)."""
    if suffix(path) not in TARGET_SUFFIXES:
        raise ImportProblem(f"'{path}': unsupported file type; use "
                            f"{', '.join(TARGET_SUFFIXES)}")
    return single_mesh(path, import_file(path))


@dataclass
class AnimatedSource:
    """An imported animated mesh and the frames its file holds."""

    obj: object
    frames: tuple[int, int]
    has_rest: bool  # False for a point cache: the mesh data is one of its frames, not a rest

    def check_frames(self, path, first, last):
        """ImportProblem if ``first``..``last`` is not inside the frames the file holds."""
        low, high = self.frames
        if first < low or last > high:
            raise ImportProblem(f"'{path}' holds frames {low}-{high}; frames {first}-{last} are "
                                "outside it")


def _action_range(actions):
    ranges = [action.frame_range for action in actions if action is not None]
    if not ranges:
        return None
    return (math.floor(min(r[0] for r in ranges) + 1e-6),
            math.ceil(max(r[1] for r in ranges) - 1e-6))


def _animation_of(obj):
    """(kind, actions) that animate the mesh object ``obj``: "cache" for a Mesh Sequence Cache,
    "rig" for armature modifiers with an action, or None."""
    if any(m.type == "MESH_SEQUENCE_CACHE" for m in obj.modifiers):
        return "cache", []
    actions = []
    for modifier in obj.modifiers:
        rig = getattr(modifier, "object", None) if modifier.type == "ARMATURE" else None
        animation = rig.animation_data if rig is not None else None
        if animation is not None and animation.action is not None:
            actions.append(animation.action)
    keys = obj.data.shape_keys
    if keys is not None and keys.animation_data is not None and keys.animation_data.action:
        actions.append(keys.animation_data.action)
    return ("rig", actions) if actions else (None, [])


def set_scene_fps(scene, fps):
    """Integer frames per second with the fraction in fps_base, as Blender stores 29.97."""
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps


def import_animated(path, fps=None):
    """Import an animated source file (FBX, Alembic, USD): its one animated mesh and frames.

    ``fps``: the scene's rate set first. Alembic keeps seconds, read as frames at the scene's
    rate; USD keeps frames and its rate is not read by Blender's importer; the FBX importer sets
    the file's own rate."""
    import bpy

    if suffix(path) not in ANIMATED_SUFFIXES:
        raise ImportProblem(f"'{path}': not an animation file; use "
                            f"{', '.join(ANIMATED_SUFFIXES)}")
    if fps is not None:
        set_scene_fps(bpy.context.scene, fps)
    objects = import_file(path)
    meshes = [obj for obj in objects if obj.type == "MESH"]
    if not meshes:
        raise ImportProblem(f"'{path}' holds no mesh")
    animated = [(obj, *_animation_of(obj)) for obj in meshes]
    animated = [entry for entry in animated if entry[1] is not None]
    if not animated:
        raise ImportProblem(f"'{path}' holds no animation of its mesh (no armature action, no "
                            "shape-key action, no mesh cache)")
    if len(animated) > 1:
        raise ImportProblem(f"'{path}' holds {len(animated)} animated meshes; one is needed")
    obj, kind, actions = animated[0]
    scene = bpy.context.scene
    # Alembic and USD importers set the scene's range to the file's (set_frame_range).
    frames = _action_range(actions) if kind == "rig" and suffix(path) in FBX_SUFFIXES else None
    frames = frames or (scene.frame_start, scene.frame_end)
    return AnimatedSource(obj, frames, has_rest=kind == "rig")
