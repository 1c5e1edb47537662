# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The factorisations of the least-squares normal matrix, one module per library, and the choice
between them (``FACTORISATIONS``, ``choose_factorisation``; bench/bench_scale.py and
bench/bench_solvers.py measure them). The normal matrix is symmetric positive definite, and what
decides the cost is a symmetric fill-reducing ordering of it:
- ``"qdldl"`` (:mod:`.qdldl_ldl`): LDL^T in qdldl's approximate-minimum-degree ordering, bundled
  for every platform; the fastest setup up to about 200k triangles and the only numeric
  re-factorisation (re-weighted systems).
- ``"cholmod"`` (:mod:`.cholmod`): CHOLMOD through cholespy, nested dissection; faster solves, and
  faster setups for large fixed systems.
- ``"superlu-mmd"`` / ``"superlu-colamd"`` (:mod:`.superlu`): SciPy alone, without qdldl. COLAMD
  orders A^T A (the two-ring graph), not A: about 30% more fill and 2x the factorisation time of
  AMD.
Every factor has ``solve(b)`` for b (n, k) and ``nonzeros()`` (None where the library does not
report it).
"""

from __future__ import annotations

import scipy.sparse as sp

from ..errors import OutOfMemoryError, ParameterError
from . import cholmod, qdldl_ldl, superlu
from .failures import with_singular_message

FACTORISATIONS = ("cholmod", "qdldl", "superlu-mmd", "superlu-colamd")

# CHOLMOD (nested dissection) against qdldl (AMD, factor read out for the triangular solves), whole
# setups and poses in one process, interleaved (AMD EPYC 2-core VM, load 0.5-1.0; setup s / pose
# ms):
# body 27k triangles 0.09 / 12.5 vs 0.14 / 9.6; 110k 0.54 / 47.5 vs 0.74 / 39.6; 440k 3.12 / 152
# vs 2.89 / 122; 1.75M 25.7 / 1324 vs 24.7 / 854; tori 110k 1.01 / 59.8 vs 0.81 / 33.3, 876k
# 28.4 / 432 vs 10.3 / 240. Its METIS ordering costs more than AMD on small meshes, and every pose
# solves faster: fixed systems of about 200k triangles and more (where the setup is no slower
# either) use it; smaller ones keep qdldl's faster setup.
CHOLMOD_MIN_UNKNOWNS = 100_000

# Without qdldl: SuperLU's multiple minimum degree on A + A^T factorises the 13.7k-unknown body in
# 0.03 s against COLAMD's 0.05 s, but grows ~n^2 (10 s at 220k unknowns against COLAMD's 1.7 s);
# they are level at about 55k unknowns.
MMD_MAX_UNKNOWNS = 60_000


def choose_factorisation(n_unknowns: int, reweightable: bool, release_gil: bool = False) -> str:
    """The factorisation (``FACTORISATIONS``) measured fastest for this size and use;
    ``release_gil``: only those that release Python's GIL while they factorise (qdldl, SuperLU;
    CHOLMOD through cholespy holds it throughout), for a setup on a thread beside a UI."""
    if (cholmod.cholespy is not None and not reweightable and not release_gil
            and n_unknowns >= CHOLMOD_MIN_UNKNOWNS and cholmod.fits(n_unknowns)):
        return "cholmod"
    if qdldl_ldl.qdldl is None:
        return "superlu-mmd" if n_unknowns <= MMD_MAX_UNKNOWNS else "superlu-colamd"
    return "qdldl"


def factorise(A: sp.csc_matrix, factorisation: str, upper: bool = False):
    """The factor of the symmetric positive definite ``A`` (both triangles, CSC; with ``upper``
    its upper triangle only, which CHOLMOD and qdldl take) for one of ``FACTORISATIONS``: an
    object with ``solve(b)`` for b (n, k), in the order of A's unknowns (a fixed qdldl system is
    solved in qdldl's order instead: ``qdldl_ldl.fixed_ldl``)."""
    if upper and factorisation.startswith("superlu"):
        raise ValueError("internal error: SuperLU factorises both triangles")
    if factorisation == "superlu-mmd":
        return superlu.SuperLUFactor(A, "MMD_AT_PLUS_A")
    if factorisation == "superlu-colamd":
        return superlu.SuperLUFactor(A, "COLAMD")
    if factorisation == "cholmod":
        if cholmod.cholespy is None:
            raise ParameterError("the cholmod factorisation needs the cholespy package")
        if not cholmod.fits(A.shape[0]):
            raise OutOfMemoryError("not enough memory (or too many unknowns) for CHOLMOD's "
                                   f"factorisation of {A.shape[0]} unknowns")
        return with_singular_message(lambda: cholmod.CholmodFactor(A, upper), A.shape[0])
    return qdldl_ldl.ldl(A, upper)
