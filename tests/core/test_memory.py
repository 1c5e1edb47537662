# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Out of memory is one clear OutOfMemoryError: refused up front from the estimate, or converted
from a failed allocation; never a topology message or a bare MemoryError."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from liedt_addon.core import (
    LiedtError,
    OutOfMemoryError,
    TopologyError,
    Transfer,
    memory,
)
from liedt_addon.core.factorisations import qdldl_ldl, superlu

ROOT = Path(__file__).resolve().parents[2]


def fail_factorisation(monkeypatch, library, fail):
    """Make ``library``'s factorisation ("qdldl" or "superlu", the other one unused) call
    ``fail()`` instead."""
    def failing(*args, **kwargs):
        return fail()
    if library == "qdldl":
        monkeypatch.setattr(qdldl_ldl.qdldl, "Solver", failing)
    else:
        monkeypatch.setattr(qdldl_ldl, "qdldl", None)
        monkeypatch.setattr(superlu, "splu", failing)


@pytest.fixture
def no_factorisation(monkeypatch):
    """Fails the test if a factorisation is reached (the refusal must come before the large
    allocations)."""
    def forbidden(*args, **kwargs):
        raise AssertionError("the factorisation was reached")
    monkeypatch.setattr(superlu, "splu", forbidden)
    monkeypatch.setattr(qdldl_ldl.qdldl, "Solver", forbidden)


def test_the_error_is_a_liedt_error_and_a_memory_error():
    assert issubclass(OutOfMemoryError, LiedtError) and issubclass(OutOfMemoryError, MemoryError)


def test_a_budget_below_the_estimate_refuses_up_front(anny_low, monkeypatch, no_factorisation):
    V, F = anny_low["verts"], anny_low["faces"]
    need = memory.setup_estimate(V.shape[2], len(F))
    monkeypatch.setattr(memory, "BUDGET_BYTES", need // 2)
    with pytest.raises(OutOfMemoryError, match=r"not enough memory for a mesh of 2,454 triangles: "
                                               r"it needs about \d+ MB, \d+ MB available"):
        Transfer(V[0, 0], V[1, 0], F)


def test_the_budget_can_come_from_the_environment(anny_low, monkeypatch, no_factorisation):
    V, F = anny_low["verts"], anny_low["faces"]
    monkeypatch.setenv("LIEDT_MEMORY_BUDGET", "1K")
    assert memory.budget() == 1024
    with pytest.raises(OutOfMemoryError, match="not enough memory"):
        Transfer(V[0, 0], V[1, 0], F)


def test_the_estimate_grows_with_the_mesh_and_a_huge_one_is_refused(monkeypatch, no_factorisation):
    """7M triangles (3.5M vertices) against a 4 GB budget: one clear line, no allocation of the mesh
    arrays beyond the inputs (faces are referenced, not copied, before the check)."""
    small = memory.setup_estimate(13_718, 27_420)
    large = memory.setup_estimate(3_500_000, 7_000_000)
    assert 0 < small < large and large > 4 << 30
    monkeypatch.setattr(memory, "BUDGET_BYTES", 4 << 30)
    with pytest.raises(OutOfMemoryError, match=r"7,000,000 triangles: it needs about [\d.]+ GB, "
                                               r"4\.00 GB available"):
        memory.check(large, "a mesh of 7,000,000 triangles")


@pytest.mark.parametrize("library", ["qdldl", "superlu"])
def test_a_failed_allocation_in_the_factorisation_says_out_of_memory(anny_low, monkeypatch,
                                                                     library):
    def no_memory():
        # What SuperLU raises when it cannot expand its work space, and pybind11 for qdldl's
        # std::bad_alloc.
        raise MemoryError()
    fail_factorisation(monkeypatch, library, no_memory)
    V, F = anny_low["verts"], anny_low["faces"]
    with pytest.raises(OutOfMemoryError, match="out of memory during the solver's setup"):
        Transfer(V[0, 0], V[1, 0], F)


# The RuntimeError messages each library gives for a zero pivot.
ZERO_PIVOT = {"superlu": "Factor is exactly singular",
              "qdldl": "Error in matric factorization. Input matrix is not quasi-definite, "
                       "factor_status = -1"}


@pytest.mark.parametrize("library", ["qdldl", "superlu"])
def test_a_zero_pivot_from_exhausted_memory_is_not_blamed_on_the_mesh(anny_low, monkeypatch,
                                                                      library):
    """SuperLU can report a failed allocation as a zero pivot; with memory gone that must not become
    the 'triangles too thin' TopologyError, while a real singular factor still is one."""
    def singular_after_memory_ran_out():
        monkeypatch.setattr(memory, "BUDGET_BYTES", 1)
        raise RuntimeError(ZERO_PIVOT[library])
    V, F = anny_low["verts"], anny_low["faces"]
    fail_factorisation(monkeypatch, library, singular_after_memory_ran_out)
    with pytest.raises(OutOfMemoryError, match="out of memory while factorising"):
        Transfer(V[0, 0], V[1, 0], F)

    monkeypatch.setattr(memory, "BUDGET_BYTES", 1 << 40)

    def singular():
        raise RuntimeError(ZERO_PIVOT[library])
    fail_factorisation(monkeypatch, library, singular)
    with pytest.raises(TopologyError, match="singular"):
        Transfer(V[0, 0], V[1, 0], F)


def test_a_failed_allocation_in_a_call_says_out_of_memory(anny_low, monkeypatch):
    V, F = anny_low["verts"], anny_low["faces"]
    t = Transfer(V[0, 0], V[1, 0], F)

    def no_memory(*args, **kwargs):
        raise MemoryError()
    monkeypatch.setattr(t._pair.kernel, "target_edges", no_memory)
    with pytest.raises(OutOfMemoryError, match=r"out of memory during the transfer of 8 pose\(s\)"):
        t(V[0, 1:])


_LIMITED = textwrap.dedent("""
    import resource, sys
    import numpy as np
    sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
    from core_meshes import grid_mesh
    from liedt_addon.core import Transfer, memory
    P, F = grid_mesh(700, 400, jitter=0.01)          # 558k triangles
    if {no_estimate}:
        memory.BUDGET_BYTES = 1 << 40                # skip the estimate: hit the real limit
    with open("/proc/self/statm") as f:
        used = int(f.read().split()[0]) * resource.getpagesize()
    limit = used + {headroom}
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    try:
        Transfer(P, P * 1.1, F)
    except Exception as exc:
        print(type(exc).__name__, "|", exc)
    else:
        print("completed")
""")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="address-space limits via /proc")
@pytest.mark.parametrize("no_estimate, headroom", [(False, 300 << 20), (True, 150 << 20)])
def test_a_real_address_space_limit_gives_the_clear_error(no_estimate, headroom):
    """In a subprocess with RLIMIT_AS a few hundred MB above its data: refused up front from the
    estimate, or (estimate disabled) failing inside the assembly; the clear error, never a topology
    message or a bare MemoryError. (With the estimate disabled and the limit reached inside
    SuperLU's own allocations, SuperLU itself can hang: the up-front estimate is what prevents
    that.)"""
    code = _LIMITED.format(root=str(ROOT), tests=str(ROOT / "tests" / "core"),
                           no_estimate=no_estimate, headroom=headroom)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env=env, check=False)
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip().splitlines()[-1]
    assert line.startswith("OutOfMemoryError | "), line
    assert ("not enough memory" if not no_estimate else "out of memory") in line


def test_setups_run_without_numpy_huge_pages_and_restore_the_callers_setting(anny_low,
                                                                             monkeypatch):
    """memory.small_pages turns numpy's madvise(MADV_HUGEPAGE) hint off inside the engine's setup
    and gives the caller back exactly what it had, also when the setup fails."""
    calls = []
    state = {"on": True}

    def fake(enabled):
        calls.append(enabled)
        previous, state["on"] = state["on"], enabled
        return previous
    monkeypatch.setattr(memory, "_set_madvise_hugepage", fake)
    real = qdldl_ldl.ldl
    seen = []

    def ldl(A, *args):
        seen.append(state["on"])
        return real(A, *args)
    monkeypatch.setattr(qdldl_ldl, "ldl", ldl)
    V, F = anny_low["verts"], anny_low["faces"]
    Transfer(V[0, 0], V[1, 0], F)
    assert seen == [False] and state["on"] is True
    state["on"] = False  # a caller who had turned it off keeps it off
    Transfer(V[0, 0], V[1, 0], F)
    assert state["on"] is False
    state["on"] = True

    def singular(A, *args):
        assert state["on"] is False
        raise TopologyError("singular")
    monkeypatch.setattr(qdldl_ldl, "ldl", singular)
    with pytest.raises(TopologyError):
        Transfer(V[0, 0], V[1, 0], F)
    assert state["on"] is True
    assert calls[0] is False
