# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""From Selection: fill the panel's pickers from the selected meshes."""

import bpy

from .. import checks
from ..checks import InputError
from ..properties import settings as panel_settings


class LIEDT_OT_from_selection(checks.SceneOperator, bpy.types.Operator):
    """Fill the pickers from the selected meshes: the active one becomes the target; of the other
    two, the current source rest (or the first by name) becomes the source rest. With more than
    three, the panel's sources stay and every other selected mesh becomes a target"""

    bl_idname = "liedt.from_selection"
    bl_label = "From Selection"
    @classmethod
    def poll(cls, context):
        return checks.poll_check(cls, context, checks.has_scene, checks.has_view_layer)

    @checks.cancels_on_input_error
    def execute(self, context):
        settings = panel_settings(context)
        meshes = [obj for obj in context.selected_objects if obj.type == "MESH"]
        active = context.view_layer.objects.active
        if len(meshes) > 3:
            return self._many_targets(settings, meshes, active)
        if len(meshes) not in (2, 3):
            raise InputError("Select three meshes (source rest, source pose and, active, the "
                             f"target), or two for shape keys; {len(meshes)} selected")
        if active is None or active not in meshes:
            raise InputError("The active object must be one of the selected meshes: it becomes "
                             "the target")
        sources = sorted((obj for obj in meshes if obj != active), key=lambda o: o.name)
        if settings.source_rest in sources:
            sources.remove(settings.source_rest)
            sources.insert(0, settings.source_rest)
        settings.target = active
        settings.targets = settings.target_collection = ""
        settings.source_rest = sources[0]
        if len(sources) == 2:
            settings.source_pose = sources[1]
            settings.source_pose_type = "OBJECT"
            self.report({"INFO"}, f"Source rest '{sources[0].name}', source pose "
                                  f"'{sources[1].name}', target '{active.name}'")
        else:
            self.report({"INFO"}, f"Source rest '{sources[0].name}', target '{active.name}'")
        return {"FINISHED"}

    def _many_targets(self, settings, meshes, active):
        sources = [settings.source_rest]
        if settings.source_pose_type == "OBJECT" and settings.source_pose is not None:
            sources.append(settings.source_pose)
        if settings.source_rest is None or any(obj not in meshes for obj in sources):
            raise InputError(f"{len(meshes)} meshes selected: to fill several targets, pick the "
                             "source rest (and source pose) in the Liedt panel and select them "
                             "too; every other selected mesh becomes a target")
        targets = sorted((obj for obj in meshes if obj not in sources), key=lambda o: o.name)
        settings.target = active if active in targets else targets[0]
        settings.targets = ", ".join(obj.name for obj in targets)
        settings.target_collection = ""
        self.report({"INFO"}, f"Source rest '{sources[0].name}', {len(targets)} targets: "
                              f"{settings.targets}")
        return {"FINISHED"}
