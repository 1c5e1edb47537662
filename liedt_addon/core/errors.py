# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Typed errors of the liedt engine.

Every error is a ``ValueError`` subclass, so callers that only know the standard library still catch
them, and the Blender layer can show ``str(err)`` verbatim in a report.
"""


class LiedtError(ValueError):
    """Base class of every error the engine raises on bad input."""


class InputError(LiedtError):
    """A vertex or face array has the wrong shape, type or non-finite values."""


class TopologyError(LiedtError):
    """Meshes disagree in vertex count or faces reference vertices that do not exist."""


class ParameterError(LiedtError):
    """An option (method, strength, weights, weighting) is out of its domain."""


class OutOfMemoryError(LiedtError, MemoryError):
    """The mesh needs more memory than the process can have (estimated before allocating, or an
    allocation failed); also a ``MemoryError``, so callers catching that still catch it."""


class CorrespondenceError(InputError):
    """Two rest meshes cannot be put in correspondence (an empty or degenerate mesh, markers naming
    missing vertices, shapes that do not overlap after alignment, a fit above its residual bound),
    or a saved correspondence does not belong to the meshes it is used with."""
