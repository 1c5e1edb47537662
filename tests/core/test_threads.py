# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Threads: the engine limits BLAS threads around its factorisation and solves (and restores them),
and splits a large pose between its own work threads without changing a bit of the result."""

import os
import re
import threading
import time
from typing import ClassVar

import numpy as np
import pytest

from liedt_addon.core import Transfer, threads
from liedt_addon.core.errors import ParameterError


class _FakeController:
    """Stands in for threadpoolctl's ThreadpoolController: records limits and when they apply."""

    active: ClassVar[list] = []
    entered: ClassVar[list] = []

    def limit(self, limits, user_api):
        fake = self

        class _Limit:
            def __enter__(self):
                fake.active.append((limits, user_api))
                fake.entered.append((limits, user_api))

            def __exit__(self, *exc):
                fake.active.pop()
        return _Limit()


@pytest.fixture
def fake_threadpoolctl(monkeypatch):
    _FakeController.active, _FakeController.entered = [], []
    monkeypatch.setattr(threads, "ThreadpoolController", _FakeController)
    monkeypatch.setattr(threads, "_controller", None)
    return _FakeController


def test_factorisation_and_solves_run_under_the_limit(anny_low, monkeypatch, fake_threadpoolctl):
    from liedt_addon.core.factorisations import qdldl_ldl

    seen = []
    real_ldl = qdldl_ldl.ldl  # qdldl's factorisation, of every system here

    def ldl(A, *args):
        seen.append(list(fake_threadpoolctl.active))
        return real_ldl(A, *args)
    monkeypatch.setattr(qdldl_ldl, "ldl", ldl)
    V, F = anny_low["verts"], anny_low["faces"]
    t = Transfer(V[0, 0], V[1, 0], F)
    assert seen == [[(1, "blas")]]
    real_solve = t.solver._system.solve

    def solve(T4):
        seen.append(list(fake_threadpoolctl.active))
        return real_solve(T4)
    monkeypatch.setattr(t.solver._system, "solve", solve)
    t(V[0, 1:])  # 8 poses: two chunks, both limited
    assert seen[1:] == [[(1, "blas")]] * 2
    assert fake_threadpoolctl.active == []  # restored after every call


def test_no_limit_when_disabled(anny_low, monkeypatch, fake_threadpoolctl):
    monkeypatch.setattr(threads, "BLAS_THREADS", None)
    V, F = anny_low["verts"], anny_low["faces"]
    Transfer(V[0, 0], V[1, 0], F)(V[0, 3])
    assert fake_threadpoolctl.entered == []


def test_results_do_not_depend_on_the_limit(anny_low, monkeypatch):
    V, F = anny_low["verts"], anny_low["faces"]
    limited = Transfer(V[0, 0], V[1, 0], F)(V[0, 1:])
    monkeypatch.setattr(threads, "BLAS_THREADS", None)
    free = Transfer(V[0, 0], V[1, 0], F)(V[0, 1:])
    np.testing.assert_allclose(limited, free, atol=1e-12, rtol=0)


# The engine's work threads (threads.in_parts).

@pytest.fixture
def two_threads(monkeypatch):
    monkeypatch.setattr(threads, "WORK_THREADS", 2)
    yield
    threads.shutdown()


def _recorder():
    calls, lock = [], threading.Lock()

    def work(start, stop):
        with lock:
            calls.append((start, stop, threading.current_thread().name))
    return calls, work


def test_parts_cover_the_range_once_the_caller_doing_the_first(two_threads):
    calls, work = _recorder()
    threads.in_parts(work, 7, 7)
    assert sorted(c[:2] for c in calls) == [(0, 3), (3, 7)]
    names = {(start, stop): name for start, stop, name in calls}
    assert names[0, 3] == threading.current_thread().name
    assert names[3, 7].startswith("liedt-work")


@pytest.mark.parametrize("n_items, max_parts", [(7, 1), (1, 5), (7, 0)])
def test_one_part_when_splitting_is_not_asked_for(two_threads, n_items, max_parts):
    calls, work = _recorder()
    threads.in_parts(work, n_items, max_parts)
    assert calls == [(0, n_items, threading.current_thread().name)]


def test_serial_blocks_and_work_threads_do_not_split(two_threads):
    calls, work = _recorder()
    with threads.serial():
        threads.in_parts(work, 8, 8)
    assert calls == [(0, 8, threading.current_thread().name)]
    # Inside a part running on a work thread, a nested call stays on that thread.
    nested = []

    def outer(start, stop):
        if start:
            inner_calls, inner = _recorder()
            threads.in_parts(inner, 8, 8)
            nested.extend(inner_calls)
    threads.in_parts(outer, 8, 8)
    assert [c[:2] for c in nested] == [(0, 8)] and nested[0][2].startswith("liedt-work")


def test_a_failing_part_is_raised_after_every_part_finished(two_threads):
    finished = []

    def work(start, stop):
        if start:
            raise ArithmeticError("part 2 failed")
        time.sleep(0.05)
        finished.append(start)
    with pytest.raises(ArithmeticError, match="part 2 failed"):
        threads.in_parts(work, 4, 4)
    assert finished == [0]


@pytest.mark.parametrize("value", ["0", "-1", "two", "1.5"])
def test_a_bad_thread_count_in_the_environment_is_one_clear_error(monkeypatch, value):
    monkeypatch.setattr(threads, "WORK_THREADS", None)
    monkeypatch.setenv("LIEDT_THREADS", value)
    with pytest.raises(ParameterError, match=f"LIEDT_THREADS must be a positive whole number "
                                             f"of threads, got '{re.escape(value)}'"):
        threads.work_threads()


def test_thread_count_from_the_environment_unless_set_in_code(monkeypatch):
    monkeypatch.setattr(threads, "WORK_THREADS", None)
    monkeypatch.setenv("LIEDT_THREADS", "3")
    assert threads.work_threads() == 3
    monkeypatch.delenv("LIEDT_THREADS")
    assert threads.work_threads() == max(1, min(2, os.cpu_count() or 1))
    monkeypatch.setattr(threads, "WORK_THREADS", 1)
    monkeypatch.setenv("LIEDT_THREADS", "3")
    assert threads.work_threads() == 1


@pytest.mark.parametrize("method, strength", [("lie", 1.0), ("lie", 0.4), ("sumner", 1.0)])
@pytest.mark.parametrize("frame", ["global", "canonical"])
def test_two_threads_give_the_poses_of_one_bit_for_bit(anny_low, monkeypatch, method, strength,
                                                        frame):
    from liedt_addon.core import least_squares, triangle_transfer

    # Small blocks and no size floor, so that the 2.4k-triangle mesh is split.
    monkeypatch.setattr(triangle_transfer, "TRIANGLE_BLOCK", 256)
    monkeypatch.setattr(least_squares, "THREAD_MIN_TRIANGLES", 0)
    V, F = anny_low["verts"], anny_low["faces"].copy()
    src, tgt = V[0, 0], V[1, 0].copy()
    tgt[F[5]] = tgt[F[5, 0]]  # a degenerate target triangle: the copied-offsets path
    on_work_threads = []
    real_blocks = triangle_transfer._TriangleTransfer._blocks

    def blocks(self, *args):
        on_work_threads.append(threading.current_thread().name.startswith("liedt-work"))
        return real_blocks(self, *args)
    monkeypatch.setattr(triangle_transfer._TriangleTransfer, "_blocks", blocks)
    results = {}
    for n in (1, 2):
        monkeypatch.setattr(threads, "WORK_THREADS", n)
        t = Transfer(src, tgt, F, method=method, frame=frame)
        results[n] = t(V[0, 1:5], strength=strength)
    threads.shutdown()
    assert any(on_work_threads) and not all(on_work_threads)
    assert np.isfinite(results[1]).all()
    assert np.array_equal(results[1], results[2])


def _split_sum(_):
    out = np.zeros(8)

    def work(start, stop):
        out[start:stop] = np.arange(start, stop)
    threads.in_parts(work, 8, 8)
    return float(out.sum())


@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork is POSIX only")
# Forking with threads alive is the very case (Python 3.12+ warns about it).
@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_a_forked_child_gets_work_threads_of_its_own(two_threads):
    import multiprocessing

    assert _split_sum(None) == 28.0  # the parent's pool exists now
    with multiprocessing.get_context("fork").Pool(1) as pool:
        # Without its own pool the child's call would wait forever on threads it does not have.
        assert pool.apply_async(_split_sum, (None,)).get(timeout=60) == 28.0
