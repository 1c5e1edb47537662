"""Blender layer of liedt: properties, operators, panel and mesh I/O (imports bpy)."""

import importlib
import importlib.util

import bpy

from . import mesh_io, operators, panel, properties

# Operators written in their own modules (bake animation, compare with a reference); each exports
# CLASSES and is registered when present.
_OPTIONAL_MODULES = ("operators_bake", "operators_compare")
_registered = []


def _optional_classes():
    classes = ()
    for name in _OPTIONAL_MODULES:
        module_name = f"{__name__}.{name}"
        if importlib.util.find_spec(module_name) is not None:
            classes += tuple(importlib.import_module(module_name).CLASSES)
    return classes


def _classes():
    # Panel last: it draws properties and operators registered before it.
    return properties.CLASSES + operators.CLASSES + _optional_classes() + panel.CLASSES


def register():
    if _registered:  # registering twice must not fail or duplicate anything
        unregister()
    try:
        for cls in _classes():
            bpy.utils.register_class(cls)
            _registered.append(cls)
        properties.register_scene_settings()
    except Exception:
        unregister()
        raise


def unregister():
    properties.unregister_scene_settings()
    while _registered:
        cls = _registered.pop()
        if getattr(cls, "is_registered", True):
            bpy.utils.unregister_class(cls)
    mesh_io.clear_cache()
