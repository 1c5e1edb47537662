# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Public engine: ``Transfer`` (prepare once per topology and target), ``transfer`` (one call)."""

from __future__ import annotations

import numpy as np

from . import creases, validation
from .errors import LiedtError
from .solver import FRAMES, METHODS, TargetSolver, checked_options

__all__ = ["FRAMES", "METHODS", "Transfer", "transfer"]


class Transfer:
    """Deformation transfer prepared for one source rest, one target rest and one topology.

    All per-topology and per-target work (canonical frames of both rest shapes, the sparse
    factorisation, component placement) happens here, in a :class:`~.solver.TargetSolver`; each call
    then costs one batch of closed-form per-triangle transfers and one back-substitution.

    >>> t = Transfer(source_rest, target_rest, faces)          # doctest: +SKIP
    >>> X = t(source_posed)                  # (V, 3) -> (V, 3); (K, V, 3) -> (K, V, 3)

    ``progress(stage, fraction)``, if given, is called as each setup stage starts ("assembly",
    "factorisation", "placement", "frames", then "done" with 1.0); raising from it cancels the
    setup (the exception propagates; see :mod:`~.solver`). A mesh that needs more memory than the
    process has raises :class:`~.errors.OutOfMemoryError` before the large allocations.

    ``frame``: the Lie method's frame, "global" (default: the source's frame carried to the target
    by one rest-to-rest rotation) or "canonical" (the paper's eq. 9). ``adaptive``: pose-adaptive
    joint weights on the target's one factorisation (docs/joint-aware.md).
    ``weighting`` None: "area" (measured best with and without ``adaptive``).
    ``repair_creases``: triangles that fold in the result are solved again as turned rest
    triangles (:mod:`~.creases`, measured in docs/quality.md); poses that do not fold are unchanged.
    None: on with ``adaptive``, off without (there the detection would triple a pose's cost).
    ``release_gil``: factorise only with what releases Python's GIL (qdldl, SuperLU), for a setup
    on a worker thread beside an interactive UI; by default large meshes use CHOLMOD, faster,
    which holds the GIL for its whole factorisation (``factorisations.choose_factorisation``).
    """

    def __init__(self, source_rest, target_rest, faces, method: str = "lie",
                 weighting: str | None = None, progress=None, frame: str = "global",
                 adaptive: bool = False, repair_creases: bool | None = None,
                 release_gil: bool = False):
        self.method, self.weighting, self.frame, self.adaptive = checked_options(
            method, weighting, frame, adaptive)
        self.repair_creases = creases.checked(repair_creases, self.adaptive)
        self.source_rest = validation.vertices("source_rest", source_rest)
        self.n_vertices = len(self.source_rest)
        self.target_rest = validation.vertices("target_rest", target_rest, self.n_vertices)
        self.faces = validation.faces(faces, self.n_vertices)
        self.solver = TargetSolver._validated(self.target_rest, self.faces, self.method,
                                              self.weighting, progress, self.frame, self.adaptive,
                                              self.repair_creases, release_gil)
        # The constructor's pair is kept here as well as in the solver's bounded cache.
        self._pair = self.solver.prepare(self.source_rest, finish=False)
        if progress is not None:
            progress("done", 1.0)
        self.solver._progress = None  # later calls report nothing

    @property
    def n_components(self) -> int:
        """Connected components the solve found (0 for the offset method, which has no solve)."""
        return self.solver.n_components

    def __call__(self, source_posed, strength: float = 1.0, weights=None, source_rest=None,
                 target_rest=None) -> np.ndarray:
        """Target posed for ``source_posed`` (V, 3) or a batch (K, V, 3); float64, same shape.

        ``strength`` in [-1, 2] scales the transfer along the geodesic (0: target rest, 1: full);
        ``weights`` (V,) in [0, 1] scales it per vertex. ``source_rest``/``target_rest`` replace the
        bases for this call (relative shape keys) while reusing the factorisation; what depends on
        the bases is cached by their content, so repeated bases cost no more than a prepared call.
        """
        # Checked once, before any base is prepared.
        checked = self.solver._checked(source_posed, strength, weights)
        pair = self._pair
        if source_rest is not None or target_rest is not None:
            pair = self.solver.prepare(
                self.source_rest if source_rest is None else source_rest,
                self.target_rest if target_rest is None else target_rest, self._validate_bases)
        return self.solver._transfer(pair, *checked)

    def _validate_bases(self, source_rest, target_rest):
        return tuple(base if base is mine else validation.vertices(name, base, self.n_vertices)
                     for name, base, mine in (("source_rest", source_rest, self.source_rest),
                                              ("target_rest", target_rest, self.target_rest)))

    def deformation_matrices(self, source_posed) -> np.ndarray:
        """Per-triangle deformations (N, 3, 3) the method applies to the target (lie, sumner)."""
        if self.method == "offset":
            raise LiedtError("the offset method has no per-triangle deformations")
        posed = validation.vertices("source_posed", source_posed, self.n_vertices)
        return self._pair.kernel.deformation_matrices(posed)


def transfer(source_rest, source_posed, target_rest, faces, method: str = "lie",
             strength: float = 1.0, weights=None, weighting: str | None = None,
             frame: str = "global", adaptive: bool = False,
             repair_creases: bool | None = None) -> np.ndarray:
    """One-shot transfer of ``source_rest -> source_posed`` onto ``target_rest``
    (see ``Transfer``)."""
    return Transfer(source_rest, target_rest, faces, method=method, weighting=weighting,
                    frame=frame, adaptive=adaptive, repair_creases=repair_creases)(
                        source_posed, strength=strength, weights=weights)
