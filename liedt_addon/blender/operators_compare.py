"""Compare a transfer result with a ground-truth mesh of the same topology.

The per-vertex error after rigid alignment is stored on the result mesh as a float attribute (mm)
and as a colour attribute made active for viewport display (Solid mode, Attribute colour), and the
summary figures are reported and kept on the result object as the ID property ``liedt_compare``.
All metrics come from ``liedt_addon.core.metrics``; every check runs before anything is written.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import BoolProperty, FloatProperty, StringProperty

from ..core import LiedtError, metrics
from . import mesh_io, render

ERROR_ATTRIBUTE = "liedt_error_mm"
ERROR_COLOR_ATTRIBUTE = "liedt_error_color"
SUMMARY_PROPERTY = "liedt_compare"


class CompareInputError(Exception):
    """Bad user input found before any change; its message is reported as-is."""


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


def _pick_objects(context, result_name, reference_name):
    def named(name, label):
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise CompareInputError(f"{label}: no object named '{name}'")
        return obj

    result = named(result_name, "Result") if result_name else context.active_object
    if result is None:
        raise CompareInputError("Result is empty: name it or make it the active object")
    if reference_name:
        reference = named(reference_name, "Reference")
    else:
        others = [o for o in context.selected_objects if o is not result]
        if len(others) != 1:
            raise CompareInputError(
                "Reference is empty: name it or select exactly one other object "
                f"besides the result ({len(others)} selected)")
        reference = others[0]
    for obj, label in ((result, "Result"), (reference, "Reference")):
        if obj.type != 'MESH':
            raise CompareInputError(f"{label} '{obj.name}' is not a mesh (it is {obj.type.lower()})")
        if obj.mode == 'EDIT':
            raise CompareInputError(f"{label} '{obj.name}' is in Edit Mode: leave it first")
    if result is reference:
        raise CompareInputError(f"Result and reference are the same object '{result.name}'")
    if result.library is not None or result.data.library is not None:
        # The error attributes would be written where they are lost on reload.
        raise CompareInputError(
            f"Result '{result.name}' is linked from a library and cannot store the error")
    return result, reference


def _world_positions_m(obj, depsgraph, scale_length):
    """Evaluated positions (modifiers, shape keys) in world space, in metres."""
    positions, topology = mesh_io.evaluated_mesh_data(obj, depsgraph)
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    world = positions.astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
    return world * scale_length, topology


def _check_topology(result, reference, res_topo, ref_topo, own_topo):
    if res_topo.n_vertices != own_topo.n_vertices:
        raise CompareInputError(
            f"Result '{result.name}': its modifiers change the vertex count "
            f"({own_topo.n_vertices} -> {res_topo.n_vertices}); the error cannot be stored per "
            "vertex")
    if ref_topo.n_vertices != res_topo.n_vertices:
        raise CompareInputError(
            f"Vertex counts differ: result '{result.name}' has {res_topo.n_vertices}, reference "
            f"'{reference.name}' has {ref_topo.n_vertices}")
    differing = mesh_io.first_differing_polygon(res_topo, ref_topo)
    if differing is not None:
        raise CompareInputError(
            f"Topology differs from reference '{reference.name}' at polygon {differing}: both "
            "meshes need the same connectivity and vertex order")
    if res_topo.n_polygons == 0:
        raise CompareInputError(f"Result '{result.name}' has no faces")


def store_error(mesh, per_vertex_m, max_mm):
    """Write the error (mm) as a point float attribute and as the displayed colour attribute."""
    values_mm = (per_vertex_m * 1e3).astype(np.float32)
    attr = mesh.attributes.get(ERROR_ATTRIBUTE)
    if attr is not None and (attr.domain != 'POINT' or attr.data_type != 'FLOAT'):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.attributes.new(ERROR_ATTRIBUTE, 'FLOAT', 'POINT')
    attr.data.foreach_set("value", values_mm)
    colors = render.error_colors(values_mm, 0.0, max_mm)
    render.set_color_attribute(mesh, colors, name=ERROR_COLOR_ATTRIBUTE)
    mesh.update()


def _show_attribute_colors(context):
    """Solid shading with attribute colours in every 3D view of the screen (none when headless)."""
    screen = context.screen
    for area in screen.areas if screen is not None else ():
        for space in area.spaces:
            if space.type == 'VIEW_3D':
                space.shading.type = 'SOLID'
                space.shading.color_type = 'VERTEX'


class LIEDT_OT_compare_reference(bpy.types.Operator):
    """Per-vertex error of a result against a ground-truth mesh of the same topology, after rigid
    alignment, stored as a colour attribute on the result"""

    bl_idname = "liedt.compare_reference"
    bl_label = "Compare with Reference"
    bl_options = {'REGISTER', 'UNDO'}  # noqa: RUF012 - Blender reads a plain set

    result: StringProperty(
        name="Result", description="Mesh object to evaluate; empty: the active object")
    reference: StringProperty(
        name="Reference",
        description="Ground-truth mesh object with the same topology; empty: the one other "
        "selected object")
    color_range_mm: FloatProperty(
        name="Colour Range (mm)", default=0.0, min=0.0, soft_max=200.0,
        description="Error shown as the top colour; 0: the maximum error of this comparison")
    show_in_viewport: BoolProperty(
        name="Show in Viewport", default=True,
        description="Switch the 3D views of this screen to Solid shading coloured by attribute")

    def execute(self, context):
        try:
            result, reference = _pick_objects(context, self.result, self.reference)
            depsgraph = context.evaluated_depsgraph_get()
            scale = context.scene.unit_settings.scale_length
            res_pos, res_topo = _world_positions_m(result, depsgraph, scale)
            ref_pos, ref_topo = _world_positions_m(reference, depsgraph, scale)
            _check_topology(result, reference, res_topo, ref_topo,
                            mesh_io.mesh_topology(result.data))
            if not (np.isfinite(res_pos).all() and np.isfinite(ref_pos).all()):
                raise CompareInputError("Positions contain NaN or infinite values")
            # One triangulation, from the reference shape, reused for both meshes.
            faces = mesh_io.triangulate(ref_topo, ref_pos)
            summary = compare_positions(res_pos, ref_pos, faces)
        except (CompareInputError, LiedtError) as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}

        max_mm = self.color_range_mm if self.color_range_mm > 0 else summary["max_mm"]
        store_error(result.data, summary["per_vertex_m"], max(max_mm, 1e-6))
        result[SUMMARY_PROPERTY] = {k: v for k, v in summary.items() if k != "per_vertex_m"}
        result[SUMMARY_PROPERTY]["color_range_mm"] = float(max_mm)
        if self.show_in_viewport:
            _show_attribute_colors(context)
        self.report(
            {'INFO'},
            f"'{result.name}' vs '{reference.name}': mean {summary['mean_mm']:.2f} mm, median "
            f"{summary['median_mm']:.2f} mm, max {summary['max_mm']:.2f} mm, paper error "
            f"{summary['paper_error']:.4g}, normal angle {summary['normal_angle_deg']:.2f} deg, "
            f"{summary['flipped_triangles']} flipped triangles (colour: 0..{max_mm:.1f} mm)")
        return {'FINISHED'}


CLASSES = (LIEDT_OT_compare_reference,)
