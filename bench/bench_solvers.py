# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The engine's factorisations side by side on the same normal matrices (why factorisations chooses
what it chooses): factorisation time, solve time for one pose (3 columns) and for four (12), the
numeric-only re-factorisation of re-weighted poses, factor non-zeros.

    .venv-bpy45/bin/python bench/bench_solvers.py                 # 27k, 110k, 440k triangles
    .venv-bpy45/bin/python bench/bench_solvers.py --sizes 27k,110k,440k,1.75M
    .venv-bpy45/bin/python bench/bench_solvers.py --smoke        # the 27k body, one round (tests)

Matrices: the area-weighted normal matrix of the meshes of bench/bench_scale.py (the Anny body
subdivided 1-to-4, and tori), built by the engine itself. Rows run interleaved, round by round, in
one process (BLAS at one thread); times are medians over the rounds.
- cholmod: CHOLMOD's L L^T in its nested-dissection ordering (METIS), through cholespy
  (``cholmod.CholmodFactor``), where cholespy is installed; it reports no non-zeros.
- qdldl: LDL^T in qdldl's AMD ordering solved by qdldl itself, one column per call
  (``qdldl_ldl.LDLFactor``: re-weighted systems); re-factorisation is its ``update`` (numeric
  only).
- qdldl, triangular: the same factor read out and solved by SuperLU's triangular solves
  (``qdldl_ldl.fixed_ldl``: what every fixed system uses); "factorise" counts qdldl's
  factorisation and the read-out, "+ read-out" the read-out alone.
- superlu-amd: for reference, SuperLU's own supernodal factor (symmetric mode, no pivoting) of the
  matrix permuted by qdldl's ordering; "factorise" counts qdldl's factorisation and the reading of
  its ordering too, "+ read-out" those two and SuperLU's factorisation after qdldl's.
- superlu-colamd / superlu-mmd: SciPy alone (MMD only up to 60k unknowns: it grows ~n^2).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_scale import SIZES, build
from machine import describe

from liedt_addon.core import Transfer, factorisations, threads
from liedt_addon.core.factorisations import cholmod, qdldl_ldl, superlu


def normal_matrix(mesh: str, level: int):
    """The engine's normal matrix (CSC, both triangles) of ``mesh`` at this size level."""
    S, T, F, _ = build(mesh, level)
    captured = []
    real = qdldl_ldl.ldl

    def capture(A, upper=False):
        # A fixed system hands over its upper triangle only: the whole matrix is kept.
        captured.append((A + sp.triu(A, 1, format="csc").T).tocsc() if upper else A.copy())
        return real(A, upper)
    qdldl_ldl.ldl = capture
    choose, factorisations.choose_factorisation = (factorisations.choose_factorisation,
                                                  lambda n, reweightable, gil: "qdldl")
    try:
        Transfer(S, T, F)
    finally:
        qdldl_ldl.ldl, factorisations.choose_factorisation = real, choose
    return captured[0], len(F)


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def measure(name: str, A, b3, b12) -> dict:
    """One round of one factorisation: seconds for each step."""
    row = {}
    if name == "qdldl":
        row["factorise"], f = _timed(lambda: qdldl_ldl.ldl(A))
        upper = sp.triu(A, format="csc")
        row["refactorise"], _ = _timed(lambda: f.update(upper))
        row["nonzeros"] = f.nonzeros()
    elif name == "qdldl, triangular":
        t_ldl, ldl = _timed(lambda: qdldl_ldl.ldl(A))
        real, qdldl_ldl.ldl = qdldl_ldl.ldl, lambda *_: ldl
        try:
            row["read_out"], (f, order) = _timed(lambda: qdldl_ldl.fixed_ldl(A))
        finally:
            qdldl_ldl.ldl = real
        del ldl
        row["factorise"] = t_ldl + row["read_out"]
        row["nonzeros"] = f.nonzeros()
        b3, b12 = b3[order], b12[order]
    elif name == "superlu-amd":
        t_ldl, ldl = _timed(lambda: qdldl_ldl.ldl(A))
        t_order, order = _timed(lambda: np.asarray(ldl._solver.factors()[2], dtype=np.int64))
        del ldl
        t_lu, f = _timed(lambda: superlu.SuperLUFactor(
            A[order][:, order].tocsc(), "NATURAL"))
        row["factorise"], row["read_out"] = t_ldl + t_order + t_lu, t_order + t_lu
        row["nonzeros"] = f.nonzeros()
        b3, b12 = b3[order], b12[order]
    else:
        row["factorise"], f = _timed(lambda: factorisations.factorise(A, name))
        row["nonzeros"] = f.nonzeros()
    row["solve3"], _ = _timed(lambda: f.solve(b3))
    row["solve12"], _ = _timed(lambda: f.solve(b12))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", default="27k,110k,440k",
                    help="comma-separated of " + ", ".join(SIZES))
    ap.add_argument("--meshes", default="body", help="body, torus or both")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--smoke", action="store_true",
                    help="the 27k body, one round (what the test suite runs)")
    args = ap.parse_args(argv)
    lines = [("| mesh | triangles | unknowns | factorisation | factorise s | + read-out s | "
              "re-factorise s | solve 1 pose (3 col) ms | solve 4 poses (12 col) ms | "
              "factor non-zeros |"), "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    loads = [os.getloadavg()[0]]
    if args.smoke:
        args.sizes, args.meshes, args.rounds = "27k", "body", 1
    cases = [(m, s) for m in args.meshes.split(",") for s in args.sizes.split(",")]
    for mesh, size in cases:
        A, n_tris = normal_matrix(mesh, SIZES[size])
        n = A.shape[0]
        rng = np.random.default_rng(0)
        b3 = np.asfortranarray(rng.standard_normal((n, 3)))
        b12 = np.asfortranarray(rng.standard_normal((n, 12)))
        names = (["cholmod"] if cholmod.cholespy is not None else []) + [
            "qdldl", "qdldl, triangular", "superlu-amd", "superlu-colamd"]
        if n <= factorisations.MMD_MAX_UNKNOWNS:
            names.append("superlu-mmd")
        rounds = {name: [] for name in names}
        with threads.limited():
            for _ in range(args.rounds):
                for name in names:
                    rounds[name].append(measure(name, A, b3, b12))
        loads.append(os.getloadavg()[0])
        for name in names:
            # Factors that report no non-zeros (CHOLMOD) give None: left out, printed "-".
            med = {k: float(np.median([r[k] for r in rounds[name]])) for k in rounds[name][0]
                   if rounds[name][0][k] is not None}
            move = f"{med['read_out']:.3f}" if "read_out" in med else "-"
            refac = f"{med['refactorise']:.3f}" if "refactorise" in med else "-"
            nonzeros = f"{med['nonzeros'] / 1e6:.2f}M" if "nonzeros" in med else "-"
            lines.append(
                f"| {mesh} | {n_tris:,} | {n:,} | {name} | {med['factorise']:.3f} | {move} | "
                f"{refac} | "
                f"{1e3 * med['solve3']:.1f} | {1e3 * med['solve12']:.1f} | "
                f"{nonzeros} |")
        print(f"  {mesh} {size} done (load {loads[-1]:.1f})", file=sys.stderr)
    print(f"Machine: {describe()}; 1-minute load {min(loads):.1f}-{max(loads):.1f}; BLAS threads "
          f"{threads.BLAS_THREADS} (threadpoolctl: {threads.CONTROLLED}); medians of "
          f"{args.rounds} interleaved rounds.\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
