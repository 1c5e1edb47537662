# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Headless-bpy fixtures for the Blender layer: a fresh factory scene with the add-on registered and
the shared Anny meshes."""

from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object

import liedt_addon

DATA = Path(__file__).resolve().parents[1] / "data"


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
    yield bpy.context.scene.liedt
    liedt_addon.unregister()


@pytest.fixture(scope="session")
def anny_low():
    """(verts (5 subjects, 9 poses, V, 3) float32, faces (F, 3) int32) of the 1229-vertex body."""
    data = np.load(DATA / "anny_lowres_1229v.npz")
    return data["verts"], data["faces"]


@pytest.fixture(scope="session")
def anny_full():
    data = np.load(DATA / "anny_full_13718v.npz")
    return data["verts"], data["faces"]


@pytest.fixture
def make_mesh(addon):
    return build_mesh_object
