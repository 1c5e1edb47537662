# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Whether two rest meshes are one surface at two resolutions (a level of detail, a retopology).

Then the correspondence needs no non-rigid fit: the fit can only slide the source along the
surface (about 1 mm on one Anny body at its two resolutions), and the alignment, made for
characters of other shapes, is off by 0.01-0.06 degrees and 0.07% of scale, which a pose's
displacements carry (0.35-0.4 mm on the same body). So the similarity is refined by iterated
closest points (point to plane) of the coarser mesh's vertices onto the finer mesh's surface (a
coarse mesh's vertices lie on the fine surface it was made from; the fine vertices lie off the
coarse chords), and the pair is the same surface when those vertices end close to it and the
finer mesh has no part the coarser one lacks (docs/cross-topology.md)."""

from __future__ import annotations

import numpy as np

from .alignment import Similarity
from .closest_point import ClosestPoints
from .lie_group import so3_exp

# Iterated closest-point steps at most (point-to-plane): from the alignment of one body at two
# resolutions the mean distance stops moving after a few (0.01 mm, against 0.3-0.6 mm after the
# alignment alone).
REFINE_STEPS = 10
# Stop once a step moves the mean distance by less than this share of it.
CONVERGED = 1e-3
# The bounds of the mean and the 99th percentile of the coarser mesh's vertices' distances to the
# finer surface, as shares of the geometric mean of the two meshes' mean edge lengths (a
# decimated mesh's vertices leave the surface by more the coarser it is). The Anny body at its
# two resolutions (11.8 and 49 mm edges) measured 0.0005 and 0.003; two different subjects a
# mean of 0.2 or more before refining; Blender's Decimate of the full body to 10% 0.04 and 0.13,
# to 5% 0.06 and 0.18 (taken as another body).
MEAN_LIMIT = 0.05
P99_LIMIT = 0.25
# No part of the finer mesh farther than this many of the coarser mesh's mean edge lengths from
# the coarser surface (the Anny full body's eyes and mouth piece inside the low-res head: 0.65).
COVER_LIMIT = 1.0
# A first step this many times the mean limit away is not worth refining further.
HOPELESS = 5.0


def mean_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Mean length of the triangles' edges (each shared edge counted twice)."""
    e = vertices[faces] - vertices[np.roll(faces, 1, axis=1)]
    return float(np.sqrt((e * e).sum(axis=2)).mean())


def _plane_step(p: np.ndarray, closest: np.ndarray, normals: np.ndarray) -> Similarity:
    """The small similarity that best moves points ``p`` onto the tangent planes (``closest``,
    ``normals``) of their closest points: point-to-plane, linearised in rotation, scale and shift
    about the points' centroid (point-to-point ICP slides along the surface: 0.8 of the distance
    left per step, 20 steps to 0.012 mm; this takes 3-5)."""
    centre = p.mean(axis=0)
    q = p - centre
    A = np.column_stack([np.cross(q, normals), np.einsum("ij,ij->i", q, normals), normals])
    b = -np.einsum("ij,ij->i", p - closest, normals)
    u = np.linalg.lstsq(A, b, rcond=None)[0]
    scale, R = 1.0 + u[3], so3_exp(u[:3])
    return Similarity(scale, R, centre + u[4:] - scale * (R @ centre))


def refined(source_rest, source_faces, target_rest, target_faces,
            similarity: Similarity) -> Similarity | None:
    """The similarity source -> target refined onto the pair's common surface, or None when the
    two rest meshes are not one surface (module docstring). ``similarity``: the alignment's."""
    h_source = similarity.scale * mean_edge_length(source_rest, source_faces)
    h_target = mean_edge_length(target_rest, target_faces)
    source_coarser = h_source >= h_target
    unit = float(np.sqrt(h_source * h_target))
    # The coarser mesh's vertices are moved onto the finer surface: the source's by the
    # similarity onto the target's, or the target's by its inverse onto the source's (``move``
    # maps those vertices into the fixed surface's frame; ``unit`` its lengths into the target's).
    # (Only the vertices that triangles use: a loose vertex says nothing of the surface.)
    if source_coarser:
        surface = ClosestPoints(target_rest, target_faces)
        points, move = source_rest[np.unique(source_faces)], similarity
    else:
        surface = ClosestPoints(source_rest, source_faces)
        points, move = target_rest[np.unique(target_faces)], similarity.inverse()

    def distances(move):
        p = move(points)
        tri, _, closest, d, _ = surface.query(p)
        return p, closest, surface.normals[tri], d * (1.0 if source_coarser else 1.0 / move.scale)

    p, closest, normals, d = distances(move)
    if d.mean() > HOPELESS * MEAN_LIMIT * unit:
        return None
    for _ in range(REFINE_STEPS):
        candidate = move.then(_plane_step(p, closest, normals))
        result = distances(candidate)
        if result[3].mean() >= d.mean():
            break
        improvement = d.mean() - result[3].mean()
        move, (p, closest, normals, d) = candidate, result
        if improvement < CONVERGED * d.mean():
            break
    if d.mean() > MEAN_LIMIT * unit or np.percentile(d, 99) > P99_LIMIT * unit:
        return None
    sim = move if source_coarser else move.inverse()
    # The finer mesh covered by the coarser one: no limb, garment or piece beyond it.
    moved = sim(source_rest)
    if source_coarser:
        gap = ClosestPoints(moved, source_faces).query(target_rest[np.unique(target_faces)])[3]
    else:
        gap = ClosestPoints(target_rest, target_faces).query(moved[np.unique(source_faces)])[3]
    if gap.max() > COVER_LIMIT * max(h_source, h_target):
        return None
    return sim
