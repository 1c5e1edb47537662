# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Joint-Aware on the target's one factor: the re-weighted normal equations solved by conjugate
gradients preconditioned by the unweighted factor (``least_squares.IteratedSystem``). What it
claims: it converges to the re-weighted solution, each step lowers the re-weighted energy, the
transfer is exactly that iteration (checked against SciPy's own preconditioned CG), no
factorisation runs per pose, the exactness properties of the transfer hold, inputs stay as given,
and the joint distortion measured in the kernel's pass is the joint weights' own."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from core_meshes import random_rotation, solver_parts

from liedt_addon.core import Transfer, factorisations
from liedt_addon.core.creases import JOINT_CANDIDATE
from liedt_addon.core.factorisations import cholmod, qdldl_ldl, superlu
from liedt_addon.core.joint_weights import JOINT_ITERATIONS, JointWeights
from liedt_addon.core.least_squares import IteratedSystem, LeastSquaresSystem
from liedt_addon.core.triangle_transfer import (
    GlobalFrameLieTriangleTransfer,
    LieTriangleTransfer,
)


def _bent(anny_low, a=0, b=1, q=5):
    """Target edges and joint factors of a real bend (posed source a, target rest b)."""
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"].astype(np.int64)
    kernel = GlobalFrameLieTriangleTransfer(V[a, 0], V[b, 0], F)
    Pv = np.ascontiguousarray(V[a, q][None].transpose(2, 0, 1))
    f = JointWeights(V[a, 0], F)(V[a, q])
    assert f.min() < 0.1  # the pose bends joints: a real re-weighting
    return V, F, kernel.target_edges(Pv), f


def _energy(X, T4, faces, weights, f):
    """sum_k f_k tr((E_k - T_k) M_k (E_k - T_k)^T) of vertices X (V, 3), spelt out."""
    e1 = X[faces[:, 1]] - X[faces[:, 0]] - T4[:, 0, :, 0].T
    e2 = X[faces[:, 2]] - X[faces[:, 0]] - T4[:, 1, :, 0].T
    m00, m01, m11 = weights[:3]
    return float(np.sum(f * (m00 * (e1 * e1).sum(1) + 2 * m01 * (e1 * e2).sum(1)
                             + m11 * (e2 * e2).sum(1))))


@pytest.mark.parametrize("weighting", ["area", "gradient"])
def test_the_iteration_converges_to_the_reweighted_solution_lowering_its_energy(anny_low,
                                                                                weighting):
    V, F, T4, f = _bent(anny_low)
    weights, solved = solver_parts(V[1, 0], F, weighting)
    base = LeastSquaresSystem(F, len(V[1, 0]), weights[:3], solved, iterative=True)
    exact = LeastSquaresSystem(F, len(V[1, 0]), [m * f for m in weights[:3]], solved).solve(T4)
    scale = np.abs(exact).max()
    energies = [_energy(IteratedSystem(base, f[:, None], k).solve(T4)[:, :, 0], T4, F, weights,
                        f) for k in range(6)]
    assert all(b < a for a, b in itertools.pairwise(energies))  # every step lowers it
    assert energies[-1] >= _energy(exact[:, :, 0], T4, F, weights, f)
    np.testing.assert_allclose(IteratedSystem(base, f[:, None], 80).solve(T4), exact,
                               atol=1e-9 * scale, rtol=0)


def test_the_adaptive_transfer_is_scipy_preconditioned_cg_from_the_plain_solution(anny_low):
    """The whole transfer against an independent assembly of G^T M F G and SciPy's PCG (same
    recurrence) preconditioned by SuperLU's factor of the unweighted matrix, started from the
    unweighted solution, JOINT_ITERATIONS steps; factors from JOINT_CANDIDATE up count as 1."""
    V, F, T4, f = _bent(anny_low)
    t = Transfer(V[0, 0], V[1, 0], F, adaptive=True, repair_creases=False)
    weights, solved = solver_parts(V[1, 0], F, t.solver.weighting)
    f = np.where(f < JOINT_CANDIDATE, f, 1.0)
    n_v, N = len(V[1, 0]), len(F)
    rows = np.arange(2 * N)
    G = sp.csr_matrix((np.r_[np.ones(2 * N), -np.ones(2 * N)],
                       (np.r_[rows, rows], np.r_[F[:, 1], F[:, 2], F[:, 0], F[:, 0]])),
                      shape=(2 * N, n_v))[:, solved]
    m00, m01, m11 = weights[:3]

    def W(g):  # per-triangle 2x2 weights times g, on the stacked (e1 rows, e2 rows) layout
        return sp.bmat([[sp.diags(m00 * g), sp.diags(m01 * g)],
                        [sp.diags(m01 * g), sp.diags(m11 * g)]])
    A = (G.T @ W(np.ones(N)) @ G).tocsc()
    AF = (G.T @ W(f) @ G).tocsc()
    lu = spla.splu(A)
    precondition = spla.LinearOperator(A.shape, matvec=lu.solve)
    X = np.zeros((n_v, 3, 1))
    for c in range(3):
        T = T4[c, :, :, 0].reshape(2 * N)
        x0 = lu.solve(G.T @ (W(np.ones(N)) @ T))
        X[solved, c, 0] = spla.cg(AF, G.T @ (W(f) @ T), x0=x0, M=precondition, rtol=0.0,
                                  atol=0.0, maxiter=JOINT_ITERATIONS)[0]
    pair = t._pair
    Pv = np.ascontiguousarray(V[0, 5][None].transpose(2, 0, 1))
    expected = t.solver._placement.place(X, V[0, 0], Pv, V[1, 0], np.ones(n_v), pair.terms)[0]
    np.testing.assert_allclose(t(V[0, 5]), expected, atol=1e-9, rtol=0)


def test_no_factorisation_runs_per_pose(anny_low, monkeypatch):
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    t = Transfer(V[0, 0], V[2, 0], F, adaptive=True)
    calls = []

    def counting(owner, name):
        real = getattr(owner, name)
        monkeypatch.setattr(owner, name, lambda *a, **k: calls.append(name) or real(*a, **k))
    counting(qdldl_ldl, "ldl")
    counting(qdldl_ldl, "fixed_ldl")
    counting(qdldl_ldl.LDLFactor, "update")
    counting(factorisations, "factorise")
    counting(superlu, "splu_factor")
    counting(cholmod, "CholmodFactor")
    out = t(V[0, 1:9])
    assert calls == []
    assert np.isfinite(out).all()
    # And the counting does see a factorisation: a new target factorises once.
    Transfer(V[0, 0], V[3, 0], F, adaptive=True)
    assert calls.count("ldl") == 1


def test_adaptive_exactness_identity_rigid_motion_and_same_rest(anny_low):
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    S0, T0 = V[0, 0], V[1, 0]
    t = Transfer(S0, T0, F, adaptive=True)
    np.testing.assert_allclose(t(S0), T0, atol=1e-12, rtol=0)  # identity pose -> target rest
    R = random_rotation(np.random.default_rng(5))
    shift = np.array([0.4, -1.2, 0.7])
    moved = t(S0 @ R.T + shift)
    # Rigid motion of the source -> the target rest moved by it (about the centroid placement).
    expected = (T0 - T0.mean(0)) @ R.T + T0.mean(0) + (S0 @ R.T + shift).mean(0) - S0.mean(0)
    np.testing.assert_allclose(moved - moved.mean(0), expected - expected.mean(0), atol=1e-9,
                               rtol=0)
    # Same rest: the transfer is the source pose, bent joints and all.
    same = Transfer(S0, S0, F, adaptive=True)
    for q in (3, 5, 8):
        np.testing.assert_allclose(same(V[0, q]), V[0, q], atol=1e-9, rtol=0)


def test_adaptive_transfers_leave_their_inputs_untouched(anny_low):
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"].copy()
    S0, T0, posed = V[0, 0].copy(), V[1, 0].copy(), V[0, 2:7].copy()
    t = Transfer(S0, T0, F, adaptive=True)
    t(posed)
    t(posed[0], strength=0.5)
    for given, kept in ((S0, V[0, 0]), (T0, V[1, 0]), (posed, V[0, 2:7]), (F, anny_low["faces"])):
        np.testing.assert_array_equal(given, kept)


@pytest.mark.parametrize("kernel", [GlobalFrameLieTriangleTransfer, LieTriangleTransfer])
@pytest.mark.parametrize("strength", [None, 0.6])
def test_the_kernels_distortion_gives_the_joint_weights_own_factors(anny_low, kernel, strength):
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"].astype(np.int64)
    k = kernel(V[2, 0], V[3, 0], F)
    poses = V[2, [1, 4, 5]].copy()
    poses[1, F[7]] = poses[1, F[7, 0]]  # one triangle collapsed by the pose
    Pv = np.ascontiguousarray(poses.transpose(2, 0, 1))
    t = None if strength is None else np.full(len(F), strength)
    d = np.empty((len(F), 3))
    T4 = k.target_edges(Pv, t, d)
    np.testing.assert_array_equal(T4, k.target_edges(Pv, t))  # the edges are the same
    joint = JointWeights(V[2, 0], F)
    np.testing.assert_allclose(joint.from_distortion(d), joint(poses), atol=1e-12, rtol=0)
