"""Blender layer of liedt: properties, operators, panel and mesh I/O (imports bpy)."""

import importlib
import importlib.util

import bpy

from . import mesh_io, operators, panel, properties

_BAKE_MODULE = __name__ + ".operators_bake"
_registered = []


def _bake_classes():
    """The bake operator lives in its own module, which may not be present yet."""
    if importlib.util.find_spec(_BAKE_MODULE) is None:
        return ()
    return tuple(importlib.import_module(_BAKE_MODULE).CLASSES)


def _classes():
    # Panel last: it draws properties and operators registered before it.
    return properties.CLASSES + operators.CLASSES + _bake_classes() + panel.CLASSES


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
