# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""TargetSolver: the factorisation's object, the cache of per-source work, progress and
cancellation."""

import numpy as np
import pytest

from liedt_addon.core import TargetSolver, Transfer, factorisations, least_squares, solver, transfer
from liedt_addon.core.factorisations import cholmod, qdldl_ldl, superlu


class _Counting:
    """Wraps a triangle-transfer class and counts how many kernels get built."""

    def __init__(self, cls):
        self.cls, self.built = cls, 0

    def __call__(self, *args):
        self.built += 1
        return self.cls(*args)


@pytest.fixture
def count_kernels(monkeypatch):
    key = ("lie", "global")  # the default method and frame
    counter = _Counting(solver._TRIANGLE_TRANSFERS[key])
    monkeypatch.setitem(solver._TRIANGLE_TRANSFERS, key, counter)
    return counter


@pytest.mark.parametrize("method", ["lie", "sumner", "offset"])
def test_target_solver_gives_what_transfer_gives(anny_low, method):
    V, F = anny_low["verts"], anny_low["faces"]
    s = TargetSolver(V[1, 0], F, method=method)
    for src in (0, 2):  # one solver, two sources
        expected = transfer(V[src, 0], V[src, 1:4], V[1, 0], F, method=method)
        np.testing.assert_allclose(s(V[src, 0], V[src, 1:4]), expected, atol=1e-12, rtol=0)
    assert s.n_components == (0 if method == "offset" else 1)


def test_repeated_bases_build_their_kernel_once(anny_low, count_kernels):
    V, F = anny_low["verts"], anny_low["faces"]
    t = Transfer(V[0, 0], V[1, 0], F)
    assert count_kernels.built == 1
    first = t(V[0, 5], source_rest=V[0, 3], target_rest=V[1, 3])
    for _ in range(3):  # fresh copies of the same content: found by content, not identity
        again = t(V[0, 5], source_rest=V[0, 3].copy(), target_rest=V[1, 3].copy())
        np.testing.assert_array_equal(again, first)
    assert count_kernels.built == 2
    t(V[0, 5])
    assert count_kernels.built == 2


def test_changed_content_is_not_served_from_the_cache(anny_low):
    """A base edited in place between calls (the same array object) must be re-prepared."""
    V, F = anny_low["verts"].astype(np.float64), anny_low["faces"]
    t = Transfer(V[0, 0], V[1, 0], F)
    base = V[0, 3].copy()
    t(V[0, 5], source_rest=base)
    base[:] = V[0, 4]
    np.testing.assert_allclose(t(V[0, 5], source_rest=base),
                               Transfer(V[0, 0], V[1, 0], F)(V[0, 5], source_rest=V[0, 4]),
                               atol=1e-12, rtol=0)


def test_cache_is_bounded_and_the_transfer_keeps_its_own_pair(anny_low, count_kernels):
    V, F = anny_low["verts"].astype(np.float64), anny_low["faces"]
    t = Transfer(V[0, 0], V[1, 0], F)
    for k in range(solver.PAIR_CACHE_SIZE + 3):
        t(V[0, 5], source_rest=V[0, 0] + 1e-3 * k)
    assert len(t.solver._pairs) <= solver.PAIR_CACHE_SIZE
    expected = transfer(V[0, 0], V[0, 5], V[1, 0], F)
    built = count_kernels.built
    np.testing.assert_allclose(t(V[0, 5]), expected, atol=1e-12)
    assert count_kernels.built == built  # the constructor's bases were never evicted


@pytest.mark.parametrize("method", ["lie", "offset"])
def test_progress_reports_the_stages_in_order(anny_low, method):
    V, F = anny_low["verts"], anny_low["faces"]
    calls = []
    Transfer(V[0, 0], V[1, 0], F, method=method, progress=lambda s, f: calls.append((s, f)))
    stages = [s for s, _ in calls]
    expected = ["assembly", "factorisation", "placement", "frames", "done"]
    assert stages == (expected if method == "lie" else ["frames", "done"])
    fractions = [f for _, f in calls]
    assert fractions == sorted(fractions) and 0.0 <= fractions[0] and calls[-1] == ("done", 1.0)


def test_target_solver_reports_done_once(anny_low):
    V, F = anny_low["verts"], anny_low["faces"]
    calls = []
    TargetSolver(V[1, 0], F, progress=lambda s, f: calls.append(s))
    assert calls == ["assembly", "factorisation", "placement", "done"]


class _Cancelled(Exception):
    pass


@pytest.mark.parametrize("at", ["assembly", "factorisation", "frames"])
def test_raising_from_progress_cancels_before_the_next_stage(anny_low, monkeypatch, at):
    factorised = []
    real = qdldl_ldl.ldl  # qdldl's factorisation, of every system here
    monkeypatch.setattr(qdldl_ldl, "ldl",
                        lambda A, *args: factorised.append(1) or real(A, *args))

    def progress(stage, fraction):
        if stage == at:
            raise _Cancelled(stage)

    V, F = anny_low["verts"], anny_low["faces"]
    with pytest.raises(_Cancelled, match=at):
        Transfer(V[0, 0], V[1, 0], F, progress=progress)
    assert bool(factorised) == (at == "frames")  # cancelled at or before factorisation: none ran


def test_later_calls_report_no_progress(anny_low):
    V, F = anny_low["verts"], anny_low["faces"]
    calls = []
    t = Transfer(V[0, 0], V[1, 0], F, progress=lambda s, f: calls.append(s))
    n = len(calls)
    t(V[0, 4], source_rest=V[0, 2])
    assert len(calls) == n


@pytest.mark.parametrize("factorisation", factorisations.FACTORISATIONS)
def test_every_factorisation_gives_the_same_result(anny_full, factorisation, monkeypatch):
    V, F = anny_full["verts"], anny_full["faces"]
    default = Transfer(V[0, 0], V[1, 0], F)
    assert default.solver.factorisation == "qdldl"  # 13.7k unknowns, qdldl installed
    monkeypatch.setattr(factorisations, "choose_factorisation", lambda n, r, g: factorisation)
    other = Transfer(V[0, 0], V[1, 0], F)
    assert other.solver.factorisation == factorisation
    np.testing.assert_allclose(other(V[0, 1:4]), default(V[0, 1:4]), atol=1e-9, rtol=0)


def test_the_factorisation_is_chosen_by_size_and_use(monkeypatch):
    from liedt_addon.core import memory

    choose = factorisations.choose_factorisation
    assert choose(13_714, False) == choose(54_844, False) == choose(219_364, True) == "qdldl"
    assert choose(219_364, False) == choose(877_444, False) == "cholmod"  # fixed, large
    assert choose(219_364, False, release_gil=True) == "qdldl"  # CHOLMOD holds the GIL
    monkeypatch.setattr(memory, "BUDGET_BYTES", memory.factor_bytes(219_364) - 1)
    assert choose(219_364, False) == "qdldl"  # no room for CHOLMOD's margin: never called
    monkeypatch.setattr(memory, "BUDGET_BYTES", None)
    assert choose(40_000_000, False) == "qdldl"  # its 32-bit indices would overflow
    monkeypatch.setattr(cholmod, "cholespy", None)  # windows-arm64: no cholespy wheel
    assert choose(219_364, False) == "qdldl"
    monkeypatch.setattr(qdldl_ldl, "qdldl", None)  # SciPy alone
    assert choose(13_714, False) == choose(13_714, True) == "superlu-mmd"
    assert choose(219_364, False) == "superlu-colamd"


def test_cholmod_solves_like_a_dense_solver():
    """CHOLMOD's factor (through cholespy) against numpy's dense solve: several columns, one
    column, column-major right-hand sides (what the system passes), a diagonal matrix."""
    import scipy.sparse as sp

    rng = np.random.default_rng(5)
    for A in (_spd(300, 1), _spd(60, 2, density=0.2), sp.diags(rng.uniform(1, 2, 40)).tocsc()):
        factor = factorisations.factorise(A, "cholmod")
        assert isinstance(factor, cholmod.CholmodFactor)
        expected = np.linalg.solve(A.toarray(), b := rng.standard_normal((A.shape[0], 5)))
        np.testing.assert_allclose(factor.solve(np.asfortranarray(b)), expected, rtol=1e-9,
                                   atol=1e-12)
        np.testing.assert_allclose(factor.solve(b[:, :1]), expected[:, :1], rtol=1e-9,
                                   atol=1e-12)


def test_cholmod_leaves_the_callers_matrix_as_it_was():
    """cholespy sorts and re-allocates CSC arrays in place; the engine hands it a copy."""
    A = _spd(200, 6)
    A.sort_indices()
    before = [a.copy() for a in (A.data, A.indices, A.indptr)]
    factorisations.factorise(A, "cholmod")
    for a, b in zip((A.data, A.indices, A.indptr), before):
        np.testing.assert_array_equal(a, b)


def test_a_singular_system_with_cholmod_is_a_topology_error():
    import scipy.sparse as sp

    from liedt_addon.core import TopologyError

    A = sp.csc_matrix(np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    with pytest.raises(TopologyError, match="singular .*Matrix is not positive definite"):
        factorisations.factorise(A, "cholmod")


def test_cholmod_is_refused_clearly_where_it_would_not_fit(monkeypatch):
    from liedt_addon.core import OutOfMemoryError, memory

    monkeypatch.setattr(memory, "BUDGET_BYTES", 1)
    with pytest.raises(OutOfMemoryError, match="CHOLMOD's factorisation of 300 unknowns"):
        factorisations.factorise(_spd(300, 1), "cholmod")
    monkeypatch.setattr(cholmod, "cholespy", None)
    with pytest.raises(least_squares.ParameterError, match="needs the cholespy package"):
        factorisations.factorise(_spd(300, 1), "cholmod")


def test_a_large_fixed_system_solves_with_cholmod_as_qdldl_does(anny_low, monkeypatch):
    """Above CHOLMOD_MIN_UNKNOWNS fixed systems factorise with CHOLMOD; the poses are qdldl's."""
    V, F = anny_low["verts"], anny_low["faces"]
    small = Transfer(V[0, 0], V[1, 0], F)
    assert small.solver.factorisation == "qdldl"
    adaptive_small = Transfer(V[0, 0], V[1, 0], F, adaptive=True)
    monkeypatch.setattr(factorisations, "CHOLMOD_MIN_UNKNOWNS", 100)
    large = Transfer(V[0, 0], V[1, 0], F)
    assert large.solver.factorisation == "cholmod"
    assert isinstance(large.solver._system._factor, cholmod.CholmodFactor)
    # Joint-Aware iterates on the target's one fixed factor: CHOLMOD's too, with the same result.
    adaptive_large = Transfer(V[0, 0], V[1, 0], F, adaptive=True)
    assert adaptive_large.solver.factorisation == "cholmod"
    np.testing.assert_allclose(adaptive_large(V[0, 1:5]), adaptive_small(V[0, 1:5]), atol=1e-9,
                               rtol=0)
    assert Transfer(V[0, 0], V[1, 0], F, release_gil=True).solver.factorisation == "qdldl"
    assert TargetSolver(V[1, 0], F, release_gil=True).factorisation == "qdldl"
    assert TargetSolver(V[1, 0], F).factorisation == "cholmod"
    np.testing.assert_allclose(large(V[0, 1:5]), small(V[0, 1:5]), atol=1e-9, rtol=0)


def test_a_fixed_system_solves_on_qdldls_factor_read_out_as_qdldl_itself_does(anny_low,
                                                                             monkeypatch):
    """A system that is never re-weighted reads qdldl's factor out once and solves it with
    SuperLU's triangular solves; qdldl's own per-column solve gives the same poses."""
    V, F = anny_low["verts"], anny_low["faces"]
    blocked = Transfer(V[0, 0], V[1, 0], F)
    assert blocked.solver.factorisation == "qdldl"
    assert isinstance(blocked.solver._system._factor, qdldl_ldl.BlockedLDL)
    monkeypatch.setattr(superlu, "BLOCKED_SOLVES", False)
    own = Transfer(V[0, 0], V[1, 0], F)
    assert isinstance(own.solver._system._factor, qdldl_ldl.LDLFactor)
    np.testing.assert_allclose(blocked(V[0, 1:5]), own(V[0, 1:5]), atol=1e-9, rtol=0)
    np.testing.assert_allclose(blocked(V[0, 2]), own(V[0, 2]), atol=1e-9, rtol=0)


def _spd(n, seed, density=0.03):
    """A random sparse symmetric positive definite matrix (CSC, both triangles)."""
    import scipy.sparse as sp

    rng = np.random.default_rng(seed)
    S = sp.random(n, n, density=density, random_state=rng, format="csc")
    return (S @ S.T + sp.identity(n)).tocsc()


@pytest.mark.parametrize("chunk", [1 << 20, 7])
def test_the_read_out_factor_solves_like_a_dense_solver(monkeypatch, chunk):
    """_BlockedLDL against numpy's dense solve, several columns, also with the read-out moving a
    few entries at a time (chunk 7: many windows) and on a diagonal matrix (L empty)."""
    import scipy.sparse as sp

    monkeypatch.setattr(qdldl_ldl, "SHIFT_CHUNK", chunk)
    rng = np.random.default_rng(3)
    for A in (_spd(300, 1), _spd(60, 2, density=0.2), sp.diags(rng.uniform(1, 2, 40)).tocsc()):
        factor, order = qdldl_ldl.fixed_ldl(A)
        assert isinstance(factor, qdldl_ldl.BlockedLDL)
        b = rng.standard_normal((A.shape[0], 5))
        x = np.empty_like(b)
        x[order] = factor.solve(np.asfortranarray(b[order]))
        np.testing.assert_allclose(x, np.linalg.solve(A.toarray(), b), rtol=1e-9, atol=1e-12)


def test_without_memory_to_read_the_factor_out_qdldl_solves_alone(anny_low, monkeypatch):
    from liedt_addon.core import memory
    from liedt_addon.core.least_squares import LeastSquaresSystem, edge_weights

    V, F = anny_low["verts"], anny_low["faces"]
    weights = edge_weights(V[1, 0].astype(float), F, "area", np.ones(len(F), bool))[:3]
    solved = np.arange(1, V.shape[2])
    blocked = LeastSquaresSystem(F, V.shape[2], weights, solved)
    monkeypatch.setattr(memory, "BUDGET_BYTES", 1)
    alone = LeastSquaresSystem(F, V.shape[2], weights, solved)
    assert isinstance(alone._factor, qdldl_ldl.LDLFactor)
    np.testing.assert_array_equal(alone.solved, solved)  # the assembly's order, not qdldl's
    T4 = np.random.default_rng(0).standard_normal((3, 2, len(F), 2))
    np.testing.assert_allclose(alone.solve(T4), blocked.solve(T4), atol=1e-9, rtol=0)


def test_out_of_memory_while_reading_the_factor_out_keeps_qdldls_factor(monkeypatch):
    real = qdldl_ldl.ldl

    class Failing:
        def factors(self):
            raise MemoryError

    def ldl(A, *args):
        factor = real(A, *args)
        factor._solver, factor.real_solver = Failing(), factor._solver
        return factor
    monkeypatch.setattr(qdldl_ldl, "ldl", ldl)
    A = _spd(50, 4)
    factor, order = qdldl_ldl.fixed_ldl(A)
    assert isinstance(factor, qdldl_ldl.LDLFactor) and order is None
    factor._solver = factor.real_solver
    b = np.random.default_rng(1).standard_normal((50, 2))
    np.testing.assert_allclose(factor.solve(b), np.linalg.solve(A.toarray(), b), rtol=1e-9)


def test_the_triangular_solves_are_used_only_if_scipy_has_them_as_called(monkeypatch):
    assert superlu.gstrs_works()  # the pinned SciPy has them
    monkeypatch.setattr(superlu, "_gstrs", None)
    assert not superlu.gstrs_works()

    def other_signature(*args):
        raise TypeError("gstrs() takes 3 arguments")
    monkeypatch.setattr(superlu, "_gstrs", other_signature)
    assert not superlu.gstrs_works()
    monkeypatch.setattr(superlu, "_gstrs", lambda *a: (np.zeros((2, 1)), 0))
    assert not superlu.gstrs_works()  # runs, but not as expected


def test_owned_gives_the_owner_of_a_whole_view_and_a_copy_of_any_other_view():
    owner = np.arange(10.0)
    assert qdldl_ldl.owned(owner) is owner
    assert qdldl_ldl.owned(owner[:]) is owner
    part = qdldl_ldl.owned(owner[2:])
    assert part.base is None and part.flags.owndata and list(part) == list(owner[2:])
    assert qdldl_ldl.owned(owner[::2]).flags.owndata


def test_without_qdldl_the_superlu_path_gives_the_same_result(anny_low, monkeypatch):
    V, F = anny_low["verts"], anny_low["faces"]
    expected = Transfer(V[0, 0], V[1, 0], F, adaptive=True)(V[0, 1:3])
    monkeypatch.setattr(qdldl_ldl, "qdldl", None)
    t = Transfer(V[0, 0], V[1, 0], F, adaptive=True)
    assert t.solver.factorisation == "superlu-mmd"
    np.testing.assert_allclose(t(V[0, 1:3]), expected, atol=1e-9, rtol=0)


def test_large_mesh_path_one_pose_per_solve_gives_the_same_batch(anny_low, monkeypatch):
    """Above WIDE_SOLVE_MAX_UNKNOWNS poses go one per solve call; results must not change."""
    from liedt_addon.core import least_squares

    V, F = anny_low["verts"], anny_low["faces"]
    w = np.linspace(0.0, 1.0, V.shape[2])
    wide = Transfer(V[0, 0], V[1, 0], F)(V[0, 1:], strength=0.8, weights=w)
    monkeypatch.setattr(least_squares, "WIDE_SOLVE_MAX_UNKNOWNS", 10)
    t = Transfer(V[0, 0], V[1, 0], F)
    assert not t.solver._system.wide
    np.testing.assert_allclose(t(V[0, 1:], strength=0.8, weights=w), wide, atol=1e-12, rtol=0)
    np.testing.assert_allclose(t(V[0, 3], strength=0.8, weights=w), wide[2], atol=1e-12, rtol=0)


def test_bad_per_call_bases_are_refused_every_time(anny_low):
    """A base is validated on a cache miss; a bad one is never cached, so it fails on every call
    with the same message, and the transfer keeps working afterwards."""
    from liedt_addon.core import InputError, TopologyError

    V, F = anny_low["verts"], anny_low["faces"]
    t = Transfer(V[0, 0], V[1, 0], F)
    bad = V[0, 3].astype(np.float64)
    bad[7, 1] = np.nan
    for _ in range(2):
        with pytest.raises(InputError, match="source_rest: non-finite coordinate .* vertex 7"):
            t(V[0, 5], source_rest=bad)
        with pytest.raises(TopologyError, match="target_rest has 3 vertices but the source rest"):
            t(V[0, 5], target_rest=V[1, 0][:3])
    assert len(t.solver._pairs) == 1  # only the constructor's pair
    np.testing.assert_allclose(t(V[0, 5]), transfer(V[0, 0], V[0, 5], V[1, 0], F), atol=1e-12)


def test_cholmod_is_not_offered_for_re_weighted_systems(anny_low):
    from liedt_addon.core.least_squares import LeastSquaresSystem, edge_weights

    V, F = anny_low["verts"], anny_low["faces"]
    weights = edge_weights(V[1, 0].astype(float), F, "area", np.ones(len(F), bool))[:3]
    with pytest.raises(least_squares.ParameterError, match="no numeric re-factorisation"):
        LeastSquaresSystem(F, V.shape[2], weights, np.arange(1, V.shape[2]), reweightable=True,
                           factorisation="cholmod")


def test_kernels_of_the_solvers_own_target_reuse_its_valid_triangles(anny_low):
    """The global-frame and Sumner kernels need only which target triangles have a frame, which
    the solver found already: reused for its own target rest (same content), found again for any
    other, and the poses are bit for bit those of a kernel that finds them itself."""
    V, F = anny_low["verts"], anny_low["faces"]
    for method in ("lie", "sumner"):
        t = Transfer(V[0, 0], V[1, 0], F, method=method)
        assert t._pair.kernel.target_valid is t.solver._target_valid
        alone = type(t._pair.kernel)(t.source_rest, t.target_rest, t.faces)
        assert alone.target_valid is not t.solver._target_valid
        np.testing.assert_array_equal(alone.target_valid, t.solver._target_valid)
        Pv = np.ascontiguousarray(np.moveaxis(V[0, 1:4], 0, -1).transpose(1, 2, 0))
        np.testing.assert_array_equal(t._pair.kernel.target_edges(Pv), alone.target_edges(Pv))
        other = t.solver.prepare(V[0, 0], V[2, 0].astype(np.float64))
        assert other.kernel.target_valid is not t.solver._target_valid
    edited = V[1, 0].astype(np.float64)
    t = Transfer(V[0, 0], edited, F)
    edited[:10] *= 2.0  # the same array, new content: a new base, found again
    pair = t.solver.prepare(V[0, 0], edited)
    assert pair.kernel.target_valid is not t.solver._target_valid
