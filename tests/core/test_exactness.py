# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Properties that the maths makes exact, checked to round-off on the real body meshes.

The full Anny mesh has four components (body, mouth piece, two eyes), so these also check that every
component is placed exactly where the exact answer puts it.
"""

import numpy as np
import pytest
from core_meshes import centred, grid_mesh, random_rotation
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from liedt_addon.core import Transfer, transfer

SOLVED = ["lie", "sumner"]
TOL = 1e-9  # metres on a 1.8 m body: round-off of a float64 sparse solve is ~1e-12


@pytest.fixture(scope="module")
def body(anny_full):
    V = anny_full["verts"].astype(np.float64)
    return V[0, 0], V[0, 4], V[1, 0], anny_full["faces"]


@pytest.mark.parametrize("method", ["lie", "sumner", "offset"])
def test_target_equal_to_source_rest_gives_source_posed(body, method):
    S00, S01, _, F = body
    np.testing.assert_allclose(transfer(S00, S01, S00, F, method=method), S01, atol=TOL, rtol=0)


@pytest.mark.parametrize("method", SOLVED)
@pytest.mark.parametrize("s", [1e-3, 3.0, 1e3])
def test_uniformly_scaled_target_gives_scaled_pose(body, method, s):
    S00, S01, _, F = body
    X = transfer(S00, S01, s * S00 + [0.4, -2.0, 7.0], F, method=method)
    np.testing.assert_allclose(centred(X), centred(s * S01), atol=TOL * s, rtol=0)


@pytest.mark.parametrize("method", SOLVED)
def test_rigidly_moved_source_moves_the_target_rigidly(body, method):
    S00, _, T10, F = body
    G = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
    X = transfer(S00, S00 @ G.T + [0.5, 0.1, -3.0], T10, F, method=method)
    np.testing.assert_allclose(centred(X), centred(T10 @ G.T), atol=TOL, rtol=0)


@pytest.mark.parametrize("method", ["lie", "sumner", "offset"])
def test_strength_zero_and_identity_pose_give_target_rest(body, method):
    S00, S01, T10, F = body
    t = Transfer(S00, T10, F, method=method)
    np.testing.assert_allclose(t(S01, strength=0.0), T10, atol=TOL, rtol=0)
    # Identity pose: no bias from a log near the identity, and the target does not drift.
    np.testing.assert_allclose(t(S00), T10, atol=TOL, rtol=0)
    np.testing.assert_allclose(t(S00, strength=0.5), T10, atol=TOL, rtol=0)


@pytest.mark.parametrize("t_", [-1.0, 0.25, 0.5, 2.0])
def test_lie_strength_follows_the_rotation_geodesic(body, t_):
    """Source rotated by angle theta, strength t: the target turns by t * theta (manifold, exact);
    Sumner's linear blend of matrices does not stay rigid."""
    S00, _, T10, F = body
    w = np.array([0.2, 0.9, -0.4])
    X = transfer(S00, S00 @ Rotation.from_rotvec(w).as_matrix().T, T10, F, strength=t_)
    expected = T10 @ Rotation.from_rotvec(t_ * w).as_matrix().T
    np.testing.assert_allclose(centred(X), centred(expected), atol=TOL, rtol=0)


def test_sumner_linear_blend_is_not_rigid(body):
    S00, _, T10, F = body
    w = np.array([0.2, 0.9, -0.4])
    X = transfer(S00, S00 @ Rotation.from_rotvec(w).as_matrix().T, T10, F, method="sumner",
                 strength=0.5)
    expected = T10 @ Rotation.from_rotvec(0.5 * w).as_matrix().T
    assert np.abs(centred(X) - centred(expected)).max() > 1e-3


@pytest.mark.parametrize("t_", [-1.0, 0.5, 2.0])
def test_lie_strength_scales_a_uniform_scaling_geometrically(body, t_):
    S00, _, T10, F = body
    X = transfer(S00, 1.5 * S00, T10, F, strength=t_)
    np.testing.assert_allclose(centred(X), centred(1.5**t_ * T10), atol=TOL, rtol=0)


def test_zero_weights_mask_gives_target_rest_and_full_mask_the_full_transfer(body):
    S00, S01, T10, F = body
    t = Transfer(S00, T10, F)
    np.testing.assert_allclose(t(S01, weights=np.zeros(len(S00))), T10, atol=TOL, rtol=0)
    np.testing.assert_allclose(t(S01, weights=np.ones(len(S00))), t(S01), atol=TOL, rtol=0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), s=st.floats(1e-2, 1e2), method=st.sampled_from(SOLVED))
def test_random_meshes_scale_and_rotation(seed, s, method):
    rng = np.random.default_rng(seed)
    S00, F = grid_mesh(7, 6, seed=seed)
    S01 = S00 + 0.3 * rng.standard_normal(S00.shape)
    G = random_rotation(rng)
    T10 = S00 @ G.T * s + rng.standard_normal(3)
    # Source and target are the same shape up to a similarity: the result is the posed source
    # under that similarity. Then a rigid motion of the source moves the target rigidly.
    X = transfer(S00 @ G.T, S01 @ G.T, T10, F, method=method)
    np.testing.assert_allclose(centred(X), centred(s * S01 @ G.T), atol=1e-9 * s, rtol=0)
    R = random_rotation(rng)
    X = transfer(S00, S00 @ R.T, T10, F, method=method)
    np.testing.assert_allclose(centred(X), centred(T10 @ R.T), atol=1e-9 * s, rtol=0)
