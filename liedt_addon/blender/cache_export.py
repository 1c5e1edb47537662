# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Alembic and USD caches of a bake, written with Blender's own exporters.

The baked frames reach the exporter as a PC2 file in a scratch folder, played on the target by a
temporary Mesh Cache modifier while the target's other modifiers are switched off (an armature
left on would pose the baked frames a second time); the exporter then writes the target alone,
selected, over the bake's frame range at the scene's frame rate, with its name and world
transform. Everything temporary (modifier, switched-off modifiers, selection, active object, scene
frame and range, scratch folder, the export's temporary file) is put back or removed whatever
happens: the cache appears only once every target's export has finished, each renamed over its
path from a temporary file in the same folder.
"""

from __future__ import annotations

import os
import secrets
import shutil
import tempfile
from dataclasses import dataclass

import bpy

from .checks import InputError

ALEMBIC_SUFFIXES = (".abc",)
USD_SUFFIXES = (".usd", ".usdc", ".usda")
# Bake output identifier -> the file suffixes it writes.
SUFFIXES = {"ALEMBIC": ALEMBIC_SUFFIXES, "USD": USD_SUFFIXES}
FORMAT_NAMES = {"ALEMBIC": "Alembic", "USD": "USD"}
# What the exporters write per frame (measured, docs/formats.md): float32 points, a float32
# normal per face corner and, with a UV map, a float32 pair per corner; text USD (.usda) about
# 3.3 times the binary size. Plus headers, topology and transforms per file. The scratch PC2
# holds the points once more.
BYTES_PER_POSITION = 12
BYTES_PER_CORNER_NORMAL = 12
BYTES_PER_CORNER_UV = 8
TEXT_USD_FACTOR = 3.5
FILE_OVERHEAD = 1 << 20


def output_of_path(path):
    """The bake output ("PC2", "ALEMBIC", "USD") a file name asks for, or None."""
    suffix = os.path.splitext(path)[1].lower()
    if suffix == ".pc2":
        return "PC2"
    for output, suffixes in SUFFIXES.items():
        if suffix in suffixes:
            return output
    return None


def article(output):
    return "an" if output == "ALEMBIC" else "a"


def check_suffix(path, output):
    """InputError unless ``path`` ends in a suffix of the ``output`` format."""
    suffixes = SUFFIXES[output]
    if os.path.splitext(path)[1].lower() not in suffixes:
        raise InputError(f"Cache file {path}: {article(output)} {FORMAT_NAMES[output]} cache "
                         f"needs a {' / '.join(suffixes)} file name")


def disk_need(n_frames, mesh, path):
    """Bytes on the output's disk for a cache of ``mesh`` at ``path``: the scratch PC2 and the
    cache (its temporary file, renamed over the old one, is the same size)."""
    n_vertices, n_corners = len(mesh.vertices), len(mesh.loops)
    per_frame = n_vertices * BYTES_PER_POSITION + n_corners * BYTES_PER_CORNER_NORMAL
    if len(mesh.uv_layers):
        per_frame += n_corners * BYTES_PER_CORNER_UV
    if os.path.splitext(path)[1].lower() == ".usda":
        per_frame *= TEXT_USD_FACTOR
    scratch = n_frames * n_vertices * BYTES_PER_POSITION
    return int(scratch + n_frames * per_frame) + FILE_OVERHEAD


def new_scratch_folder(path):
    """A scratch folder beside ``path`` for the PC2 that feeds the exporter (same disk)."""
    return tempfile.mkdtemp(prefix=".liedt_scratch_", suffix=".tmp", dir=os.path.dirname(path))


def remove_scratch_folder(folder):
    if folder and os.path.isdir(folder):
        shutil.rmtree(folder, ignore_errors=True)


@dataclass
class CacheExport:
    """One target's cache to write: ``obj`` played from ``pc2_path`` over frames
    ``first``..``last`` into ``path`` (format ``output``)."""

    obj: object
    pc2_path: str
    first: int
    last: int
    path: str
    output: str  # "ALEMBIC" | "USD"


def write_caches(context, exports):
    """Export every cache to a temporary file in its folder, then rename them all into place; on
    any failure no cache is written and the temporary files are gone. The scene is left as it
    was (selection, active object, frame, frame range, the targets' modifiers)."""
    written = []
    try:
        for export in exports:
            written.append((_export_one(context, export), export.path))
        for temporary, path in written:
            os.replace(temporary, path)
    finally:
        for temporary, _path in written:
            if os.path.exists(temporary):
                os.unlink(temporary)


def _temporary_path(path):
    # The exporters pick the format from the suffix (.usda text, .usdc/.usd binary): keep it.
    suffix = os.path.splitext(path)[1]
    folder = os.path.dirname(path)
    for _ in range(100):
        candidate = os.path.join(folder, f".liedt_{secrets.token_hex(8)}.tmp{suffix.lower()}")
        if not os.path.exists(candidate):
            return candidate
    raise InputError(f"Cannot write the cache: no temporary file name free in {folder}")


def _export_one(context, export):
    temporary = _temporary_path(export.path)
    with _SceneKept(context, export.obj) as kept:
        kept.play_pc2(export.pc2_path, export.first)
        try:
            if export.output == "ALEMBIC":
                _alembic(temporary, export.first, export.last)
            else:
                _usd(context, temporary, export.first, export.last)
        except RuntimeError as err:
            if os.path.exists(temporary):
                os.unlink(temporary)
            lines = [line.strip() for line in str(err).splitlines() if line.strip()]
            reason = lines[0].removeprefix("Error: ") if lines else "unknown error"
            raise InputError(f"Cannot write the {FORMAT_NAMES[export.output]} cache "
                             f"{export.path}: {reason}") from None
    if not os.path.isfile(temporary):
        raise InputError(f"Cannot write the {FORMAT_NAMES[export.output]} cache {export.path}: "
                         "the exporter wrote nothing")
    return temporary


def _options(operator, **wanted):
    """``wanted`` less the options this Blender's exporter does not have (they differ across
    4.2, 4.5 and 5.x: ``visible_objects_only`` is gone in 5.x)."""
    have = operator.get_rna_type().properties.keys()
    return {name: value for name, value in wanted.items() if name in have}


def _alembic(path, first, last):
    operator = bpy.ops.wm.alembic_export
    operator(**_options(
        operator, filepath=path, start=first, end=last, selected=True, visible_objects_only=False,
        flatten=True,  # world transforms: the cache does not depend on a parent left behind
        uvs=True, normals=True, face_sets=False, orcos=False, export_hair=False,
        export_particles=False, export_custom_properties=False, evaluation_mode="VIEWPORT",
        as_background_job=False, init_scene_frame_range=False))


def _usd(context, path, first, last):
    scene = context.scene
    # The USD exporter writes the scene's frame range (it has no range option).
    scene.frame_start, scene.frame_end = first, last
    operator = bpy.ops.wm.usd_export
    operator(**_options(
        operator, filepath=path, selected_objects_only=True, visible_objects_only=False,
        export_animation=True, export_materials=False, export_textures=False,
        export_uvmaps=True, export_normals=True, export_shapekeys=False, export_armatures=False,
        export_custom_properties=False, evaluation_mode="VIEWPORT"))


class _SceneKept:
    """Within the block ``obj`` alone is selected and active, its modifiers switched off; on the
    way out everything is put back and the temporary Mesh Cache modifier removed."""

    def __init__(self, context, obj):
        self.context, self.obj = context, obj
        self.modifier = None

    def __enter__(self):
        context, obj = self.context, self.obj
        scene, view_layer = context.scene, context.view_layer
        self.frame = (scene.frame_current, scene.frame_subframe)
        self.frame_range = (scene.frame_start, scene.frame_end)
        self.selected = [o for o in view_layer.objects if o.select_get(view_layer=view_layer)]
        self.active = view_layer.objects.active
        self.shown = [(m, m.show_viewport, m.show_render) for m in obj.modifiers]
        self.hidden = (obj.hide_get(view_layer=view_layer), obj.hide_viewport)
        for modifier, _viewport, _render in self.shown:
            modifier.show_viewport = modifier.show_render = False
        obj.hide_set(False, view_layer=view_layer)
        obj.hide_viewport = False
        for other in self.selected:
            other.select_set(False, view_layer=view_layer)
        obj.select_set(True, view_layer=view_layer)
        view_layer.objects.active = obj
        return self

    def play_pc2(self, pc2_path, first):
        from .operators.output import set_up_mesh_cache

        self.modifier = set_up_mesh_cache(self.obj, pc2_path, first, None)
        self.modifier.name = "liedt export"

    def __exit__(self, *_exc):
        context, obj = self.context, self.obj
        scene, view_layer = context.scene, context.view_layer
        if self.modifier is not None:
            obj.modifiers.remove(self.modifier)
        for modifier, viewport, render in self.shown:
            modifier.show_viewport, modifier.show_render = viewport, render
        obj.hide_set(self.hidden[0], view_layer=view_layer)
        obj.hide_viewport = self.hidden[1]
        obj.select_set(False, view_layer=view_layer)
        for other in self.selected:
            other.select_set(True, view_layer=view_layer)
        view_layer.objects.active = self.active
        scene.frame_start, scene.frame_end = self.frame_range
        scene.frame_set(self.frame[0], subframe=self.frame[1])
        return False
