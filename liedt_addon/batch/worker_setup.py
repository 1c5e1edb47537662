# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Dask preload of the embedded cluster's workers: the Python path without Blender's script folders.

Worker processes are spawned by this process, which has the bpy module loaded, and inherit its
``sys.path``, where bpy put its script folders (``.../bpy/5.0/scripts/modules`` holds a pure-Python
``bpy`` package). A fresh interpreter importing bpy from that path gets the wrong package, so the
workers start from the path the client had before bpy added its folders.
"""

import json
import os
import sys

ENV = "LIEDT_BATCH_SYS_PATH"


def clean_sys_path():
    """``sys.path`` without the folders the loaded bpy added (computed in the client)."""
    import bpy

    roots = [os.path.normpath(p) for p in (*bpy.utils.script_paths(), bpy.utils.script_path_user())
             if p]
    return [p for p in sys.path
            if not any(os.path.normpath(p).startswith(root) for root in roots)]


def dask_setup(worker=None):  # called by Dask when the preload is loaded
    if "bpy" not in sys.modules and ENV in os.environ:
        sys.path[:] = json.loads(os.environ[ENV])
