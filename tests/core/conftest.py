# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Fixtures of the core tests: the CC0 Anny bodies (copied into tests/data) and small meshes."""

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "data"


def _load(name):
    d = np.load(DATA / name)
    return {k: d[k] for k in d.files}


@pytest.fixture(scope="session")
def anny_full():
    """verts (5 subjects, 9 poses, 13718, 3) float32, faces (27420, 3); four closed components."""
    return _load("anny_full_13718v.npz")


@pytest.fixture(scope="session")
def anny_low():
    """verts (5, 9, 1229, 3) float32, faces (2454, 3); one closed piece."""
    return _load("anny_lowres_1229v.npz")
