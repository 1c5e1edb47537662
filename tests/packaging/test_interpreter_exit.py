"""register()/unregister() leave nothing behind, and a bpy module that loaded the add-on exits by
itself exactly as it does with Blender's own five-line reproduction (bpy_exit_repro.py): the exit
crash of the 4.2 module is Blender's (liedt_addon.cli.BPY_EXIT_BROKEN), not the add-on's."""

import subprocess
import sys
import threading
from pathlib import Path

import bpy
import pytest
from packaging_helpers import REPO_ROOT, clean_env

import liedt_addon
from liedt_addon import cli

REPRO = Path(__file__).with_name("bpy_exit_repro.py")
SIGSEGV = -11


def leftovers():
    """What an add-on can leave in the bpy module: types, properties on the ID types it extends,
    handlers, Python threads, the command-line command."""
    handlers = {name: len(getattr(bpy.app.handlers, name)) for name in dir(bpy.app.handlers)
                if isinstance(getattr(bpy.app.handlers, name), list)}
    properties = {cls.__name__: sorted(p.identifier for p in cls.bl_rna.properties)
                  for cls in (bpy.types.Scene, bpy.types.Object, bpy.types.WindowManager)}
    return {"types": sorted(n for n in dir(bpy.types) if "liedt" in n.lower()),
            "properties": properties, "handlers": handlers,
            "threads": sorted(t.name for t in threading.enumerate()),
            "cli": cli._cli_handle}


def test_unregister_leaves_what_register_found():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    before = leftovers()
    liedt_addon.register()
    during = leftovers()
    assert during["types"] and during["cli"] is not None  # it did register something
    liedt_addon.unregister()
    assert leftovers() == before


def exit_code(mode):
    run = subprocess.run([sys.executable, str(REPRO), mode], cwd=REPO_ROOT,
                         env=clean_env(PYTHONPATH=str(REPO_ROOT)), capture_output=True, text=True,
                         timeout=120, check=False)
    assert "EXIT_REPRO_DONE" in run.stdout, run.stdout + run.stderr
    return run.returncode


@pytest.mark.parametrize("mode", ["plain", "callback", "liedt"])
def test_exit_after_register_unregister_is_blenders_own(mode):
    broken = tuple(bpy.app.version[:2]) == (4, 2)
    expected = SIGSEGV if broken and mode != "plain" else 0
    assert exit_code(mode) == expected
