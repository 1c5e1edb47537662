# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""What artists see, measured: creases (locally inverted triangles), normals, drift by body region
and by Laplacian band, for every method and the variants of the quality study; writes
docs/quality.md.

Anny protocol (tests/data/README.md): for every ordered pair of distinct subjects (A, B) and every
pose q other than p00_rest, transfer (A_rest -> A_q) onto B_rest; the exact answer is B_q
(5 subjects x 4 ordered partners x 8 poses = 160 transfers). Held-out protocol:
- tuning split: ordered pairs within subjects {s0, s1, s2} x poses {p01, p03, p05, p07} (24);
- held-out split: ordered pairs involving s3 or s4 x poses {p02, p04, p06, p08} (56): no subject
  pair and no pose in common with the tuning split.
Every free parameter (the adaptive weighting grid) is chosen on the tuning split by the rule printed
in the report; results are reported on the held-out split and on all 160 transfers.

    .venv-bpy45/bin/python bench/quality.py                # -> docs/quality.md
    .venv-bpy45/bin/python bench/quality.py --faust DIR    # also DIR/tr_reg_0XX.ply (FAUST)
    .venv-bpy45/bin/python bench/quality.py --smoke --out X.md --cache DIR   # 2 transfers (tests)

FAUST registrations are research-only: the script reads the user's own copy; never commit it.
"""

from __future__ import annotations

import argparse
import itertools
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import quality_variants as qv
from machine import describe

from liedt_addon.core import Transfer, metrics

TUNE_SUBJECTS = (0, 1, 2)
TUNE_POSES = (1, 3, 5, 7)
HELD_POSES = (2, 4, 6, 8)
LOW_MODES = 10


# -- Methods: each builds a callable posed (K, V, 3) -> (K, V, 3) for one (source, target) pair ----

# The engine before the quality study (paper frame, area weighting, one factorisation per
# target), spelt out so that a change of the core's defaults does not move these rows.
TODAY = {"weighting": "area", "frame": "canonical", "adaptive": False}


def core(method, weighting="area"):
    def build(src, tgt, faces):
        return Transfer(src, tgt, faces, method=method, **{**TODAY, "weighting": weighting})
    return build


def core_opts(**options):
    def build(src, tgt, faces):
        return Transfer(src, tgt, faces, **options)
    return build


def wrapped(method, kernel=None, iterations=0, lam=1.0, alpha=None):
    def build(src, tgt, faces):
        tr = Transfer(src, tgt, faces, method=method, **TODAY)
        if alpha is not None:
            tr.study_system = qv.mixed_system(tr, alpha)
        k = None if kernel is None else kernel(src, tgt, faces)
        return lambda posed: qv.run(tr, posed, k, iterations, lam)
    return build


def adaptive(method, delta0, alpha, smooth, kernel=None):
    def build(src, tgt, faces):
        tr = Transfer(src, tgt, faces, method=method, **TODAY)
        k = None if kernel is None else kernel(src, tgt, faces)
        return lambda posed: qv.run_adaptive(tr, posed, delta0, alpha, k, smooth)
    return build


BEFORE = {
    "lie": ("Lie, paper eq. 9 (frame='canonical', weighting='area'; the earlier default)",
            core("lie")),
    "sumner": ("Sumner & Popovic (weighting='area')", core("sumner")),
    "offset": ("Offset", core("offset")),
    "lie/gradient": ("Lie, paper eq. 9, gradient (cotangent) weighting", core("lie", "gradient")),
    "sumner/gradient": ("Sumner, gradient (cotangent) weighting", core("sumner", "gradient")),
}
STUDY = {
    "lie/polar-frame": (
        "Lie, frame carried by the polar rotation of each rest-to-rest triangle map",
        wrapped("lie", qv.Polar3FrameLie)),
    "lie/patch-frame-3": ("Lie, frame carried by the Kabsch rotation of each triangle's 3-ring",
                          wrapped("lie", qv.patch_frame(3))),
    "lie/normal-transport": ("Lie, source frame turned onto the target plane (minimal rotation)",
                             wrapped("lie", qv.WorldFrameLie)),
    "lie/global-frame": ("Lie, source frame carried by the one best rest-to-rest rotation",
                         wrapped("lie", qv.GlobalFrameLie)),
    "sumner/arap-3-l1": ("Sumner + 3 ARAP local/global steps toward transferred rotations (lam 1)",
                         wrapped("sumner", iterations=3, lam=1.0)),
    "sumner/arap-3-l0.1": ("Sumner + 3 ARAP steps (lam 0.1)",
                           wrapped("sumner", iterations=3, lam=0.1)),
    "sumner/mixed-0.5": ("Sumner, weights half area, half gradient", wrapped("sumner", alpha=0.5)),
}
GRID = [(d0, a, s) for d0 in (0.05, 0.1, 0.2) for a in (0.0, 0.5, 1.0) for s in (0, 3)]


def grid_name(d0, a, s):
    return f"sumner/adaptive d0={d0} a={a} smooth={s}"


# -- Data ------------------------------------------------------------------------------------------

def load_anny():
    d = np.load(ROOT / "tests" / "data" / "anny_full_13718v.npz")
    return d["verts"].astype(np.float64), d["faces"].astype(np.int64)


def read_ply(path):
    """Vertices (V, 3) and triangles (N, 3) of a PLY file (ascii or binary little/big endian)."""
    with open(path, "rb") as fh:
        if fh.readline().strip() != b"ply":
            raise ValueError(f"{path}: not a PLY file")
        fmt, elements = None, []
        while True:
            line = fh.readline()
            if not line:
                raise ValueError(f"{path}: header without end_header")
            words = line.decode("ascii").split()
            if not words or words[0] == "comment":
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append([words[1], int(words[2]), []])
            elif words[0] == "property":
                elements[-1][2].append(words[1:])
            elif words[0] == "end_header":
                break
        types = {"char": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "int": "i4",
                 "uint": "u4", "float": "f4", "double": "f8", "int8": "i1", "uint8": "u1",
                 "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4", "float32": "f4",
                 "float64": "f8"}
        verts = faces = None
        if fmt == "ascii":
            rest = fh.read().decode("ascii").split("\n")
            pos = 0
            for name, count, props in elements:
                rows = [r.split() for r in rest[pos:pos + count]]
                pos += count
                if name == "vertex":
                    names = [p[-1] for p in props]
                    arr = np.array(rows, dtype=np.float64)
                    verts = arr[:, [names.index("x"), names.index("y"), names.index("z")]]
                elif name == "face":
                    faces = np.array([r[1:4] for r in rows], dtype=np.int64)
        else:
            end = "<" if fmt == "binary_little_endian" else ">"
            for name, count, props in elements:
                if props and props[0][0] == "list":
                    ct, it = end + types[props[0][1]], end + types[props[0][2]]
                    out = []
                    for _ in range(count):
                        n = int(np.frombuffer(fh.read(np.dtype(ct).itemsize), ct)[0])
                        out.append(np.frombuffer(fh.read(n * np.dtype(it).itemsize), it))
                    if name == "face":
                        faces = np.array([o[:3] for o in out], dtype=np.int64)
                else:
                    dt = np.dtype([(p[1], end + types[p[0]]) for p in props])
                    arr = np.frombuffer(fh.read(count * dt.itemsize), dt)
                    if name == "vertex":
                        verts = np.stack([arr["x"], arr["y"], arr["z"]], -1).astype(np.float64)
    if verts is None or faces is None:
        raise ValueError(f"{path}: no vertex or face element")
    return verts, faces


def load_faust(folder):
    """FAUST training registrations tr_reg_000 ... tr_reg_099 (subject = i // 10, pose = i % 10)
    as (10, 10, 6890, 3) and the shared faces."""
    folder = Path(folder)
    cands = [folder, folder / "training" / "registrations", folder / "registrations"]
    base = next((c for c in cands if (c / "tr_reg_000.ply").exists()), None)
    if base is None:
        raise SystemExit(f"--faust: no tr_reg_000.ply under {folder} "
                         "(or its training/registrations)")
    meshes = [read_ply(base / f"tr_reg_{i:03d}.ply") for i in range(100)]
    faces = meshes[0][1]
    V = np.stack([m[0] for m in meshes]).reshape(10, 10, -1, 3)
    return V, faces


# -- Scoring ---------------------------------------------------------------------------------------

class Scorer:
    """Per-target cached structures (neighbourhoods, Laplacian modes, regions) and per-transfer
    rows."""

    def __init__(self, V, faces, regions=True):
        self.V, self.faces = V, faces
        self.nb = metrics.triangle_neighbourhoods(faces, V.shape[2])
        self.modes = {b: metrics.laplacian_modes(V[b, 0], faces, LOW_MODES) for b in range(len(V))}
        self.regions = ({b: metrics.a_pose_regions(V[b, 0]) for b in range(len(V))}
                        if regions else None)
        self.gt_inv = {(b, q): metrics.locally_inverted_triangles(V[b, q], V[b, 0], faces, self.nb)
                       for b in range(len(V)) for q in range(1, V.shape[1])}

    def score(self, X, b, q):
        Y, F = self.V[b, q], self.faces
        A = metrics.rigid_align(X, Y)
        e = np.linalg.norm(A - Y, axis=1)
        row = {
            "mean": e.mean(), "median": np.median(e), "max": e.max(),
            "normal": metrics.normal_angle_error(X, Y, F),
            "inv": metrics.locally_inverted_triangles(X, self.V[b, 0], F, self.nb),
            "inv_gt": self.gt_inv[b, q],
            "low": metrics.low_band_fraction(A - Y, self.modes[b]),
        }
        if self.regions is not None:
            row["regions"] = metrics.error_by_region(e, self.regions[b])
        return row


def evaluate(build, scorer, transfers, keep_keys=False):
    """Rows for (a, b, q) transfers (with their keys if ``keep_keys``) and the median time per pose;
    one build per pair, all of its poses in one call."""
    V, F = scorer.V, scorer.faces
    rows, per_pose = [], []
    by_pair = {}
    for a, b, q in transfers:
        by_pair.setdefault((a, b), []).append(q)
    for (a, b), qs in by_pair.items():
        fn = build(V[a, 0], V[b, 0], F)
        t0 = time.perf_counter()
        X = fn(V[a, list(qs)])
        per_pose.append((time.perf_counter() - t0) / len(qs))
        for i, q in enumerate(qs):
            row = scorer.score(X[i], b, q)
            rows.append(((a, b, q), row) if keep_keys else row)
    return rows, float(np.median(per_pose))


def summary(rows, ms):
    r = {k: float(np.mean([x[k] for x in rows])) for k in ("mean", "median", "normal", "inv",
                                                             "inv_gt", "low")}
    r["max"] = float(np.max([x["max"] for x in rows]))
    if "regions" in rows[0]:
        r["regions"] = np.nanmean([x["regions"] for x in rows], axis=0)
    r["ms"] = 1e3 * ms
    r["n"] = len(rows)
    return r


def split(n_subjects, n_poses):
    pairs = list(itertools.permutations(range(n_subjects), 2))
    full = [(a, b, q) for a, b in pairs for q in range(1, n_poses)]
    tune = [(a, b, q) for a, b in pairs if a in TUNE_SUBJECTS and b in TUNE_SUBJECTS
            for q in TUNE_POSES]
    held = [(a, b, q) for a, b in pairs if not (a in TUNE_SUBJECTS and b in TUNE_SUBJECTS)
            for q in HELD_POSES]
    return tune, held, full


def select(grid_rows, base):
    """The rule: among grid settings whose mean error on the tuning split is at most 0.95x the
    baseline (Sumner, area weighting), the fewest locally inverted triangles per transfer; ties by
    lower mean error. None if no setting qualifies."""
    ok = [(r["inv"], r["mean"], key) for key, r in grid_rows.items()
          if r["mean"] <= 0.95 * base["mean"]]
    return min(ok)[2] if ok else None


# -- Where the error comes from --------------------------------------------------------------------

def oracle_study(scorer, transfers):
    """Sumner's per-triangle transfer error eps_k = |D_src - D_truth|_F (D_truth: the ground truth's
    own deformation gradients on the target) and the error left when the worst triangles get the
    truth: how concentrated the transfer error is, and whether a better reconstruction could
    help."""
    from liedt_addon.core.triangle_transfer import SumnerTriangleTransfer

    V, F = scorer.V, scorer.faces
    out = {"rigid": [], "top5_share": [], "base": [], "top5": [], "top20": []}
    for a, b, q in transfers:
        tr = Transfer(V[a, 0], V[b, 0], F, method="sumner", **TODAY)
        truth = SumnerTriangleTransfer(V[b, 0], V[b, 0], F)
        system, placement, terms = tr.solver._system, tr.solver._placement, tr._pair.terms
        Ds, Dt = tr.deformation_matrices(V[a, q]), truth.deformation_matrices(V[b, q])
        eps = np.linalg.norm(Ds - Dt, axis=(1, 2))
        out["rigid"].append(np.mean(eps < 1e-3))
        order = np.sort(eps**2)[::-1]
        out["top5_share"].append(order[: len(eps) // 20].sum() / order.sum())
        out["base"].append(metrics.rigid_error(tr(V[a, q]), V[b, q]))
        Pv = np.ascontiguousarray(V[a, q][None].transpose(2, 0, 1))
        for key, frac in (("top5", 0.05), ("top20", 0.2)):
            worst = eps >= np.quantile(eps, 1 - frac)
            D = np.where(worst[:, None, None], Dt, Ds)
            T = np.einsum("kij,kjl->kil", D, np.stack([truth.tgt_f1.T, truth.tgt_f2.T], -1))
            X = system.solve(np.ascontiguousarray(T.transpose(1, 2, 0))[..., None])
            X = placement.place(X, V[a, 0], Pv, V[b, 0], np.ones(V.shape[2]), terms)[0]
            out[key].append(metrics.rigid_error(X, V[b, q]))
    return {k: float(np.mean(v)) for k, v in out.items()}


def null_space_study(scorer, a=0, b=1, q=5):
    """One anchor per component (the core's solve) against a soft constraint on every vertex,
    (L + eps I) x = G^T M t with eps = 1e-12 x the mean diagonal: the largest vertex difference once
    each component's mean is removed (the error metric aligns rigidly, so only shape differences
    count)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    from liedt_addon.core.least_squares import edge_weights

    V, F = scorer.V, scorer.faces
    tr = Transfer(V[a, 0], V[b, 0], F, method="sumner", **TODAY)
    system, components = tr.solver._system, tr.solver._placement.components
    T4 = tr._pair.kernel.target_edges(np.ascontiguousarray(V[a, q][None].transpose(2, 0, 1)))
    X = system.solve(T4)[:, :, 0]
    # The full normal matrix G^T M G on every vertex, G the edge operator in the solve's layout
    # (rows: e1 of every triangle, then e2) and M the per-triangle 2x2 weights of the same solve.
    n, N = V.shape[2], len(F)
    r = np.arange(2 * N)
    G = sp.csr_matrix((np.concatenate([np.ones(2 * N), -np.ones(2 * N)]),
                       (np.concatenate([r, r]),
                        np.concatenate([F[:, 1], F[:, 2], F[:, 0], F[:, 0]]))), shape=(2 * N, n))
    m00, m01, m11, _ = edge_weights(V[b, 0], F, "area", tr._pair.kernel.target_valid)
    k = np.arange(N)
    M = sp.csr_matrix((np.concatenate([m00, m01, m01, m11]),
                       (np.concatenate([k, k, N + k, N + k]),
                        np.concatenate([k, N + k, k, N + k]))),
                      shape=(2 * N, 2 * N))
    B = (G.T @ M).tocsr()
    L = (B @ G).tocsc()
    eps = 1e-12 * float(np.abs(L.diagonal()).mean())
    rhs = np.stack([B @ T4[c, :, :, 0].reshape(2 * N) for c in range(3)], -1)
    Y = spsolve((L + eps * sp.identity(n, format="csc")).tocsc(), rhs)
    return max(float(np.abs((X[c] - X[c].mean(0)) - (Y[c] - Y[c].mean(0))).max())
               for c in components)


# -- Report ----------------------------------------------------------------------------------------

def table(results, names, labels, regions=True):
    out = [("| method | mean (mm) | median (mm) | max (mm) | normal (deg) | locally inverted / "
            "transfer (ground truth) | low-band fraction | ms / pose |"),
           "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for k in names:
        r = results[k]
        out.append(f"| {labels.get(k, k)} | {1e3 * r['mean']:.2f} | {1e3 * r['median']:.2f} | "
                   f"{1e3 * r['max']:.1f} | {r['normal']:.3f} | "
                   f"{r['inv']:.2f} ({r['inv_gt']:.2f}) | {r['low']:.3f} | {r['ms']:.1f} |")
    if regions and "regions" in results[names[0]]:
        out += ["", "Mean error by region (mm; regions of `metrics.a_pose_regions`):", "",
                "| method | " + " | ".join(metrics.REGIONS) + " |",
                "|---|" + "---:|" * len(metrics.REGIONS)]
        for k in names:
            out.append(f"| {labels.get(k, k)} | " + " | ".join(
                f"{1e3 * v:.2f}" for v in results[k]["regions"]) + " |")
    return "\n".join(out)


PARTS = ("grid", "main0", "main1", "study", "extra", "creases", "report")
NAMES_MAIN = ["lie", "sumner", "offset", "lie/gradient", "sumner/gradient", "after/lie-global",
              "after/lie-global-repair", "after/sumner", "after/lie-norepair",
              "after/lie-gradient", "after/lie"]

# Crease repair (liedt_addon.core.creases): passes x rings of the core's repair, and the variants
# that replace the folded triangles' targets or weights otherwise (bench/quality_variants.py).
CREASE_GRID = [(p, r) for p in (1, 2) for r in (0, 1, 3)]
CREASE_VARIANTS = {
    "crease/shape": (("transferred triangle turned to the neighbourhood's rotation (2 passes, "
                      "1 ring)"), {"passes": 2, "rings": 1, "target": "shape"}),
    "crease/weight": (("joint factor raised to 1, targets unchanged (2 passes, 1 ring; one more "
                       "factorisation)"), {"passes": 2, "rings": 1, "target": None,
                                           "weight": 1.0}),
    "crease/rest+weight": ("turned rest edges and joint factor raised to 1 (2 passes, 1 ring)",
                           {"passes": 2, "rings": 1, "target": "rest", "weight": 1.0}),
}


def crease_name(passes, rings):
    return f"crease passes={passes} rings={rings}"


def select_crease(rows):
    """The rule: among the settings with the fewest locally inverted triangles per transfer on the
    tuning split, the smallest repair: fewest passes (each costs a detection, and a
    back-substitution where something folds), then fewest rings (each replaces more transferred
    triangles by rigid ones). Mean-error differences between those settings are not used."""
    best = min(r["inv"] for r in rows.values())
    return min((p, r) for (p, r), row in rows.items() if row["inv"] <= best + 1e-12)


def crease_analysis(scorer, transfers):
    """Where the default (adaptive, no repair) result folds: joint factors of the folded triangles,
    and how many are folded in the ground truth and in the source pose at the same triangle."""
    from liedt_addon.core.joint_weights import JointWeights

    V, F = scorer.V, scorer.faces
    out = {"folded": 0, "gt": 0, "source": 0, "factors": [], "by_pose": {}, "n": 0}
    by_pair = {}
    for a, b, q in transfers:
        by_pair.setdefault((a, b), []).append(q)
    for (a, b), qs in by_pair.items():
        tr = Transfer(V[a, 0], V[b, 0], F, adaptive=True, repair_creases=False)
        joint = JointWeights(V[a, 0], F, tr.solver._weighted)
        X = tr(V[a, qs])
        for i, q in enumerate(qs):
            m = metrics.locally_inverted_mask(X[i], V[b, 0], F, scorer.nb)
            out["folded"] += int(m.sum())
            out["gt"] += int((m & metrics.locally_inverted_mask(V[b, q], V[b, 0], F,
                                                                  scorer.nb)).sum())
            out["source"] += int((m & metrics.locally_inverted_mask(V[a, q], V[a, 0], F,
                                                                      scorer.nb)).sum())
            out["factors"] += list(joint(V[a, q])[m])
            out["by_pose"][q] = out["by_pose"].get(q, 0) + int(m.sum())
            out["n"] += 1
    out["factors"] = np.asarray(out["factors"])
    return out



def after_methods():
    """The settings the core implements (joint_weights' constants, gradient weighting = grid share
    1); ``select`` must pick the same on the tuning split (checked in the report). The two
    recommended configurations are in bold."""
    return {
        "after/sumner": ("Sumner, gradient, adaptive joint weights, crease repair",
                         core_opts(method="sumner", weighting="gradient", frame="canonical",
                                   adaptive=True, repair_creases=True)),
        "after/lie-norepair": (("Lie, global frame, gradient, adaptive joint weights, no crease "
                                "repair (the best before the repair)"),
                               core_opts(method="lie", weighting="gradient", frame="global",
                                         adaptive=True, repair_creases=False)),
        "after/lie-gradient": (("Lie, global frame, gradient, adaptive joint weights, crease "
                                "repair (the weighting chosen for the exact re-weighting)"),
                               core_opts(method="lie", weighting="gradient", frame="global",
                                         adaptive=True, repair_creases=True)),
        "after/lie": (("**Lie, global frame, adaptive joint weights on the one factor, crease "
                       "repair (Blender's default: docs/joint-aware.md)**"),
                      core_opts(method="lie", frame="global", adaptive=True)),
        "after/lie-global": ("**Lie, global frame (core default, fast)**",
                             core_opts(method="lie", weighting="area", frame="global",
                                       adaptive=False, repair_creases=False)),
        "after/lie-global-repair": ("Lie, global frame, crease repair (repair_creases=True)",
                                    core_opts(method="lie", weighting="area", frame="global",
                                              adaptive=False, repair_creases=True)),
    }


def crease_report(crease, results):
    """Lines of the crease-repair section from the 'creases' part."""
    from liedt_addon.core import creases as core_creases

    an, rows = crease["analysis"], crease["rows"]
    f = an["factors"]
    chosen = select_crease({k: v["tune"] for k, v in rows.items() if isinstance(k, tuple)})
    core = (core_creases.CREASE_PASSES, core_creases.CREASE_RINGS)
    note = ("the core's constants (creases.CREASE_PASSES, CREASE_RINGS) are that choice"
            if chosen == core else f"WARNING: the core's constants are {core}, not the choice")
    by_mean = min((v["tune"]["mean"], k) for k, v in rows.items() if isinstance(k, tuple))[1]
    labels = {**{k: crease_name(*k) for k in rows if isinstance(k, tuple)},
              **{k: v[0] for k, v in CREASE_VARIANTS.items()}}
    keys = [k for k in rows if isinstance(k, tuple)] + list(CREASE_VARIANTS)
    per_pose = an["n"] / len(an["by_pose"])
    by_pose = ", ".join(f"p{q:02d} {n / per_pose:.2f}" for q, n in sorted(an["by_pose"].items()))
    top = sorted(an["by_pose"], key=an["by_pose"].get)[-2:]
    top_share = sum(an["by_pose"][q] for q in top) / an["folded"]
    none = results["full", "after/lie-norepair"]
    return [
        "## Crease repair (`liedt_addon.core.creases`)",
        "",
        ("Where the best configuration without the repair folds (all 160 transfers, "
         f"{none['inv']:.2f} locally inverted triangles per transfer against the ground truth's "
         f"{none['inv_gt']:.2f}): {an['folded']} folded triangles, every one a joint triangle "
         f"freed by the adaptive weights (joint factor at most {f.max():.3f}, median "
         f"{np.median(f):.4f}); only {an['gt']} of them ({100 * an['gt'] / an['folded']:.0f}%) "
         "are folded in the ground truth at the same triangle, and "
         f"{an['source']} ({100 * an['source'] / an['folded']:.0f}%) in the source pose "
         "(the source's own creases, which a transfer should carry over). Per transfer by pose: "
         f"{by_pose}: the two poses p{top[0]:02d} and p{top[1]:02d} carry "
         f"{100 * top_share:.0f}%."),
        ("- The repair: after the solve, the triangles locally inverted in the result (the "
         "metric's own test, evaluated by Newton iterations of the neighbourhoods' polar factors "
         "instead of one SVD per triangle; identical masks; with the adaptive weights only among "
         "the triangles whose joint factor is below creases.JOINT_CANDIDATE = "
         f"{core_creases.JOINT_CANDIDATE}, not tuned, far above the largest factor of a folded "
         "triangle above) but not in the source pose get their "
         "target-rest edges turned by their neighbourhood's rotation as target edges, and the "
         "pose is solved again with the same factor (one back-substitution; none for poses that "
         "do not fold, whose result is bit-identical)."),
        ("- Selection rule (tuning split): "
         f"{' '.join(select_crease.__doc__.split(':', 1)[1].split())} "
         f"Chosen: `{crease_name(*chosen)}`; {note}. The tuning split has few folds "
         f"({rows[chosen]['tune']['inv']:.2f} left per transfer by the chosen setting, a "
         "crease of the source kept by design), so it does not separate the settings on creases; "
         "the smallest repair is a rule of economy, not a measurement. Choosing by the lowest "
         f"tuning mean instead would give `{crease_name(*by_mean)}`: all 160 "
         f"{1e3 * rows[by_mean]['full']['mean']:.2f} mm and {rows[by_mean]['full']['inv']:.2f} "
         "inverted (below)."),
        "",
        "Tuning split:",
        "",
        table({k: v["tune"] for k, v in rows.items()}, keys, labels, regions=False),
        "",
        "Held-out split:",
        "",
        table({k: v["held"] for k, v in rows.items()}, keys, labels, regions=False),
        "",
        "All 160 transfers:",
        "",
        table({k: v["full"] for k, v in rows.items()}, keys, labels, regions=False),
        "",
        ("What did not win (numbers above): raising the joint factor of the folded triangles "
         "and a ring around them to 1 with their targets unchanged leaves "
         f"{rows['crease/weight']['tune']['inv']:.2f} folds per transfer on the tuning split "
         f"and costs a factorisation and accuracy (all 160: "
         f"{1e3 * rows['crease/weight']['full']['mean']:.2f} mm); with the turned rest edges as "
         f"well it ties on the tuning split ({rows['crease/rest+weight']['tune']['inv']:.2f}) "
         "but is a larger repair (a factorisation per folding pose) and loses accuracy elsewhere "
         f"(held-out {1e3 * rows['crease/rest+weight']['held']['mean']:.2f} mm, all 160 "
         f"{1e3 * rows['crease/rest+weight']['full']['mean']:.2f} mm against "
         f"{1e3 * rows[chosen]['full']['mean']:.2f}); keeping the transferred triangle's shape "
         f"and only turning it leaves more folds ({rows['crease/shape']['tune']['inv']:.2f} on "
         f"the tuning split, {rows['crease/shape']['full']['inv']:.2f} on all 160); more rings "
         "and passes remove more folds on the held-out split and all 160 but rings raise the mean "
         "error there (they replace more transferred triangles by rigid ones)."),
    ]


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def run_part(part, scorer, splits, faust_dir):
    tune, held, full = splits
    if part == "grid":
        out = {"tuned_sumner": summary(*evaluate(BEFORE["sumner"][1], scorer, tune)), "grid": {}}
        for g in GRID:
            r = summary(*evaluate(adaptive("sumner", *g), scorer, tune))
            out["grid"][grid_name(*g)] = r
            log(f"tune {grid_name(*g)}: {1e3 * r['mean']:.3f} mm, inv {r['inv']:.2f}")
        return out
    if part == "creases":
        keys = set(tune), set(held)
        out = {"analysis": crease_analysis(scorer, full), "rows": {}}
        builds = {**{(p, r): qv.crease_core(p, r, adaptive=True) for p, r in CREASE_GRID},
                  **{k: qv.crease_variant(**v[1]) for k, v in CREASE_VARIANTS.items()}}
        for key, build in builds.items():
            rows, ms = evaluate(build, scorer, full, keep_keys=True)
            out["rows"][key] = {
                "tune": summary([r for k, r in rows if k in keys[0]], ms),
                "held": summary([r for k, r in rows if k in keys[1]], ms),
                "full": summary([r for _, r in rows], ms)}
            log(f"{key}: full {out['rows'][key]['full']['inv']:.2f} inverted")
        return out
    if part == "extra":
        out = {"oracle": oracle_study(scorer, tune), "null": null_space_study(scorer),
               "faust": None}
        if faust_dir:
            FV, FF = load_faust(faust_dir)
            fs = Scorer(FV, FF, regions=False)
            ftrans = [(a_, b_, q) for a_, b_ in itertools.permutations(range(len(FV)), 2)
                      for q in range(1, FV.shape[1])]
            every = {**BEFORE, **after_methods()}
            out["faust"] = {name: summary(*evaluate(every[name][1], fs, ftrans))
                            for name in NAMES_MAIN if name != "offset"}
        return out
    every = {**BEFORE, **STUDY, **after_methods()}
    names = {"main0": NAMES_MAIN[0::2], "main1": NAMES_MAIN[1::2], "study": list(STUDY)}[part]
    tune_set, held_set = set(tune), set(held)
    results = {}
    for name in names:
        transfers = full if part != "study" else [x for x in full if x in tune_set | held_set]
        rows, ms = evaluate(every[name][1], scorer, transfers, keep_keys=True)
        if part != "study":
            results["full", name] = summary([r for _, r in rows], ms)
        results["held", name] = summary([r for k, r in rows if k in held_set], ms)
        results["tune", name] = summary([r for k, r in rows if k in tune_set], ms)
        log(f"{name}: held {1e3 * results['held', name]['mean']:.3f} mm")
    return results


def main() -> int:
    import pickle

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faust", help="folder with the user's own FAUST registrations (never commit)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "quality.md"))
    ap.add_argument("--part", choices=PARTS, help="run one part into --cache (parts can run in "
                    "parallel; 'report' then writes the page from the cache); default: everything")
    ap.add_argument("--cache", default=str(ROOT / "out" / "quality"))
    ap.add_argument("--smoke", action="store_true",
                    help="every part on one tuning and one held-out transfer, the core's own grid "
                    "settings only (the test suite's run; needs --out and --cache elsewhere than "
                    "the defaults)")
    args = ap.parse_args()
    if args.smoke and (args.out == ap.get_default("out") or args.cache == ap.get_default("cache")):
        ap.error("--smoke needs --out and --cache (it must not overwrite docs/quality.md)")
    machine = describe()
    from liedt_addon.core import threads as core_threads

    blas = (f"{core_threads.BLAS_THREADS} inside the engine's calls (threadpoolctl)"
            if core_threads.CONTROLLED else os.environ.get("OPENBLAS_NUM_THREADS", "default (2)"))
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)

    V, F = load_anny()
    splits = split(len(V), V.shape[1])
    if args.smoke:
        global GRID, CREASE_GRID
        from liedt_addon.core import creases as core_creases
        from liedt_addon.core import joint_weights as core_joint_weights

        splits = (splits[0][:1], splits[1][:1], splits[0][:1] + splits[1][:1])
        # Only the core's own settings of the two grids.
        GRID = [(core_joint_weights.JOINT_DISTORTION, 1.0, core_joint_weights.JOINT_SMOOTHING)]
        CREASE_GRID = [(core_creases.CREASE_PASSES, core_creases.CREASE_RINGS)]
    tune, held, _full = splits
    parts = [args.part] if args.part else list(PARTS)
    if any(p != "report" for p in parts):
        scorer = Scorer(V, F)
        for part in parts:
            if part != "report":
                load0 = os.getloadavg()[0]
                data = run_part(part, scorer, splits, args.faust)
                (cache / f"{part}.pkl").write_bytes(pickle.dumps(
                    {"data": data, "machine": machine, "blas": blas,
                     "load": (load0, os.getloadavg()[0])}))
    if "report" not in parts:
        return 0
    loaded = {p: pickle.loads((cache / f"{p}.pkl").read_bytes()) for p in PARTS if p != "report"}
    machine, blas = loaded["main0"]["machine"], loaded["main0"]["blas"]
    # The load when each part's process started (in its machine line), began and ended its part.
    loads = [x for p in loaded.values() for x in p["load"]] + [
        float(m.group(1)) for p in loaded.values()
        if (m := re.search(r"load average ([0-9.]+)", p["machine"]))]
    machine = re.sub(r" \(1-minute load average [0-9.]+\)", "", machine)
    load_note = (f"1-minute load average {min(loads):.1f}-{max(loads):.1f} while the "
                 f"{len(loaded)} parts ran (`--part`, in turn or side by side, on the 2 cores "
                 "shared with other work)")
    grid, tuned_sumner = loaded["grid"]["data"]["grid"], loaded["grid"]["data"]["tuned_sumner"]
    results = {**loaded["main0"]["data"], **loaded["main1"]["data"], **loaded["study"]["data"]}
    oracle, null_diff = loaded["extra"]["data"]["oracle"], loaded["extra"]["data"]["null"]
    faust = loaded["extra"]["data"]["faust"]
    crease = loaded["creases"]["data"]
    crease_lines = crease_report(crease, results)
    tuned = {"sumner": tuned_sumner}
    chosen = select(grid, tuned_sumner)
    from liedt_addon.core import joint_weights

    core_choice = grid_name(joint_weights.JOINT_DISTORTION, 1.0, joint_weights.JOINT_SMOOTHING)
    choice_note = ("the core's constants (joint_weights.JOINT_DISTORTION, JOINT_SMOOTHING, "
                   "gradient weighting) are that choice" if chosen == core_choice else
                   f"WARNING: the core's constants are `{core_choice}`, not the tuned choice")
    labels = {k: v[0] for k, v in {**BEFORE, **STUDY, **after_methods()}.items()}
    names_main = NAMES_MAIN
    names_study = ["lie", "sumner", *STUDY]
    fr = {k: results["full", k] for k in names_main}
    hr = {k: results["held", k] for k in names_main}
    best = min(fr[k]["mean"] for k in names_main)
    targets = [
        "| target (the quality study) | held-out | all 160 | met |", "|---|---:|---:|---|",
        ("| mean error of the best configuration <= 0.95 x Sumner before (mm) | "
        f"{1e3 * hr['after/lie']['mean']:.2f} <= {0.95e3 * hr['sumner']['mean']:.2f} | "
        f"{1e3 * fr['after/lie']['mean']:.2f} <= {0.95e3 * fr['sumner']['mean']:.2f} | "
        f"{'yes' if fr['after/lie']['mean'] <= 0.95 * fr['sumner']['mean'] else 'no'} |"),
        ("| locally inverted per transfer <= ground truth's | "
        f"{hr['after/lie']['inv']:.2f} vs {hr['after/lie']['inv_gt']:.2f} | "
        f"{fr['after/lie']['inv']:.2f} vs {fr['after/lie']['inv_gt']:.2f} | "
        f"{'yes' if fr['after/lie']['inv'] <= fr['after/lie']['inv_gt'] else 'no'} |"),
        (f"| normal-angle error <= 1.05 deg | {hr['after/lie']['normal']:.3f} | "
        f"{fr['after/lie']['normal']:.3f} | "
        f"{'yes' if fr['after/lie']['normal'] <= 1.05 else 'no'} |"),
        ("| Lie mode within 2% of the best mode on error | "
        f"{hr['after/lie']['mean'] / min(hr[k]['mean'] for k in names_main):.3f} x best | "
        f"{fr['after/lie']['mean'] / best:.3f} x best | "
        f"{'yes' if fr['after/lie']['mean'] <= 1.02 * best else 'no'} |"),
    ]
    lines = [
        "# Result quality: creases, normals, drift (generated by `bench/quality.py`)",
        "",
        "Do not edit by hand: `.venv-bpy45/bin/python bench/quality.py` regenerates this page.",
        "",
        (f"Machine: {machine}; BLAS threads {blas}; {load_note}. Timings are medians per pose of "
        "one call on all of a pair's poses (the transfer and its solve; the adaptive rows "
        "factorise once per pose) on that shared machine, whose load varied: they show orders of "
        "magnitude; `bench/bench_core.py --adaptive` measures speed."),
        "",
        "## Measures (`liedt_addon.core.metrics`)",
        ("- mean / median / max: per-vertex distance to the ground truth after rigid alignment; "
        "mean and median are averaged over transfers, max is the largest over all transfers."),
        ("- normal: mean angle between face normals of the aligned result and of the ground "
        "truth."),
        ("- locally inverted (`locally_inverted_triangles`): triangles whose normal points against "
        "the target-rest normal carried by the Kabsch rotation of the triangle's neighbourhood "
        "(its three vertices and their one-rings) from the target rest to the result; in brackets "
        "the ground truth's own count against the same target rest. Large rotations of whole limbs "
        "do not count, creases and folds do."),
        (f"- low-band fraction (`low_band_fraction`): share of the mass-weighted squared error "
        f"field (aligned result minus ground truth) in the {LOW_MODES} lowest eigenmodes of the "
        "target rest's cotangent Laplacian (generalised problem with the lumped mass, `eigsh` in "
        "shift-invert mode); the full mesh has 4 components, so 4 of the modes are per-component "
        "constants."),
        ("- regions (`a_pose_regions`): head / torso / arms / hands / legs / feet by position "
        "bands of the target's A-pose rest in units of its height (the eyes and mouth piece fall "
        "in the head)."),
        "",
        "## Protocol and held-out split",
        (f"Anny full mesh ({V.shape[2]} vertices, {len(F)} triangles, 4 components). All: every "
        "ordered pair of distinct subjects, rest -> each of the 8 other poses (160 transfers). "
        "Tuning split: ordered pairs within subjects s0, s1, s2 x poses p01, p03, p05, p07 "
        f"({len(tune)} transfers). Held-out split: ordered pairs involving s3 or s4 x poses p02, "
        f"p04, p06, p08 ({len(held)} transfers): no subject pair and no pose shared with the "
        "tuning split. Every choice below was made on the tuning split only."),
        "",
        "## Recommended configurations",
        "",
        ("- **Lie, global frame (core default, fast)**: `Transfer(source_rest, target_rest, "
         "faces)`, i.e. method='lie', frame='global' (the source's canonical frame carried to the "
         "target by one rest-to-rest rotation), weighting='area', adaptive=False; one "
         "factorisation per target. All 160 transfers: "
         f"{1e3 * fr['after/lie-global']['mean']:.2f} mm, normals "
         f"{fr['after/lie-global']['normal']:.3f} deg."),
        (f"- **Lie, global frame, gradient, adaptive joint weights, crease repair (best; Blender's "
         "default)**: `Transfer(..., adaptive=True)` (weighting then defaults to 'gradient', "
         "repair_creases to True); per pose the triangles the pose bends count less "
         "(`joint_weights`), one factorisation per pose in the target's own ordering, and "
         "triangles that fold in the result but not in the source pose are solved again as "
         "turned rest triangles (`creases`). All 160 transfers: "
         f"{1e3 * fr['after/lie']['mean']:.2f} mm, normals {fr['after/lie']['normal']:.3f} deg, "
         f"{fr['after/lie']['inv']:.2f} locally inverted triangles per transfer (ground truth "
         f"{fr['after/lie']['inv_gt']:.2f})."),
        (f"- The paper's eq. 9 stays available as frame='canonical', weighting='area': "
         f"{1e3 * fr['lie']['mean']:.2f} mm, normals {fr['lie']['normal']:.3f} deg."),
        "",
        "## Targets (for the best configuration)",
        "",
        *targets,
        "",
        "## Configurations (held-out split)",
        "",
        table({k: results["held", k] for k in names_main}, names_main, labels),
        "",
        "## Configurations (all 160 transfers)",
        "",
        table({k: results["full", k] for k in names_main}, names_main, labels),
        "",
        "## Everything tried (held-out split, then tuning split)",
        "",
        table({k: results["held", k] for k in names_study}, names_study, labels, regions=False),
        "",
        table({k: results["tune", k] for k in names_study}, names_study, labels, regions=False),
        "",
        "## Where the error comes from (tuning split, Sumner)",
        "",
        (f"- Per-triangle transfer error eps = |D_source - D_truth|_F (D_truth: the ground truth's "
        f"own deformation gradients on the target): {100 * oracle['rigid']:.0f}% of the triangles "
        f"have eps < 1e-3 (bones moved rigidly by the same skinning transforms on both bodies are "
        f"transferred exactly); the worst 5% of the triangles carry "
        f"{100 * oracle['top5_share']:.0f}% of the total eps^2."),
        (f"- Oracle: giving only those worst 5% their true deformation leaves "
        f"{1e3 * oracle['top5']:.2f} mm of the {1e3 * oracle['base']:.2f} mm mean error, the worst "
        f"20% {1e3 * oracle['top20']:.2f} mm. The drift (hands and feet, low Laplacian band) is "
        "the integral of the few joint triangles' wrong deformations, so a different "
        "reconstruction of the same targets (multi-resolution, a different null-space fix, ARAP "
        "toward the same rotations) cannot remove it; giving those triangles less say can (the "
        "adaptive weights)."),
        (f"- Null space: one anchor per component against a soft constraint on every vertex "
        f"differs by at most {null_diff:.1e} m in shape (pair s0 -> s1, pose p05): the fix only "
        "picks a translation per component, which the placement then sets; it is not a source of "
        "error."),
        "",
        "## Adaptive weighting grid (tuning split)",
        "",
        ("Per pose, each triangle's weight is multiplied by 1 / (1 + (d / d0)^2), d = |log(s1/s2)| "
        "of the singular values of the source triangle's in-plane map rest -> pose (0 for a "
        "rigidly moved or uniformly scaled triangle), optionally averaged `smooth` times over "
        "triangles sharing a vertex; `a` is the share of the gradient (cotangent) weighting mixed "
        "into the area weighting. "
        f"Selection rule: {' '.join(select.__doc__.split(':', 1)[1].split())} Chosen: "
        f"`{chosen}`; {choice_note}."),
        "",
        table({**grid, "sumner": tuned["sumner"]}, ["sumner", *grid], labels, regions=False),
        "",
        *crease_lines,
        "",
        "## FAUST",
        "",
    ]
    if faust:
        fn = [k for k in names_main if k in faust]
        lines += [(f"{next(iter(faust.values()))['n']} transfers: 10 subjects, every ordered pair, "
                  "pose 0 -> poses 1-9."),
                  "", table(faust, fn, labels, regions=False)]
    else:
        lines += [("Not run here: the FAUST registrations may not be redistributed and are not on "
                  "this machine. Run `bench/quality.py --faust DIR` with your own copy (DIR "
                  "holding tr_reg_000.ply ... tr_reg_099.ply, or FAUST's training/registrations "
                  "below it); the same tables are then added here for 810 transfers (pose 0 -> "
                  "poses 1-9, every ordered pair of the 10 subjects; no region table, FAUST rests "
                  "are not A-poses).")]
    Path(args.out).write_text("\n".join(lines) + "\n")
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
