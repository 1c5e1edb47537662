"""The factorisations of the least-squares normal matrix, one module per library, and the choice
between them (``FACTORISATIONS``, ``choose_factorisation``; bench/bench_scale.py and
bench/bench_solvers.py measure them). The normal matrix is symmetric positive definite, and what
decides the cost is a symmetric fill-reducing ordering of it:
- ``"qdldl"`` (:mod:`.qdldl_ldl`): LDL^T in qdldl's approximate-minimum-degree ordering, bundled
  for every platform; the fastest setup up to about 200k triangles and the only numeric
  re-factorisation (re-weighted systems).
- ``"supernodal"`` (:mod:`.supernodal`): CHOLMOD's supernodal factorisation through
  sksparse-minimal (linux-x64, windows-x64, macos-arm64), solved as a simplicial factor; the
  fastest setup for large fixed systems.
- ``"cholmod"`` (:mod:`.cholmod`): CHOLMOD through cholespy, simplicial, nested dissection; faster
  solves, and faster setups for large fixed systems, where sksparse-minimal is missing (macos-x64;
  the two cannot share a process).
- ``"superlu-mmd"`` / ``"superlu-colamd"`` (:mod:`.superlu`): SciPy alone, without qdldl. COLAMD
  orders A^T A (the two-ring graph), not A: about 30% more fill and 2x the factorisation time of
  AMD.
Every factor has ``solve(b)`` for b (n, k) and ``nonzeros()`` (None where the library does not
report it).
"""

from __future__ import annotations

import scipy.sparse as sp

from ..errors import OutOfMemoryError, ParameterError
from . import cholmod, qdldl_ldl, superlu, supernodal
from .failures import with_singular_message

FACTORISATIONS = ("supernodal", "cholmod", "qdldl", "superlu-mmd", "superlu-colamd")
# Factorisations without a numeric re-factorisation: fixed systems only.
FIXED_ONLY = ("supernodal", "cholmod")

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

# CHOLMOD's supernodal factorisation (sksparse-minimal, solved as simplicial L D L^T) against
# qdldl's factor read out for SciPy's triangular solves, on the same normal matrices, interleaved in
# one process (bench/bench_solvers.py; AMD EPYC 2-core VM under load 6.5-7; factorisation s / one
# pose's 3-column solve ms / 12-column solve ms): body 13.7k unknowns 0.070 / 4.3 / 12.7 vs
# 0.125 / 2.6 / 27.8; 55k 0.25 / 18.5 / 46 vs 0.60 / 40.5 / 102; 219k 3.9 / 96 / 378 vs
# 5.1 / 238 / 913. Faster at every size measured, but its solve holds Python's GIL (SciPy's
# releases it), so the smallest systems, whose setups take a tenth of a second either way and which
# the bake's worker threads solve side by side, keep qdldl. Against cholespy (macos-x64's CHOLMOD;
# the two cannot share a process), whole Transfers of the body, one engine per process,
# alternating, CPU seconds (the machine was at load 16-21: wall times meant little): 440k
# triangles setup 2.09-2.19 vs 2.92-3.03 s, pose 136-137 vs 129-138 ms (factorisation alone
# 1.12-1.14 vs 2.36-2.97 s, solve 46-49 vs 34-38 ms); 1.75M setup 12.6-13.7 vs 17.5-18.9 s,
# pose 658-660 vs 574-630 ms (4-15% slower): its ordering is AMD's (the wrapper does not expose
# CHOLMOD's choice), whose factor holds more than cholespy's nested dissection, and the solves read
# all of it.
SUPERNODAL_MIN_UNKNOWNS = 50_000


def choose_factorisation(n_unknowns: int, reweightable: bool, release_gil: bool = False) -> str:
    """The factorisation (``FACTORISATIONS``) measured fastest for this size and use;
    ``release_gil``: only those that release Python's GIL while they factorise (qdldl, SuperLU;
    CHOLMOD through cholespy or sksparse-minimal holds it throughout), for a setup on a thread
    beside a UI."""
    if (supernodal.CholeskySolver is not None and not reweightable and not release_gil
            and n_unknowns >= SUPERNODAL_MIN_UNKNOWNS and supernodal.fits(n_unknowns)):
        return "supernodal"
    if (cholmod.cholespy is not None and not reweightable and not release_gil
            and n_unknowns >= CHOLMOD_MIN_UNKNOWNS and cholmod.fits(n_unknowns)):
        return "cholmod"
    if qdldl_ldl.qdldl is None:
        return "superlu-mmd" if n_unknowns <= MMD_MAX_UNKNOWNS else "superlu-colamd"
    return "qdldl"


def factorise(A: sp.csc_matrix, factorisation: str, upper: bool = False):
    """The factor of the symmetric positive definite ``A`` (both triangles, CSC; with ``upper``
    its upper triangle only, which both CHOLMODs and qdldl take) for one of ``FACTORISATIONS``: an
    object with ``solve(b)`` for b (n, k), in the order of A's unknowns (a fixed qdldl system is
    solved in qdldl's order instead: ``qdldl_ldl.fixed_ldl``)."""
    if upper and factorisation.startswith("superlu"):
        raise ValueError("internal error: SuperLU factorises both triangles")
    if factorisation == "superlu-mmd":
        return superlu.SuperLUFactor(A, "MMD_AT_PLUS_A")
    if factorisation == "superlu-colamd":
        return superlu.SuperLUFactor(A, "COLAMD")
    if factorisation == "supernodal":
        if supernodal.CholeskySolver is None:
            raise ParameterError("the supernodal factorisation needs the sksparse-minimal package")
        if not supernodal.fits(A.shape[0]):
            raise OutOfMemoryError("not enough memory (or too many unknowns) for CHOLMOD's "
                                   f"factorisation of {A.shape[0]} unknowns")
        return with_singular_message(lambda: supernodal.SupernodalFactor(A, upper), A.shape[0])
    if factorisation == "cholmod":
        if cholmod.cholespy is None:
            raise ParameterError("the cholmod factorisation needs the cholespy package")
        if not cholmod.fits(A.shape[0]):
            raise OutOfMemoryError("not enough memory (or too many unknowns) for CHOLMOD's "
                                   f"factorisation of {A.shape[0]} unknowns")
        return with_singular_message(lambda: cholmod.CholmodFactor(A, upper), A.shape[0])
    return qdldl_ldl.ldl(A, upper)
