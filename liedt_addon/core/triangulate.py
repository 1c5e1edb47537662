# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Triangulation of polygon meshes from topology plus ONE reference shape.

Blender's ``loop_triangles`` depend on geometry: two meshes with the same topology can be split
differently, which breaks a per-triangle correspondence. Triangulate once here (from the arrays
Blender stores: ``loop_start``, ``loop_total``, ``corner_vert``) and reuse the triples for all
meshes.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError, TopologyError


def _ear_clip(pts: np.ndarray) -> list[tuple[int, int, int]]:
    """Ear clipping of one planar polygon given as (n, 2) points; returns local index triples."""
    n = len(pts)
    area2 = np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
    flipped = area2 < 0
    idx = list(range(n))[::-1] if flipped else list(range(n))  # clip counter-clockwise

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    tris = []
    guard = 0
    while len(idx) > 3 and guard < n * n:
        guard += 1
        m = len(idx)
        for i in range(m):
            a, b, c = idx[i - 1], idx[i], idx[(i + 1) % m]
            if cross(pts[a], pts[b], pts[c]) <= 0:
                continue  # reflex or flat corner: not an ear
            inside = False
            for j in idx:
                if j in (a, b, c):
                    continue
                p = pts[j]
                if (cross(pts[a], pts[b], p) >= 0 and cross(pts[b], pts[c], p) >= 0
                        and cross(pts[c], pts[a], p) >= 0):
                    inside = True
                    break
            if not inside:
                tris.append((a, b, c))
                idx.pop(i)
                break
        else:
            # No ear (degenerate or self-intersecting polygon): fall back to a fan of what is left.
            tris.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1))
            idx = []
            break
    if len(idx) == 3:
        tris.append(tuple(idx))
    # Keep the polygon's own winding.
    return [(a, c, b) for a, b, c in tris] if flipped else tris


def triangulate_polygons(loop_start, loop_total, corner_vert, positions,
                         return_polygon_index: bool = False):
    """Triangles (N, 3) int64 of a polygon mesh, optionally with the polygon of each triangle.

    Triangles keep polygon winding. Quads are split along their shorter diagonal in ``positions``;
    n-gons are ear-clipped in their best-fit plane. Only ``positions`` (one reference shape)
    decides, so every mesh of this topology reuses the same triples.
    """
    ls = np.asarray(loop_start, dtype=np.int64)
    lt = np.asarray(loop_total, dtype=np.int64)
    cv = np.asarray(corner_vert, dtype=np.int64)
    P = np.asarray(positions, dtype=np.float64)
    if ls.ndim != 1 or lt.shape != ls.shape or cv.ndim != 1:
        raise InputError("triangulate: loop_start and loop_total must be "
                         "1-D arrays of equal length")
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"triangulate: positions must be (V, 3), got {P.shape}")
    if len(ls) and ((lt < 3).any() or (ls < 0).any() or (ls + lt > len(cv)).any()):
        bad = int(np.flatnonzero((lt < 3) | (ls < 0) | (ls + lt > len(cv)))[0])
        raise TopologyError(f"triangulate: polygon {bad} has invalid corners "
                            f"(start {ls[bad]}, total {lt[bad]}, {len(cv)} corners)")
    if len(cv) and ((cv < 0).any() or (cv >= len(P)).any()):
        bad = int(np.flatnonzero((cv < 0) | (cv >= len(P)))[0])
        raise TopologyError(f"triangulate: corner {bad} references vertex {cv[bad]} outside "
                            f"0..{len(P) - 1}")

    tris, owner = [], []
    sel = np.flatnonzero(lt == 3)
    if len(sel):
        tris.append(cv[ls[sel, None] + np.arange(3)])
        owner.append(sel)
    sel = np.flatnonzero(lt == 4)
    if len(sel):
        q = cv[ls[sel, None] + np.arange(4)]
        d02 = np.linalg.norm(P[q[:, 0]] - P[q[:, 2]], axis=1)
        d13 = np.linalg.norm(P[q[:, 1]] - P[q[:, 3]], axis=1)
        use02 = (d02 <= d13)[:, None]
        first = np.where(use02, q[:, [0, 1, 2]], q[:, [0, 1, 3]])
        second = np.where(use02, q[:, [0, 2, 3]], q[:, [1, 2, 3]])
        tris.extend([first, second])
        owner.extend([sel, sel])
    for p in np.flatnonzero(lt > 4):
        loop = cv[ls[p]:ls[p] + lt[p]]
        pts = P[loop]
        # Newell normal of the polygon, then an orthonormal basis of its plane.
        nrm = np.cross(pts, np.roll(pts, -1, axis=0)).sum(axis=0)
        if not np.any(nrm):
            nrm = np.array([0.0, 0.0, 1.0])
        nrm /= np.linalg.norm(nrm)
        u = np.cross(nrm, [1.0, 0.0, 0.0] if abs(nrm[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(nrm, u)
        local = _ear_clip(np.stack([pts @ u, pts @ v], axis=1))
        tris.append(loop[np.array(local, dtype=np.int64)])
        owner.append(np.full(len(local), p))
    if not tris:
        faces = np.zeros((0, 3), dtype=np.int64)
        poly = np.zeros(0, dtype=np.int64)
    else:
        faces = np.concatenate(tris).astype(np.int64)
        poly = np.concatenate(owner).astype(np.int64)
        order = np.argsort(poly, kind="stable")
        faces, poly = faces[order], poly[order]
    return (faces, poly) if return_polygon_index else faces
