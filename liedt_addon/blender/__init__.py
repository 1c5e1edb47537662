# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender layer of liedt: options, checks, operators, panel and mesh I/O (imports bpy)."""

import bpy

from ..core import threads
from . import operators, panel, preview, properties, transfer_cache
from .operators import bake_run

# Panel last: it draws properties and operators registered before it.
CLASSES = properties.CLASSES + operators.CLASSES + panel.CLASSES
_registered = []


def register():
    if _registered:  # registering twice must not fail or duplicate anything
        unregister()
    try:
        for cls in CLASSES:
            bpy.utils.register_class(cls)
            _registered.append(cls)
        properties.register_scene_settings()
        preview.register()
    except Exception:
        unregister()
        raise


def unregister():
    bake_run.cancel_all()  # a modal bake would leave its temporary PC2 files otherwise
    preview.unregister()
    properties.unregister_scene_settings()
    while _registered:
        cls = _registered.pop()
        if getattr(cls, "is_registered", True):
            bpy.utils.unregister_class(cls)
    transfer_cache.clear()
    threads.shutdown()  # no idle engine thread outlives the add-on
