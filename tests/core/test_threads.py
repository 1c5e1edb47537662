"""BLAS threads: the engine limits them around its factorisation and solves, and restores them."""

from typing import ClassVar

import numpy as np
import pytest

from liedt_addon.core import Transfer, threads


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
    from liedt_addon.core import least_squares

    seen = []
    real_ldl = least_squares._ldl  # qdldl's factorisation, of every system here

    def ldl(A):
        seen.append(list(fake_threadpoolctl.active))
        return real_ldl(A)
    monkeypatch.setattr(least_squares, "_ldl", ldl)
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
