# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Crease repair (core.creases): the result's folds that the source pose does not have are solved
away, the source's own creases are carried over, and a pose that does not fold comes out
bit-identical. Fold counts come from ``metrics.locally_inverted_triangles`` (one SVD per triangle),
not from the repair's own detection."""

import numpy as np
import pytest
from core_meshes import grid_mesh, random_rotation

from liedt_addon.core import ParameterError, Transfer, metrics
from liedt_addon.core.creases import CreaseRepair

PATHS = {"adaptive": {"adaptive": True}, "global": {"adaptive": False}}


def tube(radius, n_around=24, n_len=40, length=4.0):
    """Open cylinder along z, centred at the origin: n_len rings of n_around vertices."""
    u = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    t, u = np.meshgrid(np.linspace(0, 1, n_len), u, indexing="ij")
    P = np.stack([radius * np.cos(u), radius * np.sin(u), length * t - length / 2], -1)
    i, j = np.arange(n_len - 1)[:, None], np.arange(n_around)[None]
    a, b = (i * n_around + j).ravel(), (i * n_around + (j + 1) % n_around).ravel()
    c, d = ((i + 1) * n_around + (j + 1) % n_around).ravel(), ((i + 1) * n_around + j).ravel()
    return P.reshape(-1, 3), np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def bend(P, angle, blend):
    """The upper half turned by ``angle`` about the x axis, blended linearly over |z| < blend:
    a skinned elbow."""
    th = angle * np.clip((P[:, 2] + blend) / (2 * blend), 0, 1)
    c, s = np.cos(th), np.sin(th)
    return np.stack([P[:, 0], c * P[:, 1] - s * P[:, 2], s * P[:, 1] + c * P[:, 2]], -1)


@pytest.fixture(scope="module")
def elbow():
    """A tube bent sharply at its middle onto a thinner tube: the source pose has no fold, the
    transfer folds a few triangles on the inside of the bend."""
    S0, F = tube(0.3)
    T0, _ = tube(0.25)
    S1 = bend(S0, 2.6, 0.2)
    return S0, S1, T0, F, metrics.triangle_neighbourhoods(F, len(S0))


@pytest.mark.parametrize("path", PATHS)
def test_folds_the_source_does_not_have_are_repaired(elbow, path):
    S0, S1, T0, F, nb = elbow
    assert metrics.locally_inverted_triangles(S1, S0, F, nb) == 0
    before = Transfer(S0, T0, F, repair_creases=False, **PATHS[path])(S1)
    after = Transfer(S0, T0, F, repair_creases=True, **PATHS[path])(S1)
    assert metrics.locally_inverted_triangles(before, T0, F, nb) >= 3
    assert metrics.locally_inverted_triangles(after, T0, F, nb) == 0
    assert np.isfinite(after).all()
    # A local repair: the tube keeps its place and shape away from the elbow.
    far = np.abs(T0[:, 2]) > 1.0
    assert np.abs(after - before)[far].max() < 0.05 * np.abs(before - before.mean(0)).max()


def test_the_adaptive_default_repairs_and_the_fast_default_does_not(elbow):
    S0, S1, T0, F, _ = elbow
    assert Transfer(S0, T0, F, adaptive=True).repair_creases
    assert not Transfer(S0, T0, F).repair_creases
    np.testing.assert_array_equal(Transfer(S0, T0, F, adaptive=True)(S1),
                                  Transfer(S0, T0, F, adaptive=True, repair_creases=True)(S1))
    np.testing.assert_array_equal(Transfer(S0, T0, F)(S1),
                                  Transfer(S0, T0, F, repair_creases=False)(S1))


@pytest.mark.parametrize("path", PATHS)
def test_a_pose_that_does_not_fold_is_bit_identical(anny_full, path):
    V, F = anny_full["verts"].astype(np.float64), anny_full["faces"]
    plain = Transfer(V[0, 0], V[1, 0], F, repair_creases=False, **PATHS[path])(V[0, 1])
    assert metrics.locally_inverted_triangles(plain, V[1, 0], F) == 0
    repaired = Transfer(V[0, 0], V[1, 0], F, repair_creases=True, **PATHS[path])(V[0, 1])
    np.testing.assert_array_equal(repaired, plain)


@pytest.mark.parametrize("path", PATHS)
def test_in_a_batch_only_the_folding_poses_change(anny_full, elbow, path):
    """Poses are solved a few at a time: a folding pose among others is repaired alone."""
    V, F = anny_full["verts"].astype(np.float64), anny_full["faces"]
    poses = V[0, [1, 8, 3, 4]]
    plain = Transfer(V[0, 0], V[1, 0], F, repair_creases=False, **PATHS[path])(poses)
    t = Transfer(V[0, 0], V[1, 0], F, repair_creases=True, **PATHS[path])
    repaired = t(poses)
    for k in range(len(poses)):
        np.testing.assert_allclose(repaired[k], t(poses[k]), atol=1e-12, rtol=0)
        folds = metrics.locally_inverted_triangles(plain[k], V[1, 0], F)
        if folds == 0:
            np.testing.assert_array_equal(repaired[k], plain[k])
    plain_folds, repaired_folds = (
        sum(metrics.locally_inverted_triangles(x, V[1, 0], F) for x in batch)
        for batch in (plain, repaired))
    assert repaired_folds < plain_folds


def test_fewer_folds_than_the_ground_truth_on_the_strongest_anny_bends(anny_full):
    """The two most bent poses of two target subjects: the default (adaptive) transfer folds
    fewer triangles than the exact answer has creases, and stays as accurate."""
    V, F = anny_full["verts"].astype(np.float64), anny_full["faces"]
    nb = metrics.triangle_neighbourhoods(F, V.shape[2])
    folds = {True: 0, False: 0}
    error = {True: 0.0, False: 0.0}
    truth = 0
    for a, b in ((0, 1), (3, 4)):
        for repair in (True, False):
            X = Transfer(V[a, 0], V[b, 0], F, adaptive=True, repair_creases=repair)(V[a, [4, 8]])
            folds[repair] += sum(metrics.locally_inverted_triangles(x, V[b, 0], F, nb) for x in X)
            error[repair] += sum(metrics.rigid_error(x, V[b, q]) for x, q in zip(X, (4, 8)))
        truth += sum(metrics.locally_inverted_triangles(V[b, q], V[b, 0], F, nb) for q in (4, 8))
    assert folds[True] < folds[False] and folds[True] <= truth
    assert error[True] <= 1.01 * error[False]


def test_the_source_creases_are_carried_over(anny_full):
    """Onto the source's own rest the transfer gives the source pose, creases included."""
    V, F = anny_full["verts"].astype(np.float64), anny_full["faces"]
    assert metrics.locally_inverted_triangles(V[0, 8], V[0, 0], F) > 0
    X = Transfer(V[0, 0], V[0, 0], F, adaptive=True, repair_creases=True)(V[0, 8])
    np.testing.assert_allclose(X, V[0, 8], atol=1e-9, rtol=0)


def test_detection_equals_the_metric(anny_full):
    """The repair's Newton-iteration test against the metric's SVD, triangle by triangle: on
    transfers, on ground-truth poses against other subjects' rests, and on noisy grids (flat
    and reflected neighbourhoods take the SVD fallback)."""
    V, F = anny_full["verts"].astype(np.float64), anny_full["faces"]
    nb = metrics.triangle_neighbourhoods(F, V.shape[2])
    cr = CreaseRepair(F, V.shape[2])
    X = Transfer(V[2, 0], V[3, 0], F, adaptive=True, repair_creases=False)(V[2, [4, 6, 8]])
    cases = [(x, V[3, 0]) for x in X] + [(V[b, q], V[a, 0]) for a, b, q in
                                         ((0, 0, 8), (1, 4, 4), (4, 2, 6), (3, 0, 2))]
    inverted = 0
    for P, rest in cases:
        expected = metrics.locally_inverted_mask(P, rest, F, nb)
        np.testing.assert_array_equal(cr.folded(rest, P), expected)
        inverted += expected.sum()
    assert inverted > 20
    rng = np.random.default_rng(7)
    for seed in range(6):
        P, f = grid_mesh(7, 6, seed=seed)
        if seed % 2:
            P[:, 2] = 0.0  # flat: rank-2 covariances
        Q = (P + 0.4 * rng.standard_normal(P.shape)) @ random_rotation(rng).T
        if seed == 4:
            Q[:, 0] *= -1.0  # mirrored: reflections fit best
        expected = metrics.locally_inverted_mask(Q, P, f)
        np.testing.assert_array_equal(CreaseRepair(f, len(P)).folded(P, Q), expected)


def test_repair_creases_must_be_a_flag(elbow):
    S0, _, T0, F, _ = elbow
    with pytest.raises(ParameterError, match="repair_creases"):
        Transfer(S0, T0, F, repair_creases="yes")


def test_folds_are_looked_for_where_the_joint_factors_say(anny_full):
    """With adaptive weights only triangles below FOLD_CANDIDATE are tested: on the strongest
    Anny bends every fold of the unrepaired result (counted by the metric) is among them, and the
    restricted test finds exactly those folds."""
    from liedt_addon.core.creases import FOLD_CANDIDATE
    from liedt_addon.core.joint_weights import JointWeights

    V, F = anny_full["verts"].astype(np.float64), anny_full["faces"]
    cr = CreaseRepair(F, V.shape[2])
    looked = 0.0
    for a, b in ((1, 2), (4, 0)):
        t = Transfer(V[a, 0], V[b, 0], F, adaptive=True, repair_creases=False)
        joint = JointWeights(V[a, 0], F)
        for q in (4, 8):
            X = t(V[a, q])
            among = joint(V[a, q]) < FOLD_CANDIDATE
            expected = metrics.locally_inverted_mask(X, V[b, 0], F)
            assert expected.any() and not (expected & ~among).any()
            np.testing.assert_array_equal(cr.folded(V[b, 0], X, among), expected)
            looked = max(looked, among.mean())
    assert looked < 0.5  # the restriction saves most of the test
