# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Headless rendering helpers: meshes side by side, labels, colour bar, camera, lights.

Used by bench/evaluate.py for the figures in docs/ and by tools/demo.py; not part of the add-on.
Everything is built in a scene of its own (``new_render_scene``), so the user's scenes are never
touched; ``remove_render_scene`` deletes that scene and every datablock these helpers made for it.

Engines measured with the bpy 5.0.1 module on a 2-core machine without a GPU: BLENDER_WORKBENCH
(software OpenGL) and CYCLES on the CPU both render; BLENDER_EEVEE renders too but about 20x slower
than Workbench. Workbench with a reflective matcap is the default: no sampling noise, and the matcap
reflection shows normal errors (dents, creases, faceting) as clearly as a glossy material.
"""

from __future__ import annotations

import math
import os
import time

import bpy
import numpy as np

from liedt_addon.blender import mesh_io
from liedt_addon.blender.operators.compare_reference import error_colors, set_color_attribute

COLOR_ATTRIBUTE = "liedt_color"
# Tag on every datablock made here, so cleanup removes exactly those.
_OWNER_KEY = "liedt_render_scene"


def _tag(idblock, scene_name):
    idblock[_OWNER_KEY] = scene_name
    return idblock


def new_render_scene(name="liedt_render", engine="BLENDER_WORKBENCH", resolution=(1600, 900),
                     background=(1.0, 1.0, 1.0)):
    """A fresh scene with a white background, Standard view transform and ``engine`` configured."""
    scene = bpy.data.scenes.new(name)
    _tag(scene, scene.name)
    scene.render.engine = engine
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.compression = 100  # figures live in git: smallest lossless PNG
    scene.render.film_transparent = False
    # Standard, not AgX/Filmic: colours on the meshes must match the colour bar.
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    world = _tag(bpy.data.worlds.new(name + "_world"), scene.name)
    world.color = background
    scene.world = world
    if engine == "BLENDER_WORKBENCH":
        scene.display.render_aa = "8"
    else:
        if engine == "CYCLES":
            scene.cycles.device = "CPU"
            scene.cycles.samples = 32
            scene.cycles.use_denoising = True
        world.use_nodes = True
        bg = world.node_tree.nodes.get("Background")
        if bg is not None:
            bg.inputs["Color"].default_value = (*background, 1.0)
            bg.inputs["Strength"].default_value = 1.0
    return scene


def _uses_materials(scene):
    """Cycles and EEVEE shade with node materials and lights; Workbench with set_shading."""
    return scene.render.engine != "BLENDER_WORKBENCH"


def set_shading(scene, style="matcap", matcap="check_rim_light.exr", single_color=(0.8, 0.8, 0.8)):
    """Workbench look. style: 'matcap' (reflective, shows normal errors), 'studio' (soft light with
    specular), 'flat' (unlit colours). Meshes show their ``liedt_color`` attribute (add_mesh)."""
    if scene.render.engine != "BLENDER_WORKBENCH":
        return
    shading = scene.display.shading
    shading.color_type = "VERTEX"
    shading.single_color = single_color
    shading.show_cavity = False
    shading.show_shadows = False
    shading.show_object_outline = False
    if style == "matcap":
        shading.light = "MATCAP"
        shading.studio_light = matcap
    elif style == "studio":
        shading.light = "STUDIO"
        shading.studio_light = "studio.sl"
        shading.show_specular_highlight = True
    elif style == "flat":
        shading.light = "FLAT"
    else:
        raise ValueError(f"unknown shading style {style!r}; use 'matcap', 'studio' or 'flat'")


def _cycles_material(scene, name, glossy):
    mat = _tag(bpy.data.materials.new(name), scene.name)
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    bsdf = nodes.get("Principled BSDF")
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_name = COLOR_ATTRIBUTE
    mat.node_tree.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.25 if glossy else 0.8
    bsdf.inputs["Metallic"].default_value = 0.0
    return mat


def add_mesh(scene, name, verts, faces, location=(0.0, 0.0, 0.0), colors=None,
             color=(0.8, 0.8, 0.8), smooth=True, glossy=True):
    """Add a mesh object to ``scene``. ``colors``: optional (V, 4) sRGB per-vertex colours;
    otherwise every vertex gets ``color``. Stored as the point colour attribute ``liedt_color``."""
    mesh = _tag(mesh_io.new_mesh(name, verts, faces), scene.name)
    if smooth:
        mesh.shade_smooth()
    if colors is None:
        colors = np.tile(np.array([*color[:3], 1.0], dtype=np.float32), (len(verts), 1))
    set_color_attribute(mesh, colors, COLOR_ATTRIBUTE)
    obj = _tag(bpy.data.objects.new(name, mesh), scene.name)
    obj.location = location
    scene.collection.objects.link(obj)
    if _uses_materials(scene):
        mesh.materials.append(_cycles_material(scene, name + "_mat", glossy))
    return obj


def add_text(scene, text, location, size=0.1, color=(0.05, 0.05, 0.05), align="CENTER"):
    """Text facing the front camera (-Y), converted to a mesh so it carries a flat colour."""
    curve = bpy.data.curves.new("liedt_text_curve", type="FONT")
    curve.body = text
    curve.size = size
    curve.align_x = align
    curve.align_y = "CENTER"
    tmp = bpy.data.objects.new("liedt_text_tmp", curve)
    mesh = _tag(bpy.data.meshes.new_from_object(tmp), scene.name)
    bpy.data.objects.remove(tmp)
    bpy.data.curves.remove(curve)
    colors = np.tile(np.array([*color, 1.0], dtype=np.float32), (len(mesh.vertices), 1))
    set_color_attribute(mesh, colors, COLOR_ATTRIBUTE)
    obj = _tag(bpy.data.objects.new("liedt_text", mesh), scene.name)
    obj.location = location
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)  # text plane XY -> XZ, facing -Y
    scene.collection.objects.link(obj)
    if _uses_materials(scene):
        mesh.materials.append(_emission_material(scene, color))
    return obj


def _emission_material(scene, color):
    mat = _tag(bpy.data.materials.new("liedt_flat"), scene.name)
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emit = nodes.new("ShaderNodeEmission")
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_name = COLOR_ATTRIBUTE
    mat.node_tree.links.new(attr.outputs["Color"], emit.inputs["Color"])
    mat.node_tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat


def nice_step(raw):
    """Smallest of 1, 2, 2.5, 5 times a power of ten that is >= raw (> 0): a round tick step."""
    p = 10.0 ** math.floor(math.log10(raw))
    return next(m * p for m in (1, 2, 2.5, 5, 10) if m * p >= raw * (1 - 1e-9))


def add_color_bar(scene, vmin, vmax, origin, width, height, label="", text_size=None, unit=""):
    """Vertical colour bar (a strip of quads with vertex colours) with tick labels to its right,
    on round steps from vmin."""
    n = 64
    z = np.linspace(0.0, height, n + 1)
    verts = np.zeros((2 * (n + 1), 3), dtype=np.float32)
    verts[0::2, 0] = 0.0
    verts[1::2, 0] = width
    verts[0::2, 2] = z
    verts[1::2, 2] = z
    i = np.arange(n)
    quads = np.stack([2 * i, 2 * i + 1, 2 * i + 3, 2 * i + 2], axis=1)
    values = np.repeat(np.linspace(vmin, vmax, n + 1), 2)
    # Face the camera: the strip lies in the XZ plane with normal -Y.
    bar = add_mesh(scene, "liedt_color_bar", verts, quads, location=origin,
                   colors=error_colors(values, vmin, vmax), smooth=False, glossy=False)
    if _uses_materials(scene):
        bar.data.materials.clear()
        bar.data.materials.append(_emission_material(scene, (1.0, 1.0, 1.0)))
    size = text_size if text_size is not None else height / 14
    ox, oy, oz = origin
    step = nice_step((vmax - vmin) / 5)
    for value in np.arange(vmin, vmax + 1e-9 * step, step):
        f = (value - vmin) / (vmax - vmin)
        add_text(scene, f"{value:g}{unit}", (ox + width * 1.25, oy, oz + f * height), size=size,
                 align="LEFT")
    if label:
        add_text(scene, label, (ox + width / 2, oy, oz + height + 1.4 * size), size=size)
    return bar


class GridLayout:
    """Result of ``grid_layout``: moved vertex arrays and where rows and columns are."""

    def __init__(self, placed, col_centres, row_bases, row_height, bounds):
        self.placed = placed  # placed[r][c]: (V, 3) float64 or None
        self.col_centres = col_centres  # x of each column's centre
        self.row_bases = row_bases  # z of each row's baseline (feet)
        self.row_height = row_height
        self.bounds = bounds  # ((xmin, zmin), (xmax, zmax)) of all meshes


def grid_layout(shapes, gap=0.12, yaw_deg=0.0):
    """Place a rows x cols grid of vertex arrays in the XZ plane (y = 0 at each mesh's centre),
    feet on each row's baseline, each column as wide as its widest mesh.

    shapes[r][c]: (V, 3) array or None. Each mesh is first turned by ``yaw_deg`` about Z, so a 3/4
    view shows more of the shape than a straight front view.
    """
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rotated = [[None if v is None else np.asarray(v, dtype=np.float64) @ yaw.T for v in row]
               for row in shapes]
    n_cols = max(len(row) for row in rotated)
    widths = np.zeros(n_cols)
    height = 0.0
    for row in rotated:
        for col, v in enumerate(row):
            if v is not None:
                widths[col] = max(widths[col], np.ptp(v[:, 0]))
                height = max(height, np.ptp(v[:, 2]))
    widths += gap
    height += gap
    col_centres = np.concatenate(([0.0], np.cumsum(widths)[:-1])) + 0.5 * widths
    row_bases = -np.arange(len(rotated)) * height
    placed = []
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for r, row in enumerate(rotated):
        out = []
        for col, v in enumerate(row):
            if v is None:
                out.append(None)
                continue
            centre_x = 0.5 * (v[:, 0].min() + v[:, 0].max())
            centre_y = 0.5 * (v[:, 1].min() + v[:, 1].max())
            moved = v + np.array([col_centres[col] - centre_x, -centre_y,
                                  row_bases[r] - v[:, 2].min()])
            lo = np.minimum(lo, moved[:, [0, 2]].min(axis=0))
            hi = np.maximum(hi, moved[:, [0, 2]].max(axis=0))
            out.append(moved)
        placed.append(out)
    return GridLayout(placed, col_centres, row_bases, height, (tuple(lo), tuple(hi)))


def add_grid_labels(scene, layout, column_labels, row_labels, size, top_gap, left_gap):
    """Headings over the columns of a ``grid_layout`` and labels left of its rows (right-aligned,
    a little under each row's middle height); returns (the labels' x, the headings' z)."""
    top = layout.bounds[1][1] + top_gap
    for c, label in enumerate(column_labels):
        add_text(scene, label, (layout.col_centres[c], -1.0, top), size=size)
    label_x = layout.bounds[0][0] - left_gap
    for r, label in enumerate(row_labels):
        add_text(scene, label, (label_x, -1.0, layout.row_bases[r] + 0.45 * layout.row_height),
                 size=size, align="RIGHT")
    return label_x, top


def add_rectangles(scene, name, rects, colors, depth=0.0):
    """One flat mesh of axis-aligned rectangles (x0, z0, x1, z1) in the plane y = depth, facing -Y,
    each with its own sRGB colour (N, 3)."""
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    colors = np.asarray(colors, dtype=np.float32).reshape(-1, 3)
    x0, z0, x1, z1 = rects.T
    corners = np.stack([np.stack([x0, np.full_like(x0, depth), z0], 1),
                        np.stack([x1, np.full_like(x0, depth), z0], 1),
                        np.stack([x1, np.full_like(x0, depth), z1], 1),
                        np.stack([x0, np.full_like(x0, depth), z1], 1)], axis=1)
    quads = np.arange(4 * len(rects)).reshape(-1, 4)
    rgba = np.hstack([np.repeat(colors, 4, axis=0), np.ones((4 * len(rects), 1), np.float32)])
    obj = add_mesh(scene, name, corners.reshape(-1, 3), quads, colors=rgba, smooth=False,
                   glossy=False)
    if _uses_materials(scene):
        obj.data.materials.clear()
        obj.data.materials.append(_emission_material(scene, (1.0, 1.0, 1.0)))
    return obj


def add_bar_chart(scene, categories, series, colors, y_label="", y_max=None, n_ticks=5,
                  size=(16.0, 6.0), value_format="{:.1f}"):
    """Grouped bar chart as flat geometry in the XZ plane, origin at the bottom-left of the axes.

    categories: labels along x (may contain newlines); series: list of (name, values) with one
    value per category; colors: one sRGB triple per series. Returns the XZ bounds of everything
    drawn, for ``frame_camera``. Render it with ``set_shading(scene, 'flat')``.
    """
    width, height = size
    values = np.array([v for _, v in series], dtype=np.float64)
    top = float(values.max()) if values.size and values.max() > 0 else 1.0
    if y_max is None:
        # Ticks on a round step, axis just above the data.
        step = nice_step(top * 1.05 / n_ticks)
        n_ticks = math.ceil(top * 1.05 / step)
        y_max = step * n_ticks
    n_cat, n_ser = len(categories), len(series)
    group = width / n_cat
    bar = 0.8 * group / n_ser
    text = height / 28
    bars, bar_colors = [], []
    for j in range(n_ser):
        for i in range(n_cat):
            x0 = i * group + 0.1 * group + j * bar
            bar_top = min(values[j, i], y_max) / y_max * height
            bars.append((x0, 0.0, x0 + 0.92 * bar, bar_top))
            bar_colors.append(colors[j])
            add_text(scene, value_format.format(values[j, i]),
                     (x0 + 0.46 * bar, -0.02, bar_top + 0.6 * text), size=0.65 * text)
    add_rectangles(scene, "liedt_chart_bars", bars, bar_colors)
    grid = [(0.0, -0.004 * height, width, 0.004 * height)]
    grid_colors = [(0.2, 0.2, 0.2)]
    for k in range(1, n_ticks + 1):
        z = k / n_ticks * height
        grid.append((0.0, z - 0.0015 * height, width, z + 0.0015 * height))
        grid_colors.append((0.85, 0.85, 0.85))
    grid.append((-0.003 * height, 0.0, 0.003 * height, height))
    grid_colors.append((0.2, 0.2, 0.2))
    add_rectangles(scene, "liedt_chart_axes", grid, grid_colors, depth=0.02)
    for k in range(n_ticks + 1):
        value = k / n_ticks * y_max
        add_text(scene, f"{value:g}", (-0.4 * text, -0.02, k / n_ticks * height), size=text,
                 align="RIGHT")
    for i, label in enumerate(categories):
        add_text(scene, label, ((i + 0.5) * group, -0.02, -1.6 * text), size=0.9 * text)
    if y_label:
        add_text(scene, y_label, (0.0, -0.02, height + 1.6 * text), size=text, align="LEFT")
    # Legend: one row above the axes, right-aligned.
    swatch = text
    legend_x = width
    legend_z = height + 1.6 * text
    for j in reversed(range(n_ser)):
        name = series[j][0]
        label_w = 0.6 * text * len(name)
        legend_x -= label_w
        add_text(scene, name, (legend_x, -0.02, legend_z), size=text, align="LEFT")
        legend_x -= 1.3 * swatch
        add_rectangles(scene, f"liedt_legend_{j}",
                       [(legend_x, legend_z - 0.5 * swatch, legend_x + swatch,
                         legend_z + 0.5 * swatch)], [colors[j]])
        legend_x -= 1.5 * swatch
    return ((min(legend_x, -4.0 * text), -4.5 * text), (width, height + 3.0 * text))


def frame_camera(scene, bounds_min, bounds_max, margin=0.03, pixel_width=None):
    """Orthographic camera on -Y looking at +Y, fitted to the XZ box [bounds_min, bounds_max].

    With ``pixel_width`` the render resolution becomes that wide and as tall as the box's aspect
    needs, so no image area is wasted; otherwise the box is fitted inside the set resolution.
    """
    cam_data = _tag(bpy.data.cameras.new("liedt_camera"), scene.name)
    cam_data.type = "ORTHO"
    cam = _tag(bpy.data.objects.new("liedt_camera", cam_data), scene.name)
    scene.collection.objects.link(cam)
    (x0, z0), (x1, z1) = bounds_min, bounds_max
    w, h = (x1 - x0) * (1 + 2 * margin), (z1 - z0) * (1 + 2 * margin)
    if pixel_width is not None:
        scene.render.resolution_x = int(pixel_width)
        scene.render.resolution_y = max(1, round(pixel_width * h / w))
    aspect = scene.render.resolution_x / scene.render.resolution_y
    # Ortho scale spans the larger image side.
    cam_data.ortho_scale = max(w, h * aspect) if aspect >= 1 else max(w / aspect, h)
    cam_data.clip_start = 0.01
    cam_data.clip_end = 100.0
    cam.location = (0.5 * (x0 + x1), -20.0, 0.5 * (z0 + z1))
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.camera = cam
    if _uses_materials(scene):
        _add_cycles_lights(scene, cam.location)
    return cam


def _add_cycles_lights(scene, target):
    # Key, fill and rim area lights: highlights move with the surface normal, so dents show.
    for name, offset, energy in (("key", (-4, -6, 4), 250.0), ("fill", (5, -5, 1), 80.0),
                                 ("rim", (0, 6, 5), 150.0)):
        light = _tag(bpy.data.lights.new("liedt_" + name, "AREA"), scene.name)
        light.energy = energy
        light.size = 3.0
        obj = _tag(bpy.data.objects.new("liedt_" + name, light), scene.name)
        obj.location = (target[0] + offset[0], offset[1], target[2] + offset[2])
        direction = np.array([target[0], 0.0, target[2]]) - np.array(obj.location)
        obj.rotation_euler = _look_rotation(direction)
        scene.collection.objects.link(obj)


def _look_rotation(direction):
    from mathutils import Vector

    return Vector(direction).to_track_quat("-Z", "Y").to_euler()


def render_to_file(scene, path):
    """Render ``scene`` with its camera to a PNG at ``path``; returns the seconds it took."""
    if scene.camera is None:
        raise ValueError(f"scene {scene.name!r} has no camera; call frame_camera first")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    scene.render.filepath = os.path.abspath(path)
    start = time.perf_counter()
    bpy.ops.render.render(write_still=True, scene=scene.name)
    return time.perf_counter() - start


def remove_render_scene(scene):
    """Delete ``scene`` and every datablock the helpers created for it."""
    name = scene.name
    collections = (bpy.data.objects, bpy.data.meshes, bpy.data.materials, bpy.data.cameras,
                   bpy.data.lights, bpy.data.worlds)
    for coll in collections:
        for idblock in [b for b in coll if b.get(_OWNER_KEY) == name]:
            coll.remove(idblock)
    bpy.data.scenes.remove(scene)
