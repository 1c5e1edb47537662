"""The engine's work threads (``liedt_addon.core.threads``): one pose on 1 thread and on 2, in one
process, interleaved, on the same prepared transfer.

    .venv-bpy45/bin/python bench/bench_threads.py                  # 27k, 110k, 440k (~1 min)
    .venv-bpy45/bin/python bench/bench_threads.py --sizes 27k,110k,440k,1.75M

Meshes: the Anny body subdivided as in bench_scale.py (method lie, area weighting, the default
factorisation for its size). Per round each thread count runs the per-triangle kernel
(``target_edges``), the right-hand sides (``LeastSquaresSystem._right_hand_sides``) and a whole
single-pose call, on a different pose each round; medians over the rounds. "same result" checks
that both thread counts give bit-identical target edges, right-hand sides and poses.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_scale import SIZES, build
from machine import describe as describe_machine

PARTS = ("kernel", "right-hand sides", "whole pose")


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t0, out


def run_size(level: int, rounds: int) -> dict:
    from liedt_addon.core import Transfer, threads

    S, T, F, P = build("body", level)
    t = Transfer(S, T, F, weighting="area")
    kernel, system = t._pair.kernel, t.solver._system
    times = {(n, part): [] for n in (1, 2) for part in PARTS}
    same = True
    for r in range(rounds):
        posed = P[r % len(P)]
        Pv = np.ascontiguousarray(posed[None].transpose(2, 0, 1))
        results = {}
        for n in ((1, 2) if r % 2 == 0 else (2, 1)):
            threads.WORK_THREADS = n
            dt, T4 = _timed(kernel.target_edges, Pv)
            times[n, "kernel"].append(dt)
            dt, b = _timed(system._right_hand_sides, T4)
            times[n, "right-hand sides"].append(dt)
            dt, out = _timed(t, posed)
            times[n, "whole pose"].append(dt)
            results[n] = (T4, b, out)
        same &= all(np.array_equal(x, y) for x, y in zip(results[1], results[2]))
    threads.WORK_THREADS = None
    return {"triangles": len(F), "same": same, "factorisation": t.solver.factorisation,
            **{f"{n} {part}": float(np.median(v)) for (n, part), v in times.items()}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", default="27k,110k,440k",
                    help="comma-separated of " + ", ".join(SIZES))
    ap.add_argument("--rounds", type=int, default=9)
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    rows, loads = [], [os.getloadavg()[0]]
    with threadpool_limits(1):
        for size in args.sizes.split(","):
            rows.append(run_size(SIZES[size.strip()], args.rounds))
            loads.append(os.getloadavg()[0])
            print(f"  {size}: done (load {loads[-1]:.1f})", file=sys.stderr)
    print(f"Machine: {describe_machine()}; 1-minute load {min(loads):.1f}-{max(loads):.1f}; "
          f"BLAS threads 1 (threadpoolctl); {args.rounds} rounds, medians.\n")
    print("| triangles | factorisation | " + " | ".join(f"{p}: 1 / 2 threads" for p in PARTS)
          + " | same result |")
    print("|---:|---|" + "---:|" * len(PARTS) + "---|")
    for r in rows:
        cells = [f"{1e3 * r[f'1 {p}']:.1f} / {1e3 * r[f'2 {p}']:.1f} ms "
                 f"({r[f'1 {p}'] / r[f'2 {p}']:.2f}x)" for p in PARTS]
        print(f"| {r['triangles']:,} | {r['factorisation']} | " + " | ".join(cells)
              + f" | {'yes' if r['same'] else 'NO'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
