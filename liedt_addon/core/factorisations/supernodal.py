"""CHOLMOD's supernodal Cholesky through sksparse-minimal (a fork of cholespy with CHOLMOD built
supernodal, on its own reference BLAS/LAPACK), for large fixed systems (``choose_factorisation``).
Bundled where wheels exist (linux-x64, windows-x64, macos-arm64); macos-x64 runs cholespy's
simplicial CHOLMOD instead (:mod:`.cholmod`) and windows-arm64 qdldl.

The two libraries cannot share a process: both register the same compiled class with nanobind, so
the one imported second loses it (sksparse-minimal's import fails, cholespy's loses its
double-precision solver). :mod:`.cholmod` imports cholespy only where this module found no
sksparse-minimal."""

from __future__ import annotations

import threading

import numpy as np
import scipy.sparse as sp

try:  # bundled where wheels exist; ImportError too when cholespy was loaded first (see above)
    from sksparse_minimal._cholespy_core import CholeskySolver
except (ImportError, OSError):  # pragma: no cover - tested by disabling it (tests/core)
    CholeskySolver = None

from .. import memory

# The factor is converted to simplicial L D L^T before it solves: its supernodal solve runs on the
# bundled reference BLAS and took about 3x the time of the simplicial L D L^T one per pose, the
# simplicial L L^T 1.1-1.5x (bench/bench_solvers.py, interleaved: 219k unknowns 281 / 140 / 96 ms
# for 3 columns); the conversion costs 2-3% of the factorisation. (to_ll, to_super) of CHOLMOD's
# change_factor.
SOLVE_LAYOUT = (0, 0)


def fits(n_unknowns: int) -> bool:
    """Room for the factorisation: the supernodal factor and, while it is converted, its simplicial
    copy (about L and U of ``memory.factor_bytes``). Like cholespy, the library does not report a
    failed allocation (nor CHOLMOD's 32-bit index limit), so it is only called where neither can
    happen; qdldl, which reports both, takes the rest."""
    return (memory.factor_nonzeros(n_unknowns) < np.iinfo(np.int32).max
            and memory.fits(memory.factor_bytes(n_unknowns)))


def _own_int32(a: np.ndarray) -> np.ndarray:
    return a if a.dtype == np.int32 and a.flags.owndata and a.flags.c_contiguous else (
        np.array(a, dtype=np.int32))


class SupernodalFactor:
    """CHOLMOD's supernodal L L^T of a symmetric positive definite matrix, in CHOLMOD's default
    ordering (AMD; METIS when AMD's fill is poor), then converted to simplicial L D L^T for the
    solves (``SOLVE_LAYOUT``). The factorisation took 0.4-0.5x the CPU time of cholespy's simplicial
    one at 219k unknowns (the comment at ``factorisations.SUPERNODAL_MIN_UNKNOWNS``); it takes the
    right-hand sides row-major and keeps its own copy of the factor only (the library does not
    report the fill)."""

    def __init__(self, A: sp.csc_matrix, upper: bool = False):
        """``A``: both triangles, or with ``upper`` the upper triangle only (CSC)."""
        upper = A if upper else sp.triu(A, format="csc")
        # CHOLMOD factorises the lower triangle given as CSC: the upper triangle's CSR. The library
        # sorts, sums duplicates and re-allocates (C realloc) the arrays it is given in place, so
        # it gets arrays of its own: fresh, canonical (nothing to sort or sum: the realloc keeps
        # the size) and owning their memory, never views of the caller's.
        lower = upper.tocsr()
        lower.sum_duplicates()
        indptr, indices = _own_int32(lower.indptr), _own_int32(lower.indices)
        data = lower.data if lower.data.flags.owndata else lower.data.copy()
        del lower
        try:
            self._solver = CholeskySolver(A.shape[0], indptr, indices, data)
        except ValueError as exc:  # its only report of a zero or negative pivot
            if "positive definite" not in str(exc):
                raise
            raise RuntimeError(str(exc)) from None
        del indptr, indices, data
        if SOLVE_LAYOUT is not None:  # None: solve the supernodal factor (bench/bench_solvers.py)
            self._solver.change_factor(*SOLVE_LAYOUT)
        # One scratch buffer per factor in the library: one solve at a time.
        self._lock = threading.Lock()

    def nonzeros(self) -> int | None:
        """Stored non-zeros of the factor: None, the library does not report them."""
        return None

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.ascontiguousarray(b)
        x = np.empty_like(b)
        with self._lock:
            self._solver.solve(b, x, 0)  # mode 0: CHOLMOD_A, A x = b
        return x
