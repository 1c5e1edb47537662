# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Seams: target vertices that coincide at rest (a mesh split along edges) solved as one surface.

Every glTF import and most FBX imports split vertices at UV seams and hard edges: two or more
vertices at the same rest position, not connected. The least-squares solve saw each side of such a
seam as a separate piece, solved and placed apart, and the seam opened (up to 15 mm on the Anny
body). Here each group of coincident vertices keeps one unknown, its representative (the group's
lowest index), and every other member (a duplicate) is tied to it at a per-pose offset:

    x_dup = x_rep + c,   c = (t_dup - t_rep) + s * scale * ((p_dup - p_rep) - (q_dup - q_rep))

with t the target rest, q and p the source rest and pose read at the target's vertices (the same
vertices on a shared mesh; through the vertex map of a correspondence), s the pair's strength and
``scale`` the target/source size ratio. At a real seam both sides are one point of the source, so
c = 0 and the seam stays shut (exactly: both sides are the same unknown); where the source pulls
coincident vertices apart (a closed mouth modelled with separate lips, opened by the pose) the
target's follow by what the source does between them. This is the limit of a stiff spring
w |x_dup - x_rep - c|^2 for w -> infinity, solved exactly by a change of variables
x = P y + c (P copies each representative's unknown to its duplicates): the normal matrix is
P^T A P, the welded mesh's own (assembled by giving a duplicate its representative's index: a
fixed matrix, factorised once per target, and no stiffness to choose or to spoil its conditioning),
and the right-hand side is P^T B (T - G c): the target edges of the few triangles that touch a
duplicate, less the edges of the offsets. A pose whose offsets are all zero changes nothing else.
A mesh without coincident vertices never reaches any of this (``find`` returns None).

The groups also join the pieces into one component for the anchors and the placement
(``placement.mesh_components``), and the joint weights' smoothing and the crease repair's
neighbourhoods read the welded faces (``welded_faces``), so a split mesh is solved as its unsplit
original is.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

# Vertices closer than this times the rest's bounding-box diagonal are one point (2 um on a 2 m
# body). The duplicates of an edge split are bit-identical copies; the tolerance only absorbs a
# few float32 rounding steps of an exporter that wrote them through different transforms (a
# float32 ulp at 1 m is 6e-8 m), far below any modelled detail (Blender's Merge by Distance
# defaults to 0.1 mm). Vertices merged by mistake would still follow what the source does
# between them (their offset c), never be glued against the source.
SEAM_TOLERANCE = 1e-6
# Relative motions of two duplicates below this times the source's size are round-off, not motion.
NOISE = 1e-12
# Projections within the tolerance of this many others make the search a KD-tree's instead.
_MAX_CROWD = 32
# The direction the search sorts along (``coincident``): (1, phi, phi^2), normalised.
_OBLIQUE = np.array([1.0, 1.618033988749895, 2.618033988749895]) / 3.2360679774997894


def coincident(rest: np.ndarray, tolerance: float = SEAM_TOLERANCE):
    """(duplicates, representatives) (both (D,) int64) of the groups of vertices of ``rest``
    within ``tolerance`` times its bounding-box diagonal of each other (chained: a group is a
    connected set of such pairs), each duplicate with its group's lowest index; None when no two
    vertices coincide. Non-finite vertices take part in no group."""
    idx = None
    pts = rest
    if not np.isfinite(rest).all():
        idx = np.flatnonzero(np.isfinite(rest).all(axis=1))
        pts = rest[idx]
    if len(pts) < 2:
        return None
    by_axis = np.ascontiguousarray(pts.T)  # (3, V): its reductions are 10x faster than (V, 3)'s
    radius = tolerance * float(np.linalg.norm(by_axis.max(axis=1) - by_axis.min(axis=1)))
    # Points within ``radius`` of each other are within it along any direction: in the order of
    # their projections, every pair k places apart whose projections are within ``radius`` is a
    # candidate (k = 1, 2, ... until none is), checked in 3D. A mesh costs one sort and a few
    # passes (measured on the 13.7k-vertex body: 1.0 ms, against 8 ms for a KD-tree's pairs).
    # The direction is oblique: a mirror-symmetric mesh's plane of symmetry (its vertices share
    # x = 0) is not a crowd of candidates.
    proj = _OBLIQUE @ by_axis
    order = np.argsort(proj, kind="stable")
    ordered = proj[order]
    found = []
    for k in range(1, len(order)):
        near = np.flatnonzero(ordered[k:] - ordered[:-k] <= radius)
        if not len(near):
            break
        if k > _MAX_CROWD:
            # Many points on one plane across the direction (never seen on a modelled mesh):
            # a KD-tree of them all, whose cost does not depend on the direction.
            found = [cKDTree(pts).query_pairs(radius, output_type="ndarray")]
            break
        a, b = order[near], order[near + k]
        gap = by_axis[:, a] - by_axis[:, b]
        keep = np.einsum("ij,ij->j", gap, gap) <= radius * radius
        found.append(np.stack([a[keep], b[keep]], axis=1))
    pairs = np.concatenate(found) if found else np.empty((0, 2), dtype=np.intp)
    if not len(pairs):
        return None
    n = len(rest)
    if idx is not None:
        pairs = idx[pairs]
    graph = sp.csr_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                          shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    members = np.unique(pairs)
    lab = labels[members]
    # The lowest index of each group: members are sorted, so the first of each label.
    first = np.full(labels.max() + 1, -1, dtype=np.int64)
    first[lab[::-1]] = members[::-1]
    reps = first[lab]
    dup = members != reps
    return members[dup].astype(np.int64), reps[dup]


def representatives(rest: np.ndarray, tolerance: float = SEAM_TOLERANCE):
    """(V,) each vertex's group representative (itself when it coincides with no other), or None
    when no two vertices of ``rest`` coincide (``coincident``)."""
    found = coincident(rest, tolerance)
    if found is None:
        return None
    representative = np.arange(len(rest))
    representative[found[0]] = found[1]
    return representative


class Seams:
    """The coincident vertices of one target topology (see the module docstring): ``dups``,
    ``reps`` (D,) each duplicate with its representative, ``welded_faces`` (faces naming
    representatives only), and the triangles that touch a duplicate (``triangles``) with the
    offset slot of each of their corners (``slots`` (M, 3); D: not a duplicate, offset 0)."""

    def __init__(self, dups: np.ndarray, reps: np.ndarray, faces: np.ndarray, n_vertices: int,
                 tolerance: float = SEAM_TOLERANCE):
        self.tolerance = tolerance
        self._cache = None  # (target rest, source rest, their terms): ``_rest_terms``
        self.dups, self.reps = np.asarray(dups, dtype=np.int64), np.asarray(reps, dtype=np.int64)
        self.n_vertices, self._faces = n_vertices, faces
        d = len(self.dups)
        welded = np.arange(n_vertices, dtype=faces.dtype)
        welded[self.dups] = self.reps
        self.welded_faces = np.take(welded, faces)
        slot = np.full(n_vertices, d, dtype=np.int64)
        slot[self.dups] = np.arange(d)
        slots = np.take(slot, faces)
        self.triangles = np.flatnonzero((slots < d).any(axis=1))
        self.slots = slots[self.triangles]
        # Each vertex's share in a mean over distinct points (1 / group size): ``averaged``.
        self._group = np.arange(n_vertices)
        self._group[self.dups] = self.reps
        members = np.unique(np.concatenate([self.dups, self.reps]))
        self._members = members
        self._count = np.bincount(self._group[members], minlength=n_vertices)
        self._distinct = np.ones(n_vertices, dtype=bool)
        self._distinct[self.dups] = False

    @classmethod
    def find(cls, rest: np.ndarray, faces: np.ndarray, tolerance: float = SEAM_TOLERANCE):
        """The seams of ``rest`` (``coincident``), or None when no two vertices coincide."""
        found = coincident(rest, tolerance)
        return None if found is None else cls(*found, faces, len(rest), tolerance)

    def among(self, used: np.ndarray):
        """These seams restricted to the groups with a vertex in ``used`` (V,) (vertices of weighted
        triangles: the others are placed, not solved), or None when no group is left."""
        group_used = used.copy()
        np.logical_or.at(group_used, self.reps, used[self.dups])
        keep = group_used[self.reps]
        if keep.all():
            return self
        if not keep.any():
            return None
        return Seams(self.dups[keep], self.reps[keep], self._faces, self.n_vertices,
                     self.tolerance)

    def offsets(self, target_rest: np.ndarray, source_rest: np.ndarray, posed: np.ndarray,
                vertex_strength: np.ndarray, scale: float):
        """Offsets c (D, 3, K) of each duplicate from its representative for the poses ``posed``
        (K, V, 3) of ``source_rest`` (both on the target's vertices), ``vertex_strength`` (V,)
        the transfer's strength per vertex and ``scale`` the target/source size ratio; None when
        they are all exactly zero (a real seam: its sides are one point of the source)."""
        rest, follow, apart, noise = self._rest_terms(target_rest, source_rest)
        d, r = self.dups[follow], self.reps[follow]
        motion = posed[:, d] - posed[:, r]
        motion -= apart
        # Round-off of a map whose rows for the two vertices differ in their last bits (4e-16 m
        # on 32 duplicates of the split body through a correspondence) is no motion: it would
        # cost every pose the adjusted target edges (1.4 ms of 9.7 at 27k triangles).
        motion[np.einsum("kdi,kdi->kd", motion, motion) <= noise] = 0.0
        moving = motion.any()
        if not moving and rest is None:
            return None
        K = len(posed)
        c = np.zeros((len(self.dups), 3, K)) if rest is None else np.repeat(rest[:, :, None], K,
                                                                             axis=2)
        if moving:
            s = 0.5 * (vertex_strength[d] + vertex_strength[r]) * scale
            c[follow] += (s[:, None] * motion).transpose(1, 2, 0)
        return c

    def _rest_terms(self, target_rest: np.ndarray, source_rest: np.ndarray):
        """What :meth:`offsets` needs of the rest shapes (kept for the last pair seen: a prepared
        pair's): the target's rest offsets (D, 3) (None: all zero), the duplicates that follow the
        source (indices), their source rest offsets and the squared round-off bound of a motion.

        Only where the source has the two vertices at one point of its rest too (its own seam, or
        lips it opens) does the pose say what happens between them. Elsewhere the two sides read
        different parts of the source: a correspondence fitted to a split target (measured: 546 of
        3724 duplicates of the split Anny body read source points 0.01 to 9 edge lengths, up to
        58 mm, from their representative's) or a source not split where the target is; those stay
        shut, one surface solved from the triangles of both sides."""
        cached = self._cache
        if cached is not None and cached[0] is target_rest and cached[1] is source_rest:
            return cached[2]
        d, r = self.dups, self.reps
        rest = target_rest[d] - target_rest[r]
        apart = source_rest[d] - source_rest[r]
        diagonal = float(np.linalg.norm(np.ptp(source_rest, axis=0)))
        follow = np.flatnonzero(np.linalg.norm(apart, axis=1) <= self.tolerance * diagonal)
        terms = (rest if rest.any() else None, follow, apart[follow], (NOISE * diagonal) ** 2)
        self._cache = (target_rest, source_rest, terms)
        return terms

    def adjusted(self, T4: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """Target edges T4 (3, 2, N, K) less the edges of the offsets (D, 3, K) at the triangles
        touching a duplicate: T - G c, the right-hand side of the welded unknowns (a copy)."""
        padded = np.zeros((len(self.dups) + 1,) + offsets.shape[1:])
        padded[:-1] = offsets
        c0, c1, c2 = (padded[self.slots[:, i]] for i in range(3))  # (M, 3, K)
        out = T4.copy()
        out[:, 0, self.triangles] -= (c1 - c0).transpose(1, 0, 2)
        out[:, 1, self.triangles] -= (c2 - c0).transpose(1, 0, 2)
        return out

    def expand(self, X: np.ndarray, offsets: np.ndarray | None) -> np.ndarray:
        """X (V, 3 K) with every duplicate at its representative plus its offset, in place."""
        X[self.dups] = X[self.reps]
        if offsets is not None:
            X[self.dups] += offsets.reshape(len(self.dups), -1)
        return X

    def averaged(self, weights: np.ndarray) -> np.ndarray:
        """Per-vertex ``weights`` (V,) with each group's members given their mean (a mask painted
        differently on the two sides of a seam would otherwise open it)."""
        m = self._members
        sums = np.bincount(self._group[m], weights=weights[m], minlength=self.n_vertices)
        out = weights.copy()
        out[m] = sums[self._group[m]] / self._count[self._group[m]]
        return out

    def distinct(self) -> np.ndarray:
        """(V,) mask of the vertices that are not duplicates (one per point; read only)."""
        return self._distinct
