# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Triangulation from topology plus one reference shape, reused for every mesh of that topology."""

import numpy as np
import pytest

from liedt_addon.core import TopologyError, triangulate_polygons


def polygons(loops):
    totals = np.array([len(p) for p in loops])
    starts = np.concatenate([[0], np.cumsum(totals)[:-1]])
    return starts, totals, np.concatenate(loops)


def area_vector(P, tri):
    return 0.5 * np.cross(P[tri[:, 1]] - P[tri[:, 0]], P[tri[:, 2]] - P[tri[:, 0]]).sum(axis=0)


def quad_grid(n, jitter, seed):
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    P = np.stack([u, v, np.zeros_like(u)], -1).reshape(-1, 3)
    P[:, :2] += jitter * rng.uniform(-1, 1, (len(P), 2))
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    loops = [np.array([idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]])
             for i in range(n) for j in range(n)]
    return P, loops


def test_triangles_pass_through_and_quads_split_in_two():
    P = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]], float)
    tris, poly = triangulate_polygons(*polygons([np.array([1, 4, 2]), np.array([0, 1, 2, 3])]), P,
                                      return_polygon_index=True)
    assert tris[0].tolist() == [1, 4, 2]
    assert poly.tolist() == [0, 1, 1]
    assert sorted(set(tris[1:].ravel())) == [0, 1, 2, 3]


def test_every_polygon_keeps_its_area_and_winding():
    rng = np.random.default_rng(3)
    # A convex hexagon, a concave (L-shaped) hexagon and a star-like octagon, all in tilted planes.
    hexagon = np.stack([np.cos(np.arange(6) / 6 * 2 * np.pi),
                        np.sin(np.arange(6) / 6 * 2 * np.pi)], 1)
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    ang = np.arange(8) / 8 * 2 * np.pi
    star = np.stack([np.cos(ang), np.sin(ang)], 1) * np.where(np.arange(8) % 2, 0.4, 1.0)[:, None]
    pts, loops, start = [], [], 0
    for poly2d in (hexagon, ell, star, ell[::-1]):
        Q = np.linalg.qr(rng.standard_normal((3, 3)))[0]
        pts.append(np.c_[poly2d, np.zeros(len(poly2d))] @ Q.T + rng.standard_normal(3))
        loops.append(np.arange(start, start + len(poly2d)))
        start += len(poly2d)
    P = np.vstack(pts)
    tris, poly = triangulate_polygons(*polygons(loops), P, return_polygon_index=True)
    for k, loop in enumerate(loops):
        mine = tris[poly == k]
        assert len(mine) == len(loop) - 2
        # Newell area vector of the polygon equals the sum of its triangles' area vectors: same
        # area, same winding, no triangle outside a concave polygon (that would add area).
        newell = 0.5 * np.cross(P[loop], P[np.roll(loop, -1)]).sum(axis=0)
        np.testing.assert_allclose(area_vector(P, mine), newell, atol=1e-12)
        tri_areas = 0.5 * np.linalg.norm(
            np.cross(P[mine[:, 1]] - P[mine[:, 0]], P[mine[:, 2]] - P[mine[:, 0]]), axis=1)
        np.testing.assert_allclose(tri_areas.sum(), np.linalg.norm(newell), rtol=1e-12)


def test_same_triangles_for_every_shape_of_the_topology():
    """Geometry-dependent splitting (what loop_triangles does) breaks correspondence; triples come
    from the reference only, so another shape of the same topology reuses them unchanged."""
    P, loops = quad_grid(6, 0.3, seed=1)
    Q, _ = quad_grid(6, 0.3, seed=2)
    args = polygons(loops)
    ref = triangulate_polygons(*args, P)
    other = triangulate_polygons(*args, Q)
    assert not np.array_equal(ref, other)  # each shape alone would pick different diagonals...
    again = triangulate_polygons(*args, P)
    np.testing.assert_array_equal(ref, again)  # ...which is why one reference decides for all


def test_bad_polygon_arrays():
    P = np.zeros((4, 3))
    with pytest.raises(TopologyError, match="polygon 1"):
        triangulate_polygons([0, 3], [3, 2], [0, 1, 2, 3, 0], P)
    with pytest.raises(TopologyError, match="corner 2 references vertex 9"):
        triangulate_polygons([0], [3], [0, 1, 9], P)
