# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""qdldl's LDL^T in its AMD ordering: the fastest factorisation of small and medium systems, and the
only one that re-factorises new values of the same pattern without redoing the ordering
(``LDLFactor.update``, what re-weighted systems use). A fixed system reads qdldl's factor out once
and solves it with SuperLU's triangular solves (``BlockedLDL``): one pass over the factor for all
the columns of a call, where qdldl's own solve reads it once per column."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

try:  # bundled with the extension (every platform); the core also runs on SciPy alone
    import qdldl
except ImportError:  # pragma: no cover - the fallback is tested by disabling it (tests/core)
    qdldl = None

from .. import memory
from ..errors import ParameterError
from . import superlu
from .failures import with_singular_message


class LDLFactor:
    """qdldl's LDL^T of a symmetric positive definite matrix given by its upper triangle (CSC)."""

    def __init__(self, upper: sp.csc_matrix):
        self._solver = qdldl.Solver(upper, upper=True)

    def update(self, upper: sp.csc_matrix) -> None:
        """New values, same pattern: numeric re-factorisation in the same ordering."""
        self._solver.update(upper, upper=True)

    def solve(self, b: np.ndarray) -> np.ndarray:
        out = np.empty(b.shape, order="F")
        for j in range(b.shape[1]):
            out[:, j] = self._solver.solve(np.ascontiguousarray(b[:, j]))
        return out

    def nonzeros(self) -> int:
        """Stored non-zeros of the factor (L and D); costs a copy of L (benchmarks only)."""
        L, d, _ = self._solver.factors()
        return int(L.nnz + len(d))


# Entries scaled or moved per step while qdldl's factor is read out (``BlockedLDL``): bounds the
# temporary arrays to a few MB at any size.
SHIFT_CHUNK = 1 << 20


class BlockedLDL:
    """qdldl's L D L^T of a fixed system, read out once and solved by SciPy's SuperLU triangular
    solves (``gstrs``): L, unit lower, as SuperLU's L (one column per supernode, each column's
    first entry the diagonal of U: D), and U = D L^T as its U. One pass over the factor solves
    every column of a call, where qdldl's solve reads it once per column; the results agree to
    round-off. Keeps L and U (twice qdldl's L), in the factor's order (see ``fixed_ldl``)."""

    def __init__(self, data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, d: np.ndarray):
        """From qdldl's strictly lower L (CSC, sorted rows, owned arrays that are then reused:
        grown in place to hold the diagonal) and D."""
        n, nnz = len(indptr) - 1, len(data)
        self.n = n
        indptr, indices = indptr.astype(np.intc, copy=False), indices.astype(np.intc, copy=False)
        # U's CSC is the CSR of L (L's arrays read as the CSR of L^T, turned to CSC), entry (i, j)
        # times d[i].
        U = sp.csr_matrix((data, indices, indptr), shape=(n, n)).tocsc()
        self._U = (U.data, U.indices.astype(np.intc, copy=False),
                   U.indptr.astype(np.intc, copy=False))
        del U
        scale = np.empty(min(nnz, SHIFT_CHUNK))
        for s in range(0, nnz, SHIFT_CHUNK):
            e = min(s + SHIFT_CHUNK, nnz)
            np.take(d, self._U[1][s:e], out=scale[:e - s])
            self._U[0][s:e] *= scale[:e - s]
        del scale
        # L with its diagonal, in place (realloc, no copy of the pages): each column's entries
        # move right by the number of diagonal entries before them, a window of columns at a
        # time from the end, so that nothing is overwritten unread.
        data.resize(nnz + n, refcheck=False)
        indices.resize(nnz + n, refcheck=False)
        cuts = np.searchsorted(indptr, np.arange(0, nnz, SHIFT_CHUNK), side="right") - 1
        stop = n
        for start in cuts[::-1]:
            lo, hi = indptr[start], indptr[stop]
            off_diagonal = np.ones(hi - lo + stop - start, dtype=bool)
            off_diagonal[indptr[start:stop] - lo + np.arange(stop - start)] = False
            for a in (data, indices):
                a[lo + start:hi + stop][off_diagonal] = a[lo:hi].copy()
            stop = start
        indptr = indptr + np.arange(n + 1, dtype=np.intc)
        data[indptr[:-1]] = d
        indices[indptr[:-1]] = np.arange(n, dtype=np.intc)
        self._L = (data, indices, indptr)

    def nonzeros(self) -> int:
        """Stored non-zeros of the factor (L with its diagonal, and U)."""
        return int(len(self._L[0]) + len(self._U[0]))

    def solve(self, b: np.ndarray) -> np.ndarray:
        return superlu.triangular_solve(self._L, self._U, b)


def fixed_ldl(A: sp.csc_matrix, upper: bool = False):
    """(factor, ordering) of a system that is never re-weighted (``A`` both triangles, or with
    ``upper`` the upper one only): ``BlockedLDL`` and qdldl's AMD
    ordering (position j of the factor holds unknown order[j]); or, where SciPy's triangular
    solves are missing or the memory to read the factor out is not there (about twice qdldl's L
    more, checked first), qdldl's own factor and None (unknowns in the assembly's order)."""
    factor = ldl(A, upper)
    n = A.shape[0]
    if not superlu.BLOCKED_SOLVES or not memory.fits(memory.factor_bytes(n)):
        return factor, None
    try:
        L, d, order = factor._solver.factors()
    except MemoryError:
        return factor, None  # qdldl's factor is intact and solves alone
    if L.nnz + n >= np.iinfo(np.intc).max:  # SuperLU indexes with C ints
        return factor, None
    arrays = [owned(a) for a in (L.data, L.indices, L.indptr)]
    # No view of L may outlive this (its arrays are grown in place next), and qdldl's own copy
    # goes before U is allocated: the peak stays at two L's, and U reuses the pages just freed
    # (fresh pages cost most of a large read-out on a virtual machine).
    del L, factor
    return BlockedLDL(*arrays, d), np.asarray(order, dtype=np.int64)


def owned(a: np.ndarray) -> np.ndarray:
    """``a`` if it owns its memory, the array that does when ``a`` is a plain view of all of it
    (what SciPy makes of qdldl's arrays), so that it can be resized in place; else a copy."""
    if a.flags.owndata:
        return a
    base = a.base
    if (isinstance(base, np.ndarray) and base.flags.owndata and base.dtype == a.dtype
            and base.size == a.size and base.flags.c_contiguous
            and base.ctypes.data == a.ctypes.data):
        return base
    return a.copy()


def ldl(A: sp.csc_matrix, upper: bool = False) -> LDLFactor:
    """qdldl's factor of ``A`` (both triangles; with ``upper`` its upper triangle only)."""
    if qdldl is None:
        raise ParameterError("the qdldl factorisations need the qdldl package")
    return with_singular_message(
        lambda: LDLFactor(A if upper else sp.triu(A, format="csc")), A.shape[0])
