# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Scene settings behind the Liedt panel, generated from the option table (``options.py``)."""

import bpy
from bpy.props import PointerProperty

from .options import panel_annotations, poll_mesh_object

__all__ = ("CLASSES", "LIEDT_PG_settings", "poll_mesh_object", "register_scene_settings",
           "unregister_scene_settings")


class LIEDT_PG_settings(bpy.types.PropertyGroup):
    __annotations__ = panel_annotations()


CLASSES = (LIEDT_PG_settings,)


def settings(context):
    """The panel's settings of the context's scene (None without the add-on's scene property)."""
    return getattr(context.scene, "liedt", None)


def register_scene_settings():
    bpy.types.Scene.liedt = PointerProperty(type=LIEDT_PG_settings)


def unregister_scene_settings():
    if hasattr(bpy.types.Scene, "liedt"):
        del bpy.types.Scene.liedt
