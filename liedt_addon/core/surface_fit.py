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
STIFFNESS = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5)
MAX_NORMAL_ANGLE = 60.0
TRIM = 4.0
COT_MAX = 1e3
# Weight of a marker pair against the whole forward term (which weighs 1 in all).
MARKER_WEIGHT = 1.0
TETHER = 1e-6
DEBUG = False
SMOOTHNESS = "bilaplacian"
STEPS_PER_LEVEL = 3
FIT_SAMPLES = 3000
AFFINE_STEPS = 0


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


def _strided(n: int, most: int) -> np.ndarray:
    return np.arange(0, n, max(1, -(-n // most)))


def _affine_fit(A: np.ndarray, B: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(4, 3): rows 0-2 the linear part M (as M^T... applied as x @ M^T), row 3 the shift,
    minimising sum w |M a + t - b|^2."""
    H = np.concatenate([A, np.ones((len(A), 1))], axis=1)
    Hw = H * w[:, None]
    sol = np.linalg.lstsq(Hw.T @ H, Hw.T @ B, rcond=None)[0]   # (4, 3): [M^T; t]
    return np.concatenate([sol[:3].T, sol[3:]])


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
    if SMOOTHNESS == "bilaplacian":
        mass0 = vertex_areas(start, source_faces)
        area0 = mass0.sum()
        inv = 1.0 / np.maximum(mass0, 1e-12 * area0 / n)
        L = (area0 * (L @ sp.diags(inv) @ L)).tocsr()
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
    # Queries on strided subsets: the smoothness carries the fit to the other vertices.
    fwd = _strided(n, FIT_SAMPLES)
    rev = _strided(len(target_vertices), FIT_SAMPLES)
    z, z_normals = target_vertices[rev], target_normals[rev]
    z_mass = target_mass[rev] / max(target_mass[rev].sum(), np.finfo(float).tiny)
    reference = start
    levels = [None] * AFFINE_STEPS + [a for a in stiffness for _ in range(STEPS_PER_LEVEL)]
    for step, alpha in enumerate(levels):
        if progress is not None:
            progress(step / len(levels))
        mass = vertex_areas(Y, source_faces)[fwd]
        mass /= max(mass.sum(), np.finfo(float).tiny)
        normals = vertex_normals(Y, source_faces)[fwd]
        # Forward: source vertices to the target surface.
        _, _, c, d_f, ok_f = target.query(Y[fwd], normals, MAX_NORMAL_ANGLE)
        keep_f = ok_f & (d_f <= TRIM * np.median(d_f[ok_f]) if ok_f.any() else ok_f)
        wf = np.where(keep_f, mass, 0.0)
        # Reverse: target vertices to the fitted source surface.
        fitted = ClosestPoints(Y, source_faces)
        tri, bary, _, d_r, ok_r = fitted.query(z, z_normals, MAX_NORMAL_ANGLE)
        keep_r = ok_r & (d_r <= TRIM * np.median(d_r[ok_r]) if ok_r.any() else ok_r)
        wr = np.where(keep_r, z_mass, 0.0)
        if DEBUG:
            print(f"step {step} alpha {alpha}: fwd {1000 * mass @ d_f:.2f} mm kept "
                  f"{keep_f.mean():.3f} rev {1000 * z_mass @ d_r:.2f} mm kept "
                  f"{keep_r.mean():.3f}")
        R = barycentric_rows(tri, bary, source_faces, n)
        if alpha is None:
            # An affine step: the whole source by the best affine map of the pairs both ways.
            src_pts = np.concatenate([Y[fwd], R @ Y])
            dst_pts = np.concatenate([c, z])
            w = np.concatenate([wf, wr])
            Aff = _affine_fit(src_pts, dst_pts, w)
            Y = Y @ Aff[:3].T + Aff[3]
            reference = Y.copy()
            continue
        F = sp.csr_matrix((wf, (np.arange(len(fwd)), fwd)), shape=(len(fwd), n))
        RtW = (R.T @ sp.diags(wr)).tocsr()
        tether = TETHER / n
        A = alpha * L + sp.diags(tether + np.bincount(fwd, weights=wf, minlength=n)) + RtW @ R
        b = alpha * (L @ reference) + F.T @ c + RtW @ z + tether * Y
        if marker_rows is not None:
            M, goal, idx = marker_rows
            A = A + M
            np.add.at(b, idx, (MARKER_WEIGHT / len(idx)) * goal)
        A = sp.csc_matrix(A)
        factor = least_squares.factorise(A, least_squares.choose_factorisation(n, False))
        Y = np.asarray(factor.solve(np.asfortranarray(b)))
    return FitResult(Y, len(stiffness))
