# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""What a failed factorisation means for the user: out of memory, or a singular mesh."""

from __future__ import annotations

from .. import memory
from ..errors import OutOfMemoryError, TopologyError


def with_singular_message(factor, n_unknowns: int):
    """``factor()``, with a library's zero-pivot ``RuntimeError`` turned into the typed error
    that says why."""
    try:
        return factor()
    except RuntimeError as exc:
        # SuperLU reports some failed allocations as a zero pivot: with less memory left than the
        # factor needs, say out of memory rather than blame the mesh.
        need, have = memory.factor_bytes(n_unknowns), memory.budget()
        if have is not None and have < need:
            raise OutOfMemoryError(
                f"out of memory while factorising ({exc}): the factor needs about "
                f"{need / 2**20:.0f} MB, {have / 2**20:.0f} MB available") from None
        raise TopologyError(
            f"the least-squares system of this mesh is singular ({exc}); the target rest "
            "probably has triangles too thin for float64") from None
