"""Semantic error of the correspondence on the Anny bodies: where the fit puts each source vertex
against where it truly belongs (the fast inner loop of the correspondence's tuning).

At one resolution every Anny subject shares a topology, so the true correspondence of subject A's
low-res source onto subject B's full-res target is known: A's low-res vertex i belongs at B's
low-res vertex i (which lies on B's full surface to well under 1 mm); full -> low, A's full vertex
j belongs at B's full vertex j (on B's low surface to about 1-2 mm: the same-subject rows give that
floor). The semantic error is the mean distance of ``corr.fitted_source`` (in the target's frame)
to that truth; "torso" is the part of it on the vertices of the trunk (A's rest, between 50% and
80% of the height and within 0.14 of the height of the body's axis: the A-pose arms are outside).

    .venv-bpy45/bin/python bench/correspondence_quality.py --split tune            # 20 pairs
    .venv-bpy45/bin/python bench/correspondence_quality.py --split tune --pairs 6 --transfer
    .venv-bpy45/bin/python bench/correspondence_quality.py --set correspondence.GUIDE_WEIGHT=0
    .venv-bpy45/bin/python bench/correspondence_quality.py --times    # correspondence seconds
    .venv-bpy45/bin/python bench/correspondence_quality.py --times --before /tmp/rev --rounds 5
    .venv-bpy45/bin/python bench/correspondence_quality.py --smoke    # the test suite's run
    .venv-bpy45/bin/python bench/correspondence_quality.py --transfer --pelvis-markers 4

``--transfer`` adds the transfer error of the same pairs (default sampling, the split's poses)
and its ratio to the same-topology transfer, and the correlation of the two over the pairs.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from before_after import before_core
from cross_topology_core import (
    SPLITS,
    farthest_points,
    load,
    mean_error,
    pelvis_vertices,
    placed_markers,
    row_groups,
    semantic,
)
from machine import describe

from liedt_addon.core import CrossTopologyTransfer, Transfer, correspond

# Pairs in an order that mixes subjects, so --pairs 6 is not all from subject 0.
PAIRS = [(3, 4), (1, 2), (2, 0), (0, 1), (2, 3), (3, 2), (4, 0), (1, 3), (0, 4), (4, 2),
         (2, 1), (3, 0), (0, 2), (1, 4), (4, 3), (3, 1), (2, 4), (0, 3), (4, 1), (1, 0)]


def peer_markers(meshes, n=32):
    """markers(src_res, a, b) as bench/cross_topology_eval.py gives the public peer: n
    farthest-point vertices of subject a's body (no eyes or mouth piece) at the source's
    resolution, each paired with the nearest vertex of subject a at the target's resolution (the
    indices name the same places on every subject)."""
    body = {"low": np.arange(meshes["low"][0].shape[2]),
            "full": np.load(ROOT / "tests" / "data" / "anny_full_13718v.npz")["body_vertex_ids"]}

    def markers(src_res, a, b):
        tgt_res = "full" if src_res == "low" else "low"
        src = meshes[src_res][0][a, 0]
        picked = body[src_res][farthest_points(src[body[src_res]], n)]
        _, nearest = cKDTree(meshes[tgt_res][0][a, 0]).query(src[picked])
        return np.stack([picked, nearest], axis=1).astype(np.int64)
    return markers


def pelvis_markers(meshes, n, jitter=0.0):
    """markers(src_res, a, b): n markers on the pelvis of subject a (``pelvis_vertices``), paired
    as ``peer_markers`` pairs, or with ``jitter`` (metres) each placed off (``placed_markers``)."""
    body = {"low": np.arange(meshes["low"][0].shape[2]),
            "full": np.load(ROOT / "tests" / "data" / "anny_full_13718v.npz")["body_vertex_ids"]}

    def markers(src_res, a, b):
        tgt_res = "full" if src_res == "low" else "low"
        src = meshes[src_res][0][a, 0]
        picked = pelvis_vertices(src, body[src_res], n)
        placed = placed_markers(src[picked], meshes[tgt_res][0][a, 0], jitter, 7 * a + n)
        return np.stack([picked, placed], axis=1).astype(np.int64)
    return markers


def run(meshes, poses, pairs, transfer=False, same_subjects=2, log=print, markers=None):
    rows = []
    for src_res, tgt_res in (("low", "full"), ("full", "low")):
        sv, sf = meshes[src_res]
        tv, tf = meshes[tgt_res]
        for a, b in list(pairs) + [(s, s) for s in range(same_subjects)]:
            t0 = time.perf_counter()
            m = None if markers is None else markers(src_res, a, b)
            corr = correspond(sv[a, 0], sf, tv[b, 0], tf, markers=m)
            seconds = time.perf_counter() - t0
            # The truth: B's vertex of the source's own index, at the source's resolution.
            row = {"direction": f"{src_res} -> {tgt_res}", "a": a, "b": b, "corr_s": seconds,
                   "residual": corr.residual,
                   "covered": bool((np.diff(corr.triangle_map.indptr) > 0).all()),
                   **semantic(corr, sv[b, 0], sv[a, 0])}
            if transfer:
                t = CrossTopologyTransfer(sv[a, 0], sf, tv[b, 0], tf, correspondence=corr)
                row["cross"] = mean_error(t(sv[a, list(poses)]), tv[b], poses)
                if a != b:
                    same = Transfer(tv[a, 0], tv[b, 0], tf)
                    row["same"] = mean_error(same(tv[a, list(poses)]), tv[b], poses)
                    row["ratio"] = row["cross"] / row["same"]
            rows.append(row)
            log(f"  {row['direction']} s{a} -> s{b}: semantic {1000 * row['mean']:.2f} mm "
                f"(torso {1000 * row['torso']:.2f}, p90 {1000 * row['p90']:.2f})"
                + (f", cross {1000 * row['cross']:.2f} mm" if "cross" in row else "")
                + (f" ratio {row['ratio']:.3f}" if "ratio" in row else "")
                + f", {seconds:.2f} s (load {os.getloadavg()[0]:.1f})")
    return rows


def summary(rows) -> str:
    lines = [("| direction | pairs | semantic (mm) | torso (mm) | p90 (mm) | transfer (mm) | "
             "same topology (mm) | ratio | correspondence (s, median) | worst residual | "
             "covered |"), "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|:---:|"]
    for direction, label, sel in row_groups(rows):
        def mm(key, sel=sel):
            return f"{1000 * np.mean([r[key] for r in sel]):.2f}" if key in sel[0] else ""
        ratio = ""
        if "same" in sel[0]:
            cross, same = (np.mean([r[k] for r in sel]) for k in ("cross", "same"))
            ratio = f"{cross / same:.3f}"
        lines.append(f"| {direction} | {label} ({len(sel)}) | {mm('mean')} | {mm('torso')} | "
                     f"{mm('p90')} | {mm('cross')} | {mm('same')} | {ratio} | "
                     f"{np.median([r['corr_s'] for r in sel]):.2f} | "
                     f"{max(r['residual'] for r in sel):.4f} | "
                     f"{'yes' if all(r['covered'] for r in sel) else 'NO'} |")
    return "\n".join(lines)


def correlation(rows) -> str:
    sel = [r for r in rows if "ratio" in r]
    if len(sel) < 3:
        return ""
    s = np.array([r["mean"] for r in sel])
    q = np.array([r["ratio"] for r in sel])
    e = np.array([r["cross"] - r["same"] for r in sel])
    return (f"Correlation over {len(sel)} pairs (both directions): semantic error against the "
            f"transfer's ratio r = {np.corrcoef(s, q)[0, 1]:.2f}, against its excess over the "
            f"same-topology error r = {np.corrcoef(s, e)[0, 1]:.2f}.")


def times(meshes, variants, rounds=3, before=None) -> str:
    """Median seconds of correspond() per case and variant ({name: {module.CONSTANT: value}};
    ``before``: (name, another tree's core) for one more, that tree's default), interleaved in one
    process (the machine's load moves every variant alike)."""
    lv, lf = meshes["low"]
    fv, ff = meshes["full"]
    cases = {"low -> full (2.5k -> 27k triangles)": (lv[0, 0], lf, fv[1, 0], ff),
             "full -> low (27k -> 2.5k)": (fv[0, 0], ff, lv[1, 0], lf),
             "full -> full (27k -> 27k)": (fv[0, 0], ff, fv[1, 0], ff)}
    calls = {name: (settings, correspond) for name, settings in variants.items()}
    if before is not None:
        calls[before[0]] = ({}, before[1].correspond)
    seconds = {(v, c): [] for v in calls for c in cases}
    for _ in range(rounds):
        for name, (settings, function) in calls.items():
            with constants(settings):
                for case, args in cases.items():
                    t0 = time.perf_counter()
                    function(*args)
                    seconds[(name, case)].append(time.perf_counter() - t0)
    lines = ["| variant | " + " | ".join(cases) + " |", "|---|" + "---:|" * len(cases)]
    for name in calls:
        lines.append(f"| {name} | " + " | ".join(f"{np.median(seconds[(name, c)]):.2f}"
                                                 for c in cases) + " |")
    return "\n".join(lines) + (f"\n\nMedian of {rounds}, interleaved; 1-minute load average "
                               f"after {os.getloadavg()[0]:.1f}; BLAS held to one thread.")


class constants:
    """Context: liedt_addon.core constants set to other values ({"module.NAME": value}), then
    restored."""

    def __init__(self, settings):
        self.settings, self.saved = settings, []

    def __enter__(self):
        for name, value in self.settings.items():
            module, constant = name.rsplit(".", 1)
            target = importlib.import_module(f"liedt_addon.core.{module}")
            old = getattr(target, constant)  # a misspelt name fails here, not silently
            self.saved.append((target, constant, old))
            setattr(target, constant, type(old)(value))
        return self

    def __exit__(self, *exc):
        for target, constant, old in reversed(self.saved):
            setattr(target, constant, old)


def write_section(label: str, text: str) -> None:
    """Put ``text`` into docs/cross-topology.md between <!-- quality:label --> and its end mark
    (replacing an earlier run's), before the generated part of bench/cross_topology_core.py."""
    doc = ROOT / "docs" / "cross-topology.md"
    content = doc.read_text()
    start, end = f"<!-- quality:{label} -->", f"<!-- /quality:{label} -->"
    block = f"{start}\n{text}\n{end}"
    if start in content:
        head, rest = content.split(start, 1)
        content = head + block + rest.split(end, 1)[1]
    else:
        head, sep, tail = content.partition("<!-- bench -->")
        content = head + block + "\n\n" + sep + tail
    doc.write_text(content)
    print(f"wrote {doc} ({start})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=sorted(SPLITS), default="held")
    parser.add_argument("--pairs", type=int, default=None)
    parser.add_argument("--transfer", action="store_true")
    parser.add_argument("--same", type=int, default=2, help="same-subject pairs (floor)")
    parser.add_argument("--set", action="append", default=[], metavar="MODULE.NAME=VALUE",
                        help="a variant: set a constant of liedt_addon.core.MODULE (repeatable), "
                             "e.g. correspondence.GUIDE_WEIGHT=0")
    parser.add_argument("--markers", action="store_true",
                        help="with the 32 markers the public peer gets (cross_topology_eval.py)")
    parser.add_argument("--pelvis-markers", type=int, default=0, metavar="N",
                        help="with N markers on the pelvis (pelvis_markers)")
    parser.add_argument("--marker-jitter", type=float, default=0.0, metavar="METRES",
                        help="with --pelvis-markers: each placed up to this far off")
    parser.add_argument("--write", metavar="LABEL",
                        help="also write the table into docs/cross-topology.md, section LABEL")
    parser.add_argument("--times", action="store_true",
                        help="only the correspondence times, guided and not, interleaved")
    parser.add_argument("--before", metavar="TREE",
                        help="with --times: also another checkout's correspondence (e.g. "
                             "`git archive REV liedt_addon | tar -x -C /tmp/rev`), interleaved")
    parser.add_argument("--rounds", type=int, default=3, help="with --times: rounds")
    parser.add_argument("--smoke", action="store_true",
                        help="one pair and one same-subject pair (the test suite's run)")
    args = parser.parse_args()
    if args.smoke:
        args.pairs, args.same = 1, 1
    settings = {}
    for setting in args.set:
        name, value = setting.split("=", 1)
        settings[name] = ast.literal_eval(value)
    constants(settings).__enter__()
    for name, value in settings.items():
        print(f"variant: {name} = {value!r}")
    print(describe())
    meshes = load()
    what = (f"{describe()}. Command: `bench/correspondence_quality.py "
            f"{' '.join(sys.argv[1:])}`.")
    if args.times:
        before = None
        if args.before:
            before = (f"before ({Path(args.before).name}, guided)",
                      before_core(args.before)[0])
        text = times(meshes, {"guided (default)": {},
                              "no guides": {"correspondence.GUIDE_WEIGHT": 0.0}},
                     args.rounds, before)
        print(text)
        if args.write:
            write_section(args.write, f"{what}\n\n{text}")
        return
    markers = peer_markers(meshes) if args.markers else None
    if args.pelvis_markers:
        markers = pelvis_markers(meshes, args.pelvis_markers, args.marker_jitter)
    rows = run(meshes, SPLITS[args.split], PAIRS[:args.pairs], args.transfer, args.same,
               markers=markers)
    text = (f"{summary(rows)}\n\n{correlation(rows)} Poses: the {args.split} split; "
            f"1-minute load average after: {os.getloadavg()[0]:.1f}.")
    print(text)
    if args.write:
        write_section(args.write, f"{what}\n\n{text}")


if __name__ == "__main__":
    main()
