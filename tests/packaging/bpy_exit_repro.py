"""Blender's bpy module exit bug without liedt (see tests/conftest.py):

    python bpy_exit_repro.py callback   # a property with a Python poll callback, registered then
                                        # unregistered: rc 139 on bpy 4.2, hangs on 4.5, 0 on 5.x
    python bpy_exit_repro.py plain      # the same without a callback: rc 0 everywhere
    python bpy_exit_repro.py liedt      # liedt_addon.register() then unregister(): as "callback"

Prints EXIT_REPRO_DONE before the interpreter exits.
"""

import sys

import bpy

mode = sys.argv[1]
if mode == "liedt":
    import liedt_addon

    liedt_addon.register()
    liedt_addon.unregister()
else:
    def is_mesh(_self, obj):
        return obj.type == "MESH"

    pointer = {"poll": is_mesh} if mode == "callback" else {}

    class REPRO_PG_settings(bpy.types.PropertyGroup):
        target: bpy.props.PointerProperty(type=bpy.types.Object, **pointer)

    bpy.utils.register_class(REPRO_PG_settings)
    bpy.utils.unregister_class(REPRO_PG_settings)
print("EXIT_REPRO_DONE", flush=True)
