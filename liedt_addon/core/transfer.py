"""Public engine: ``Transfer`` (prepare once per topology and target) and ``transfer`` (one call)."""

from __future__ import annotations

import numpy as np

from . import validation
from .errors import LiedtError
from .reconstruct import WEIGHTINGS, ComponentPlacement, JointWeights, LeastSquaresReconstruction
from .triangle_transfer import (
    GlobalFrameLieTriangleTransfer,
    LieTriangleTransfer,
    SumnerTriangleTransfer,
)

METHODS = ("lie", "sumner", "offset")
# The Lie method's frame: "canonical" is the paper's eq. 9 (each target triangle's first-edge frame),
# "global" the source's frame carried by one rest-to-rest rotation (docs/quality.md).
FRAMES = ("global", "canonical")
# Defaults chosen by measurement (docs/quality.md, held-out Anny transfers): the gradient
# (cotangent) weighting with pose-adaptive joint weights and the global frame. The paper's eq. 9 as
# published is method="lie", frame="canonical", weighting="area", adaptive=False.
DEFAULT_WEIGHTING = "gradient"
_TRIANGLE_TRANSFERS = {("lie", "canonical"): LieTriangleTransfer,
                       ("lie", "global"): GlobalFrameLieTriangleTransfer,
                       ("sumner", "canonical"): SumnerTriangleTransfer,
                       ("sumner", "global"): SumnerTriangleTransfer}

# Poses are processed a few at a time: per-triangle temporaries of one pose (about 0.7 MB each for a
# 27k-triangle body) stay in cache, while a few poses give the solve several columns at once.
POSE_CHUNK = 4  # 12 right-hand-side columns per solve call (reconstruct.SOLVE_COLUMNS)


class Transfer:
    """Deformation transfer prepared for one source rest, one target rest and one topology.

    All per-topology and per-target work (canonical frames of both rest shapes, the sparse
    factorisation, component placement) happens here; each call then costs one batch of closed-form
    per-triangle transfers and one back-substitution.

    ``frame`` (Lie method): "global" carries the source's frame to the target by one best
    rest-to-rest rotation, "canonical" uses each target triangle's first-edge frame (paper eq. 9).
    ``adaptive``: per pose, triangles the pose bends non-rigidly get less weight
    (``reconstruct.JointWeights``); this costs one factorisation per pose instead of one per target.

    >>> t = Transfer(source_rest, target_rest, faces)          # doctest: +SKIP
    >>> X = t(source_posed)                  # (V, 3) -> (V, 3); (K, V, 3) -> (K, V, 3)
    """

    def __init__(self, source_rest, target_rest, faces, method: str = "lie",
                 weighting: str = DEFAULT_WEIGHTING, frame: str = "global", adaptive: bool = True):
        self.method = validation.choice("method", method, METHODS)
        self.weighting = validation.choice("weighting", weighting, WEIGHTINGS)
        self.frame = validation.choice("frame", frame, FRAMES)
        # adaptive: per-pose joint weights (reconstruct.JointWeights), one factorisation per pose.
        self.adaptive = bool(adaptive)
        self.source_rest = validation.vertices("source_rest", source_rest)
        self.n_vertices = len(self.source_rest)
        self.target_rest = validation.vertices("target_rest", target_rest, self.n_vertices)
        self.faces = validation.faces(faces, self.n_vertices)
        if self.method == "offset":
            return
        self._kernel_class = _TRIANGLE_TRANSFERS[self.method, self.frame]
        kernel = self._kernel_class(self.source_rest, self.target_rest, self.faces)
        self._kernel = kernel
        self._solver = LeastSquaresReconstruction(
            self.faces, self.n_vertices, self.target_rest, self.weighting, kernel.target_valid)
        self._placement = ComponentPlacement(
            self._solver.components, self._solver.used, self.target_rest)
        self._rest_terms = self._placement.rest_terms(self.source_rest, self.target_rest)
        self._joint_weights = (JointWeights(self.source_rest, self.faces, kernel.target_valid)
                               if self.adaptive else None)

    @property
    def n_components(self) -> int:
        """Connected components the solve found (0 for the offset method, which has no solve)."""
        return 0 if self.method == "offset" else len(self._solver.components)

    def __call__(self, source_posed, strength: float = 1.0, weights=None, source_rest=None,
                 target_rest=None) -> np.ndarray:
        """Target posed for ``source_posed`` (V, 3) or a batch (K, V, 3); float64, same shape.

        ``strength`` in [-1, 2] scales the transfer along the geodesic (0: target rest, 1: full);
        ``weights`` (V,) in [0, 1] scales it per vertex. ``source_rest``/``target_rest`` replace the
        bases for this call (relative shape keys) while reusing the factorisation.
        """
        posed = validation.vertices("source_posed", source_posed, self.n_vertices, batched=True)
        s = validation.strength(strength)
        w = None if weights is None else validation.weights(weights, self.n_vertices)
        src = self.source_rest if source_rest is None else validation.vertices(
            "source_rest", source_rest, self.n_vertices)
        tgt = self.target_rest if target_rest is None else validation.vertices(
            "target_rest", target_rest, self.n_vertices)
        single = posed.ndim == 2
        if single:
            posed = posed[None]
        vertex_strength = np.full(self.n_vertices, s) if w is None else s * w

        if self.method == "offset":
            out = tgt + vertex_strength[:, None] * (posed - src)
        else:
            kernel, terms, joint = self._kernel, self._rest_terms, self._joint_weights
            if source_rest is not None or target_rest is not None:
                kernel = self._kernel_class(src, tgt, self.faces)
                terms = self._placement.rest_terms(src, tgt)
                if self.adaptive and source_rest is not None:
                    joint = JointWeights(src, self.faces, self._kernel.target_valid)
            tri_strength = None
            if w is not None:
                tri_strength = vertex_strength[self.faces].mean(axis=1)
            elif s != 1.0:
                tri_strength = np.full(len(self.faces), s)
            out = np.empty_like(posed)
            chunk = 1 if self.adaptive else POSE_CHUNK
            for k in range(0, len(posed), chunk):
                Pv = np.ascontiguousarray(posed[k:k + chunk].transpose(2, 0, 1))
                solver = self._solver
                if self.adaptive:
                    # Weights from this pose; the target rest and its mask as in the cached solver,
                    # and every factor > 0, so the components and their placement are unchanged.
                    solver = LeastSquaresReconstruction(
                        self.faces, self.n_vertices, self.target_rest, self.weighting,
                        self._kernel.target_valid, joint(posed[k]))
                X = solver.solve(kernel.target_edges(Pv, tri_strength))
                out[k:k + chunk] = self._placement.place(
                    X, src, Pv, tgt, vertex_strength, terms)
        if not np.isfinite(out).all():
            # Every path is built to stay finite; reaching this is a bug, never a silent NaN.
            raise LiedtError("internal error: the transfer produced non-finite coordinates")
        return out[0] if single else out

    def deformation_matrices(self, source_posed) -> np.ndarray:
        """Per-triangle 3x3 deformations (N, 3, 3) the method applies to the target (lie, sumner)."""
        if self.method == "offset":
            raise LiedtError("the offset method has no per-triangle deformations")
        posed = validation.vertices("source_posed", source_posed, self.n_vertices)
        return self._kernel.deformation_matrices(posed)


def transfer(source_rest, source_posed, target_rest, faces, method: str = "lie",
             strength: float = 1.0, weights=None, weighting: str = DEFAULT_WEIGHTING,
             frame: str = "global", adaptive: bool = True) -> np.ndarray:
    """One-shot transfer of ``source_rest -> source_posed`` onto ``target_rest`` (see ``Transfer``)."""
    return Transfer(source_rest, target_rest, faces, method=method, weighting=weighting,
                    frame=frame, adaptive=adaptive)(source_posed, strength=strength, weights=weights)
