# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""liedt engine: deformation transfer on the Lie-body manifold (pure NumPy/SciPy, no bpy).

    from liedt_addon.core import transfer, Transfer
    X = transfer(source_rest, source_posed, target_rest, faces, method="lie")

    # meshes of different topology, through a correspondence:
    from liedt_addon.core import CrossTopologyTransfer
    X = CrossTopologyTransfer(source_rest, source_faces, target_rest, target_faces)(source_posed)
"""

from . import metrics
from .correspondence import Correspondence, correspond, placed_on_source
from .cross_topology import CrossTopologyTransfer
from .errors import (
    CorrespondenceError,
    InputError,
    LiedtError,
    OutOfMemoryError,
    ParameterError,
    TopologyError,
)
from .solver import FRAMES, METHODS, TargetSolver
from .transfer import Transfer, transfer
from .triangulate import triangulate_polygons
from .validation import STRENGTH_RANGE

__all__ = [
    "FRAMES",
    "METHODS",
    "STRENGTH_RANGE",
    "Correspondence",
    "CorrespondenceError",
    "CrossTopologyTransfer",
    "InputError",
    "LiedtError",
    "OutOfMemoryError",
    "ParameterError",
    "TargetSolver",
    "TopologyError",
    "Transfer",
    "correspond",
    "metrics",
    "placed_on_source",
    "transfer",
    "triangulate_polygons",
]
