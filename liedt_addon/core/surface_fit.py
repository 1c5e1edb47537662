"""Non-rigid fit of one surface onto another of any topology: the source vertices move onto the
target surface, smoothly.

Energy over the fitted source vertex positions Y (V, 3), given their aligned start Y0, as in
non-rigid ICP (Amberg et al. 2007) and Sumner & Popovic 2004 section 5 (closest points and a
smoothness term, iterated while the smoothness is relaxed):

    alpha (Y - Y0)^T L (Y - Y0)                         membrane energy of the displacement
  + sum_i m_i |y_i - c_i|^2                             forward: each source vertex to its closest
                                                        target point c_i
  + sum_j n_j |sum_b beta_jb y_b - z_j|^2               reverse: each target vertex z_j to its
                                                        closest point on the fitted source surface
  + markers, heavy, and a tiny tether to the last iterate (keeps loose vertices determined)

L is the cotangent Laplacian of the source rest (cotangents clamped to [0, COT_MAX]: a proper
M-matrix, robust to slivers), m and n the vertex areas of the two surfaces as shares of
their totals: every term is an integral over a surface, so the weights mean the same at any
resolution. Pairs whose normals disagree by more than ``MAX_NORMAL_ANGLE`` or whose distance exceeds
``TRIM`` times the median are left out of a step (a thigh does not pull onto the other thigh, a
piece the other mesh lacks does not pull at all). Both closest-point terms are point-to-point and
the unknowns' three coordinates decouple: one sparse factorisation per step, three right-hand
sides.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from . import least_squares
from .closest_point import ClosestPoints, vertex_normals
from .lie_group import corner_indices

# Stiffness schedule (dimensionless: membrane energy against mean squared distance), from stiff to
# soft, one closest-point step each. Chosen on the tuning split (bench/cross_topology_core.py).
STIFFNESS = (30.0, 10.0, 3.0, 1.0, 0.3, 0.1)
MAX_NORMAL_ANGLE = 60.0
TRIM = 4.0
COT_MAX = 1e3
# Weight of a marker pair against the whole forward term (which weighs 1 in all).
MARKER_WEIGHT = 1.0
TETHER = 1e-6
DEBUG = False


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Symmetric positive semi-definite (V, V) cotangent Laplacian, cotangents clamped to
    [0, COT_MAX]; degenerate triangles add nothing."""
    corners = corner_indices(faces)
    n = len(vertices)
    rows, cols, vals = [], [], []
    for i in range(3):
        a, b, c = corners[i], corners[(i + 1) % 3], corners[(i + 2) % 3]
        u, v = vertices[b] - vertices[a], vertices[c] - vertices[a]
        cross = np.linalg.norm(np.cross(u, v), axis=1)
        dotp = (u * v).sum(axis=1)
        cot = np.divide(dotp, cross, out=np.zeros_like(dotp), where=cross > 0)
        w = 0.5 * np.clip(cot, 0.0, COT_MAX)
        rows += [b, c]
        cols += [c, b]
        vals += [-w, -w]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    W = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    return (W - sp.diags(np.asarray(W.sum(axis=1)).ravel())).tocsr()


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """A third of the area of each vertex's triangles."""
    corners = corner_indices(faces)
    a, b, c = (vertices[i] for i in corners)
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    out = np.zeros(len(vertices))
    for ci in corners:
        np.add.at(out, ci, area / 3.0)
    return out


def barycentric_rows(triangles: np.ndarray, bary: np.ndarray, faces: np.ndarray, n_cols: int,
                     weights: np.ndarray | None = None) -> sp.csr_matrix:
    """(n, n_cols) rows: each point as the barycentric combination of its triangle's vertices."""
    n = len(triangles)
    data = bary if weights is None else bary * weights[:, None]
    return sp.csr_matrix((data.ravel(), (np.repeat(np.arange(n), 3), faces[triangles].ravel())),
                         shape=(n, n_cols))


class FitResult:
    def __init__(self, fitted: np.ndarray, steps: int):
        self.fitted, self.steps = fitted, steps


def fit(start: np.ndarray, source_faces: np.ndarray, target: ClosestPoints,
        target_vertices: np.ndarray, target_faces: np.ndarray, markers=None,
        stiffness=None, progress=None) -> FitResult:
    """Fitted source vertices (V, 3), from their aligned positions ``start`` onto the surface
    ``target`` (see the module docstring). ``markers``: (source vertex, target vertex) pairs."""
    stiffness = STIFFNESS if stiffness is None else stiffness
    n = len(start)
    L = cotangent_laplacian(start, source_faces)
    target_mass = vertex_areas(target_vertices, target_faces)
    target_mass /= max(target_mass.sum(), np.finfo(float).tiny)
    target_normals = vertex_normals(target_vertices, target_faces)
    Y = start.copy()
    marker_rows = None
    if markers is not None and len(markers):
        m = len(markers)
        marker_rows = (sp.csr_matrix((np.full(m, MARKER_WEIGHT / m), (markers[:, 0],
                                      markers[:, 0])), shape=(n, n)),
                       target_vertices[markers[:, 1]], markers[:, 0])
    for step, alpha in enumerate(stiffness):
        if progress is not None:
            progress(step / len(stiffness))
        mass = vertex_areas(Y, source_faces)
        mass /= max(mass.sum(), np.finfo(float).tiny)
        normals = vertex_normals(Y, source_faces)
        # Forward: source vertices to the target surface.
        _, _, c, d_f, ok_f = target.query(Y, normals, MAX_NORMAL_ANGLE)
        keep_f = ok_f & (d_f <= TRIM * np.median(d_f[ok_f]) if ok_f.any() else ok_f)
        wf = np.where(keep_f, mass, 0.0)
        # Reverse: target vertices to the fitted source surface.
        fitted = ClosestPoints(Y, source_faces)
        tri, bary, _, d_r, ok_r = fitted.query(target_vertices, target_normals, MAX_NORMAL_ANGLE)
        keep_r = ok_r & (d_r <= TRIM * np.median(d_r[ok_r]) if ok_r.any() else ok_r)
        wr = np.where(keep_r, target_mass, 0.0)
        if DEBUG:
            print(f"step {step} alpha {alpha}: fwd {1000 * mass @ d_f:.2f} mm kept "
                  f"{keep_f.mean():.3f} rev {1000 * target_mass @ d_r:.2f} mm kept "
                  f"{keep_r.mean():.3f}")
        R = barycentric_rows(tri, bary, source_faces, n)
        RtW = (R.T @ sp.diags(wr)).tocsr()
        tether = TETHER / n
        A = alpha * L + sp.diags(wf + tether) + RtW @ R
        b = alpha * (L @ start) + wf[:, None] * c + RtW @ target_vertices + tether * Y
        if marker_rows is not None:
            M, goal, idx = marker_rows
            A = A + M
            np.add.at(b, idx, (MARKER_WEIGHT / len(idx)) * goal)
        A = sp.csc_matrix(A)
        factor = least_squares.factorise(A, least_squares.choose_factorisation(n, False))
        Y = np.asarray(factor.solve(np.asfortranarray(b)))
    return FitResult(Y, len(stiffness))
