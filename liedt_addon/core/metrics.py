"""Accuracy measures for comparing a transfer result X with a ground truth Y of the same topology.

All functions take (V, 3) arrays and compare in the units of the input (metres for the Anny data).
"""

from __future__ import annotations

import numpy as np

from . import validation
from .fits import kabsch_rotation


def _pair(X, Y):
    X = validation.vertices("result", X)
    Y = validation.vertices("reference", Y, len(X), reference="the result")
    return X, Y


def rigid_align(X, Y) -> np.ndarray:
    """X moved by the rotation and translation (no scale, no reflection) that best fits it to Y."""
    X, Y = _pair(X, Y)
    R = kabsch_rotation(X, Y)
    return (X - X.mean(axis=0)) @ R.T + Y.mean(axis=0)


def per_vertex_rigid_error(X, Y) -> np.ndarray:
    """Distance of every vertex to the reference after rigid (Kabsch) alignment, (V,)."""
    X, Y = _pair(X, Y)
    return np.linalg.norm(rigid_align(X, Y) - Y, axis=1)


def rigid_error(X, Y) -> float:
    """Mean per-vertex distance after rigid alignment."""
    return float(per_vertex_rigid_error(X, Y).mean())


def paper_error(X, Y) -> float:
    """The paper's error: both centred to zero mean and scaled to unit Frobenius norm, then the mean
    point distance (dimensionless)."""
    X, Y = _pair(X, Y)
    Xc, Yc = X - X.mean(axis=0), Y - Y.mean(axis=0)
    nx, ny = np.linalg.norm(Xc), np.linalg.norm(Yc)
    Xc = Xc / nx if nx > 0 else Xc
    Yc = Yc / ny if ny > 0 else Yc
    return float(np.linalg.norm(Xc - Yc, axis=1).mean())


def face_normals(X, faces) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals (N, 3) and a mask of faces with a defined normal."""
    X = validation.vertices("positions", X)
    f = validation.faces(faces, len(X))
    n = np.cross(X[f[:, 1]] - X[f[:, 0]], X[f[:, 2]] - X[f[:, 0]])
    ln = np.linalg.norm(n, axis=1)
    ok = ln > 0
    return np.divide(n, ln[:, None], out=np.zeros_like(n), where=ok[:, None]), ok


def _aligned_normal_cosines(X, Y, faces):
    X, Y = _pair(X, Y)
    f = validation.faces(faces, len(X))
    nx, okx = face_normals(rigid_align(X, Y), f)
    ny, oky = face_normals(Y, f)
    ok = okx & oky
    return np.clip(np.einsum("ki,ki->k", nx[ok], ny[ok]), -1.0, 1.0)


def normal_angle_error(X, Y, faces) -> float:
    """Mean angle in degrees between face normals of X (rigidly aligned to Y) and of Y."""
    c = _aligned_normal_cosines(X, Y, faces)
    return float(np.degrees(np.arccos(c)).mean()) if len(c) else 0.0


def flipped_triangles(X, reference, faces) -> int:
    """Number of triangles whose orientation is reversed against the reference (normals > 90 deg
    apart after rigid alignment)."""
    return int(np.count_nonzero(_aligned_normal_cosines(X, reference, faces) < 0.0))


def nonpositive_determinants(deformations) -> int:
    """Number of per-triangle 3x3 deformations with det <= 0 (reflections or collapses), e.g. from
    ``Transfer.deformation_matrices``."""
    D = np.asarray(deformations, dtype=np.float64)
    return int(np.count_nonzero(np.linalg.det(D) <= 0.0))
