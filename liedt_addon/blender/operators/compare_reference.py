# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Compare with Reference: the per-vertex error of a result against a ground-truth mesh of the same
topology, after rigid alignment.

The error is stored on the result mesh as a float attribute (mm) and as a colour attribute made
active for viewport display (Solid mode, Attribute colour); the summary figures are reported and
kept on the result object as the ID property ``liedt_compare``. All metrics come from
``liedt_addon.core.metrics``; every check runs before anything is written.
"""

import bpy
import numpy as np

from ...core import metrics
from .. import checks, mesh_io
from ..checks import InputError
from ..options import operator_options

ERROR_ATTRIBUTE = "liedt_error_mm"
ERROR_COLOR_ATTRIBUTE = "liedt_error_color"
SUMMARY_PROPERTY = "liedt_compare"

# sRGB control points of the error colour map (dark blue -> teal -> yellow -> red), evenly spaced.
_ERROR_CMAP = np.array([
    [0.05, 0.05, 0.35],
    [0.10, 0.35, 0.75],
    [0.10, 0.65, 0.70],
    [0.45, 0.80, 0.35],
    [0.95, 0.85, 0.20],
    [0.95, 0.45, 0.10],
    [0.70, 0.05, 0.05],
])


def error_colors(values, vmin, vmax):
    """Map scalars to sRGB RGBA rows (N, 4) float32; values outside [vmin, vmax] are clamped."""
    values = np.asarray(values, dtype=np.float64)
    if not vmax > vmin:
        raise ValueError(f"colour range needs vmax > vmin, got vmin={vmin}, vmax={vmax}")
    t = np.clip((values - vmin) / (vmax - vmin), 0.0, 1.0) * (len(_ERROR_CMAP) - 1)
    lo = np.minimum(np.floor(t).astype(np.int64), len(_ERROR_CMAP) - 2)
    frac = (t - lo)[:, None]
    rgb = _ERROR_CMAP[lo] * (1.0 - frac) + _ERROR_CMAP[lo + 1] * frac
    return np.hstack([rgb, np.ones((len(values), 1))]).astype(np.float32)


def _fresh_attribute(attributes, name, data_type):
    """The point attribute ``name`` of ``data_type``, replacing one of another domain or type."""
    attr = attributes.get(name)
    if attr is not None and (attr.domain != "POINT" or attr.data_type != data_type):
        attributes.remove(attr)
        attr = None
    return attr if attr is not None else attributes.new(name, data_type, "POINT")


def set_color_attribute(mesh, colors, name):
    """Write (V, 4) sRGB colours to a point FLOAT_COLOR attribute and make it the one the
    viewport shows (the active one). The render colour attribute stays the mesh's own: a material
    reading the character's vertex colours keeps rendering them, not a heat map."""
    colors = np.ascontiguousarray(colors, dtype=np.float32)
    if colors.shape != (len(mesh.vertices), 4):
        raise ValueError(f"colors must be ({len(mesh.vertices)}, 4), got {colors.shape}")
    attr = _fresh_attribute(mesh.color_attributes, name, "FLOAT_COLOR")
    attr.data.foreach_set("color_srgb", colors.ravel())
    mesh.color_attributes.active_color_name = name
    return attr


def compare_positions(result, reference, faces):
    """Metrics of result (V, 3) against reference (V, 3), both in metres, on triangles ``faces``.

    Returns a dict: per_vertex_m (V,), mean_mm, median_mm, max_mm, paper_error,
    normal_angle_deg, flipped_triangles.
    """
    per_vertex = np.asarray(metrics.per_vertex_rigid_error(result, reference), dtype=np.float64)
    return {
        "per_vertex_m": per_vertex,
        "mean_mm": float(per_vertex.mean() * 1e3),
        "median_mm": float(np.median(per_vertex) * 1e3),
        "max_mm": float(per_vertex.max() * 1e3),
        "paper_error": float(metrics.paper_error(result, reference)),
        "normal_angle_deg": float(metrics.normal_angle_error(result, reference, faces)),
        "flipped_triangles": int(metrics.flipped_triangles(result, reference, faces)),
    }


def store_error(mesh, per_vertex_m, max_mm, attribute=ERROR_ATTRIBUTE,
                color_attribute=ERROR_COLOR_ATTRIBUTE):
    """Write the error (mm) as a point float attribute and as the displayed colour attribute
    (Show Correspondence writes its fit distance the same way, under its own names)."""
    values_mm = (per_vertex_m * 1e3).astype(np.float32)
    attr = _fresh_attribute(mesh.attributes, attribute, "FLOAT")
    attr.data.foreach_set("value", values_mm)
    set_color_attribute(mesh, error_colors(values_mm, 0.0, max_mm), color_attribute)
    mesh.update()


def _pick_objects(context, result_name, reference_name):
    result = checks.resolve_object(result_name, context.active_object, "Result",
                                   "name it or make it the active object")
    others = [o for o in context.selected_objects if o is not result]
    reference = checks.resolve_object(
        reference_name, others[0] if len(others) == 1 else None, "Reference",
        f"name it or select exactly one other object besides the result ({len(others)} selected)")
    for obj, label in ((result, "Result"), (reference, "Reference")):
        checks.usable_mesh(obj, label)
    checks.distinct(result, "Result", reference, "reference")
    # The error attributes would be written where they are lost on reload.
    checks.editable(result, "Result")
    return result, reference


def _world_positions_m(obj, depsgraph, scale_length):
    """Evaluated positions (modifiers, shape keys) in world space, in metres."""
    positions, topology = mesh_io.evaluated_mesh_data(obj, depsgraph)
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    world = positions.astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
    return world * scale_length, topology


def show_attribute_colors(context):
    """Solid shading with attribute colours in every 3D view of the screen (none when headless)."""
    screen = context.screen
    for area in screen.areas if screen is not None else ():
        for space in area.spaces:
            if space.type == "VIEW_3D":
                space.shading.type = "SOLID"
                space.shading.color_type = "VERTEX"


@operator_options("result", "reference", "color_range_mm", "show_in_viewport")
class LIEDT_OT_compare_reference(checks.SceneOperator, bpy.types.Operator):
    """Per-vertex error of a result against a ground-truth mesh of the same topology, after rigid
    alignment, stored as a colour attribute on the result"""

    bl_idname = "liedt.compare_reference"
    bl_label = "Compare with Reference"

    @checks.cancels_on_input_error
    def execute(self, context):
        result, reference = _pick_objects(context, self.result, self.reference)
        depsgraph = context.evaluated_depsgraph_get()
        scale = context.scene.unit_settings.scale_length
        res_pos, res_topo = _world_positions_m(result, depsgraph, scale)
        ref_pos, ref_topo = _world_positions_m(reference, depsgraph, scale)
        own_topo = mesh_io.mesh_topology(result.data)
        if res_topo.n_vertices != own_topo.n_vertices:
            raise InputError(
                f"Result '{result.name}': its modifiers change the vertex count "
                f"({own_topo.n_vertices} -> {res_topo.n_vertices}); the error cannot be stored "
                "per vertex")
        checks.same_topology(result, res_topo, "result", reference, ref_topo, "reference")
        checks.has_faces(result, res_topo)
        if not (np.isfinite(res_pos).all() and np.isfinite(ref_pos).all()):
            raise InputError("Positions contain NaN or infinite values")
        # One triangulation, from the reference shape, reused for both meshes.
        faces = mesh_io.triangulate(ref_topo, ref_pos)
        summary = compare_positions(res_pos, ref_pos, faces)

        max_mm = self.color_range_mm if self.color_range_mm > 0 else summary["max_mm"]
        store_error(result.data, summary["per_vertex_m"], max(max_mm, 1e-6))
        result[SUMMARY_PROPERTY] = {k: v for k, v in summary.items() if k != "per_vertex_m"}
        result[SUMMARY_PROPERTY]["color_range_mm"] = float(max_mm)
        if self.show_in_viewport:
            show_attribute_colors(context)
        self.report(
            {"INFO"},
            f"'{result.name}' vs '{reference.name}': mean {summary['mean_mm']:.2f} mm, median "
            f"{summary['median_mm']:.2f} mm, max {summary['max_mm']:.2f} mm, paper error "
            f"{summary['paper_error']:.4g}, normal angle {summary['normal_angle_deg']:.2f} deg, "
            f"{summary['flipped_triangles']} flipped triangles (colour: 0..{max_mm:.1f} mm)")
        return {"FINISHED"}
