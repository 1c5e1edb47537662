# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Paths and helpers shared by the packaging tests (a module of its own: ``conftest`` is a name
that several test folders use, so importing from it picks whichever was loaded first)."""

import os
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
DATA = REPO_ROOT / "tests" / "data"

for extra in (REPO_ROOT / "tools", REPO_ROOT / "tests" / "blender"):  # build_extension, bpy_helpers
    if str(extra) not in sys.path:
        sys.path.insert(0, str(extra))


def clean_env(**extra):
    """Environment for a child Python that must not see this checkout or this venv's packages."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "BLENDER_"))}
    env.update(extra)
    return env
