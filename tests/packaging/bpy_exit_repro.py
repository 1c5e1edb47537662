# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender's bpy module exit bug without liedt (see tests/conftest.py):

    python bpy_exit_repro.py callback   # a property with a Python poll callback, registered then
                                        # unregistered: rc 139 on bpy 4.2, 0 on 4.5.17 and 5.x
    python bpy_exit_repro.py plain      # the same without a callback: rc 0 everywhere
    python bpy_exit_repro.py operator   # an operator class left registered: rc 139 on 4.2 and 4.5
    python bpy_exit_repro.py liedt      # liedt_addon.register() then unregister(): rc 0
    python bpy_exit_repro.py enable     # the add-on enabled as a user's script does, left enabled:
                                        # rc 0 (liedt unregisters itself at exit in a bpy module)

Prints EXIT_REPRO_DONE before the interpreter exits.
"""

import sys

import bpy

mode = sys.argv[1]
if mode == "liedt":
    import liedt_addon

    liedt_addon.register()
    liedt_addon.unregister()
elif mode == "enable":
    import addon_utils

    addon_utils.enable("liedt_addon", default_set=True, handle_error=None)
    assert hasattr(bpy.types, "LIEDT_OT_transfer_pose"), "the add-on did not register"
elif mode == "operator":
    class REPRO_OT_noop(bpy.types.Operator):
        bl_idname = "repro.noop"
        bl_label = "No-op"

        def execute(self, _context):
            return {"FINISHED"}

    bpy.utils.register_class(REPRO_OT_noop)
else:
    def is_mesh(_self, obj):
        return obj.type == "MESH"

    pointer = {"poll": is_mesh} if mode == "callback" else {}

    class REPRO_PG_settings(bpy.types.PropertyGroup):
        target: bpy.props.PointerProperty(type=bpy.types.Object, **pointer)

    bpy.utils.register_class(REPRO_PG_settings)
    bpy.utils.unregister_class(REPRO_PG_settings)
print("EXIT_REPRO_DONE", flush=True)
