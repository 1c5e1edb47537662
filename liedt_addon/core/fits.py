# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Best rigid and similarity motions between point sets (Umeyama), batched; and size ratios."""

from __future__ import annotations

import numpy as np


def rms_radius(P: np.ndarray) -> np.ndarray:
    """Root-mean-square distance of points (..., n, 3) from their centroid."""
    c = P - P.mean(axis=-2, keepdims=True)
    return np.sqrt(np.einsum("...ni,...ni->...", c, c) / P.shape[-2])


def scale_ratio(target: np.ndarray, source: np.ndarray) -> float:
    """Size of ``target`` over size of ``source`` (RMS radius); 1 for a source of size 0."""
    rs = rms_radius(source)
    return float(rms_radius(target) / rs) if rs > 0 else 1.0


def similarity_fit(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (..., 3, 3) and scale c (...) minimising |c R (A - mean A) - (B - mean B)|
    (Umeyama), batched over leading axes; reflections are excluded."""
    A = A - A.mean(axis=-2, keepdims=True)
    B = B - B.mean(axis=-2, keepdims=True)
    U, sv, Vt = np.linalg.svd(np.swapaxes(A, -1, -2) @ B)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros(d.shape + (3, 3))
    D[..., 0, 0] = D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    var = np.einsum("...ni,...ni->...", A, A)
    trace = sv[..., 0] + sv[..., 1] + d * sv[..., 2]
    scale = np.divide(trace, var, out=np.ones_like(trace), where=var > 0)
    return np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2), scale


def kabsch_rotation(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Rotations R (..., 3, 3) minimising |R (A - mean A) - (B - mean B)| per leading index."""
    return similarity_fit(A, B)[0]
