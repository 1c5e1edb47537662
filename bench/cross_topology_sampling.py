"""Cross-topology samplings and Joint-Aware, on the Anny bodies (docs/cross-topology-sampling.md).

The protocol of bench/cross_topology_core.py (its ``load``, ``mean_error`` and ``SPLITS``): source
subject A at one resolution, rest -> pose q, onto subject B's rest at the other resolution, the
exact answer B at pose q; every ordered pair of different subjects (20) and the same subject
across resolutions (5), both directions, no markers. One correspondence per pair serves every
sampling and option, so the rows differ by the sampling alone. Rows against the same-topology
transfer of the same pairs at the target's resolution, with the same ``adaptive`` option.

Tuning split p01 p03 p05 p07 (the default was chosen there), held-out p02 p04 p06 p08 (reported).

    .venv-bpy45/bin/python bench/cross_topology_sampling.py --split tune
    .venv-bpy45/bin/python bench/cross_topology_sampling.py --write    # both splits -> docs/
    .venv-bpy45/bin/python bench/cross_topology_sampling.py --smoke    # one pair, one pose
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from cross_topology_core import SPLITS, load, mean_error
from machine import describe

from liedt_addon.core import Correspondence, CrossTopologyTransfer, Transfer, correspond
from liedt_addon.core.correspondence import mesh_digest
from liedt_addon.core.cross_topology import SAMPLINGS

DOC = ROOT / "docs" / "cross-topology-sampling.md"
SAMPLING_ORDER = ("binding", "vertices", "triangles")


def load_line() -> str:
    return f"load average {os.getloadavg()[0]:.1f}"


def run(meshes, splits, samplings, n_pairs=None, same_subjects=5, adaptive=(False, True),
        log=print):
    """One row per (direction, pair, split): {(sampling, adaptive): error}, {adaptive: same}."""
    pairs = list(itertools.permutations(range(5), 2))[:n_pairs]
    pairs += [(s, s) for s in range(same_subjects)]
    rows = []
    for src_res, tgt_res in (("low", "full"), ("full", "low")):
        sv, sf = meshes[src_res]
        tv, tf = meshes[tgt_res]
        for a, b in pairs:
            corr = correspond(sv[a, 0], sf, tv[b, 0], tf)
            cross = {}
            for option in adaptive:
                for sampling in samplings:
                    t = CrossTopologyTransfer(sv[a, 0], sf, tv[b, 0], tf, correspondence=corr,
                                              sampling=sampling, adaptive=option)
                    for split, poses in splits.items():
                        cross[split, sampling, option] = mean_error(
                            t(sv[a, list(poses)]), tv[b], poses)
            same = {}
            if a != b:
                for option in adaptive:
                    shared = Transfer(tv[a, 0], tv[b, 0], tf, adaptive=option)
                    for split, poses in splits.items():
                        same[split, option] = mean_error(shared(tv[a, list(poses)]), tv[b], poses)
            for split in splits:
                rows.append({"direction": f"{src_res} -> {tgt_res}", "a": a, "b": b,
                             "split": split,
                             "cross": {k[1:]: v for k, v in cross.items() if k[0] == split},
                             "same": {k[1]: v for k, v in same.items() if k[0] == split}})
            log(f"  {src_res} -> {tgt_res} s{a} -> s{b}: " + ", ".join(
                f"{k[1]}{'/JA' if k[2] else ''} {1000 * v:.2f}" for k, v in cross.items()
                if k[0] == next(iter(splits))) + f" mm ({load_line()})", flush=True)
    return rows


def groups(rows, split):
    for direction in ("low -> full", "full -> low"):
        for label, same_subject in (("different subjects", False), ("same subject", True)):
            sel = [r for r in rows if r["split"] == split and r["direction"] == direction
                   and (r["a"] == r["b"]) == same_subject]
            if sel:
                yield f"{direction}, {label} ({len(sel)})", sel, same_subject


def sampling_table(rows, split, samplings) -> str:
    """Plain solves (adaptive False): error per sampling, and the ratio to the same topology."""
    head = ["transfer"] + [f"{s} (mm)" for s in samplings] + [
        "same topology (mm)"] + [f"ratio {s}" for s in samplings]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for name, sel, same_subject in groups(rows, split):
        errors = [np.mean([r["cross"][s, False] for r in sel]) for s in samplings]
        cells = [f"{1000 * e:.2f}" for e in errors]
        if same_subject:
            cells += [""] + [""] * len(samplings)
        else:
            same = np.mean([r["same"][False] for r in sel])
            cells += [f"{1000 * same:.2f}"] + [f"{e / same:.2f}" for e in errors]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def joint_table(rows, split, samplings) -> str:
    """Joint-Aware (adaptive True) against plain, per sampling, and the same-topology gain."""
    head = ["transfer", "sampling", "plain (mm)", "Joint-Aware (mm)", "Joint-Aware / plain",
            "same topology: plain / Joint-Aware (mm)", "same topology: Joint-Aware / plain"]
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(head) - 2)]
    for name, sel, same_subject in groups(rows, split):
        if not same_subject:
            plain_same = np.mean([r["same"][False] for r in sel])
            ja_same = np.mean([r["same"][True] for r in sel])
        for s in samplings:
            plain = np.mean([r["cross"][s, False] for r in sel])
            ja = np.mean([r["cross"][s, True] for r in sel])
            same_cells = ("| |" if same_subject else
                          f"| {1000 * plain_same:.2f} / {1000 * ja_same:.2f} | "
                          f"{ja_same / plain_same:.3f} |")
            lines.append(f"| {name} | {s} | {1000 * plain:.2f} | {1000 * ja:.2f} | "
                         f"{ja / plain:.3f} {same_cells}")
    return "\n".join(lines)


def joint_aware_stand_in(meshes, poses, n_pairs=None, log=print):
    """Joint-Aware against plain low -> full (default sampling) with the fitted correspondence and
    with a stand-in for an exact one: the low-res vertices are the same template on every subject,
    so subject B's own low -> full correspondence maps subject A's low-res vertices onto B's
    13,718 vertices semantically right. Same-topology full -> full alongside."""
    lv, lf = meshes["low"]
    fv, ff = meshes["full"]
    own = {b: correspond(lv[b, 0], lf, fv[b, 0], ff) for b in range(5)}
    rows = []
    for a, b in list(itertools.permutations(range(5), 2))[:n_pairs]:
        o = own[b]
        stand_in = Correspondence(o.triangle_map, o.vertex_map, o.distance, o.residual,
                                  o.similarity, o.fitted_source, o.alignment_residual,
                                  mesh_digest(lv[a, 0], lf), o.target_digest)
        row = []
        for corr in (correspond(lv[a, 0], lf, fv[b, 0], ff), stand_in):
            for adaptive in (False, True):
                t = CrossTopologyTransfer(lv[a, 0], lf, fv[b, 0], ff, correspondence=corr,
                                          adaptive=adaptive)
                row.append(mean_error(t(lv[a, list(poses)]), fv[b], poses))
        for adaptive in (False, True):
            shared = Transfer(fv[a, 0], fv[b, 0], ff, adaptive=adaptive)
            row.append(mean_error(shared(fv[a, list(poses)]), fv[b], poses))
        rows.append(row)
        log(f"  stand-in s{a} -> s{b}: " + " ".join(f"{1000 * v:.2f}" for v in row)
            + f" mm ({load_line()})", flush=True)
    r = np.mean(rows, axis=0)
    return ("| low -> full, different subjects | plain (mm) | Joint-Aware (mm) | "
            "Joint-Aware / plain |\n|---|---:|---:|---:|\n"
            + "\n".join(f"| {name} ({len(rows)} pairs) | {1000 * r[i]:.2f} | "
                        f"{1000 * r[i + 1]:.2f} | {r[i + 1] / r[i]:.3f} |"
                        for name, i in (("fitted correspondence", 0),
                                        ("stand-in for an exact correspondence", 2),
                                        ("same topology, full -> full", 4))))


def pose_times(meshes, samplings, repeats=9):
    """Median ms per pose at the 13,718-vertex target: cross low -> full per sampling against the
    same-topology full -> full, plain and Joint-Aware, interleaved in one process."""
    lv, lf = meshes["low"]
    fv, ff = meshes["full"]
    corr = correspond(lv[0, 0], lf, fv[1, 0], ff)
    calls = {}
    for adaptive in (False, True):
        calls["same", adaptive] = Transfer(fv[0, 0], fv[1, 0], ff, adaptive=adaptive)
        for s in samplings:
            calls[s, adaptive] = CrossTopologyTransfer(lv[0, 0], lf, fv[1, 0], ff,
                                                       correspondence=corr, sampling=s,
                                                       adaptive=adaptive)
    runs = {name: [] for name in calls}
    loads = []
    for k in range(repeats):
        p = 1 + k % 8
        for name, call in calls.items():
            pose = fv[0, p] if name[0] == "same" else lv[0, p]
            t0 = time.perf_counter()
            call(pose)
            runs[name].append(1000 * (time.perf_counter() - t0))
        loads.append(os.getloadavg()[0])
    return {k: float(np.median(v)) for k, v in runs.items()}, loads


def time_table(times, samplings) -> str:
    lines = ["| path | plain (ms) | ratio to same topology | Joint-Aware (ms) | ratio |",
             "|---|---:|---:|---:|---:|"]
    for name in ("same",) + tuple(samplings):
        plain, ja = times[name, False], times[name, True]
        label = "same topology full -> full" if name == "same" else f"cross low -> full, {name}"
        lines.append(f"| {label} | {plain:.1f} | {plain / times['same', False]:.2f} | "
                     f"{ja:.1f} | {ja / times['same', True]:.2f} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=sorted(SPLITS) + ["both"], default="both")
    parser.add_argument("--pairs", type=int, default=None, help="the first N different pairs")
    parser.add_argument("--samplings", nargs="+", default=list(SAMPLING_ORDER),
                        choices=SAMPLINGS)
    parser.add_argument("--no-times", action="store_true")
    parser.add_argument("--write", action="store_true", help=f"write {DOC.relative_to(ROOT)}")
    parser.add_argument("--smoke", action="store_true",
                        help="one pair, one same-subject pair, one pose, no times")
    args = parser.parse_args()
    meshes = load()
    names = sorted(SPLITS) if args.split == "both" else [args.split]
    splits = {n: SPLITS[n][:1] if args.smoke else SPLITS[n] for n in names}
    samplings = tuple(args.samplings)
    machine = describe()
    print(machine, f"; BLAS held to one thread by the engine; OMP_NUM_THREADS="
          f"{os.environ.get('OMP_NUM_THREADS', 'unset')}")
    rows = run(meshes, splits, samplings, 1 if args.smoke else args.pairs,
               same_subjects=1 if args.smoke else 5)
    text = []
    for split in names:
        poses = ", ".join(f"p0{p}" for p in splits[split])
        text.append(f"### {split} split ({poses}): plain solves\n\n"
                    f"{sampling_table(rows, split, samplings)}\n\n"
                    f"### {split} split ({poses}): Joint-Aware against plain\n\n"
                    f"{joint_table(rows, split, samplings)}\n\n({load_line()} after the run)")
    if not args.smoke:
        split = "tune" if "tune" in names else names[0]
        text.append(f"### Joint-Aware and the correspondence ({split} split)\n\n"
                    + joint_aware_stand_in(meshes, splits[split], args.pairs))
    if not (args.smoke or args.no_times):
        times, loads = pose_times(meshes, samplings)
        text.append("### Per pose at the 13,718-vertex target (median of 9, interleaved)\n\n"
                    f"{time_table(times, samplings)}\n\n1-minute load average during the "
                    f"timing: {min(loads):.1f}-{max(loads):.1f}; BLAS held to one thread by "
                    "the engine.")
    body = "\n\n".join(text)
    print(body)
    if args.write:
        head = DOC.read_text().split("<!-- bench -->")[0] if DOC.exists() else ""
        DOC.write_text(head + "<!-- bench -->\n## Measured (generated by "
                       "bench/cross_topology_sampling.py)\n\n"
                       f"Machine: {machine}. Shared with other jobs (under load): times are "
                       f"inflated and noisy.\n\n{body}\n")
        print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
