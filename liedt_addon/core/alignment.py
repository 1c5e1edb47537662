# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Initial alignment of two rest shapes of any topology: one similarity (scale, rotation, shift).

Characters placed side by side, at different sizes or turned must correspond, so the alignment
normalises position and size (area-weighted surface centroid and RMS radius, which do not depend on
the resolution of the mesh) and tries several rotations: the identity (the common case of two
characters standing the same way) and the four proper rotations that map the source's principal
axes onto the target's (the sign of each axis is ambiguous). Each start is refined by scaled rigid
ICP on surface samples, closest points both ways, and the start with the lowest symmetric residual
wins; a start near the identity wins any near tie (``IDENTITY_TIE``), since an almost symmetric
body (front and back) could otherwise turn round on noise. Markers (pairs of vertices) with at least
three non-collinear pairs give the start directly, and take part in every ICP step with a heavy
weight.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .closest_point import ClosestPoints, triangle_normals
from .lie_group import corner_indices

# Surface samples per mesh in the ICP (strided over vertices and triangle centroids): 1000 chose
# the same starts and the same transfer errors on the tuning split as 2000, in half the time.
ICP_SAMPLES = 1000
# Steps of every start, then more steps for the starts within ``SURVIVOR_FACTOR`` of the best.
FIRST_STEPS, ICP_STEPS = 4, 12
SURVIVOR_FACTOR = 1.5
# Point-to-surface steps that finish the chosen start.
SURFACE_STEPS = 10
# Pairs farther than this many times the median pair distance are left out of a step (trimming).
ICP_TRIM = 3.0
# Residuals within this factor of the best count as a tie, which the start nearest the identity
# wins.
IDENTITY_TIE = 1.05
# A marker pair weighs as much as this share of all the surface samples together.
MARKER_SHARE = 0.25


class Similarity:
    """x -> scale R x + t (R a rotation, scale > 0)."""

    def __init__(self, scale: float, R: np.ndarray, t: np.ndarray):
        self.scale, self.R, self.t = float(scale), np.asarray(R, float), np.asarray(t, float)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.scale * (x @ self.R.T) + self.t

    def inverse(self) -> Similarity:
        """x -> R^T (x - t) / scale."""
        return Similarity(1.0 / self.scale, self.R.T, -(self.R.T @ self.t) / self.scale)

    def then(self, other: Similarity) -> Similarity:
        """other after self."""
        return Similarity(other.scale * self.scale, other.R @ self.R,
                          other.scale * (other.R @ self.t) + other.t)

    def as_tuple(self):
        return self.scale, self.R.copy(), self.t.copy()


def surface_samples(vertices: np.ndarray, faces: np.ndarray):
    """(points (n, 3), weights (n,)): the vertices, each with a third of its triangles' area, and
    the triangle centroids with the other two thirds; both resolution-independent integrals."""
    corners = corner_indices(faces)
    _, area = triangle_normals(vertices, faces)
    vertex_area = np.bincount(faces.ravel(), weights=np.repeat(area / 9.0, 3),
                              minlength=len(vertices))
    centroids = sum(vertices[c] for c in corners) / 3.0
    return (np.concatenate([vertices, centroids]),
            np.concatenate([vertex_area, area * (2.0 / 3.0)]))


def moments(points: np.ndarray, weights: np.ndarray):
    """(centroid (3,), RMS radius, principal axes (3, 3) as columns, largest variance first)."""
    w = weights / weights.sum()
    c = w @ points
    d = points - c
    cov = (d * w[:, None]).T @ d
    values, axes = np.linalg.eigh(cov)
    return c, float(np.sqrt(max(values.sum(), 0.0))), axes[:, ::-1]


def weighted_similarity(A: np.ndarray, B: np.ndarray, w: np.ndarray) -> Similarity:
    """The similarity minimising sum w |s R a + t - b|^2 (Umeyama, weighted; no reflection)."""
    w = w / w.sum()
    ca, cb = w @ A, w @ B
    A0, B0 = A - ca, B - cb
    H = (A0 * w[:, None]).T @ B0
    U, sv, Vt = np.linalg.svd(H)
    d = 1.0 if np.linalg.det(Vt.T @ U.T) >= 0 else -1.0
    D = np.diag([1.0, 1.0, d])
    R = Vt.T @ D @ U.T
    var = float(w @ (A0 * A0).sum(axis=1))
    s = float((sv[0] + sv[1] + d * sv[2]) / var) if var > 0 else 1.0
    return Similarity(s, R, cb - s * R @ ca)


def _strided(points, weights, n):
    step = max(1, len(points) // n)
    return points[::step], weights[::step] * step


def rotation_angle(R: np.ndarray) -> float:
    """Angle of a rotation matrix, radians."""
    return float(np.arccos(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)))


class Alignment:
    """The chosen similarity source -> target and its symmetric residual (mean distance of the
    samples to the other shape's samples, both ways, over the target's RMS radius)."""

    def __init__(self, similarity: Similarity, residual: float, candidates: list):
        self.similarity, self.residual, self.candidates = similarity, residual, candidates


def align(source_rest, source_faces, target_rest, target_faces, markers=None) -> Alignment:
    """Best similarity from the source rest onto the target rest (see the module docstring)."""
    sp_, sw = surface_samples(source_rest, source_faces)
    tp, tw = surface_samples(target_rest, target_faces)
    cs, rs, axes_s = moments(sp_, sw)
    ct, rt, axes_t = moments(tp, tw)
    sp_, sw = _strided(sp_, sw, ICP_SAMPLES)
    tp, tw = _strided(tp, tw, ICP_SAMPLES)
    sw, tw = sw / sw.sum(), tw / tw.sum()
    tree_t = cKDTree(tp)
    starts = []
    if markers is not None and len(markers) >= 3:
        a, b = source_rest[markers[:, 0]], target_rest[markers[:, 1]]
        if np.linalg.matrix_rank(a - a.mean(axis=0), tol=1e-9 * rs) >= 2:
            starts.append(weighted_similarity(a, b, np.ones(len(a))))
    if not starts:
        scale = rt / rs if rs > 0 else 1.0
        rotations = [np.eye(3)]
        for signs in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)):
            Rs = axes_s * np.array(signs, float)
            if np.linalg.det(Rs) * np.linalg.det(axes_t) < 0:
                Rs = Rs * np.array([1.0, 1.0, -1.0])
            rotations.append(axes_t @ Rs.T)
        starts = [Similarity(scale, R, ct - scale * R @ cs) for R in rotations]
    marker_pairs = None
    if markers is not None and len(markers):
        marker_pairs = (source_rest[markers[:, 0]], target_rest[markers[:, 1]])
    def run(sim, steps):
        for _ in range(steps):
            sim, residual = _icp_step(sim, sp_, sw, tp, tw, tree_t, marker_pairs)
        return residual / rt if rt > 0 else residual, sim

    results = [run(start, FIRST_STEPS) for start in starts]
    best = min(r for r, _ in results)
    results = [run(s, ICP_STEPS - FIRST_STEPS) if r <= SURVIVOR_FACTOR * best else (r, s)
               for r, s in results]
    best = min(r for r, _ in results)
    tied = [(rotation_angle(s.R), r, s) for r, s in results if r <= IDENTITY_TIE * best]
    _, residual, sim = min(tied, key=lambda x: x[0])
    # Point-to-surface steps from the chosen start: samples of different densities bias the
    # point-to-point pairs (a mesh and its subdivision converge 0.25% too small), exact closest
    # points do not (identical surfaces are a fixed point).
    source_surface = ClosestPoints(source_rest, source_faces)
    target_surface = ClosestPoints(target_rest, target_faces)
    s_vert, t_vert = (v[_strided_index(len(v), ICP_SAMPLES)] for v in (source_rest, target_rest))
    for _ in range(SURFACE_STEPS):
        forward = target_surface.query(sim(s_vert))[2]
        back = (t_vert - sim.t) @ sim.R / sim.scale
        reverse = source_surface.query(back)[2]
        sim = weighted_similarity(np.concatenate([s_vert, reverse]),
                                  np.concatenate([forward, t_vert]),
                                  np.ones(len(s_vert) + len(t_vert)))
    return Alignment(sim, residual, results)


def _strided_index(n: int, most: int) -> np.ndarray:
    return np.arange(0, n, max(1, -(-n // most)))


def _icp_step(sim: Similarity, sp_, sw, tp, tw, tree_t, markers):
    """One scaled-ICP step from ``sim``: closest samples both ways, trimmed, weighted Umeyama.
    Returns (new similarity, symmetric mean distance before the step)."""
    moved = sim(sp_)
    d_f, j_f = tree_t.query(moved)
    d_r, j_r = cKDTree(moved).query(tp)
    residual = 0.5 * (float(sw @ d_f) + float(tw @ d_r))
    keep_f = d_f <= ICP_TRIM * np.median(d_f)
    keep_r = d_r <= ICP_TRIM * np.median(d_r)
    A = [sp_[keep_f], sp_[j_r[keep_r]]]
    B = [tp[j_f[keep_f]], tp[keep_r]]
    W = [sw[keep_f], tw[keep_r]]
    if markers is not None:
        A.append(markers[0])
        B.append(markers[1])
        W.append(np.full(len(markers[0]), 2.0 * MARKER_SHARE / len(markers[0])))
    return weighted_similarity(np.concatenate(A), np.concatenate(B), np.concatenate(W)), residual
