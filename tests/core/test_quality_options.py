# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The quality options (Lie frame carried by one rest-to-rest rotation, pose-adaptive joint
weights, crease repair) keep every exactness property of the paper's method, on the 4-component
body mesh."""

import numpy as np
import pytest
from core_meshes import centred, grid_mesh, random_rotation
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from liedt_addon.core import Transfer, metrics, transfer
from liedt_addon.core.joint_weights import joint_weights
from liedt_addon.core.triangle_transfer import GlobalFrameLieTriangleTransfer

TOL = 1e-9
CONFIGS = {
    "lie-global": {"method": "lie", "frame": "global"},
    "lie-global-adaptive": {"method": "lie", "frame": "global", "weighting": "gradient",
                            "adaptive": True},
    "sumner-adaptive": {"method": "sumner", "weighting": "gradient", "adaptive": True},
    "lie-global-repair": {"method": "lie", "frame": "global", "repair_creases": True},
}
LIE = ["lie-global", "lie-global-adaptive", "lie-global-repair"]


@pytest.fixture(scope="module")
def body(anny_full):
    V = anny_full["verts"].astype(np.float64)
    return V[0, 0], V[0, 4], V[1, 0], anny_full["faces"]


@pytest.mark.parametrize("cfg", CONFIGS)
def test_target_equal_to_source_rest_gives_source_posed(body, cfg):
    S00, S01, _, F = body
    np.testing.assert_allclose(transfer(S00, S01, S00, F, **CONFIGS[cfg]), S01, atol=TOL, rtol=0)


@pytest.mark.parametrize("cfg", CONFIGS)
@pytest.mark.parametrize("s", [1e-3, 3.0])
def test_uniformly_scaled_target_gives_scaled_pose(body, cfg, s):
    S00, S01, _, F = body
    X = transfer(S00, S01, s * S00 + [0.4, -2.0, 7.0], F, **CONFIGS[cfg])
    np.testing.assert_allclose(centred(X), centred(s * S01), atol=TOL * s, rtol=0)


@pytest.mark.parametrize("cfg", CONFIGS)
def test_rigidly_moved_source_moves_the_target_rigidly(body, cfg):
    S00, _, T10, F = body
    G = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
    X = transfer(S00, S00 @ G.T + [0.5, 0.1, -3.0], T10, F, **CONFIGS[cfg])
    np.testing.assert_allclose(centred(X), centred(T10 @ G.T), atol=TOL, rtol=0)


@pytest.mark.parametrize("cfg", CONFIGS)
def test_strength_zero_identity_pose_and_zero_mask_give_target_rest(body, cfg):
    S00, S01, T10, F = body
    t = Transfer(S00, T10, F, **CONFIGS[cfg])
    np.testing.assert_allclose(t(S01, strength=0.0), T10, atol=TOL, rtol=0)
    np.testing.assert_allclose(t(S00), T10, atol=TOL, rtol=0)
    np.testing.assert_allclose(t(S00, strength=0.5), T10, atol=TOL, rtol=0)
    np.testing.assert_allclose(t(S01, weights=np.zeros(len(S00))), T10, atol=TOL, rtol=0)


@pytest.mark.parametrize("cfg", LIE)
@pytest.mark.parametrize("t_", [-1.0, 0.5, 2.0])
def test_lie_strength_follows_rotation_and_scaling_geodesics(body, cfg, t_):
    S00, _, T10, F = body
    w = np.array([0.2, 0.9, -0.4])
    X = transfer(S00, S00 @ Rotation.from_rotvec(w).as_matrix().T, T10, F, strength=t_,
                 **CONFIGS[cfg])
    expected = T10 @ Rotation.from_rotvec(t_ * w).as_matrix().T
    np.testing.assert_allclose(centred(X), centred(expected), atol=TOL, rtol=0)
    X = transfer(S00, 1.5 * S00, T10, F, strength=t_, **CONFIGS[cfg])
    np.testing.assert_allclose(centred(X), centred(1.5**t_ * T10), atol=TOL, rtol=0)


@pytest.mark.parametrize("cfg", CONFIGS)
def test_partial_strength_and_batches_match_single_calls(body, anny_full, cfg):
    S00, _, T10, F = body
    V = anny_full["verts"].astype(np.float64)
    t = Transfer(S00, T10, F, **CONFIGS[cfg])
    poses = V[0, [2, 5, 7]]
    batch = t(poses, strength=0.7)
    for k in range(3):
        np.testing.assert_allclose(batch[k], t(poses[k], strength=0.7), atol=1e-12, rtol=0)


def test_global_frame_stays_on_the_group(body):
    S00, S01, T10, F = body
    D = GlobalFrameLieTriangleTransfer(S00, T10, F).deformation_matrices(S01)
    assert metrics.nonpositive_determinants(D) == 0


def test_joint_weights_are_one_for_rigid_and_scaled_poses_and_follow_the_distortion():
    P, F = grid_mesh(5, 4, seed=3)
    R = random_rotation(np.random.default_rng(1))
    for posed in (P @ R.T + 2.0, 0.3 * P):
        np.testing.assert_allclose(joint_weights(P, posed, F), 1.0, atol=1e-12)
    # A shear of the whole (flattened) grid: every triangle's in-plane map is the same 2x2 matrix,
    # so its distortion is log(s1 / s2) from numpy's SVD.
    flat = P.copy()
    flat[:, 2] = 0.0
    A = np.array([[1.2, 0.5, 0.0], [0.0, 0.9, 0.0], [0.0, 0.0, 1.0]])
    s = np.linalg.svd(A[:2, :2], compute_uv=False)
    expected = 1.0 / (1.0 + (np.log(s[0] / s[1]) / 0.05) ** 2)
    w = joint_weights(flat, flat @ A.T, F, distortion=0.05, smoothing=0)
    np.testing.assert_allclose(w, expected, rtol=1e-9)
    # Smoothing averages over triangles sharing a vertex: constants stay, values stay in range.
    np.testing.assert_allclose(joint_weights(flat, flat @ A.T, F, 0.05, 4), expected, rtol=1e-9)
    bent = flat.copy()
    bent[7] += [0.0, 0.0, 0.8]
    w0, w3 = joint_weights(flat, bent, F, 0.05, 0), joint_weights(flat, bent, F, 0.05, 3)
    assert w0.min() < w3.min() and w3.max() <= 1.0 and (w3 > 0).all()


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), s=st.floats(1e-2, 1e2), cfg=st.sampled_from(list(CONFIGS)))
def test_random_meshes_scale_and_rotation(seed, s, cfg):
    rng = np.random.default_rng(seed)
    S00, F = grid_mesh(7, 6, seed=seed)
    S01 = S00 + 0.3 * rng.standard_normal(S00.shape)
    G = random_rotation(rng)
    T10 = S00 @ G.T * s + rng.standard_normal(3)
    X = transfer(S00 @ G.T, S01 @ G.T, T10, F, **CONFIGS[cfg])
    np.testing.assert_allclose(centred(X), centred(s * S01 @ G.T), atol=1e-9 * s, rtol=0)
    R = random_rotation(rng)
    X = transfer(S00, S00 @ R.T, T10, F, **CONFIGS[cfg])
    np.testing.assert_allclose(centred(X), centred(T10 @ R.T), atol=1e-9 * s, rtol=0)


@pytest.mark.parametrize("cfg", ["lie-global-adaptive", "sumner-adaptive"])
def test_zero_area_target_triangle_acts_as_absent_under_adaptive_weights(anny_low, cfg):
    """The joint weights are averaged over neighbouring triangles: a triangle without weight must
    take no part in that average, so the result equals that of the mesh without the face."""
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    T10 = V[1, 0].copy()
    T10[F[100]] = T10[F[100]].mean(axis=0)
    X = transfer(V[0, 0], V[0, 2], T10, F, **CONFIGS[cfg])
    without = transfer(V[0, 0], V[0, 2], T10, np.delete(F, 100, axis=0), **CONFIGS[cfg])
    assert np.isfinite(X).all()
    np.testing.assert_allclose(X, without, atol=1e-9, rtol=0)
