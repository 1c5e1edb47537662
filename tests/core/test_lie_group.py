# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The group SO(3) x G_P x G_S: canonical frames, in-plane deformations, exp/log."""

import numpy as np
import pytest
from core_meshes import random_rotation
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from liedt_addon.core.lie_group import (
    canonical_frames,
    deformation_power,
    gp_exp,
    gp_log,
    inplane_deformation,
    so3_exp,
    so3_log,
)

rng = np.random.default_rng(7)


def test_canonical_frame_maps_edges_to_canonical_triangle():
    e1, e2 = rng.standard_normal((2, 500, 3))
    R, a1, a2, b2, valid = canonical_frames(e1, e2)
    assert valid.all()
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    c1 = np.einsum("kij,kj->ki", R, e1)
    c2 = np.einsum("kij,kj->ki", R, e2)
    np.testing.assert_allclose(c1[:, 1:], 0.0, atol=1e-12)
    np.testing.assert_allclose(c2[:, 2], 0.0, atol=1e-12)
    assert (c1[:, 0] > 0).all() and (c2[:, 1] > 0).all()
    np.testing.assert_allclose(c1[:, 0], a1, rtol=1e-12)
    np.testing.assert_allclose(c2[:, 0], a2, atol=1e-12)
    np.testing.assert_allclose(c2[:, 1], b2, rtol=1e-12)


def test_degenerate_triangles_are_flagged_and_finite():
    e1 = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1, 1], [1.0, 0, 0]])
    e2 = np.array([[1.0, 0, 0], [2.0, 0, 0], [0.0, 0, 0], [0.0, 1e-3, 0]])
    R, a1, a2, b2, valid = canonical_frames(e1, e2)
    assert valid.tolist() == [False, False, False, True]
    assert np.isfinite(R).all() and np.isfinite([a1, a2, b2]).all()


def test_inplane_deformation_reproduces_the_deformed_canonical_triangle():
    a1, b2, c1, d2 = rng.uniform(0.1, 3.0, (4, 200))
    a2, c2 = rng.uniform(-2, 2, (2, 200))
    S, F, H = inplane_deformation(a1, a2, b2, c1, c2, d2)
    assert (S > 0).all() and (H > 0).all()
    PS = S[:, None, None] * np.stack([np.stack([np.ones_like(F), F], -1),
                                      np.stack([np.zeros_like(H), H], -1)], -2)
    Ca = np.stack([np.stack([a1, a2], -1), np.stack([np.zeros_like(b2), b2], -1)], -2)
    Cb = np.stack([np.stack([c1, c2], -1), np.stack([np.zeros_like(d2), d2], -1)], -2)
    np.testing.assert_allclose(PS @ Ca, Cb, atol=1e-12)


def test_so3_exp_matches_scipy_and_log_inverts_it():
    axes = rng.standard_normal((1000, 3))
    w = axes / np.linalg.norm(axes, axis=1, keepdims=True) * rng.uniform(0, np.pi - 1e-3, (1000, 1))
    R = so3_exp(w)
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-13)
    np.testing.assert_allclose(so3_log(R), w, atol=1e-12)


@pytest.mark.parametrize("gap", [0.0, 1e-12, 1e-9, 1e-6, 1e-3])
def test_so3_exp_log_round_trip_near_pi(gap):
    axes = rng.standard_normal((300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    R = Rotation.from_rotvec(axes * (np.pi - gap)).as_matrix()
    w = so3_log(R)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), np.pi - gap, atol=1e-9)
    np.testing.assert_allclose(so3_exp(w), R, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-300, 1e-15, 1e-8, 1e-4])
def test_so3_log_near_identity_has_no_bias(angle):
    axis = np.array([[0.6, -0.8, 0.0]])
    R = Rotation.from_rotvec(axis * angle).as_matrix()
    w = so3_log(R)
    np.testing.assert_allclose(w, axis * angle, atol=1e-17, rtol=1e-9)
    assert so3_log(np.eye(3)[None]).tolist() == [[0.0, 0.0, 0.0]]


@given(F=st.floats(-50, 50), h=st.floats(-8, 8))
def test_gp_exp_log_round_trip(F, h):
    H = np.exp(h)
    f, hh = gp_log(np.array(F), np.array(H))
    F2, H2 = gp_exp(f, hh)
    assert np.isclose(F2, F, rtol=1e-10, atol=1e-12) and np.isclose(H2, H, rtol=1e-12)


def test_gp_log_is_the_matrix_logarithm():
    from scipy.linalg import expm

    for F, H in [(0.3, 2.0), (-1.5, 0.2), (2.0, 1.0), (0.7, 1.0 + 1e-12)]:
        f, h = gp_log(np.array(F), np.array(H))
        np.testing.assert_allclose(expm(np.array([[0.0, f], [0.0, h]])), [[1.0, F], [0.0, H]],
                                   atol=1e-12)


@settings(max_examples=50)
@given(seed=st.integers(0, 2**32 - 1), t=st.floats(-1, 2))
def test_deformation_power_is_a_one_parameter_subgroup(seed, t):
    r = np.random.default_rng(seed)
    W = random_rotation(r)[None]
    S, H = np.exp(r.uniform(-1, 1, (2, 1)))
    F = r.uniform(-2, 2, 1)
    # g^t g^(1-t) = g for every component; g^0 = identity; g^1 = g.
    Wa, Sa, Fa, Ha = deformation_power(W, S, F, H, np.array([t]))
    Wb, Sb, Fb, Hb = deformation_power(W, S, F, H, np.array([1.0 - t]))
    np.testing.assert_allclose(Wa @ Wb, W, atol=1e-10)
    np.testing.assert_allclose(Sa * Sb, S, rtol=1e-12)
    Pa = np.array([[1, Fa[0]], [0, Ha[0]]])
    Pb = np.array([[1, Fb[0]], [0, Hb[0]]])
    np.testing.assert_allclose(Pa @ Pb, [[1, F[0]], [0, H[0]]], atol=1e-10)
    W0, S0, F0, H0 = deformation_power(W, S, F, H, np.array([0.0]))
    np.testing.assert_allclose(W0[0], np.eye(3), atol=1e-15)
    assert S0[0] == 1.0 and F0[0] == 0.0 and H0[0] == 1.0
