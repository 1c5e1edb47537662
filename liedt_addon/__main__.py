"""``python -m liedt_addon <command> ...``: the ``blender -c liedt`` command run with the bpy module.

The add-on is registered for the run (the bpy module starts without it) and unregistered after.
"""

import os
import sys


def run(argv):
    from . import cli, register, unregister

    register()
    try:
        return cli.main(argv)
    finally:
        unregister()


if __name__ == "__main__":
    code = run(sys.argv[1:])
    sys.stdout.flush()
    sys.stderr.flush()
    # The bpy 4.2 module crashes (SIGSEGV) at interpreter shutdown once the add-on's settings were
    # registered; every output is written and closed by now, so leave without that shutdown.
    os._exit(code)
