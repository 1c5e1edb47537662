# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Pose-adaptive joint weights: triangles that a pose bends count less in the reconstruction.

Where the error of a per-triangle transfer comes from (docs/quality.md): on two bodies posed by the
same skinning, triangles that the pose moves rigidly (bones) are transferred exactly; the few that
it bends (joints) carry almost all of the per-triangle error, and the least-squares solve adds
their wrong deformations up along the limbs (the drift of hands and feet). Giving those triangles
less say, per pose, removes most of it. The weights change with the pose; the re-weighted energy
is solved on the target's one factorisation (``least_squares.IteratedSystem``,
``JOINT_ITERATIONS`` steps), and the distortion d comes from the kernel's own pass
(``triangle_transfer``, ``JointWeights.from_distortion``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .lie_group import canonical_coordinates, canonical_frames, corner_indices, edges

# Chosen on a tuning split of the Anny protocol and
# measured on held-out subject pairs and poses in docs/quality.md (bench/quality.py).
JOINT_DISTORTION = 0.05
JOINT_SMOOTHING = 3
# Conjugate-gradient steps of a re-weighted solve on the target's one factor
# (``least_squares.IteratedSystem``), chosen on the tuning split (docs/quality.md).
JOINT_ITERATIONS = 1


class JointWeights:
    """Per-triangle weight factors in (0, 1] for posed sources of one source rest (call it with a
    posed (V, 3)): 1 / (1 + (d / distortion)^2), d = |log(s1 / s2)| of the singular values of the
    source triangle's in-plane map rest -> posed (0 for a rigidly moved or uniformly scaled
    triangle, whatever its orientation, size or corner order), then averaged ``smoothing`` times
    over the triangles sharing a vertex. Triangles the pose moves rigidly (bones) keep full weight;
    those it bends (joints, whose deformation depends on the body's shape and so transfers least
    well) count less, which removes most of the drift of hands and feet (docs/quality.md).
    Triangles outside ``mask`` (no weight in the solve) take no part in the averaging, so such a
    triangle acts exactly as if it were absent; triangles degenerate in the source rest have no
    distortion to measure and count as rigid. Everything but the posed frames is computed once;
    a batch of poses (K, V, 3) gives (K, N) in one pass. ``welded_faces``: the faces with the
    duplicates of a split target's seams replaced by their representatives (:mod:`.seams`), for
    the averaging only: it reaches across the seams, as on the unsplit mesh (None: ``faces``)."""

    def __init__(self, source_rest, faces, mask=None, distortion: float = JOINT_DISTORTION,
                 smoothing: int = JOINT_SMOOTHING, welded_faces=None):
        n = len(faces)
        self.faces, self.distortion, self.smoothing = faces, distortion, smoothing
        self.mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self._corners = corner_indices(faces)
        _, self.a1, self.a2, self.b2, self.source_ok = canonical_frames(
            *edges(source_rest, faces, self._corners))
        self.average = None
        if smoothing:
            rows = np.repeat(np.arange(n), 3)
            shared = faces if welded_faces is None else welded_faces
            T = sp.csr_matrix((self.mask[rows].astype(float), (rows, shared.ravel())),
                              shape=(n, len(source_rest)))
            A = (T @ T.T).tocsr()
            deg = np.asarray(A.sum(axis=1)).ravel()
            self.average = sp.diags(np.divide(1.0, deg, out=np.zeros(n), where=deg > 0)) @ A

    def __call__(self, posed) -> np.ndarray:
        """Factors (N,) for one posed (V, 3), or (K, N) for a batch (K, V, 3)."""
        posed = np.asarray(posed, dtype=np.float64)
        if posed.ndim == 3:
            # The poses side by side: one pass of the arithmetic and of each averaging step.
            P = np.ascontiguousarray(posed.transpose(1, 2, 0)).reshape(posed.shape[1], -1)
            return self._factors(P, len(posed)).T
        return self._factors(posed, 1)[:, 0]

    def _factors(self, P: np.ndarray, k: int) -> np.ndarray:
        """Factors (N, k) for poses laid out as P (V, 3 k) (coordinate-major, pose-minor)."""
        n = len(self.faces)
        v0, v1, v2 = (np.take(P, c, axis=0).reshape(n, 3, k) for c in self._corners)
        e1, e2 = v1 - v0, v2 - v0
        del v0, v1, v2
        # Only the posed triangles' canonical coordinates (measured with the gathers above: 9.0
        # -> 6.5 ms per pose at 27k triangles, 28.2 -> 21.1 at 110k, the same values).
        c1, c2, d2 = canonical_coordinates(e1.transpose(1, 0, 2), e2.transpose(1, 0, 2))[:3]
        a1, a2, b2 = self.a1[:, None], self.a2[:, None], self.b2[:, None]
        # C01 C00^-1 is upper triangular [[m00, m01], [0, m11]] with m00, m11 > 0 (degenerate
        # triangles have unit placeholder coordinates). Its singular values s1 >= s2 have
        # (s1 - s2)^2 = (m00 - m11)^2 + m01^2 and (s1 + s2)^2 = (m00 + m11)^2 + m01^2, so
        # d = log(s1 / s2) = 2 artanh(sqrt(ratio)) without cancellation: exactly 0 up to round-off
        # of the inputs for a rigidly moved or uniformly scaled triangle, whose factor is then 1.
        m00, m01, m11 = c1 / a1, (c2 - c1 * a2 / a1) / b2, d2 / b2
        m01sq = m01 * m01
        d = 2.0 * np.arctanh(np.sqrt(((m00 - m11) ** 2 + m01sq) / ((m00 + m11) ** 2 + m01sq)))
        return self._smoothed(np.where(self.source_ok[:, None], d, 0.0))

    def from_distortion(self, d: np.ndarray) -> np.ndarray:
        """Factors (K, N) from distortions d (N, K) measured elsewhere (the kernel's pass,
        ``triangle_transfer.target_edges(..., distortion=)``; 0 for source-degenerate
        triangles): the per-pose work of :meth:`__call__` without its gathers."""
        return self._smoothed(d).T

    def _smoothed(self, d: np.ndarray) -> np.ndarray:
        """Factors (N, k) of distortions (N, k), averaged ``smoothing`` times."""
        f = 1.0 / (1.0 + (d / self.distortion) ** 2)
        if self.smoothing:
            # Averages of 1 - f (rows of ``average`` sum to 1): all-ones stays exactly ones.
            g = 1.0 - f
            for _ in range(self.smoothing):
                g = np.where(self.mask[:, None], self.average @ g, g)
            f = 1.0 - g
        return f


def log_ratio(F: np.ndarray, H: np.ndarray) -> np.ndarray:
    """d = log(s1 / s2) of the singular values of the in-plane map S [[1, F], [0, H]] (H > 0),
    written 2 artanh(sqrt(ratio)) without cancellation, as in :class:`JointWeights`."""
    Fsq = F * F
    return 2.0 * np.arctanh(np.sqrt(((1.0 - H) ** 2 + Fsq) / ((1.0 + H) ** 2 + Fsq)))


def joint_weights(source_rest, posed, faces, distortion: float = JOINT_DISTORTION,
                  smoothing: int = JOINT_SMOOTHING, mask: np.ndarray | None = None) -> np.ndarray:
    """:class:`JointWeights` for one posed source in one call."""
    return JointWeights(source_rest, faces, mask, distortion, smoothing)(posed)


