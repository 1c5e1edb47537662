"""Which least-squares weighting should be the default? Accuracy of every (method, weighting) pair on
the shared Anny protocol (full mesh: rest -> every other pose, every ordered pair of subjects).

    .venv/bin/python bench/weighting.py

Prints a Markdown table: mean per-vertex error after rigid alignment (mm), mean normal angle error
(degrees), flipped triangles per transfer, and the lie/sumner ratio for each weighting.
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from liedt_addon.core import Transfer, metrics
from liedt_addon.core.least_squares import WEIGHTINGS


def main() -> int:
    d = np.load(ROOT / "tests" / "data" / "anny_full_13718v.npz")
    V = d["verts"].astype(np.float64)
    F = d["faces"]
    rows = {}
    for weighting in WEIGHTINGS:
        for method in ("lie", "sumner"):
            err, ang, flips = [], [], []
            for a, b in itertools.permutations(range(V.shape[0]), 2):
                X = Transfer(V[a, 0], V[b, 0], F, method=method, weighting=weighting)(V[a, 1:])
                for q in range(V.shape[1] - 1):
                    gt = V[b, q + 1]
                    err.append(metrics.rigid_error(X[q], gt))
                    ang.append(metrics.normal_angle_error(X[q], gt, F))
                    flips.append(metrics.flipped_triangles(X[q], gt, F))
            rows[weighting, method] = (1e3 * np.mean(err), np.mean(ang), np.mean(flips))
            print(f"  {weighting:8s} {method:6s} {rows[weighting, method][0]:.3f} mm", file=sys.stderr)
    print(f"Anny protocol, {V.shape[0] * (V.shape[0] - 1) * (V.shape[1] - 1)} transfers per row.\n")
    print("| weighting | method | mean error (mm) | normal error (deg) | flipped / transfer | "
          "lie / sumner |")
    print("|---|---|---:|---:|---:|---:|")
    for weighting in WEIGHTINGS:
        ratio = rows[weighting, "lie"][0] / rows[weighting, "sumner"][0]
        for method in ("lie", "sumner"):
            e, a, f = rows[weighting, method]
            r = f"{ratio:.3f}" if method == "lie" else ""
            print(f"| {weighting} | {method} | {e:.2f} | {a:.3f} | {f:.1f} | {r} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
