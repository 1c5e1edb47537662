# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Fixtures for the command-line tests (liedt_addon/cli.py, __main__.py): a fresh factory scene
with the add-on registered and the 1229-vertex Anny bodies."""

import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

import liedt_addon

REPO_ROOT = Path(__file__).resolve().parents[2]
DATA = REPO_ROOT / "tests" / "data"
for extra in ("blender", "cli"):  # bpy_helpers, cli_helpers
    sys.path.insert(0, str(REPO_ROOT / "tests" / extra))


@pytest.fixture(scope="module")
def factory_settings():
    """Blender's factory settings, the preferences included, once per test module (no test here
    changes a preference; the batch tests, earlier in the same run, do)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.fixture
def addon(factory_settings):
    # The empty factory scene for each test: the factory startup file without resetting the
    # preferences, a seventh of read_factory_settings' 50 ms.
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    liedt_addon.register()
    yield
    liedt_addon.unregister()


@pytest.fixture(scope="session")
def anny_low():
    data = np.load(DATA / "anny_lowres_1229v.npz")
    return data["verts"].astype(np.float64), data["faces"]
