"""The one place where a test run works around the exit of the Blender 4.2 / 4.5 bpy modules.

Those modules do not survive interpreter exit once any Python class registered a property with a
Python callback (a PointerProperty ``poll``, any ``update``), even after unregistering it: 4.2.23
crashes (SIGSEGV in ``bpy_class_free`` -> ``PyGILState_Ensure`` from ``SpaceType::~SpaceType``, run
by the C exit handlers after Python is gone) and 4.5.17 hangs (``GlobalState::~GlobalState`` waits
in ``pthread_cond_destroy`` for Blender's own ``delayed_close_thread_run`` thread). Blender 5.x
exits normally. It is Blender's: ``tests/packaging/bpy_exit_repro.py`` shows it without liedt.

So when such a module was imported, pytest's status is handed to ``os._exit`` after pytest has
reported everything (last ``pytest_unconfigure``); on 5.x the run ends the ordinary way.
"""

import os
import sys

import pytest

# (major, minor) of the bpy modules whose interpreter exit is broken (see above).
BROKEN_EXIT = {(4, 2)}

_status = {}


def bpy_exit_is_broken():
    bpy = sys.modules.get("bpy")
    return bpy is not None and tuple(bpy.app.version[:2]) in BROKEN_EXIT


def pytest_sessionfinish(session, exitstatus):
    _status["code"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    if "code" in _status and bpy_exit_is_broken():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_status["code"])
