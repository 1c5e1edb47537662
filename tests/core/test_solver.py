"""TargetSolver: the factorisation's object, the cache of per-source work, progress and
cancellation."""

import numpy as np
import pytest

from liedt_addon.core import TargetSolver, Transfer, least_squares, solver, transfer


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
    real = least_squares.factorise
    monkeypatch.setattr(least_squares, "factorise",
                        lambda *a, **k: factorised.append(1) or real(*a, **k))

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


@pytest.mark.parametrize("factorisation", least_squares.FACTORISATIONS)
def test_every_factorisation_gives_the_same_result(anny_full, factorisation, monkeypatch):
    V, F = anny_full["verts"], anny_full["faces"]
    default = Transfer(V[0, 0], V[1, 0], F)
    assert default.solver.factorisation == "qdldl"  # 13.7k unknowns, qdldl installed
    monkeypatch.setattr(least_squares, "choose_factorisation", lambda n, r: factorisation)
    other = Transfer(V[0, 0], V[1, 0], F)
    assert other.solver.factorisation == factorisation
    np.testing.assert_allclose(other(V[0, 1:4]), default(V[0, 1:4]), atol=1e-9, rtol=0)


def test_the_factorisation_is_chosen_by_size_and_use(monkeypatch):
    choose = least_squares.choose_factorisation
    assert choose(13_714, False) == choose(219_364, False) == choose(219_364, True) == "qdldl"
    monkeypatch.setattr(least_squares, "qdldl", None)  # SciPy alone
    assert choose(13_714, False) == choose(13_714, True) == "superlu-mmd"
    assert choose(219_364, False) == "superlu-colamd"


def _large(monkeypatch, upgrade_after):
    """Make the 1.2k-vertex body count as a large system (above LDL_SOLVE_MAX_UNKNOWNS)."""
    monkeypatch.setattr(least_squares, "LDL_SOLVE_MAX_UNKNOWNS", 100)
    monkeypatch.setattr(least_squares, "UPGRADE_AFTER", upgrade_after)


def test_a_large_system_moves_to_superlu_once_its_solves_cost_more_than_the_move(
        anny_low, monkeypatch):
    V, F = anny_low["verts"], anny_low["faces"]
    expected = Transfer(V[0, 0], V[1, 0], F)(V[0, 1:5])
    _large(monkeypatch, 1e9)  # never pays off: stays on qdldl
    stays = Transfer(V[0, 0], V[1, 0], F)
    np.testing.assert_allclose(stays(V[0, 1:5]), expected, atol=1e-12, rtol=0)
    assert stays.solver.factorisation == "qdldl"
    _large(monkeypatch, 0.0)  # pays off at the first solve
    moves = Transfer(V[0, 0], V[1, 0], F)
    assert moves.solver.factorisation == "qdldl"
    first = moves(V[0, 1])
    assert moves.solver.factorisation == "superlu-amd"
    assert moves.solver._system._upgrade is None  # moved once; A released
    np.testing.assert_allclose(first, expected[0], atol=1e-12, rtol=0)
    np.testing.assert_allclose(moves(V[0, 1:5]), expected, atol=1e-9, rtol=0)


def test_a_target_with_the_same_pattern_factorises_in_the_known_ordering_at_once(
        anny_low, monkeypatch):
    """After one large system's move, another target of the same topology starts on SuperLU in
    the kept ordering (no qdldl, no move) and gives what a qdldl system gives; another pattern
    does not use it; only ORDERINGS_KEPT orderings are kept."""
    V, F = anny_low["verts"], anny_low["faces"]
    _large(monkeypatch, 0.0)
    first = Transfer(V[0, 0], V[1, 0], F)
    first(V[0, 1])  # moves, and keeps its ordering
    assert len(least_squares._orderings) == 1
    factorised = []
    real = least_squares.factorise
    monkeypatch.setattr(least_squares, "factorise",
                        lambda *a, **k: factorised.append(a[1]) or real(*a, **k))
    other = Transfer(V[0, 0], V[2, 0], F)  # another body, same topology
    assert other.solver.factorisation == "superlu-amd" and factorised == []
    assert other.solver._system._upgrade is None
    _large(monkeypatch, 1e9)
    least_squares._orderings.clear()
    reference = Transfer(V[0, 0], V[2, 0], F)
    assert reference.solver.factorisation == "qdldl"
    np.testing.assert_allclose(other(V[0, 1:5]), reference(V[0, 1:5]), atol=1e-9, rtol=0)
    # Another pattern (the vertices numbered otherwise) is factorised by qdldl, and the kept
    # orderings are bounded.
    _large(monkeypatch, 0.0)
    rng = np.random.default_rng(5)
    for _ in range(least_squares.ORDERINGS_KEPT + 2):
        p = rng.permutation(V.shape[2])
        W, G = V[:, :, p], np.argsort(p)[F]
        t = Transfer(W[0, 0], W[1, 0], G)
        assert t.solver.factorisation == "qdldl"
        t(W[0, 1])
    assert len(least_squares._orderings) == least_squares.ORDERINGS_KEPT


def test_a_large_system_without_memory_for_superlu_stays_on_qdldl(anny_low, monkeypatch):
    from liedt_addon.core import memory

    V, F = anny_low["verts"], anny_low["faces"]
    _large(monkeypatch, 0.0)
    t = Transfer(V[0, 0], V[1, 0], F)
    expected = t.solver._system._factor
    monkeypatch.setattr(memory, "BUDGET_BYTES", 1)  # after the setup: only the move is refused
    t(V[0, 1])
    assert t.solver.factorisation == "qdldl" and t.solver._system._factor is expected
    assert t.solver._system._upgrade is None  # not tried again on every solve


def test_without_qdldl_the_superlu_path_gives_the_same_result(anny_low, monkeypatch):
    V, F = anny_low["verts"], anny_low["faces"]
    expected = Transfer(V[0, 0], V[1, 0], F, adaptive=True)(V[0, 1:3])
    monkeypatch.setattr(least_squares, "qdldl", None)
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


def test_superlu_amd_by_name_is_not_reweightable(anny_low):
    from liedt_addon.core import ParameterError
    from liedt_addon.core.least_squares import LeastSquaresSystem

    V, F = anny_low["verts"], anny_low["faces"]
    weights = (np.ones(len(F)), np.zeros(len(F)), np.ones(len(F)))
    with pytest.raises(ParameterError, match="'superlu-amd' factorisation cannot be re-weighted"):
        LeastSquaresSystem(F, V.shape[2], weights, np.arange(1, V.shape[2]),
                           reweightable=True, factorisation="superlu-amd")
