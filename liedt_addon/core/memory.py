# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Memory the engine is about to need, checked against what the process may use, before allocating.

The budget is ``BUDGET_BYTES`` if set (or the environment variable ``LIEDT_MEMORY_BUDGET``, in
bytes, or with a K/M/G suffix), else the memory the system reports available (Linux
``MemAvailable``, Windows ``ullAvailPhys``, macOS physical memory) further limited by the process's
address-space limit (``RLIMIT_AS``) where one is set. Exceeding it raises :class:`OutOfMemoryError`
with the estimate and the budget; so does any ``MemoryError`` inside the engine (``guard``).
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from .errors import OutOfMemoryError

try:  # numpy's switch for madvise(MADV_HUGEPAGE) on large arrays (private; numpy 2 moved it)
    _set_madvise_hugepage = np._core.multiarray._set_madvise_hugepage
except AttributeError:
    _set_madvise_hugepage = getattr(np.core.multiarray, "_set_madvise_hugepage", None)

BUDGET_BYTES: int | None = None

# Peak bytes of a Transfer's setup per triangle (lie method, everything but the factor); bytes per
# stored non-zero of a factor (8 of value, 4 of index); and SuperLU's non-zeros (L and U) in qdldl's
# AMD ordering for n unknowns, about FILL_BASE * n ** (1 + FILL_EXPONENT), of which qdldl's L holds
# half and SciPy's COLAMD about COLAMD_FILL times as many. Fitted on the sweep of
# bench/bench_scale.py, tori (the worst fill measured: 6.5M non-zeros at 55k unknowns, 28.9M at
# 219k, 131M at 876k; bodies 3.2M, 18.3M and 101M), and on the setup peaks: 7.0M triangles (3.5M
# unknowns) took 9.45 GiB above its data, estimated 11.2 GiB; rounded up, so estimates err high.
# The setup factorises with qdldl; reading its factor out for the triangular solves of a fixed
# system (factorisations.qdldl_ldl.fixed_ldl: L and U, twice qdldl's L) checks its own need
# (``factor_bytes``) when it happens, and without it the system solves with qdldl alone.
SETUP_BYTES = 32 << 20  # scratch of SciPy/SuperLU beyond the per-triangle arrays, any size
SETUP_BYTES_PER_TRIANGLE = 1200
FACTOR_BYTES_PER_NONZERO = 12
FILL_BASE, FILL_EXPONENT = 42.0, 0.093
COLAMD_FILL = 1.4  # 23.6M vs 18.3M at 219k unknowns, 135M vs 101M at 877k (bodies)
# What Joint-Aware keeps beside the factor (least_squares.IteratedSystem): the whole of A (both
# triangles, about 3.5 entries per triangle), B^T (6 per triangle) at 8 bytes of value and 4 of
# index, and the corners' positions among the unknowns (3 per triangle): about 140 bytes per
# triangle, as the scatter matrix of the exact re-weighted reference (least_squares._Scatter).
REWEIGHT_BYTES_PER_TRIANGLE = 140
# The crease repair's neighbourhood operator (creases.CreaseRepair), checked when it is built.
CREASE_BYTES_PER_TRIANGLE = 170


def _parse(text: str) -> int:
    text = text.strip().upper()
    scale = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(text[-1:], 1)
    return int(float(text[:-1] if scale > 1 else text) * scale)


def _system_available() -> int | None:
    if sys.platform.startswith("linux"):
        try:
            with open("/proc/meminfo") as f:
                for line in f:
                    if line.startswith("MemAvailable:"):
                        return int(line.split()[1]) * 1024
        except (OSError, ValueError, IndexError):
            return None
    if sys.platform == "win32":
        import ctypes

        class Status(ctypes.Structure):
            _fields_ = [("dwLength", ctypes.c_ulong), ("dwMemoryLoad", ctypes.c_ulong)] + [
                (name, ctypes.c_ulonglong) for name in (
                    "ullTotalPhys", "ullAvailPhys", "ullTotalPageFile", "ullAvailPageFile",
                    "ullTotalVirtual", "ullAvailVirtual", "ullAvailExtendedVirtual")]
        status = Status()
        status.dwLength = ctypes.sizeof(Status)
        if ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status)):
            return int(status.ullAvailPhys)
        return None
    try:  # macOS and other POSIX systems: physical memory (macOS compresses before it swaps)
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _address_space_left() -> int | None:
    try:
        import resource
    except ImportError:  # Windows
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        with open("/proc/self/statm") as f:
            used = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        used = 0
    return max(soft - used, 0)


def budget() -> int | None:
    """Bytes the engine may still allocate; None if unknown (then nothing is refused up front)."""
    if BUDGET_BYTES is not None:
        return int(BUDGET_BYTES)
    env = os.environ.get("LIEDT_MEMORY_BUDGET")
    if env:
        try:
            return _parse(env)
        except ValueError:
            pass  # a malformed variable must not break transfers: fall back to the system's figure
    limits = [b for b in (_system_available(), _address_space_left()) if b is not None]
    return min(limits) if limits else None


def factor_nonzeros(n_unknowns: int) -> float:
    """Estimated non-zeros of SuperLU's factor (L and U) in an AMD ordering for ``n_unknowns``
    vertices."""
    return FILL_BASE * n_unknowns ** (1.0 + FILL_EXPONENT)


def setup_estimate(n_vertices: int, n_triangles: int, reweightable: bool = False,
                   ldl: bool = True) -> int:
    """Peak bytes a Transfer's setup is expected to need above its inputs (``reweightable``: with
    what Joint-Aware keeps beside the factor, ``adaptive=True``; ``ldl``: factorised by qdldl,
    else by SuperLU alone in SciPy's orderings)."""
    share = 0.5 if ldl else COLAMD_FILL
    return int(SETUP_BYTES + SETUP_BYTES_PER_TRIANGLE * n_triangles
               + REWEIGHT_BYTES_PER_TRIANGLE * n_triangles * reweightable
               + share * FACTOR_BYTES_PER_NONZERO * factor_nonzeros(n_vertices))


def factor_bytes(n_unknowns: int) -> int:
    """Estimated bytes of a factor with L and U in an AMD ordering for ``n_unknowns`` vertices
    (SuperLU's, or qdldl's L read out with U = D L^T): what reading qdldl's factor out for the
    triangular solves needs on top of qdldl's own, and what a kept factor holds."""
    return int(FACTOR_BYTES_PER_NONZERO * factor_nonzeros(n_unknowns))


def _gib(n: float) -> str:
    return f"{n / (1 << 30):.2f} GB" if n >= 1 << 28 else f"{n / (1 << 20):.0f} MB"


def fits(need: int) -> bool:
    """``need`` bytes fit in the budget (always, when the budget is unknown)."""
    have = budget()
    return have is None or need <= have


def check(need: int, what: str) -> None:
    """Raise OutOfMemoryError if ``need`` bytes exceed the budget."""
    have = budget()
    if have is not None and need > have:
        raise OutOfMemoryError(
            f"not enough memory for {what}: it needs about {_gib(need)}, {_gib(have)} available")


@contextlib.contextmanager
def small_pages():
    """Run the block with numpy's transparent-huge-page hint off, then restore the caller's.

    numpy asks Linux for huge pages on every array of 4 MB or more. The engine's setup touches
    hundreds of MB of fresh, short-lived arrays once, and with the kernel's common
    ``defrag=madvise`` setting each huge-page fault may first compact memory: measured on the
    project machine, a fresh 100 MB array took 0.153 s to fill with the hint and 0.038 s without,
    and the 440k-triangle setup 1.95-2.11 s against 1.55-1.61 s (system time 0.64-0.75 vs
    0.24-0.27 s); single poses did not change (bench/bench_scale.py). Only a hint: no effect where
    it does not exist."""
    if _set_madvise_hugepage is None:
        yield
        return
    previous = _set_madvise_hugepage(False)
    try:
        yield
    finally:
        _set_madvise_hugepage(previous)


@contextlib.contextmanager
def guard(what: str):
    """Turn a MemoryError inside the block into an OutOfMemoryError naming ``what``."""
    try:
        yield
    except OutOfMemoryError:
        raise
    except MemoryError:
        have = budget()
        tail = f" ({_gib(have)} available)" if have is not None else ""
        raise OutOfMemoryError(f"out of memory during {what}{tail}") from None
