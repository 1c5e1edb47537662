# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Core engine size sweep: setup, one pose, a batch of 16, peak memory, growth, factorisation.

    .venv-bpy45/bin/python bench/bench_scale.py                # bodies, tori: 27k-1.75M (~6 min)
    .venv-bpy45/bin/python bench/bench_scale.py --sizes 27k,110k  # of 27k, 110k, 440k, 1.75M
    .venv-bpy45/bin/python bench/bench_scale.py --meshes body --write docs/scale.md

Meshes: the shared Anny body (27k triangles) subdivided 1-to-4 once, twice, three times, with its
rest shapes and poses subdivided alike; and closed tori (uneven thickness, bent and twisted poses)
of about the same sizes. Each case runs in a fresh subprocess so that its peak resident memory is
its own; "above data" subtracts what the process held once the meshes were built. Method lie, area
weighting. Times are medians (setup: 3 repeats up to 110k, 1 above; "first poses": the 5 single
calls right after the setup; "later poses": 5 single calls after 15 more; batch: 3 calls of 16
poses, per pose). "solve" says how the factor is solved: "CHOLMOD" is CHOLMOD's own (cholmod:
nested-dissection ordering, ``cholmod.CholmodFactor``, which reports no non-zeros),
"triangular" qdldl's factor read out and solved by SuperLU's triangular solves
(``qdldl_ldl.BlockedLDL``), "qdldl" its own per-column solve. "estimate" is the engine's
up-front memory estimate for the setup (``liedt_addon.core.memory``), which refuses meshes that
do not fit before allocating, and, where qdldl's factor is read out, the read-out's own estimate
(checked when it happens; the peak RSS includes it). ``--compare-no-cholmod`` adds the engine
without cholespy (what the windows-arm64 zip runs), ``--compare-scipy`` SciPy alone. ``--smoke``:
the 27k body alone (what the test suite runs).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_core import deform, mesh_case, subdivide, torus
from machine import describe as describe_machine

SIZES = {"27k": 0, "110k": 1, "440k": 2, "1.75M": 3}
# How each factor class solves (the table's "solve" column).
SOLVES = {"BlockedLDL": "triangular", "LDLFactor": "qdldl", "SuperLUFactor": "SuperLU",
          "CholmodFactor": "CHOLMOD"}
# Torus grids with 2 * a * b triangles close to the body's sizes.
TORI = {0: (234, 59), 1: (468, 117), 2: (936, 234), 3: (1872, 468)}


def build(mesh: str, level: int):
    """(source rest, target rest, faces, poses (8, V, 3))."""
    if mesh == "body":
        S, T, F, P = mesh_case("body")
        shapes = np.concatenate([np.stack([S, T]), P])
        for _ in range(level):
            shapes, F = subdivide(shapes, F)
        return shapes[0], shapes[1], F, shapes[2:]
    a, b = TORI[level]
    S, F = torus(a, b)
    T, _ = torus(a, b, R=1.1, r=0.25)
    return S, T, F, np.stack([deform(S, x) for x in np.linspace(0.1, 0.8, 8)])


def _median_time(fn, n):
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


# What each engine of the sweep leaves installed: "default" everything the extension bundles;
# "no-cholmod" without cholespy (the windows-arm64 zip); "scipy" SciPy alone (SuperLU in SciPy's
# own orderings: the core without the bundled wheels).
ENGINES = {"default": "", "no-cholmod": " (no cholespy: windows-arm64)", "scipy": " (SciPy alone)"}


def run_case(mesh: str, level: int, engine: str) -> dict:
    from liedt_addon.core import Transfer, memory, threads
    from liedt_addon.core.factorisations import cholmod, qdldl_ldl

    S, T, F, P = build(mesh, level)
    if engine in ("no-cholmod", "scipy"):
        cholmod.cholespy = None
    if engine == "scipy":
        qdldl_ldl.qdldl = None
    data_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    stages = {}
    before = [0]
    last = [None, time.perf_counter()]

    def progress(stage, fraction):
        if stage == "factorisation":
            before[0] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        now = time.perf_counter()
        if last[0] is not None:
            stages[last[0]] = stages.get(last[0], 0.0) + now - last[1]
        last[:] = [stage, now]

    t = None
    setups = []
    for _ in range(3 if level <= 1 else 1):
        del t
        stages.clear()
        t0 = time.perf_counter()
        t = Transfer(S, T, F, progress=progress)
        setups.append(time.perf_counter() - t0)
    system = t.solver._system
    solve = SOLVES[type(system._factor).__name__]
    first = [_time(t, P[k % 8]) for k in range(5)]
    for k in range(5, 20):
        t(P[k % 8])
    later = [_time(t, P[k % 8]) for k in range(5)]
    batch = np.concatenate([P, P])[:16]
    batch16 = _median_time(lambda: t(batch), 3) / 16
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {
        "mesh": mesh, "triangles": len(F), "vertices": len(S), "setup_s": float(np.median(setups)),
        "factor_s": stages.get("factorisation", float("nan")),
        "first_pose_s": float(np.median(first)), "pose_s": float(np.median(later)),
        "batch16_s": batch16, "peak_b": peak, "above_b": peak - data_rss,
        "before_factor_b": before[0] - data_rss,
        "estimate_b": memory.setup_estimate(len(S), len(F), ldl=qdldl_ldl.qdldl is not None),
        "read_out_estimate_b": memory.factor_bytes(len(S)) if solve == "triangular" else 0,
        "factor_nnz": system._factor.nonzeros(),
        "factorisation": t.solver.factorisation, "solve": solve,
        "engine": engine,
        "blas": (f"{threads.BLAS_THREADS} (threadpoolctl)" if threads.CONTROLLED
                 else "not controlled (no threadpoolctl)"),
        "work_threads": threads.work_threads(),
    }


def _time(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def growth(rows: list[dict], key: str) -> str:
    """Exponent k of cost ~ triangles^k from the previous size of the same mesh and engine (rows of
    other engines may lie between)."""
    out, last = {}, {}
    for row in rows:
        prev = last.get((row["mesh"], row["engine"]))
        if prev is not None:
            out[id(row)] = (np.log(row[key] / prev[key])
                            / np.log(row["triangles"] / prev["triangles"]))
        last[(row["mesh"], row["engine"])] = row
    return out


def table(rows: list[dict]) -> str:
    gs, gp = growth(rows, "setup_s"), growth(rows, "pose_s")
    mib = 1 << 20
    lines = [
        ("| mesh | triangles | factorisation, solve | setup s (factorisation) | first poses | "
         "later poses | batch-16 per pose | "
         "peak RSS (above data; before factorising; estimate: setup + read-out) | "
         "factor non-zeros | growth k setup / pose |"),
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        k = (f"{gs[id(r)]:.2f} / {gp[id(r)]:.2f}" if id(r) in gs else "-")
        name = f"{r['factorisation']}, {r['solve']}{ENGINES[r['engine']]}"
        read_out = f" + {r['read_out_estimate_b'] / mib:,.0f}" if r["read_out_estimate_b"] else ""
        nnz = "-" if r["factor_nnz"] is None else f"{r['factor_nnz'] / 1e6:.2f}M"
        lines.append(
            f"| {r['mesh']} | {r['triangles']:,} | {name} | {r['setup_s']:.2f} "
            f"({r['factor_s']:.2f}) | {1e3 * r['first_pose_s']:.1f} ms | "
            f"{1e3 * r['pose_s']:.1f} ms | {1e3 * r['batch16_s']:.1f} ms | "
            f"{r['peak_b'] / mib:,.0f} MiB ({r['above_b'] / mib:,.0f}; "
            f"{r['before_factor_b'] / mib:,.0f}; {r['estimate_b'] / mib:,.0f}{read_out}) | "
            f"{nnz} | {k} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", default=",".join(SIZES),
                    help="comma-separated of " + ", ".join(SIZES))
    ap.add_argument("--meshes", default="body,torus", help="body, torus or both")
    ap.add_argument("--compare-scipy", action="store_true",
                    help="also run the engine with SciPy alone (SuperLU in SciPy's orderings)")
    ap.add_argument("--compare-no-cholmod", action="store_true",
                    help="also run the engine without cholespy (what windows-arm64 runs)")
    ap.add_argument("--smoke", action="store_true",
                    help="the smallest case only: the 27k body (the test suite's run)")
    ap.add_argument("--write", metavar="MARKDOWN", help="also write the table to this file")
    ap.add_argument("--case", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.case:
        mesh, level, engine = args.case
        print(json.dumps(run_case(mesh, int(level), engine)))
        return 0
    if args.smoke:
        args.sizes, args.meshes = "27k", "body"
    sizes = [s.strip() for s in args.sizes.split(",")]
    unknown = [s for s in sizes if s not in SIZES]
    if unknown:
        ap.error(f"unknown size {unknown[0]!r}; choose from {', '.join(SIZES)}")
    rows, loads = [], []
    for mesh in args.meshes.split(","):
        for size in sizes:
            level = SIZES[size]
            engines = (["default"] + ["no-cholmod"] * args.compare_no_cholmod
                       + ["scipy"] * args.compare_scipy)
            for engine in engines:
                loads.append(os.getloadavg()[0])
                out = subprocess.run(
                    [sys.executable, __file__, "--case", mesh, str(level), engine],
                    capture_output=True, text=True, check=False)
                if out.returncode:
                    print(out.stderr, file=sys.stderr)
                    return 1
                row = json.loads(out.stdout.strip().splitlines()[-1])
                rows.append(row)
                print(f"  {mesh} {row['triangles']:,} {row['factorisation']}, {row['solve']}: "
                      f"setup {row['setup_s']:.2f} s, first poses "
                      f"{1e3 * row['first_pose_s']:.1f} ms, later {1e3 * row['pose_s']:.1f} ms "
                      f"(load {loads[-1]:.1f})", file=sys.stderr)
    loads.append(os.getloadavg()[0])
    header = (f"Machine: {describe_machine()}; 1-minute load during the sweep "
              f"{min(loads):.1f}-{max(loads):.1f}; BLAS threads {rows[0]['blas']}; the engine's "
              f"work threads {rows[0]['work_threads']} (bench/bench_threads.py).")
    text = f"{header}\n\n{table(rows)}\n"
    print(text)
    if args.write:
        command = " ".join(["bench/bench_scale.py"] + (argv if argv is not None else sys.argv[1:]))
        Path(args.write).write_text(
            "# Core engine at production sizes (generated by bench/bench_scale.py)\n\n"
            f"`{command}`\n\n"
            + text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
