# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Live Preview: turn the target's live preview of the animated source on or off."""

import bpy

from .. import checks, mesh_io, preview
from ..options import operator_options, resolve
from ..progress import Progress
from ..properties import settings as panel_settings
from .transfer_inputs import read_transfer_inputs, usable_object


@operator_options("source_rest", "source_pose", "target", "space", "method", "joint_aware",
                  "strength", "mask_vertex_group", "correspondence", "preview_action")
class LIEDT_OT_live_preview(checks.SceneOperator, bpy.types.Operator):
    """Make the target follow the animated source while scrubbing or playing, without baking
    (a preview shape key rewritten on every frame change; off leaves the target as it was)"""

    bl_idname = "liedt.live_preview"
    bl_label = "Live Preview"

    @checks.cancels_on_input_error
    def execute(self, context):
        settings = panel_settings(context)
        target = checks.resolve_object(self.target, getattr(settings, "target", None), "Target",
                                       checks.picker_hint("target"))
        running = preview.is_active(target)
        turn_on = {"ON": True, "OFF": False}.get(self.action, not running)
        if not turn_on:
            if running:
                preview.stop(target)
            self.target = target.name
            self.report({"INFO"}, f"Live preview of '{target.name}' off")
            return {"FINISHED"}
        inputs = read_transfer_inputs(self, context, several_targets=False)[0]
        target = inputs.target
        rest = inputs.source_rest
        animated = (usable_object(self, settings, "source_pose", "Animated source")
                    if self.source_pose or getattr(settings, "source_pose", None) is not None
                    else rest)
        self.source_pose = animated.name
        checks.distinct(animated, "Animated source", target, "target")
        checks.editable(target, "Target")
        checks.mesh_not_shared(target, [(rest, "Source rest"), (animated, "Animated source")])
        checks.in_view_layer(animated, "Animated source", context.view_layer)
        if animated is not rest:
            checks.same_topology(rest, mesh_io.mesh_topology(rest.data), "source rest", animated,
                                 mesh_io.mesh_topology(animated.data), "animated source")
        evaluated = animated.evaluated_get(context.evaluated_depsgraph_get()).data
        checks.evaluated_vertex_count(animated, len(evaluated.vertices),
                                      inputs.source_vertex_count)
        method, strength, mask = resolve(self, settings, "method", "strength",
                                         "mask_vertex_group")
        with Progress(context, 1, "live preview", counted=False) as progress:
            inputs.prepared(progress.stage)
        preview_settings = preview.PreviewSettings(
            target=target.name, source_rest=rest.name, animated=animated.name,
            method=inputs.method, strength=inputs.strength, mask=mask or "",
            joint_aware=inputs.joint_aware, in_place=inputs.in_place)
        preview_settings.identify(target, rest, animated)
        # On again: the running preview is replaced only once the new one is known to work.
        preview.start(context, preview_settings, inputs, replace=running)
        cross = inputs.cross_report()
        if cross:
            self.report({"INFO"}, cross)
        self.report({"INFO"}, f"Live preview of '{target.name}' on: it follows "
                    f"'{animated.name}' ({method.lower()}, strength {strength:g})")
        return {"FINISHED"}
