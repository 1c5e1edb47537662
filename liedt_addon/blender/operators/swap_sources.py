# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Swap Sources: exchange the source rest and source pose pickers."""

import bpy

from .. import checks
from ..properties import settings as panel_settings


class LIEDT_OT_swap_sources(checks.SceneOperator, bpy.types.Operator):
    """Swap the source rest and source pose pickers"""

    bl_idname = "liedt.swap_sources"
    bl_label = "Swap Sources"

    def execute(self, context):
        settings = panel_settings(context)
        settings.source_rest, settings.source_pose = settings.source_pose, settings.source_rest
        return {"FINISHED"}
