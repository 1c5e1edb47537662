# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Joint-Aware settings on the Anny protocol's tuning split, the chosen one reported on the held-out
split; writes docs/joint-aware.md.

    .venv-bpy45/bin/python bench/joint_aware.py --before /tmp/main      # -> docs/joint-aware.md
    .venv-bpy45/bin/python bench/joint_aware.py --quick                 # fewer rows, to stdout

The splits are bench/quality.py's (tuning: ordered pairs within subjects s0-s2 x poses p01, p03,
p05, p07, 24 transfers; held-out: pairs involving s3 or s4 x poses p02, p04, p06, p08, 56). Rows:
plain (the core default), Joint-Aware as this tree computes it with each number of conjugate-
gradient steps on the target's one factor (``joint_weights.JOINT_ITERATIONS``; "exact": enough
steps to reach the re-weighted solution, 1e-9 of the mesh) and each weighting, with and without
the crease repair; with ``--before TREE`` also TREE's Joint-Aware (``adaptive=True`` as it was:
one re-factorisation per pose). Per row: mean error (mm, after rigid alignment), locally inverted
triangles per transfer (ground truth's in brackets), the share of transfers more than 10% worse
than plain, the worst and the median per-transfer ratio to plain.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_joint_aware import before_core
from machine import describe
from quality import load_anny, split

from liedt_addon.core import Transfer, metrics
from liedt_addon.core import solver as core_solver

EXACT = 100  # steps: the re-weighted solution (1e-10 m by 50 steps on the low-res body)
RULE = ("the fewest steps whose tuning mean error is within 1% of the lowest among the settings "
        "that are more than 10% worse than plain in at most 2% of the tuning transfers")


def rows_for(make, V, F, transfers, nb, gt_inv):
    """Per-transfer (error m, locally inverted) for ``make(src, tgt)`` -> callable on poses."""
    out = {}
    by_pair = {}
    for a, b, q in transfers:
        by_pair.setdefault((a, b), []).append(q)
    for (a, b), qs in by_pair.items():
        fn = make(V[a, 0], V[b, 0])
        X = fn(V[a, qs])
        for i, q in enumerate(qs):
            out[a, b, q] = (metrics.rigid_error(X[i], V[b, q]),
                            metrics.locally_inverted_triangles(X[i], V[b, 0], F, nb))
    return out


def summary(rows, plain, gt_inv, keys):
    e = np.array([rows[k][0] for k in keys])
    p = np.array([plain[k][0] for k in keys])
    return {"mean": 1e3 * e.mean(), "inv": np.mean([rows[k][1] for k in keys]),
            "gt": np.mean([gt_inv[k] for k in keys]), "worse": 100 * np.mean(e > 1.1 * p),
            "worst": float(np.max(e / p)), "median": float(np.median(e / p))}


def joint_aware(steps, weighting, repair):
    def make(src, tgt, F):
        t = Transfer(src, tgt, F, adaptive=True, weighting=weighting, repair_creases=repair)

        def run(poses):
            saved = core_solver.JOINT_ITERATIONS
            core_solver.JOINT_ITERATIONS = steps
            try:
                return t(poses)
            finally:
                core_solver.JOINT_ITERATIONS = saved
        return run
    return make


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--before", metavar="TREE", help="also TREE's Joint-Aware")
    ap.add_argument("--quick", action="store_true", help="area weighting only, to stdout")
    ap.add_argument("--smoke", action="store_true",
                    help="one transfer per split, one setting, to stdout (the test suite's run)")
    ap.add_argument("--write", default=str(ROOT / "docs" / "joint-aware.md"))
    args = ap.parse_args(argv)
    V, F = load_anny()
    tune, held, _ = split(V.shape[0], V.shape[1])
    if args.smoke:
        tune, held = tune[:1], held[:1]
    keys = {"tune": tune, "held": held}
    nb = metrics.triangle_neighbourhoods(F, V.shape[2])
    gt_inv = {(a, b, q): metrics.locally_inverted_triangles(V[b, q], V[b, 0], F, nb)
              for a, b, q in tune + held}
    both = tune + held
    settings = {"plain": ("plain (core default)", lambda s, t, F: Transfer(s, t, F))}
    grid = ({"area": (1,)} if args.smoke else {"area": (1, 2, 3, 5, EXACT)} if args.quick
            else {"area": (1, 2, 3, 5, EXACT), "gradient": (1, 3, EXACT)})
    for w, all_steps in grid.items():
        for steps in all_steps:
            for repair in ((True, False) if steps in (1, EXACT) and w == "area" else (True,)):
                label = (f"Joint-Aware, {w}, {'exact' if steps == EXACT else steps} step(s), "
                         f"repair {'on' if repair else 'off'}")
                settings[(w, steps, repair)] = (label, joint_aware(steps, w, repair))
    if args.before:
        before, _ = before_core(args.before)
        settings["before"] = ("before: Joint-Aware (one re-factorisation per pose)",
                              lambda s, t, F: before.Transfer(s, t, F, adaptive=True))
    results = {}
    for key, (label, build) in settings.items():
        results[key] = rows_for(lambda s, t, b=build: b(s, t, F), V, F, both, nb, gt_inv)
        r = summary(results[key], results["plain"], gt_inv, tune)
        print(f"{label}: tune {r['mean']:.3f} mm, {r['worse']:.1f}% worse", file=sys.stderr)
    table = {split_: {k: summary(results[k], results["plain"], gt_inv, ks)
                      for k in settings} for split_, ks in keys.items()}
    # The rule, on the tuning split only, among this tree's area-weighted settings with repair.
    ok = {k: r for k, r in table["tune"].items()
          if isinstance(k, tuple) and k[2] and r["worse"] <= 2.0}
    if not ok:  # a split too small for the rule (--smoke): report the first setting
        ok = {next(k for k in settings if isinstance(k, tuple)): None}
        chosen = next(iter(ok))
    else:
        best = min(r["mean"] for r in ok.values())
        chosen = min((k for k, r in ok.items() if r["mean"] <= 1.01 * best), key=lambda k: k[1])
    core_choice = (core_solver.default_weighting(True), core_solver.JOINT_ITERATIONS, True)
    warning = ([f"WARNING: the core's setting is {core_choice}, not the tuned choice {chosen}.",
                ""] if core_choice != chosen else [])
    lines = ["# Joint-Aware: steps, weighting, crease repair (generated by `bench/joint_aware.py`)",
             "", ("Do not edit by hand: `.venv-bpy45/bin/python bench/joint_aware.py --before "
                  "TREE` regenerates this page."), "", f"Machine: {describe()}.", "",
             (f"Splits as in [quality.md](quality.md): tuning {len(tune)} transfers, held-out "
             f"{len(held)}. Rule (tuning split only): {RULE}. Chosen: "
             f"**{settings[chosen][0]}** (the core's `JOINT_ITERATIONS` = "
             f"{core_solver.JOINT_ITERATIONS}, default weighting "
             f"`{core_solver.default_weighting(True)}`)."), "", *warning]
    for split_ in ("tune", "held"):
        lines += [f"## {'Tuning' if split_ == 'tune' else 'Held-out'} split", "",
                  ("| setting | mean (mm) | locally inverted / transfer (ground truth) | "
                  "> 10% worse than plain | worst ratio | median ratio |"),
                  "|---|---:|---:|---:|---:|---:|"]
        for k, (label, _) in settings.items():
            r = table[split_][k]
            name = f"**{label}**" if k == chosen else label
            lines.append(f"| {name} | {r['mean']:.2f} | {r['inv']:.2f} ({r['gt']:.2f}) | "
                         f"{r['worse']:.1f}% | {r['worst']:.2f} | {r['median']:.3f} |")
        lines.append("")
    text = "\n".join(lines)
    if args.quick or args.smoke:
        print(text)
    else:
        Path(args.write).write_text(text)
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
