# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Non-rigid fit of one surface onto another of any topology: the source vertices move onto the
target surface, smoothly.

Energy over the displacement D (V, 3) of the source vertices from their aligned start Y0, as in
non-rigid ICP (Amberg et al. 2007) and Sumner & Popovic 2004 section 5 (closest points and a
smoothness term, iterated while the smoothness is relaxed):

    alpha D^T B D                                    bending energy of the displacement
  + sum_i m_i |y_i - c_i|^2                          forward: source vertices to their closest
                                                     target points c_i
  + sum_j n_j |sum_b beta_jb y_b - z_j|^2            reverse: target vertices z_j to their closest
                                                     points on the fitted source surface
  + markers, heavy; guides, light (automatic pairs: ``correspondence``, ``landmarks``); and a
    tiny tether to the last iterate (keeps loose vertices determined)

B = A0 L M^-1 L (``bilaplacian``: cotangent L with cotangents clamped to [0, COT_MAX], lumped
mass M, total area A0) is zero for constant and small for locally affine displacements, so a limb
may turn and stretch but not crumple; m and n are the vertex areas of the two surfaces as shares
of their totals. Every term is an integral over a surface, so the weights mean the same at any
resolution, and alpha is scale-free. Pairs whose normals disagree by more than
``MAX_NORMAL_ANGLE`` or whose distance exceeds ``TRIM`` times the median are left out of a step
(a thigh does not pull onto the other thigh, a piece the other mesh lacks does not pull at all).
The closest-point terms are point-to-point, so the three coordinates decouple: one sparse
factorisation per step, three right-hand sides. Sources above ``FIT_NODES`` vertices are fitted
through a displacement field on about that many nodes (``node_interpolation``), so the system
stays small at any resolution. Measured on the tuning split (docs/cross-topology.md): a membrane
(Dirichlet) smoothness, an affine pre-fit and one step per stiffness level were each worse.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from . import factorisations
from .closest_point import ClosestPoints, vertex_normals
from .lie_group import corner_indices

# Stiffness schedule (dimensionless: membrane energy against mean squared distance), from stiff to
# soft, one closest-point step each. Chosen on the tuning split (bench/cross_topology_core.py).
STIFFNESS = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6)
MAX_NORMAL_ANGLE = 60.0
TRIM = 4.0
COT_MAX = 1e3
# Weight of a marker pair against the whole forward term (which weighs 1 in all).
MARKER_WEIGHT = 1.0
TETHER = 1e-6
STEPS_PER_LEVEL = 3
# The last steps go without the guides: the closest points alone settle the surface the guides
# held (with the guides to the end, the target's vertices re-sampled on the fitted source made
# 179 folded triangles instead of 37 on the test pair, and rigid motions lost exactness).
GUIDE_FREE_STEPS = 3
# Closest-point queries per direction and step (strided samples of each mesh).
FIT_SAMPLES = 3000
# Sources with more vertices than this are fitted through a displacement field on about this many
# nodes (``node_interpolation``): the system stays small whatever the source's resolution.
FIT_NODES = 2000
NODE_NEIGHBOURS = 4
# Approximate nearest neighbours for the fit's candidates (each within 1.5x the k-th distance).
CANDIDATE_EPS = 0.5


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
    return np.bincount(faces.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(vertices))


def barycentric_rows(triangles: np.ndarray, bary: np.ndarray, faces: np.ndarray, n_cols: int,
                     weights: np.ndarray | None = None) -> sp.csr_matrix:
    """(n, n_cols) rows: each point as the barycentric combination of its triangle's vertices."""
    n = len(triangles)
    data = bary if weights is None else bary * weights[:, None]
    return sp.csr_matrix((data.ravel(), (np.repeat(np.arange(n), 3), faces[triangles].ravel())),
                         shape=(n, n_cols))


def _strided(n: int, most: int) -> np.ndarray:
    return np.arange(0, n, max(1, -(-n // most)))


def bilaplacian(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """A0 L M^-1 L: the bending energy of a displacement field (L cotangent, M lumped vertex
    areas, A0 the total area, which makes it scale-free), zero for constant fields and small for
    locally affine ones: a limb may turn and stretch, not crumple."""
    L = cotangent_laplacian(vertices, faces)
    mass = vertex_areas(vertices, faces)
    area = mass.sum()
    inv = 1.0 / np.maximum(mass, 1e-12 * area / len(vertices))
    return (area * (L @ sp.diags(inv) @ L)).tocsr()


def node_interpolation(vertices: np.ndarray, faces: np.ndarray, most: int):
    """(V, m) CSR rows summing to 1 that interpolate a displacement field from m <= about ``most``
    nodes (one vertex per cell of a grid sized for that many over the surface), each vertex from
    its ``NODE_NEIGHBOURS`` nearest nodes with weights (1 - d / d_next)^2 as in embedded
    deformation (Sumner et al. 2007); None when the mesh has no more vertices than that (every
    vertex is a node)."""
    n = len(vertices)
    if n <= most:
        return None
    area = vertex_areas(vertices, faces).sum()
    cell = np.sqrt(area / most)
    _, first = np.unique(np.floor(vertices / cell).astype(np.int64), axis=0, return_index=True)
    nodes = np.sort(first)
    k = min(NODE_NEIGHBOURS, len(nodes) - 1)
    d, j = cKDTree(vertices[nodes]).query(vertices, k=k + 1)
    w = (1.0 - d[:, :k] / np.maximum(d[:, k:], np.finfo(float).tiny)) ** 2
    w[w.sum(axis=1) == 0, 0] = 1.0
    w /= w.sum(axis=1, keepdims=True)
    return sp.csr_matrix((w.ravel(), (np.repeat(np.arange(n), k), j[:, :k].ravel())),
                         shape=(n, len(nodes)))


class FitResult:
    def __init__(self, fitted: np.ndarray, steps: int):
        self.fitted, self.steps = fitted, steps


def fit(start: np.ndarray, source_faces: np.ndarray, target: ClosestPoints,
        target_vertices: np.ndarray, target_faces: np.ndarray, markers=None,
        stiffness=None, progress=None, guides=None) -> FitResult:
    """Fitted source vertices (V, 3), from their aligned positions ``start`` onto the surface
    ``target`` (see the module docstring). ``markers``: (source vertex, target vertex) pairs.
    ``guides``: (source vertices (k,), their goals (k, 3), weights (k,)), soft pairs held at
    every step (the automatic landmarks of the correspondence)."""
    stiffness = STIFFNESS if stiffness is None else stiffness
    n = len(start)
    smooth = bilaplacian(start, source_faces)
    W = node_interpolation(start, source_faces, FIT_NODES)
    if W is not None:
        smooth = (W.T @ smooth @ W).tocsr()
    m = smooth.shape[0]

    def on_nodes(rows):  # rows of vertex weights (k, n) -> (k, m)
        return rows if W is None else rows @ W

    target_mass = vertex_areas(target_vertices, target_faces)
    target_mass /= max(target_mass.sum(), np.finfo(float).tiny)
    target_normals = vertex_normals(target_vertices, target_faces)
    # Queries on strided subsets: the smoothness carries the fit to the other vertices.
    fwd = _strided(n, FIT_SAMPLES)
    rev = _strided(len(target_vertices), FIT_SAMPLES)
    z, z_normals = target_vertices[rev], target_normals[rev]
    z_mass = target_mass[rev] / max(target_mass[rev].sum(), np.finfo(float).tiny)
    Fw = on_nodes(sp.csr_matrix((np.ones(len(fwd)), (np.arange(len(fwd)), fwd)),
                                shape=(len(fwd), n)))
    marker_rows = None
    if markers is not None and len(markers):
        rows = sp.csr_matrix((np.ones(len(markers)), (np.arange(len(markers)), markers[:, 0])),
                             shape=(len(markers), n))
        marker_rows = (on_nodes(rows), np.full(len(markers), MARKER_WEIGHT / len(markers)),
                       target_vertices[markers[:, 1]] - start[markers[:, 0]])
    guide_rows = None
    if guides is not None and len(guides[0]):
        g_src, g_goal, g_weight = guides
        rows = sp.csr_matrix((np.ones(len(g_src)), (np.arange(len(g_src)), g_src)),
                             shape=(len(g_src), n))
        guide_rows = (on_nodes(rows), g_weight, g_goal - start[g_src])
    x = np.zeros((m, 3))
    Y = start.copy()
    levels = [a for a in stiffness for _ in range(STEPS_PER_LEVEL)]
    cand_f = cand_r = None
    for step, alpha in enumerate(levels):
        if progress is not None:
            progress(step / len(levels))
        # One pass over the fitted triangles for the closest points, the masses and the normals.
        fitted = ClosestPoints(Y, source_faces)
        mass = fitted.vertex_areas()[fwd]
        mass /= max(mass.sum(), np.finfo(float).tiny)
        normals = fitted.vertex_normals()[fwd]
        if step % STEPS_PER_LEVEL == 0:
            # Candidate triangles once per level (approximate nearest centroids); the level's
            # other steps, which move the surface less, project onto the same candidates.
            cand_f = target.nearest_triangles(Y[fwd], CANDIDATE_EPS)
            cand_r = fitted.nearest_triangles(z, CANDIDATE_EPS)
        # Forward: source vertices to the target surface.
        _, _, c, d_f, ok_f = target.query(Y[fwd], normals, MAX_NORMAL_ANGLE, candidates=cand_f)
        keep_f = ok_f & (d_f <= TRIM * np.median(d_f[ok_f]) if ok_f.any() else ok_f)
        wf = np.where(keep_f, mass, 0.0)
        # Reverse: target vertices to the fitted source surface.
        tri, bary, _, d_r, ok_r = fitted.query(z, z_normals, MAX_NORMAL_ANGLE, candidates=cand_r)
        keep_r = ok_r & (d_r <= TRIM * np.median(d_r[ok_r]) if ok_r.any() else ok_r)
        wr = np.where(keep_r, z_mass, 0.0)
        R = barycentric_rows(tri, bary, source_faces, n)
        Rw = on_nodes(R)
        blocks = [(Fw, wf, c - start[fwd]), (Rw, wr, z - R @ start)]
        if marker_rows is not None:
            blocks.append(marker_rows)
        if guide_rows is not None and step < len(levels) - GUIDE_FREE_STEPS:
            blocks.append(guide_rows)
        A = alpha * smooth + TETHER / m * sp.identity(m)
        b = TETHER / m * x
        for rows, w, goal in blocks:
            Rt = (rows.T @ sp.diags(w)).tocsr()
            A = A + Rt @ rows
            b = b + Rt @ goal
        factor = factorisations.factorise(sp.csc_matrix(A),
                                          factorisations.choose_factorisation(m, False))
        x = np.asarray(factor.solve(np.asfortranarray(b)))
        Y = start + (x if W is None else W @ x)
    return FitResult(Y, len(levels))
