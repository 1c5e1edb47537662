# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The exact re-weighting of a system (``LeastSquaresSystem.reweighted``: one ordering per target,
values re-assembled by a scatter matrix, factorised in natural order; the reference the
Joint-Aware iteration converges to, tests/core/test_joint_aware_iteration.py) gives what a fresh
system with the re-weighted triangles gives; exactly ones skip the iteration; batches equal single
calls."""

import numpy as np
import pytest
from core_meshes import grid_mesh, random_rotation, solver_parts

from liedt_addon.core import Transfer, factorisations
from liedt_addon.core.factorisations import qdldl_ldl
from liedt_addon.core.joint_weights import JointWeights
from liedt_addon.core.least_squares import LeastSquaresSystem, ReweightedSystem

ADAPTIVE = {"method": "lie", "frame": "global", "weighting": "gradient", "adaptive": True}


def _systems(rest, faces, weighting):
    """The reweightable system of a target (what TargetSolver builds) and its ingredients."""
    weights, solved = solver_parts(rest, faces, weighting)
    system = LeastSquaresSystem(faces, len(rest), weights[:3], solved, reweightable=True)
    return system, weights, solved


# qdldl (its numeric update), and SciPy alone: SuperLU in the base factor's MMD or COLAMD ordering.
@pytest.mark.parametrize("factorisation", ["qdldl", "superlu-mmd", "superlu-colamd"])
@pytest.mark.parametrize("weighting", ["gradient", "area"])
def test_reweighted_solve_equals_a_fresh_system_with_the_reweighted_triangles(
        anny_full, weighting, factorisation, monkeypatch):
    if factorisation != "qdldl":
        monkeypatch.setattr(qdldl_ldl, "qdldl", None)
    if factorisation == "superlu-colamd":  # what meshes above MMD_MAX_UNKNOWNS get without qdldl
        monkeypatch.setattr(factorisations, "MMD_MAX_UNKNOWNS", 0)
    V = anny_full["verts"].astype(np.float64)
    F = anny_full["faces"]
    system, weights, solved = _systems(V[1, 0], F, weighting)
    assert system.factorisation == factorisation
    rng = np.random.default_rng(7)
    factors = rng.uniform(0.02, 1.0, len(F))  # far wider than the joint weights' spread
    T4 = rng.standard_normal((3, 2, len(F), 2))
    fresh = LeastSquaresSystem(F, len(V[1, 0]), [m * factors for m in weights[:3]], solved)
    expected = fresh.solve(T4)
    scale = np.abs(expected).max()
    # Twice: with qdldl the second pose re-factorises the first one's factor in place.
    for f in (factors, factors[::-1]):
        if f is not factors:
            expected = LeastSquaresSystem(F, len(V[1, 0]), [m * f for m in weights[:3]],
                                          solved).solve(T4)
        reweighted = system.reweighted(f)
        assert isinstance(reweighted, ReweightedSystem)
        np.testing.assert_allclose(reweighted.solve(T4), expected, atol=1e-10 * scale, rtol=0)
    # The base system's own factor is untouched by the re-weighted poses.
    np.testing.assert_allclose(system.solve(T4), LeastSquaresSystem(
        F, len(V[1, 0]), weights[:3], solved).solve(T4), atol=1e-10 * scale, rtol=0)
    if factorisation != "qdldl":
        # The fast path factorises in the base system's ordering: its fill is the fresh system's.
        fast = system.reweighted(factors)._lu
        fresh_lu = fresh._factor._lu
        assert fast.L.nnz + fast.U.nnz == fresh_lu.L.nnz + fresh_lu.U.nnz


def test_rigid_and_scaled_poses_give_exactly_one_and_skip_the_iteration(anny_full):
    V = anny_full["verts"].astype(np.float64)
    F = anny_full["faces"]
    S00, T10 = V[0, 0], V[1, 0]
    R = random_rotation(np.random.default_rng(3))
    joint = JointWeights(S00, F)
    adaptive = Transfer(S00, T10, F, **ADAPTIVE)
    plain = Transfer(S00, T10, F, method="lie", frame="global", weighting="gradient")
    for posed in (S00, S00 @ R.T + [0.3, -1.0, 2.0], 1.7 * S00):
        assert (joint(posed) == 1.0).all()
        assert adaptive.solver._reweighted(joint(posed)) is adaptive.solver._system
        # The target's own system, so the non-adaptive result with the same weighting (the same
        # factor; the non-adaptive system solves it by SuperLU's triangular solves: round-off).
        np.testing.assert_allclose(adaptive(posed), plain(posed), atol=1e-12, rtol=0)
    # A bent pose is re-weighted.
    assert adaptive.solver._reweighted(joint(V[0, 4])) is not adaptive.solver._system


def test_joint_weights_of_a_batch_equal_single_calls(anny_low):
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    joint = JointWeights(V[0, 0], F)
    batch = joint(V[0, 1:7])
    assert batch.shape == (6, len(F))
    for k in range(6):
        np.testing.assert_allclose(batch[k], joint(V[0, k + 1]), rtol=1e-14, atol=0)


def test_joint_weights_distortion_is_accurate_near_rigid():
    """d = log(s1 / s2) of an in-plane map close to a rotation, against numpy's SVD: the
    cancellation-free form keeps relative accuracy where s1^2 - s2^2 is tiny."""
    P, F = grid_mesh(5, 4, seed=2)
    flat = P.copy()
    flat[:, 2] = 0.0
    for eps in (1e-9, 1e-6, 1e-3):
        A = np.array([[1.0 + eps, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        d = np.log1p(eps)
        expected = 1.0 / (1.0 + (d / 0.05) ** 2)
        w = JointWeights(flat, F, smoothing=0)(flat @ A.T)
        np.testing.assert_allclose(1.0 - w, 1.0 - expected, rtol=1e-6)


def test_adaptive_batches_longer_than_a_chunk_equal_single_calls(anny_low):
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    t = Transfer(V[0, 0], V[3, 0], F, **ADAPTIVE)
    poses = V[0, [1, 2, 3, 4, 5, 6, 0]]  # more than POSE_CHUNK, and the rest pose (no re-weighting)
    batch = t(poses)
    for k in range(len(poses)):
        np.testing.assert_allclose(batch[k], t(poses[k]), atol=1e-12, rtol=0)


def test_reweighted_systems_keep_their_own_values_when_interleaved(anny_low, monkeypatch):
    """With qdldl one work factor per target is re-factorised in place: a system made, then another
    made (another pose, another thread), then the first solved again must still solve its own
    weights; solving twice without anything in between re-factorises nothing."""
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    system, weights, solved = _systems(V[1, 0], F, "gradient")
    assert system.factorisation == "qdldl"
    rng = np.random.default_rng(11)
    f1, f2 = rng.uniform(0.05, 1.0, (2, len(F)))
    T4 = rng.standard_normal((3, 2, len(F), 1))
    expected = [LeastSquaresSystem(F, len(V[1, 0]), [m * f for m in weights[:3]], solved).solve(T4)
                for f in (f1, f2)]
    scale = max(np.abs(e).max() for e in expected)
    first, second = system.reweighted(f1), system.reweighted(f2)
    updates = []
    real = qdldl_ldl.LDLFactor.update
    monkeypatch.setattr(qdldl_ldl.LDLFactor, "update",
                        lambda self, upper: updates.append(1) or real(self, upper))
    for system_, want in ((first, expected[0]), (first, expected[0]), (second, expected[1])):
        np.testing.assert_allclose(system_.solve(T4), want, atol=1e-10 * scale, rtol=0)
    assert len(updates) == 2  # first's values back once, then second's; the repeat solved only
