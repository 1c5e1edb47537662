# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m liedt_addon <command>``: the ``blender -c liedt`` command run with the bpy module.

The add-on is registered for the run (the bpy module starts without it) and unregistered after.
"""

import sys


def run(argv):
    from . import cli, register, unregister

    register()
    try:
        return cli.main(argv)
    finally:
        unregister()


if __name__ == "__main__":
    from .cli import leave

    leave(run(sys.argv[1:]))
