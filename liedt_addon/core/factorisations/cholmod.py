# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""CHOLMOD through cholespy: simplicial L L^T in a nested-dissection (METIS) ordering, for large
fixed systems (``choose_factorisation``). Bundled where wheels exist (every platform but
windows-arm64)."""

from __future__ import annotations

import threading

import numpy as np
import scipy.sparse as sp

try:  # CHOLMOD, bundled where wheels exist (every platform but windows-arm64)
    import cholespy
except (ImportError, OSError):  # pragma: no cover - tested by disabling it (tests/core)
    cholespy = None  # also a compiled library that fails to load: the engine runs on qdldl

from .. import memory


def fits(n_unknowns: int) -> bool:
    """Room for CHOLMOD's factorisation, with a margin of one more factor: cholespy does not
    report a failed allocation (nor CHOLMOD's 32-bit index limit), so it is only called where
    neither can happen; qdldl, which reports both, takes the rest."""
    return (memory.factor_nonzeros(n_unknowns) < np.iinfo(np.int32).max
            and memory.fits(memory.factor_bytes(n_unknowns)))


class CholmodFactor:
    """CHOLMOD's L L^T (through cholespy: simplicial, in CHOLMOD's nested-dissection ordering by
    METIS) of a symmetric positive definite matrix. On surface meshes its solves took about half
    the time of qdldl's factor in AMD order at every size measured, and its factorisation less
    time from about 200k triangles (bench/bench_solvers.py; cholespy does not report the fill);
    it takes the right-hand sides row-major and keeps its own copy of the factor only."""

    def __init__(self, A: sp.csc_matrix, upper: bool = False):
        """``A``: both triangles, or with ``upper`` the upper triangle only (CSC)."""
        upper = A if upper else sp.triu(A, format="csc")
        # The upper triangle's CSC arrays are the CSR of the lower one, which CHOLMOD factorises.
        # Given as CSR, cholespy converts a copy; given CSC, it would sort and re-allocate the
        # caller's arrays in place.
        try:
            self._solver = cholespy.CholeskySolverD(
                A.shape[0], upper.indptr.astype(np.int32), upper.indices.astype(np.int32),
                np.ascontiguousarray(upper.data), cholespy.MatrixType.CSR)
        except ValueError as exc:  # its only report of a zero or negative pivot
            if "positive definite" not in str(exc):
                raise
            raise RuntimeError(str(exc)) from None
        # cholespy solves through one scratch buffer per factor: one solve at a time.
        self._lock = threading.Lock()

    def nonzeros(self) -> int | None:
        """Stored non-zeros of the factor: None, cholespy does not report them."""
        return None

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.ascontiguousarray(b)
        x = np.empty_like(b)
        with self._lock:
            self._solver.solve(b, x)
        return x
