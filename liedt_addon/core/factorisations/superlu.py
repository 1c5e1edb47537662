# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""SciPy's SuperLU: the factorisation without qdldl, and its triangular solves on factors given as
arrays (a private SciPy function, behind :func:`triangular_solve` and checked by
:func:`gstrs_works` before it is ever used)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .failures import with_singular_message

try:  # SciPy's SuperLU triangular solves on factors given as arrays (private API)
    from scipy.sparse.linalg._dsolve._superlu import gstrs as _gstrs
except ImportError:  # pragma: no cover - checked below; qdldl's own solve is used instead
    _gstrs = None


def gstrs_works() -> bool:
    """The private gstrs exists with the signature ``triangular_solve`` calls (checked once, on a
    2x2 system whose solution is known), so another SciPy falls back to qdldl's own solve."""
    if _gstrs is None:
        return False
    one = np.ones(2)
    try:  # L = [[1, 0], [0.5, 1]] (its diagonal holds U's), U = [[2, 1], [0, 4]]: A = L U
        x, info = _gstrs("N", 2, 3, np.array([2.0, 0.5, 4.0]), np.array([0, 1, 1], np.intc),
                         np.array([0, 2, 3], np.intc), 2, 1, one[:1], np.array([0], np.intc),
                         np.array([0, 0, 1], np.intc), np.asfortranarray([[3.0], [5.5]]))
    except (TypeError, ValueError, SystemError):
        return False
    return info == 0 and np.allclose(x[:, 0], one)


BLOCKED_SOLVES = gstrs_works()


def triangular_solve(L, U, b: np.ndarray) -> np.ndarray:
    """x = U^-1 L^-1 b for SuperLU-layout factors ``L`` and ``U``, each (data, indices, indptr) in
    CSC with C-int indices (L unit lower with U's diagonal as each column's first entry, as
    SuperLU stores it), for b (n, k) in column-major order. Only where ``BLOCKED_SOLVES``."""
    n = len(L[2]) - 1
    x, info = _gstrs("N", n, len(L[0]), *L, n, len(U[0]), *U, b)
    if info:  # pragma: no cover - only invalid arguments make gstrs fail
        raise RuntimeError(f"SuperLU's triangular solve failed (info {info})")
    return x


class SuperLUFactor:
    """SuperLU of the SPD matrix in the ordering ``spec`` ("NATURAL": ``A`` is permuted
    already)."""

    def __init__(self, A: sp.csc_matrix, spec: str):
        self._lu = splu_factor(A, spec)
        # Position of each unknown in the factor (what the re-weighting scatter permutes by).
        self.column_order = self._lu.perm_c

    def nonzeros(self) -> int:
        """Stored non-zeros of the factor (L and U)."""
        return int(self._lu.L.nnz + self._lu.U.nnz)

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._lu.solve(b)


def splu_factor(A, spec: str):
    """SuperLU factor of the SPD ``A`` (symmetric mode, no pivoting) in the ordering ``spec``
    ("NATURAL": ``A`` is permuted already)."""
    return with_singular_message(lambda: splu(
        A, permc_spec=spec, diag_pivot_thresh=0.0, options={"SymmetricMode": True}), A.shape[0])
