# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Cross-topology transfer in the core, measured on the Anny bodies; writes docs/cross-topology.md.

Protocol (tests/data/README.md, "Across topologies"): source subject A at one resolution, rest
(p00_rest) -> pose q, onto subject B's rest at the other resolution; the exact answer is B at pose
q at B's resolution. Every ordered pair of different subjects (20), and the same subject across
resolutions (5 each way). Rows against the same-topology transfer of the same pairs and poses at
the target's resolution (full -> full, low -> low). Error: mean per-vertex distance after rigid
(Kabsch, no scale) alignment (``metrics.rigid_error``), no markers anywhere.

Tuning split: poses p01, p03, p05, p07 (every free parameter of the correspondence was chosen on
these); held-out split: p02, p04, p06, p08, the poses reported.

    .venv-bpy45/bin/python bench/cross_topology_core.py              # held-out table to stdout
    .venv-bpy45/bin/python bench/cross_topology_core.py --split tune
    .venv-bpy45/bin/python bench/cross_topology_core.py --write      # -> docs/cross-topology.md
    .venv-bpy45/bin/python bench/cross_topology_core.py --pairs 4    # the first 4 pairs only
    .venv-bpy45/bin/python bench/cross_topology_core.py --pose-times /tmp/before  # per pose only,
        # against another checkout (git archive HEAD liedt_addon | tar -x -C /tmp/before)
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe

from liedt_addon.core import CrossTopologyTransfer, Transfer, correspond, metrics

DATA = ROOT / "tests" / "data"
SPLITS = {"tune": (1, 3, 5, 7), "held": (2, 4, 6, 8)}


def load():
    def read(name):
        d = np.load(DATA / name)
        return d["verts"].astype(np.float64), d["faces"].astype(np.int64)
    return {"full": read("anny_full_13718v.npz"), "low": read("anny_lowres_1229v.npz")}


def torso_mask(rest: np.ndarray) -> np.ndarray:
    """The trunk of an A-pose body (Z up): between 50% and 80% of the height, within 0.14 of the
    height of its axis (the arms are outside)."""
    z = rest[:, 2]
    lo, hi = z.min(), z.max()
    h = hi - lo
    centre = rest[(z > lo + 0.5 * h) & (z < lo + 0.8 * h)].mean(axis=0)
    radial = np.linalg.norm(rest[:, :2] - centre[:2], axis=1)
    return (z > lo + 0.5 * h) & (z < lo + 0.8 * h) & (radial < 0.14 * h)


def farthest_points(points, k):
    """k well-spread indices into ``points``: greedy farthest-point sampling from the highest."""
    chosen = [int(np.argmax(points[:, 2]))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(k - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return np.array(chosen)


def pelvis_vertices(rest, body, n):
    """n farthest-point vertices (indices into ``rest``) of the pelvis of an A-pose body (Z up):
    the ``body`` vertices between 35% and 55% of the height, within 13% of the height of the
    band's axis (the hands hanging beside it are left out)."""
    points = rest[body]
    z = points[:, 2]
    h = float(np.ptp(z))
    band = (z > z.min() + 0.35 * h) & (z < z.min() + 0.55 * h)
    axis = points[band, :2].mean(axis=0)
    band &= np.linalg.norm(points[:, :2] - axis, axis=1) < 0.13 * h
    ids = body[band]
    return ids[farthest_points(rest[ids], n)]


def placed_markers(places, other, jitter=0.0, seed=0):
    """The vertices of ``other`` (V, 3) a marker at each of ``places`` (n, 3) goes to: the nearest,
    or with ``jitter`` (metres) one between half of it and all of it away (a marker placed by
    hand; the nearest where none is that near, as on a coarse mesh)."""
    tree = cKDTree(other)
    nearest = tree.query(places)[1]
    if jitter > 0:
        rng = np.random.default_rng(seed)
        for k, p in enumerate(places):
            near = np.asarray(tree.query_ball_point(p, jitter), dtype=np.int64)
            near = near[np.linalg.norm(other[near] - p, axis=1) > 0.5 * jitter]
            if len(near):
                nearest[k] = int(rng.choice(near))
    return nearest


def semantic(corr, truth, source_rest) -> dict:
    """The semantic error of a correspondence (bench/correspondence_quality.py): distances of
    the fitted source to the truth, the source's vertices of the target subject."""
    d = np.linalg.norm(corr.fitted_source - truth, axis=1)
    torso = torso_mask(source_rest)
    return {"mean": float(d.mean()), "torso": float(d[torso].mean()),
            "p90": float(np.percentile(d, 90))}


def mean_error(X, truth, poses):
    return float(np.mean([metrics.rigid_error(X[i], truth[p]) for i, p in enumerate(poses)]))


def run(meshes, poses, n_pairs=None, log=print, same_subjects=5):
    """Per (direction, pair): cross error, same-topology error, correspondence seconds, setup
    seconds, residual, triangles per target row."""
    pairs = list(itertools.permutations(range(5), 2))[:n_pairs]
    rows = []
    for (src_res, tgt_res) in (("low", "full"), ("full", "low")):
        sv, sf = meshes[src_res]
        tv, tf = meshes[tgt_res]
        for a, b in pairs + [(s, s) for s in range(same_subjects)]:
            t0 = time.perf_counter()
            corr = correspond(sv[a, 0], sf, tv[b, 0], tf)
            t1 = time.perf_counter()
            t = CrossTopologyTransfer(sv[a, 0], sf, tv[b, 0], tf, correspondence=corr)
            t2 = time.perf_counter()
            cross = mean_error(t(sv[a, list(poses)]), tv[b], poses)
            blend = mean_error(CrossTopologyTransfer(
                sv[a, 0], sf, tv[b, 0], tf, correspondence=corr, sampling="triangles")(
                    sv[a, list(poses)]), tv[b], poses)
            same = None
            if a != b:
                shared = Transfer(tv[a, 0], tv[b, 0], tf)
                same = mean_error(shared(tv[a, list(poses)]), tv[b], poses)
            # The fit against the template truth (bench/correspondence_quality.py).
            sem = semantic(corr, sv[b, 0], sv[a, 0])
            rows.append({"direction": f"{src_res} -> {tgt_res}", "a": a, "b": b,
                         "semantic": sem["mean"], "torso": sem["torso"],
                         "cross": cross, "blend": blend, "same": same, "corr_s": t1 - t0,
                         "setup_s": t2 - t1,
                         "residual": corr.residual,
                         "rows": corr.triangle_map.nnz / corr.triangle_map.shape[0],
                         "covered": bool((np.diff(corr.triangle_map.indptr) > 0).all())})
            r = rows[-1]
            log(f"  {r['direction']} s{a} -> s{b}: cross {1000 * cross:.2f} mm (triangles "
                f"{1000 * blend:.2f})"
                + (f", same topology {1000 * same:.2f} mm" if same is not None else "")
                + f", semantic {1000 * r['semantic']:.1f} mm (torso {1000 * r['torso']:.1f})"
                + f", correspondence {r['corr_s']:.2f} s (load {os.getloadavg()[0]:.1f})")
    return rows


def pose_times(meshes, repeats=7, cores=None):
    """Median ms per pose: cross low -> full (both samplings) against same-topology full -> full
    (the same target), interleaved in one process. ``cores``: {label: liedt core module}; with
    more than one, every label's calls are interleaved too and the keys are "label: call"."""
    cores = cores or {"": sys.modules["liedt_addon.core"]}
    lv, lf = meshes["low"]
    fv, ff = meshes["full"]
    calls = {}
    for label, core in cores.items():
        corr = core.correspond(lv[0, 0], lf, fv[1, 0], ff)
        prefix = f"{label}: " if len(cores) > 1 else ""
        calls[prefix + "default"] = core.CrossTopologyTransfer(lv[0, 0], lf, fv[1, 0], ff,
                                                               correspondence=corr)
        calls[prefix + "triangles"] = core.CrossTopologyTransfer(
            lv[0, 0], lf, fv[1, 0], ff, correspondence=corr, sampling="triangles")
        calls[prefix + "same"] = core.Transfer(fv[0, 0], fv[1, 0], ff)
    runs = {name: [] for name in calls}
    t0 = time.perf_counter()
    correspond(fv[0, 0], ff, fv[1, 0], ff)
    full_to_full = time.perf_counter() - t0
    for k in range(repeats):
        p = 1 + k % 8
        for name, call in calls.items():
            pose = fv[0, p] if name.endswith("same") else lv[0, p]
            t0 = time.perf_counter()
            call(pose)
            runs[name].append(1000 * (time.perf_counter() - t0))
    return {**{k: float(np.median(v)) for k, v in runs.items()}, "full_to_full": full_to_full}


def pose_times_table(meshes, before, repeats):
    """Per pose, this tree against ``before`` interleaved call by call: a table to print."""
    from before_after import before_core
    old, tmp = before_core(before)
    try:
        load_start = os.getloadavg()[0]
        times = pose_times(meshes, repeats, {"before": old, "after": sys.modules[
            "liedt_addon.core"]})
    finally:
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)
    lines = [("| tree | same topology (ms) | cross, default sampling (ms) | ratio | "
              "cross, triangles (ms) | ratio |"), "|---|---:|---:|---:|---:|---:|"]
    for label in ("before", "after"):
        same, default, tri = (times[f"{label}: {k}"] for k in ("same", "default", "triangles"))
        lines.append(f"| {label} | {same:.2f} | {default:.2f} | {default / same:.3f} | "
                     f"{tri:.2f} | {tri / same:.3f} |")
    return ("\n".join(lines) + f"\n\nLow-res s0 onto full s1 (13,718 vertices), median of "
            f"{repeats} per call, interleaved; 1-minute load average {load_start:.1f} at the "
            f"start, {os.getloadavg()[0]:.1f} at the end; BLAS held to one thread by the engine.")


def row_groups(rows):
    """(direction, "different subjects" or "same subject", the rows) of each group that has rows,
    the directions in the tables' order."""
    for direction in ("low -> full", "full -> low"):
        for label, group in (("different subjects", lambda r: r["a"] != r["b"]),
                             ("same subject", lambda r: r["a"] == r["b"])):
            sel = [r for r in rows if r["direction"] == direction and group(r)]
            if sel:
                yield direction, label, sel


def summary(rows):
    out = []
    for direction, label, sel in row_groups(rows):
        cross = np.mean([r["cross"] for r in sel])
        blend = np.mean([r["blend"] for r in sel])
        same = np.mean([r["same"] for r in sel]) if sel[0]["same"] is not None else None
        out.append((f"{direction}, {label} ({len(sel)})", 1000 * cross, 1000 * blend,
                    None if same is None else 1000 * same,
                    None if same is None else cross / same,
                    None if same is None else blend / same,
                    np.median([r["corr_s"] for r in sel]), max(r["residual"] for r in sel),
                    all(r["covered"] for r in sel),
                    1000 * np.mean([r["semantic"] for r in sel]),
                    1000 * np.mean([r["torso"] for r in sel])))
    return out


def table(summary_rows) -> str:
    lines = [("| transfer | cross, default sampling (mm) | cross, triangles (mm) | "
              "same topology, same pairs (mm) | ratio default | ratio triangles | "
              "correspondence (s, median) | worst residual | every triangle covered | "
              "semantic error (mm) | on the torso (mm) |"),
             "|---|---:|---:|---:|---:|---:|---:|---:|:---:|---:|---:|"]

    def f(v, fmt):
        return "" if v is None else format(v, fmt)
    for (name, cross, blend, same, ratio, ratio_b, corr_s, res, covered, semantic,
         torso) in summary_rows:
        lines.append(f"| {name} | {cross:.2f} | {blend:.2f} | {f(same, '.2f')} | "
                     f"{f(ratio, '.2f')} | {f(ratio_b, '.2f')} | {corr_s:.2f} | {res:.4f} | "
                     f"{'yes' if covered else 'NO'} | {semantic:.1f} | {torso:.1f} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=sorted(SPLITS), default="held")
    parser.add_argument("--pairs", type=int, default=None)
    parser.add_argument("--write", action="store_true", help="write docs/cross-topology.md")
    parser.add_argument("--smoke", action="store_true",
                        help="one pair, one same-subject pair, one pose (the test suite's run)")
    parser.add_argument("--pose-times", type=Path, metavar="BEFORE_TREE",
                        help="only the per-pose times, against another checkout, interleaved")
    parser.add_argument("--repeats", type=int, default=31, help="calls per variant (--pose-times)")
    args = parser.parse_args()
    meshes = load()
    if args.pose_times:
        print(describe())
        print(pose_times_table(meshes, args.pose_times, args.repeats))
        return
    poses = SPLITS[args.split][:1] if args.smoke else SPLITS[args.split]
    machine = describe()
    print(machine)
    rows = run(meshes, poses, 1 if args.smoke else args.pairs, same_subjects=1 if args.smoke else 5)
    text = table(summary(rows))
    print(text)
    if args.smoke:
        return
    times = pose_times(meshes)
    timing = (f"Per pose (13,718-vertex target, median of 7, interleaved): cross-topology "
              f"{times['default']:.1f} ms (default sampling), {times['triangles']:.1f} ms "
              f"(triangles), "
              f"same-topology {times['same']:.1f} ms ({times['default'] / times['same']:.2f}x, "
              f"{times['triangles'] / times['same']:.2f}x). Correspondence full -> full "
              f"(27k triangles each, s0 -> s1): {times['full_to_full']:.2f} s. "
              f"1-minute load average after: "
              f"{os.getloadavg()[0]:.1f}; BLAS held to one thread by the engine.")
    print(timing)
    if args.write:
        write(text, timing, machine, args.split, rows)


def write(text, timing, machine, split, rows):
    per_pair = [("| direction | pair | default (mm) | triangles (mm) | same topology (mm) | "
                 "correspondence (s) | residual | semantic (mm) |"),
                "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        same = "" if r["same"] is None else f"{1000 * r['same']:.2f}"
        per_pair.append(f"| {r['direction']} | s{r['a']} -> s{r['b']} | "
                        f"{1000 * r['cross']:.2f} | {1000 * r['blend']:.2f} | {same} | "
                        f"{r['corr_s']:.2f} | {r['residual']:.5f} | "
                        f"{1000 * r['semantic']:.1f} |")
    doc = ROOT / "docs" / "cross-topology.md"
    head = doc.read_text().split("<!-- bench -->")[0] if doc.exists() else ""
    body = (f"<!-- bench -->\n## Measured (generated by bench/cross_topology_core.py)\n\n"
            f"Poses: the {split} split ({', '.join(f'p0{p}' for p in SPLITS[split])}); "
            f"no markers. Machine: {machine}. The machine was shared with other jobs "
            f"(under load): times are inflated and noisy.\n\n{text}\n\n{timing}\n\n"
            "### Every pair\n\n" + "\n".join(per_pair) + "\n")
    doc.write_text(head + body)
    print(f"wrote {doc}")


if __name__ == "__main__":
    main()
