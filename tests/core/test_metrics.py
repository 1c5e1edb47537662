# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Accuracy measures against hand-made expectations."""

import numpy as np
from core_meshes import grid_mesh, random_rotation
from scipy.spatial.transform import Rotation

from liedt_addon.core import metrics

P, F = grid_mesh(6, 6, seed=4)


def _orient(X):
    """Sign of each triangle's planar (x, y) orientation."""
    a, b, c = X[F[:, 0], :2], X[F[:, 1], :2], X[F[:, 2], :2]
    return np.sign((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])


def test_rigid_error_ignores_rigid_motion_but_not_deformation():
    R = Rotation.from_rotvec([0.4, 0.1, -1.0]).as_matrix()
    moved = P @ R.T + [3.0, -1.0, 2.0]
    assert metrics.rigid_error(moved, P) < 1e-12
    np.testing.assert_allclose(metrics.rigid_align(moved, P), P, atol=1e-12)
    # Scaling is not rigid: a 10% larger copy has a known error.
    big = 1.1 * (P - P.mean(0)) + P.mean(0)
    expected = 0.1 * np.linalg.norm(P - P.mean(0), axis=1).mean()
    np.testing.assert_allclose(metrics.rigid_error(big, P), expected, rtol=1e-9)


def test_per_vertex_error_localises_a_bump():
    Y = np.vstack([P, np.zeros((200, 3)) + np.linspace(0, 1, 200)[:, None]])
    X = Y.copy()
    X[3] += [0.0, 0.0, 1e-3]  # one vertex of 236 moved by 1 mm: alignment hardly changes
    e = metrics.per_vertex_rigid_error(X, Y)
    assert np.argmax(e) == 3 and 0.9e-3 < e[3] < 1e-3 and np.median(e) < 1e-5


def test_paper_error_is_invariant_to_similarity_and_zero_for_equal():
    assert metrics.paper_error(P * 5.0 + 2.0, P) < 1e-15
    assert metrics.paper_error(P + np.random.default_rng(0).normal(0, 0.1, P.shape), P) > 1e-3


def test_normal_angle_and_flips():
    R = random_rotation(np.random.default_rng(5))
    assert metrics.normal_angle_error(P @ R.T, P, F) < 1e-6
    assert metrics.flipped_triangles(P @ R.T, P, F) == 0
    # A flat grid with one interior vertex dragged across its neighbours: the triangles whose 2-D
    # orientation (sign of the planar cross product) reversed are exactly the flipped ones.
    flat = P.copy()
    flat[:, 2] = 0.0
    folded = flat.copy()
    folded[14, :2] += [2.5, 0.4]

    expected = int(np.count_nonzero(_orient(folded) != _orient(flat)))
    assert expected > 0
    assert metrics.flipped_triangles(folded, flat, F) == expected
    assert metrics.normal_angle_error(folded, flat, F) > 0.0


def test_nonpositive_determinants_counts_reflections_and_collapses():
    D = np.stack([np.eye(3), np.diag([1.0, 1.0, -1.0]), np.diag([1.0, 0.0, 1.0]), 2 * np.eye(3)])
    assert metrics.nonpositive_determinants(D) == 2


# -- Local inversions, regions, Laplacian bands ---------------------------------------------------

def _strip(n=40, m=4, length=10.0, width=1.0):
    u, v = np.meshgrid(np.linspace(0, length, n), np.linspace(0, width, m), indexing="ij")
    flat = np.stack([u, v, np.zeros_like(u)], -1).reshape(-1, 3)
    idx = np.arange(n * m).reshape(n, m)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return flat, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def test_neighbourhood_is_the_corners_one_rings():
    flat, f = _strip(5, 3)
    N = metrics.triangle_neighbourhoods(f, len(flat)).toarray() > 0
    for k in (0, 5, len(f) - 1):
        expected = set(f[k])
        for tri in f:
            for i in range(3):
                if tri[i] in f[k]:
                    expected |= {tri[(i + 1) % 3], tri[(i + 2) % 3]}
        assert set(np.flatnonzero(N[k])) == expected


def test_a_rolled_strip_has_no_local_inversions_but_global_flips():
    # Rolling the strip isometrically onto a cylinder through 300 degrees turns far triangles'
    # normals by more than 90 degrees (global "flipped"), yet nothing is creased.
    flat, f = _strip()
    r = 10.0 / np.radians(300.0)
    ang = flat[:, 0] / r
    rolled = np.stack([r * np.sin(ang), flat[:, 1], r * (1 - np.cos(ang))], -1)
    R = random_rotation(np.random.default_rng(2))
    assert metrics.flipped_triangles(rolled @ R.T, flat, f) > 0
    assert metrics.locally_inverted_triangles(rolled @ R.T, flat, f) == 0
    assert metrics.locally_inverted_triangles(flat @ R.T + 5.0, flat, f) == 0


def test_a_fold_counts_exactly_the_reversed_triangles():
    flat = P.copy()
    flat[:, 2] = 0.0
    folded = flat.copy()
    folded[14, :2] += [2.5, 0.4]

    reversed_ = _orient(folded) != _orient(flat)
    assert reversed_.sum() >= 2
    R = random_rotation(np.random.default_rng(9))
    mask = metrics.locally_inverted_mask(folded @ R.T - 1.0, flat, F)
    np.testing.assert_array_equal(mask, reversed_)


def test_a_pose_regions_of_a_stick_figure():
    # Height 2 from z = 0: points placed well inside each band of the documented rule.
    pts = {
        "head": (0.0, 1.9), "torso": (0.1, 1.3), "arms": (0.4, 1.5), "hands": (0.6, 1.1),
        "legs": (0.15, 0.5), "feet": (0.15, 0.02),
    }
    X = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]] + [[x, 0.0, z] for x, z in pts.values()]
                 + [[-x, 0.3, z] for x, z in pts.values()])
    r = metrics.a_pose_regions(X)
    names = [metrics.REGIONS[i] for i in r[2:]]
    assert names == list(pts) * 2


def test_error_by_region_means():
    e = np.array([1.0, 3.0, 10.0, 0.5])
    np.testing.assert_array_equal(metrics.error_by_region(e, [0, 0, 2, 2], 4),
                                  [2.0, np.nan, 5.25, np.nan])


def test_cotangent_laplacian_has_linear_precision_and_the_mass_is_the_area():
    flat = P.copy()
    flat[:, 2] = 0.0
    L, mass = metrics.cotangent_laplacian(flat, F)
    inner = _interior(F)
    assert len(inner) > 0
    lin = 2.0 * flat[:, 0] - 0.7 * flat[:, 1] + 3.0
    np.testing.assert_allclose((L @ lin)[inner], 0.0, atol=1e-12)
    assert np.abs(L @ lin).max() > 1e-3  # boundary vertices do see the gradient
    area = 0.5 * np.abs(np.cross(flat[F[:, 1]] - flat[F[:, 0]],
                                 flat[F[:, 2]] - flat[F[:, 0]])).sum()
    np.testing.assert_allclose(mass.sum(), area, rtol=1e-12)


def _edges_count(F):
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    return uniq, count


def _boundary(F):
    uniq, count = _edges_count(F)
    return np.unique(uniq[count == 1])


def _interior(F):
    return np.setdiff1d(np.unique(F), _boundary(F))


def test_low_band_fraction_against_dense_eigenvectors():
    import scipy.linalg

    k = 6
    L, mass = metrics.cotangent_laplacian(P, F)
    # Independent reference: the dense generalized eigenproblem.
    lam, vec = scipy.linalg.eigh(L.toarray(), np.diag(mass))
    modes = metrics.laplacian_modes(P, F, k=k)
    low, high = vec[:, 2], vec[:, k + 3]
    assert abs(lam[k + 3] - lam[k - 1]) > 1e-6
    E = np.zeros((len(P), 3))
    E[:, 0], E[:, 2] = 3.0 * low, -2.0 * low
    np.testing.assert_allclose(metrics.low_band_fraction(E, modes), 1.0, atol=1e-9)
    E = np.stack([high, 0 * high, 0.5 * high], -1)
    np.testing.assert_allclose(metrics.low_band_fraction(E, modes), 0.0, atol=1e-9)
    # Mixed: 3^2 of low against 4^2 of high (both M-unit) gives 9 / 25.
    E = np.stack([3.0 * low, 4.0 * high, 0 * low], -1)
    np.testing.assert_allclose(metrics.low_band_fraction(E, modes), 9 / 25, atol=1e-9)
    # A constant field lies in the constant (lambda = 0) mode of this one-piece mesh.
    np.testing.assert_allclose(metrics.low_band_fraction(np.ones((len(P), 3)), modes), 1.0,
                               atol=1e-9)
