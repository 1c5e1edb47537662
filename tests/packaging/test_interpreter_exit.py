# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""register()/unregister() leave nothing behind, and a script of the user's that enables the add-on
in a bpy module and ends normally exits with its own code (0) on every release: the exit crashes
of the 4.2 and 4.5 modules are Blender's (bpy_exit_repro.py shows them without liedt), and the
add-on avoids both (liedt_addon.cli.BPY_EXIT_BROKEN says how)."""

import subprocess
import sys
import tempfile
import threading
import time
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


# A process is deadlocked when every one of its threads sleeps on a lock (a futex) and it gains
# no CPU time over this many consecutive polls (POLL_SECONDS apart): one still exiting, however
# slowly under load, is runnable or gains CPU time. The last count only ends a process that does
# neither (a spin), so that it cannot hang the run.
DEADLOCK_POLLS = 20
POLL_SECONDS = 0.05
MAX_POLLS = 2400


def deadlock_state(pid):
    """The process's CPU ticks when every thread sleeps on a futex, else None (also where /proc
    does not say: then only MAX_POLLS ends a hang)."""
    ticks = 0
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            if fields[0] != "S" or "futex" not in (task / "wchan").read_text():
                return None
            ticks += int(fields[11]) + int(fields[12])  # utime, stime
    except OSError:
        return None
    return ticks


def exit_code(mode):
    """The script's exit code; None when it deadlocks in the exit (then killed)."""
    with tempfile.TemporaryFile("w+") as log:
        process = subprocess.Popen([sys.executable, str(REPRO), mode], cwd=REPO_ROOT,
                                   env=clean_env(PYTHONPATH=str(REPO_ROOT)), stdout=log,
                                   stderr=subprocess.STDOUT, text=True)
        try:
            code, last, unchanged = None, None, 0
            for _ in range(MAX_POLLS):
                code = process.poll()
                if code is not None:
                    break
                state = deadlock_state(process.pid)
                unchanged = unchanged + 1 if state is not None and state == last else 0
                last = state
                if unchanged >= DEADLOCK_POLLS:
                    break
                time.sleep(POLL_SECONDS)
        finally:
            if process.poll() is None:
                process.kill()
            process.wait()
        log.seek(0)
        output = log.read()
    assert "EXIT_REPRO_DONE" in output, "ended or hung before the exit: " + output
    assert code is not None or unchanged >= DEADLOCK_POLLS, (
        f"neither exited nor deadlocked after {MAX_POLLS} polls: {output}")
    return code


# What Blender's bpy modules do by themselves: the crashes liedt has to avoid.
@pytest.mark.parametrize("mode", ["plain", "callback", "operator"])
def test_exit_of_the_bpy_module_without_liedt(mode):
    version = tuple(bpy.app.version[:2])
    crashes = {"plain": (), "callback": ((4, 2),), "operator": ((4, 2),)}[mode]
    if mode == "operator" and version == (4, 5):  # crashes or hangs in its exit handlers
        assert exit_code(mode) in (SIGSEGV, None)
        return
    assert exit_code(mode) == (SIGSEGV if version in crashes else 0)


@pytest.mark.parametrize("mode", ["liedt", "enable"])
def test_a_script_that_enables_the_add_on_exits_with_its_own_code(mode):
    assert exit_code(mode) == 0


def test_pickers_poll_for_meshes_except_on_bpy_42():
    """On 4.2 a poll callback alone makes the module crash at exit: the pickers go without and
    the operators' mesh check (checks.py) refuses other objects."""
    from liedt_addon.blender import options

    expected = None if tuple(bpy.app.version[:2]) == (4, 2) else options.poll_mesh_object
    assert options.PICKER_POLL is expected
