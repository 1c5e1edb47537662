"""liedt engine: deformation transfer on the Lie-body manifold (pure NumPy/SciPy, no bpy).

    from liedt_addon.core import transfer, Transfer
    X = transfer(source_rest, source_posed, target_rest, faces, method="lie")
"""

from . import metrics
from .errors import InputError, LiedtError, OutOfMemoryError, ParameterError, TopologyError
from .solver import FRAMES, METHODS, TargetSolver
from .transfer import Transfer, transfer
from .triangulate import triangulate_polygons
from .validation import STRENGTH_RANGE

__all__ = [
    "FRAMES", "METHODS", "STRENGTH_RANGE", "InputError", "LiedtError", "OutOfMemoryError",
    "ParameterError", "TargetSolver", "TopologyError", "Transfer", "metrics", "transfer",
    "triangulate_polygons",
]
