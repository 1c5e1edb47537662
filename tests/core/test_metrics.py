"""Accuracy measures against hand-made expectations."""

import numpy as np
from core_meshes import grid_mesh, random_rotation
from scipy.spatial.transform import Rotation

from liedt_addon.core import metrics

P, F = grid_mesh(6, 6, seed=4)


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

    def orient(X):
        a, b, c = X[F[:, 0], :2], X[F[:, 1], :2], X[F[:, 2], :2]
        return np.sign((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])

    expected = int(np.count_nonzero(orient(folded) != orient(flat)))
    assert expected > 0
    assert metrics.flipped_triangles(folded, flat, F) == expected
    assert metrics.normal_angle_error(folded, flat, F) > 0.0


def test_nonpositive_determinants_counts_reflections_and_collapses():
    D = np.stack([np.eye(3), np.diag([1.0, 1.0, -1.0]), np.diag([1.0, 0.0, 1.0]), 2 * np.eye(3)])
    assert metrics.nonpositive_determinants(D) == 2
