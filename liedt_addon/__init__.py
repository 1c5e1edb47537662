# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""liedt: deformation transfer (poses, shape keys, animation) between characters, on the Lie-body
manifold (Shabayek et al., ICIP 2018): directly between characters that share mesh connectivity,
through a fitted correspondence between characters that do not.

``liedt_addon.core`` is pure numpy/scipy. Importing this package does not import bpy, so the core is
usable (and testable) outside Blender; the Blender layer is imported by register().
"""


def register():
    from . import blender, cli

    blender.register()
    cli.register_cli()  # `blender -c liedt ...`
    cli.unregister_at_exit(unregister)


def unregister():
    from . import blender, cli

    cli.cancel_unregister_at_exit(unregister)
    cli.unregister_cli()
    blender.unregister()
