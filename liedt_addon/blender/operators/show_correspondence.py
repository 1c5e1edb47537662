# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Show Correspondence: how the source rest fits a target of another mesh, to look at before (or
after) transferring through it. The per-vertex fit distance of the target (mm) is written as a
float attribute and as the displayed colour attribute, with Compare with Reference's colour map;
the figures are reported and kept on the target as the ID property ``liedt_correspondence``.

The correspondence is the one the transfers use (``transfer_cache``): showing it first means the
transfer that follows fits nothing, and a correspondence file given here is read or written as the
transfers do."""

import bpy

from .. import checks, mesh_io, transfer_cache
from ..checks import InputError
from ..options import operator_options, resolve
from ..properties import settings as panel_settings
from . import compare_reference
from .transfer_inputs import (
    TransferInputs,
    naming_the_pair,
    set_source_mesh,
    usable_object,
    use_world_space,
)

DISTANCE_ATTRIBUTE = "liedt_fit_distance_mm"
DISTANCE_COLOR_ATTRIBUTE = "liedt_fit_distance_color"
SUMMARY_PROPERTY = "liedt_correspondence"


@operator_options("source_rest", "target", "space", "correspondence", "correspondence_file",
                  "fit_range_mm",
                  "show_in_viewport")
class LIEDT_OT_show_correspondence(checks.SceneOperator, bpy.types.Operator):
    """Fit (or reuse) the correspondence between the source rest and a target of another mesh and
    show each target vertex's fit distance as a colour attribute"""

    bl_idname = "liedt.show_correspondence"
    bl_label = "Show Correspondence"

    @checks.cancels_on_input_error
    def execute(self, context):
        settings = panel_settings(context)
        source = usable_object(self, settings, "source_rest", "Source rest")
        target = usable_object(self, settings, "target", "Target")
        checks.distinct(source, "Source rest", target, "target")
        checks.editable(target, "Target")  # the attributes would be lost on reload
        topology = mesh_io.mesh_topology(target.data)
        checks.has_faces(target, topology)
        source_topology = mesh_io.mesh_topology(source.data)
        space, mode = resolve(self, settings, "space", "correspondence")
        source_co = checks.checked_rest(source, "Source rest")
        target_co = checks.checked_rest(target, "Target")
        inputs = TransferInputs(
            source_rest=source, target=target, topology=topology, source_rest_co=source_co,
            target_rest_co=target_co, method="lie", strength=1.0, weights=None,
            world=use_world_space(space, source, source_co, target, target_co))
        inputs.source_rest_co = inputs.source_space(source_co)
        inputs.target_rest_co = inputs.target_space(target_co)
        set_source_mesh(inputs, source_topology, self.correspondence_file, mode)
        if not inputs.cross:
            raise InputError(f"Source rest '{source.name}' and target '{target.name}' have the "
                             "same mesh: transfers between them are direct, with no "
                             "correspondence to show")
        with naming_the_pair(inputs):
            fit = transfer_cache.correspondence(
                inputs.source_topology, inputs.source_rest_co, topology, inputs.target_rest_co,
                inputs.markers, inputs.correspondence_file, in_place=inputs.in_place)
        fit = fit.in_metres(inputs.metres_per_unit())
        distance_m = fit.distance_m
        top_mm = self.fit_range_mm if self.fit_range_mm > 0 else fit.max_mm
        compare_reference.store_error(target.data, distance_m, max(top_mm, 1e-6),
                                      DISTANCE_ATTRIBUTE, DISTANCE_COLOR_ATTRIBUTE)
        n_markers = 0 if inputs.markers is None else len(inputs.markers)
        markers_text = f"{n_markers} markers"
        if fit.correspondence.same_surface and n_markers:  # not fitted: nothing uses them
            markers_text, n_markers = f"{n_markers} markers not used", 0
        target[SUMMARY_PROPERTY] = {
            "source": source.name, "mean_mm": fit.mean_mm, "max_mm": fit.max_mm,
            "residual": float(fit.correspondence.residual), "seconds": fit.seconds,
            "markers": n_markers, "color_range_mm": float(top_mm),
            "same_surface": fit.correspondence.same_surface,
            "in_place": fit.correspondence.in_place}
        if self.show_in_viewport:
            compare_reference.show_attribute_colors(context)
        self.source_rest, self.target = source.name, target.name
        self.report({"INFO"}, (
            f"Correspondence '{source.name}' -> '{target.name}' ({fit.how()}): "
            f"{fit.distance_name} "
            f"mean {fit.mean_mm:.2f} mm, max {fit.max_mm:.2f} mm, residual "
            f"{fit.correspondence.residual:.3g}, {markers_text} (colour: "
            f"0..{top_mm:.1f} mm)" + fit.surface_note()))
        return {"FINISHED"}
