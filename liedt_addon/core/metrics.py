# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Accuracy measures for comparing a transfer result X with a ground truth Y of the same topology.

All functions take (V, 3) arrays and compare in the units of the input (metres for the Anny data).
The second half measures what an artist sees: local inversions (creases), error by body region and
by frequency band (how much of the error is low-frequency drift).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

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


# -- What artists see: local inversions, error by body region, error by frequency band -------------

def triangle_neighbourhoods(faces, n_vertices: int):
    """Sparse (N, V) 0/1 matrix: row k marks triangle k's neighbourhood, its three vertices and
    every vertex sharing an edge with one of them (the union of the corners' one-rings)."""
    f = validation.faces(faces, n_vertices)
    n = len(f)
    rows = np.repeat(np.arange(n), 3)
    T = sp.csr_matrix((np.ones(3 * n), (rows, f.ravel())), shape=(n, n_vertices))
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    A = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    A = A + A.T + sp.identity(n_vertices, format="csr")
    N = (T @ A).tocsr()
    N.data[:] = 1.0
    return N


def touched_columns(N: sp.csr_matrix, *per_vertex: np.ndarray):
    """(N, arrays) restricted to the vertices (columns) some row of N touches: N's columns
    renumbered in order, so products add the same terms in the same order, and the rows of each
    (V, ...) array of ``per_vertex`` kept for them. N and the arrays as given when every vertex
    is touched."""
    touched = np.zeros(N.shape[1], dtype=bool)
    touched[N.indices] = True
    if touched.all():
        return N, per_vertex
    cols = np.flatnonzero(touched)
    compact = sp.csr_matrix((N.data, (np.cumsum(touched) - 1)[N.indices], N.indptr),
                            shape=(N.shape[0], len(cols)))
    return compact, tuple(a[cols] for a in per_vertex)


def neighbourhood_rotations(X, rest, neighbourhoods, rows=None) -> np.ndarray:
    """Kabsch rotations (no reflection) (n, 3, 3) of the neighbourhoods (rows of the sparse (N, V)
    0/1 matrix ``neighbourhoods``, all or ``rows``) from ``rest`` to X, both (V, 3) float64."""
    N = neighbourhoods
    if rows is not None:
        N, (X, rest) = touched_columns(neighbourhoods[rows], X, rest)
    count = np.maximum(np.asarray(N.sum(axis=1)).ravel(), 1.0)
    # Cross-covariance of each neighbourhood from sums over its vertices, all triangles at once:
    # H = sum a b^T - (sum a)(sum b)^T / n.
    sa, sb = N @ rest, N @ X
    sab = (N @ (rest[:, :, None] * X[:, None, :]).reshape(len(X), 9)).reshape(-1, 3, 3)
    H = sab - sa[:, :, None] * sb[:, None, :] / count[:, None, None]
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    U[..., :, 2] *= np.where(d == 0, 1.0, d)[:, None]
    return np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)


def locally_inverted_mask(X, rest, faces, neighbourhoods=None, rows=None) -> np.ndarray:
    """(N,) True where triangle k of X is locally inverted: its normal points against (negative dot
    product) the rest normal carried by the best rotation (Kabsch, no reflection) of the triangle's
    neighbourhood (:func:`triangle_neighbourhoods`) from ``rest`` to X. Unlike
    :func:`flipped_triangles` this ignores any large rotation of a whole limb and counts only
    creases and folds. Triangles degenerate in either shape are not counted. ``rows``: test only
    these triangles (the mask is then (len(rows),))."""
    X = validation.vertices("result", X)
    rest = validation.vertices("rest", rest, len(X), reference="the result")
    f = validation.faces(faces, len(X))
    N = triangle_neighbourhoods(f, len(X)) if neighbourhoods is None else neighbourhoods
    R = neighbourhood_rotations(X, rest, N, rows)
    if rows is not None:
        f = f[rows]
    n_rest, ok_rest = face_normals(rest, f)
    n_x, ok_x = face_normals(X, f)
    carried = np.einsum("kij,kj->ki", R, n_rest)
    return ok_rest & ok_x & (np.einsum("ki,ki->k", carried, n_x) < 0.0)


def locally_inverted_triangles(X, rest, faces, neighbourhoods=None) -> int:
    """Number of locally inverted triangles of X against its rest shape (see
    :func:`locally_inverted_mask`); count the ground truth's own with the same call."""
    return int(np.count_nonzero(locally_inverted_mask(X, rest, faces, neighbourhoods)))


REGIONS = ("head", "torso", "arms", "hands", "legs", "feet")


def a_pose_regions(rest) -> np.ndarray:
    """Region index into :data:`REGIONS` per vertex of an upright body in an A-pose (Z up, arms
    along +-X, the Anny/MakeHuman rest pose), by position bands in units of the body height h:
    z = height above the lowest vertex / h, x = |distance from the median X| / h.
    head z > 0.85; arms 0.45 < z < 0.86 and x > 0.125 + 0.25 max(z - 0.8, 0) (the shoulder line);
    hands the arm's part with x > 0.22 beyond the wrist line 0.62 x - 0.78 z > -0.332;
    feet z < 0.045; legs the rest below z = 0.47; torso what is left. Separate small components
    (eyes, mouth) fall into the head by position."""
    P = validation.vertices("rest", rest)
    h = np.ptp(P[:, 2])
    z = (P[:, 2] - P[:, 2].min()) / (h if h > 0 else 1.0)
    x = np.abs(P[:, 0] - np.median(P[:, 0])) / (h if h > 0 else 1.0)
    r = np.full(len(P), REGIONS.index("torso"))
    r[z > 0.85] = REGIONS.index("head")
    arm = (z > 0.45) & (z < 0.86) & (x > 0.125 + 0.25 * np.clip(z - 0.8, 0.0, None))
    r[arm] = REGIONS.index("arms")
    r[arm & (x > 0.22) & (0.62 * x - 0.78 * z > 0.62 * 0.22 - 0.78 * 0.60)] = REGIONS.index("hands")
    r[(z <= 0.47) & ~arm] = REGIONS.index("legs")
    r[z < 0.045] = REGIONS.index("feet")
    return r


def error_by_region(per_vertex, regions, n_regions: int = len(REGIONS)) -> np.ndarray:
    """Mean of a per-vertex quantity per region label 0..n_regions-1 (NaN for an empty one)."""
    e = np.asarray(per_vertex, dtype=np.float64)
    r = np.asarray(regions)
    total = np.bincount(r, weights=e, minlength=n_regions)
    count = np.bincount(r, minlength=n_regions)
    return np.divide(total, count, out=np.full(n_regions, np.nan), where=count > 0)


def cotangent_laplacian(rest, faces):
    """Cotangent stiffness matrix L (V, V), positive semi-definite, and the lumped (barycentric)
    mass (V,): a third of the area of every incident triangle."""
    P = validation.vertices("rest", rest)
    f = validation.faces(faces, len(P))
    n = len(P)
    rows, cols, vals = [], [], []
    twice_area = np.linalg.norm(np.cross(P[f[:, 1]] - P[f[:, 0]], P[f[:, 2]] - P[f[:, 0]]), axis=1)
    ok = twice_area > 0
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        a, b = P[f[:, j]] - P[f[:, i]], P[f[:, k]] - P[f[:, i]]
        # cot of the angle at corner i weighs edge (j, k): cot = a.b / |a x b|.
        cot = np.divide(np.einsum("ki,ki->k", a, b), twice_area, out=np.zeros(len(f)), where=ok)
        w = 0.5 * cot
        rows += [f[:, j], f[:, k], f[:, j], f[:, k]]
        cols += [f[:, k], f[:, j], f[:, j], f[:, k]]
        vals += [-w, -w, w, w]
    L = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, n))
    mass = np.bincount(f.ravel(), weights=np.repeat(twice_area / 6.0, 3), minlength=n)
    return L, mass


def laplacian_modes(rest, faces, k: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """The k lowest eigenmodes of the cotangent Laplacian, L phi = lambda M phi with the lumped mass
    M (shift-invert just below 0), as (Phi (V, k) M-orthonormal, mass (V,)). Each connected
    component contributes one constant mode (lambda = 0). Vertices in no face get mass 0 and no
    weight in :func:`low_band_fraction`."""
    L, mass = cotangent_laplacian(rest, faces)
    used = mass > 0
    idx = np.flatnonzero(used)
    Lr, mr = L[idx][:, idx].tocsc(), mass[idx]
    Mr = sp.diags(mr).tocsc()
    # A shift a millionth of the mean diagonal ratio below 0: L - sigma M is positive definite.
    sigma = -1e-6 * float(np.mean(Lr.diagonal() / mr))
    _, vecs = eigsh(Lr, k=k, M=Mr, sigma=sigma, which="LM")
    Phi = np.zeros((len(mass), k))
    Phi[idx] = vecs
    # eigsh normalises to Phi^T M Phi = I already; renormalise against round-off.
    Phi /= np.sqrt(np.einsum("vk,v,vk->k", Phi, mass, Phi))
    return Phi, mass


def low_band_fraction(field, modes) -> float:
    """Fraction of the mass-weighted squared norm of a vector field (V, 3) (e.g. the error
    rigid_align(X, Y) - Y) that lies in the span of ``modes`` = :func:`laplacian_modes`:
    sum |Phi^T M E|^2 / sum_v m_v |E_v|^2, in [0, 1]."""
    Phi, mass = modes
    E = np.asarray(field, dtype=np.float64)
    total = float(np.einsum("v,vi,vi->", mass, E, E))
    if total == 0.0:
        return 0.0
    c = Phi.T @ (mass[:, None] * E)
    return float(np.sum(c * c) / total)
