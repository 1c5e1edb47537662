# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Closest points on a triangle mesh: KD-tree candidates, then an exact point-triangle projection.

Blender's BVH is not available to the bpy-free core, and SciPy has no point-to-mesh query, so a
query takes the ``CANDIDATES`` triangles whose centroids are nearest (``scipy.spatial.cKDTree``)
and projects the point exactly onto each (Ericson, *Real-Time Collision Detection* 5.1.5,
vectorised), keeping the nearest. On meshes whose triangles are of similar size near the query the
true closest triangle is among them; a long sliver whose centroid is far can be missed, which costs
a slightly farther point, never a wrong one (every answer is a true point of the surface).

Normal compatibility: with ``normals`` (one unit vector per query point) a candidate whose face
normal points more than ``max_angle`` away is passed over while a compatible one exists, so a point
on the inside of a thigh does not snap onto the other thigh; a point with no compatible candidate
keeps its nearest (``compatible`` False reports it).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from .lie_group import corner_indices, dot

# Triangles whose centroids are nearest, projected exactly per query point.
CANDIDATES = 8


def triangle_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unit normals (N, 3), areas (N,)); degenerate triangles get a zero normal and area 0."""
    a, b, c = (vertices[i] for i in corner_indices(faces))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1)
    return np.divide(n, length[:, None], out=np.zeros_like(n), where=length[:, None] > 0), \
        0.5 * length


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3); a vertex in no triangle with area gets zero."""
    return _summed_normals(*triangle_normals(vertices, faces), faces, len(vertices))


def _summed_normals(fn, area, faces, n_vertices) -> np.ndarray:
    weighted = fn * area[:, None]
    flat = faces.ravel()
    n = np.stack([np.bincount(flat, weights=np.repeat(weighted[:, j], 3),
                              minlength=n_vertices) for j in range(3)], axis=1)
    length = np.linalg.norm(n, axis=1)
    return np.divide(n, length[:, None], out=np.zeros_like(n), where=length[:, None] > 0)


def project_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Barycentric coordinates (u, v, w), each (m,), of the point of each triangle (a, b, c)
    nearest to p, all given component-first (3, m); degenerate triangles give their nearest
    vertex or edge point, never NaN."""
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2, d3, d4, d5, d6 = (dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp),
                              dot(ac, cp))
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2

    def ratio(num, den):
        return np.divide(num, den, out=np.zeros_like(num), where=den != 0)

    # Inside the face first; then Ericson's regions in reverse order of his tests, so that the
    # earlier tests (vertex regions first) win where several hold.
    den = va + vb + vc
    v, w = ratio(vb, den), ratio(vc, den)
    e43, e56 = d4 - d3, d5 - d6
    m = (va <= 0) & (e43 >= 0) & (e56 >= 0)                      # edge BC
    if m.any():
        t = ratio(e43, e43 + e56)
        v, w = np.where(m, 1.0 - t, v), np.where(m, t, w)
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)                         # edge AC
    if m.any():
        v, w = np.where(m, 0.0, v), np.where(m, ratio(d2, d2 - d6), w)
    m = (d6 >= 0) & (d5 <= d6)                                    # corner C
    v, w = np.where(m, 0.0, v), np.where(m, 1.0, w)
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)                         # edge AB
    if m.any():
        v, w = np.where(m, ratio(d1, d1 - d3), v), np.where(m, 0.0, w)
    m = (d3 >= 0) & (d4 <= d3)                                    # corner B
    v, w = np.where(m, 1.0, v), np.where(m, 0.0, w)
    m = (d1 <= 0) & (d2 <= 0)                                     # corner A
    v, w = np.where(m, 0.0, v), np.where(m, 0.0, w)
    return 1.0 - v - w, v, w


class ClosestPoints:
    """Closest-point queries onto one triangle mesh (vertices (V, 3), faces (N, 3)); build once per
    surface position (the fit rebuilds it as the fitted surface moves)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, candidates: int = CANDIDATES):
        self.vertices, self.faces = vertices, faces
        self._corners = corner_indices(faces)
        self.normals, self.areas = triangle_normals(vertices, faces)
        self.centroids = sum(vertices[c] for c in self._corners) / 3.0
        self._P = np.ascontiguousarray(vertices.T)
        self.candidates = min(candidates, len(faces))

    def vertex_normals(self) -> np.ndarray:
        """:func:`vertex_normals` of this surface, from the triangle normals it holds."""
        return _summed_normals(self.normals, self.areas, self.faces, len(self.vertices))

    def vertex_areas(self) -> np.ndarray:
        """(V,) a third of the area of each vertex's triangles."""
        return np.bincount(self.faces.ravel(), weights=np.repeat(self.areas / 3.0, 3),
                           minlength=len(self.vertices))

    @cached_property
    def tree(self) -> cKDTree:
        """KD-tree of the triangle centroids, built on first use (unbalanced: a quarter of the
        build time of a balanced one, queries as fast)."""
        return cKDTree(self.centroids, balanced_tree=False, compact_nodes=False)

    def nearest_triangles(self, points: np.ndarray, eps: float = 0.0) -> np.ndarray:
        """Candidate triangles (n, candidates) of each point: nearest centroids (``eps`` > 0:
        approximately, each within 1 + eps of the true k-th distance; half the time)."""
        _, cand = self.tree.query(points, k=self.candidates, eps=eps)
        return cand.reshape(len(points), self.candidates)

    def query(self, points: np.ndarray, normals: np.ndarray | None = None,
              max_angle: float = 90.0, penalty: float = np.inf, candidates=None):
        """(triangle (n,), barycentric (n, 3), closest point (n, 3), distance (n,), compatible
        (n,)) for query points (n, 3); see the module docstring for ``normals``/``max_angle``.
        ``penalty``: a length added to the distance of incompatible candidates when they are
        ranked (inf: passed over while a compatible one exists), so a point lying on the surface
        keeps its own triangle at a sharp fold. ``candidates``: (n, k) triangles to project on
        (from :meth:`nearest_triangles`, possibly of an earlier position of this mesh's
        vertices); by default this mesh's nearest ones."""
        if candidates is None:
            candidates = self.nearest_triangles(points)
        n, k = candidates.shape
        cand = candidates.ravel()
        a, b, c = (np.take(self._P, np.take(ci, cand), axis=1) for ci in self._corners)
        p = np.repeat(np.ascontiguousarray(points.T), k, axis=1)
        u, v, w = project_on_triangles(p, a, b, c)
        closest = u * a + v * b + w * c
        diff = closest - p
        d2 = dot(diff, diff).reshape(n, k)
        compatible = np.ones(n, dtype=bool)
        score = d2
        if normals is not None:
            ok = (np.einsum("ij,ij->i", self.normals[cand], np.repeat(normals, k, axis=0))
                  >= np.cos(np.radians(max_angle))).reshape(n, k)
            compatible = ok.any(axis=1)
            worse = np.inf if np.isinf(penalty) else (np.sqrt(d2) + penalty) ** 2
            score = np.where(ok | ~compatible[:, None], d2, worse)
        best = np.argmin(score, axis=1)
        flat = np.arange(n) * k + best
        # Round-off can leave a coordinate at -1e-17: the weights of a map stay non-negative.
        bary = np.maximum(np.stack([u[flat], v[flat], w[flat]], axis=1), 0.0)
        bary /= bary.sum(axis=1, keepdims=True)
        return (cand[flat], bary, np.ascontiguousarray(closest[:, flat].T),
                np.sqrt(d2.ravel()[flat]), compatible)
