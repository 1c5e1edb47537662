# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Accuracy report and figures: liedt's methods against Blender's built-in Transfer Shape Key.

Protocol (tests/data/README.md): for every ordered pair of distinct subjects (A, B) and every pose
q other than p = p00_rest, transfer (A_p -> A_q) onto B_p; the exact answer is B_q. Every core
method ("lie", "sumner", "offset") and Blender's Object > Shape Keys > Transfer Shape Key in its
three modes (run through bpy) are scored with liedt_addon.core.metrics.

Writes <out>/results.md and <out>/figures/*.png (rendered headless with bpy's Workbench engine).

    .venv-bpy45/bin/python bench/evaluate.py            # full protocol -> docs/
    .venv-bpy45/bin/python bench/evaluate.py --quick    # 3 subjects, 3 poses -> out/quick/
    .venv-bpy45/bin/python bench/evaluate.py --smoke --out DIR   # 2 subjects, no figures (tests)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tools")]

import bpy
import cross_topology_eval  # bench/cross_topology_eval.py
import numpy as np
import render  # tools/render.py
from machine import describe as describe_machine  # bench/machine.py

from liedt_addon.blender import mesh_io
from liedt_addon.core import METHODS, Transfer, metrics, transfer

# Timings depend on what else runs: the 1-minute load average at start goes into the report.
_START_LOAD = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
# Core rows: (method, adaptive), each method with and without Joint-Aware (like with like).
CORE_ROWS = {"lie": ("lie", False), "lie_ja": ("lie", True), "sumner": ("sumner", False),
             "sumner_ja": ("sumner", True), "offset": ("offset", False)}
CORE_METHODS = tuple(CORE_ROWS)
assert {m for m, _ in CORE_ROWS.values()} == set(METHODS)
BUILTIN_MODES = ("OFFSET", "RELATIVE_FACE", "RELATIVE_EDGE")
LABELS = {
    "lie": "liedt Lie (core default)",
    "lie_ja": "liedt Lie, Joint-Aware (the add-on's default)",
    "sumner": "liedt Sumner & Popovic",
    "sumner_ja": "liedt Sumner & Popovic, Joint-Aware",
    "offset": "liedt Offset",
    "blender_OFFSET": "Blender Transfer Shape Key: Offset",
    "blender_RELATIVE_FACE": "Blender Transfer Shape Key: Relative Face",
    "blender_RELATIVE_EDGE": "Blender Transfer Shape Key: Relative Edge",
}
ROW_LABELS = {
    "lie": "liedt Lie", "lie_ja": "liedt Lie\nJoint-Aware", "sumner": "liedt Sumner",
    "sumner_ja": "liedt Sumner\nJoint-Aware", "offset": "liedt Offset",
    "blender_OFFSET": "Blender built-in:\nOffset",
    "blender_RELATIVE_FACE": "Blender built-in:\nRelative Face",
    "blender_RELATIVE_EDGE": "Blender built-in:\nRelative Edge",
}
SHORT_LABELS = {
    "lie": "Lie", "lie_ja": "Lie JA", "sumner": "Sumner", "sumner_ja": "Sumner JA",
    "offset": "liedt Offset",
    "blender_OFFSET": "Blender Offset", "blender_RELATIVE_FACE": "Blender Rel. Face",
    "blender_RELATIVE_EDGE": "Blender Rel. Edge",
}
# sRGB bar colours per method in the per-pose chart.
METHOD_COLORS = {
    "lie": (0.12, 0.47, 0.71), "lie_ja": (0.35, 0.65, 0.85), "sumner": (1.0, 0.5, 0.05),
    "sumner_ja": (1.0, 0.73, 0.47), "offset": (0.6, 0.6, 0.6),
    "blender_OFFSET": (0.84, 0.15, 0.16), "blender_RELATIVE_FACE": (0.58, 0.4, 0.74),
    "blender_RELATIVE_EDGE": (0.55, 0.34, 0.29),
}


# -- Blender's built-in Transfer Shape Key, driven headless -------------------------------------

def make_builtin_source(name, rest, poses, faces):
    """Source object as Transfer Shape Key reads it: the reference key is the rest shape and each
    pose is a shape key; the operator copies the ACTIVE key of the selected object."""
    obj = mesh_io.new_mesh_object(name, rest, faces)
    obj.shape_key_add(name="Basis", from_mix=False)
    for q, pose in enumerate(poses):
        key = obj.shape_key_add(name=f"pose_{q}", from_mix=False)
        key.value = 0.0  # 5.0 creates keys at 1.0
        key.points.foreach_set("co", np.ascontiguousarray(pose, np.float32).ravel())
    return obj


def builtin_transfer(source, key_index, target, mode):
    """Run bpy.ops.object.shape_key_transfer from source's key ``key_index`` onto ``target``.

    The operator receives on the ACTIVE object and reads the other SELECTED object's active shape
    key relative to that object's reference key; on a target without keys it first adds a Basis
    from the target's mesh. The new key is read back and removed, so the target stays as it was.
    Returns ((V, 3) float64 positions, seconds the operator took).
    """
    view_layer = bpy.context.view_layer
    for obj in view_layer.objects:
        obj.select_set(False)
    source.select_set(True)
    target.select_set(True)
    view_layer.objects.active = target
    source.active_shape_key_index = key_index
    n_keys = len(target.data.shape_keys.key_blocks) if target.data.shape_keys else 0
    start = time.perf_counter()
    status = bpy.ops.object.shape_key_transfer(mode=mode, use_clamp=False)
    seconds = time.perf_counter() - start
    blocks = target.data.shape_keys.key_blocks if target.data.shape_keys else []
    if status != {"FINISHED"} or len(blocks) != max(n_keys, 1) + 1:
        raise RuntimeError(f"shape_key_transfer {mode} returned {status} with {len(blocks)} keys")
    key = blocks[-1]
    buf = np.empty(len(key.points) * 3, dtype=np.float32)
    key.points.foreach_get("co", buf)
    target.shape_key_remove(key)
    return buf.reshape(-1, 3).astype(np.float64), seconds


def check_builtin_driver(rest, poses, faces):
    """Sanity check of the driver: with target = a copy of the source, every mode must give the
    source's pose back (not its rest shape, not another key)."""
    source = make_builtin_source("liedt_check_src", rest, poses, faces)
    target = mesh_io.new_mesh_object("liedt_check_tgt", rest, faces)
    worst = {}
    for mode in BUILTIN_MODES:
        for q in (0, len(poses) - 1):
            X, _ = builtin_transfer(source, q + 1, target, mode)
            err = float(np.abs(X - poses[q]).max())
            moved = float(np.abs(poses[q] - rest).max())
            # Float32 barycentric transforms on sliver triangles leave ~0.05 mm; a wrong key or
            # the rest shape would be off by the pose's motion (tens of cm).
            if not err < 1e-3:
                raise RuntimeError(f"built-in {mode}: identical source and target give max "
                                   f"error {err:.3g} m (pose moves up to {moved:.3g} m)")
            worst[mode] = max(worst.get(mode, 0.0), err)
    for obj in (source, target):
        mesh = obj.data
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)  # its shape keys go with it
    bpy.context.view_layer.update()
    return worst


# -- scoring ---------------------------------------------------------------------------------

def score(X, truth, faces):
    per_vertex = np.asarray(metrics.per_vertex_rigid_error(X, truth), dtype=np.float64)
    return {
        "per_vertex": per_vertex,
        "mean": float(per_vertex.mean()),
        "paper": float(metrics.paper_error(X, truth)),
        "normal": float(metrics.normal_angle_error(X, truth, faces)),
        "flipped": int(metrics.flipped_triangles(X, truth, faces)),
    }


def run_protocol(verts, faces, subjects, poses, figure_pair, log):
    """All transfers. Returns records[method] = list of dicts and the figure pair's results."""
    faces64 = faces.astype(np.int64)
    records = {m: [] for m in (*CORE_METHODS, *(f"blender_{m}" for m in BUILTIN_MODES))}
    figure = {m: {} for m in records}
    prepared_times = {m: [] for m in CORE_METHODS}
    factor_times = {m: [] for m in CORE_METHODS}
    pairs = [(a, b) for a in subjects for b in subjects if a != b]
    offsets = {}  # liedt's offset results, to cross-check Blender's Offset mode
    offset_gap = 0.0

    # Core methods: one-shot transfer() per (pair, pose) is what is timed and scored; a prepared
    # Transfer (factorised once per pair) is timed too and must agree with it.
    for method in CORE_METHODS:
        options = {"method": CORE_ROWS[method][0], "adaptive": CORE_ROWS[method][1]}
        for a, b in pairs:
            src_rest, tgt_rest = verts[a, 0].astype(np.float64), verts[b, 0].astype(np.float64)
            start = time.perf_counter()
            prepared = Transfer(src_rest, tgt_rest, faces64, **options)
            factor_times[method].append(time.perf_counter() - start)
            for q in poses:
                src_pose = verts[a, q].astype(np.float64)
                start = time.perf_counter()
                X = transfer(src_rest, src_pose, tgt_rest, faces64, **options)
                seconds = time.perf_counter() - start
                start = time.perf_counter()
                X_prepared = prepared(src_pose)
                prepared_times[method].append(time.perf_counter() - start)
                gap = float(np.abs(X - X_prepared).max())
                if gap > 1e-9:
                    raise RuntimeError(f"{method}: Transfer and transfer() differ by {gap:.3g} m")
                rec = score(X, verts[b, q].astype(np.float64), faces64)
                rec.update(src=a, tgt=b, pose=q, seconds=seconds)
                records[method].append(rec)
                if (a, b) == figure_pair:
                    figure[method][q] = (X, rec["per_vertex"])
                if method == "offset":
                    offsets[(a, b, q)] = X
            log(f"  {method:7s} {a}->{b}: mean "
                f"{np.mean([r['mean'] for r in records[method][-len(poses):]]) * 1e3:6.2f} mm")

    # Blender's built-in operator, one source object per subject with a key per pose.
    sources = {a: make_builtin_source(f"liedt_src_{a}", verts[a, 0], verts[a, 1:], faces)
               for a in subjects}
    targets = {b: mesh_io.new_mesh_object(f"liedt_tgt_{b}", verts[b, 0], faces) for b in subjects}
    for mode in BUILTIN_MODES:
        method = f"blender_{mode}"
        for a, b in pairs:
            for q in poses:
                X, seconds = builtin_transfer(sources[a], q, targets[b], mode)
                if mode == "OFFSET" and (a, b, q) in offsets:
                    offset_gap = max(offset_gap, float(np.abs(X - offsets[(a, b, q)]).max()))
                rec = score(X, verts[b, q].astype(np.float64), faces64)
                rec.update(src=a, tgt=b, pose=q, seconds=seconds)
                records[method].append(rec)
                if (a, b) == figure_pair:
                    figure[method][q] = (X, rec["per_vertex"])
            log(f"  {method} {a}->{b}: mean "
                f"{np.mean([r['mean'] for r in records[method][-len(poses):]]) * 1e3:6.2f} mm")
    timing = {"prepared": prepared_times, "factor": factor_times, "offset_gap": offset_gap}
    return records, figure, timing


# -- report ----------------------------------------------------------------------------------

def standard_poses(poses, rest=0):
    """The data README's "every other pose" from p = rest, read as every pose other than rest
    (the reading of the core's accuracy tests)."""
    return [q for q in poses if q != rest]


def alternate_poses(poses, rest=0):
    """The other reading of "every other pose": alternate poses q = rest + 2, rest + 4, ..."""
    return [q for q in poses if q != rest and (q - rest) % 2 == 0]


def summarise(recs):
    pooled = np.concatenate([r["per_vertex"] for r in recs])
    return {
        "mean": pooled.mean() * 1e3,
        "median": float(np.median(pooled)) * 1e3,
        "max": pooled.max() * 1e3,
        "paper": float(np.mean([r["paper"] for r in recs])),
        "normal": float(np.mean([r["normal"] for r in recs])),
        "flipped_total": int(sum(r["flipped"] for r in recs)),
        "flipped_max": int(max(r["flipped"] for r in recs)),
        "seconds": float(np.median([r["seconds"] for r in recs])),
        "n": len(recs),
    }


def machine_description():
    return f"{describe_machine()}; load average {_START_LOAD:.1f} at start"


def lie_against_sumner(records, poses):
    """One line each with and without Joint-Aware: the median per-transfer ratio of Lie's mean
    error to Sumner's (same pair, same pose), named a tie within 1%."""
    lines = []
    for lie, sumner, label in (("lie", "sumner", "without"), ("lie_ja", "sumner_ja", "with")):
        theirs = {(r["src"], r["tgt"], r["pose"]): r["mean"] for r in records[sumner]}
        ratio = [r["mean"] / theirs[r["src"], r["tgt"], r["pose"]] for r in records[lie]
                 if r["pose"] in poses]
        median = float(np.median(ratio))
        verdict = ("they tie" if abs(median - 1.0) <= 0.01
                   else "Lie is lower" if median < 1.0 else "Sumner is lower")
        lines.append(f"- {label.capitalize()} Joint-Aware, Lie against Sumner: median per-transfer "
                     f"ratio of the mean errors {median:.3f} (Lie lower in "
                     f"{100 * np.mean(np.array(ratio) < 1.0):.0f}% of the {len(ratio)} "
                     f"transfers): {verdict}.")
    return lines


def write_report(path, records, timing, names, pose_names, subjects, poses, n_vertices,
                 n_faces, figures, args, render_info, driver_check):
    standard = standard_poses(poses)
    summaries = {m: summarise([r for r in recs if r["pose"] in standard])
                 for m, recs in records.items()}
    alternate = alternate_poses(poses)
    summaries_alt = {m: summarise([r for r in recs if r["pose"] in alternate])
                     for m, recs in records.items()}
    n_pairs = len(subjects) * (len(subjects) - 1)
    lines = [
        "# Accuracy: liedt against Sumner and Blender's built-in transfer",
        "",
        "Written by `bench/evaluate.py`" + (" `--quick`" if args.quick else "")
        + "; do not edit by hand.",
        "",
        (f"Data: Anny bodies (CC0, `{os.path.relpath(args.data, ROOT)}`), {n_vertices} vertices, "
         f"{n_faces} triangles, four closed components; {len(subjects)} subjects, so "
         f"{n_pairs} ordered pairs of distinct subjects. For a pair (A, B) and a pose q, "
         "(A_p00 -> A_q) is transferred onto B_p00 and compared with B_q, the target subject "
         "posed with the same skinning parameters."),
        "",
        (f"**Standard protocol** (tests/data/README.md): p = p00_rest and every other pose, "
         f"read as every pose other than the rest pose, q = "
         f"{', '.join(pose_names[q] for q in standard)}: {n_pairs * len(standard)} transfers per "
         "method (the reading of the core's accuracy tests). The second table reads \"every "
         'other pose" as alternate poses '
         f"({', '.join(pose_names[q] for q in alternate)}; {n_pairs * len(alternate)} transfers), "
         "under which the offset baseline lands nearer the README's reference figure of about "
         "45 mm."),
        "",
        f"Machine: {machine_description()}.",
        "",
        "## Summary",
        "",
        ("Per-vertex error after rigid (Kabsch) alignment of each result to its ground truth, "
         "pooled over all vertices of all transfers. Paper error: the normalised error of "
         "Shabayek et al. 2018 (`metrics.paper_error`), mean over transfers. Normal angle: mean "
         "angle between result and ground-truth triangle normals. Flipped: triangles whose "
         "orientation flips against the ground truth, total over all transfers (largest in one "
         "transfer). Time: median wall time of one transfer (core: one-shot `transfer()` "
         "including factorisation; Blender: the operator call, pure Python)."),
        "",
    ]
    header = [
        ("| method | mean (mm) | median (mm) | max (mm) | paper error | normal angle (deg) "
         "| flipped total (max) | time per transfer (ms) |"),
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for title, table in ((f"Standard protocol (all {len(standard)} poses other than rest):",
                          summaries),
                         (f"Alternate poses ({', '.join(pose_names[q] for q in alternate)}):",
                          summaries_alt)):
        lines += [title, "", *header]
        for m, s in table.items():
            lines.append(
                f"| {LABELS[m]} | {s['mean']:.2f} | {s['median']:.2f} | {s['max']:.1f} | "
                f"{s['paper']:.4g} | {s['normal']:.2f} | {s['flipped_total']} "
                f"({s['flipped_max']}) | {s['seconds'] * 1e3:.0f} |")
        lines.append("")
    rf, off = summaries["blender_RELATIVE_FACE"], summaries["blender_OFFSET"]
    lines += [
        "Reading the numbers (standard protocol):",
        "",
        (f"- liedt Lie's mean error is "
         f"{summaries['lie']['mean'] / summaries['sumner']['mean']:.2f}x "
        f"Sumner's and {summaries['lie']['mean'] / off['mean']:.2f}x that of Blender's Offset "
        "mode."),
        *lie_against_sumner(records, standard),
        (f"- Blender's Relative Face mode has a "
         f"{'lower' if rf['median'] < off['median'] else 'higher'} median than Offset "
         f"({rf['median']:.1f} vs "
        f"{off['median']:.1f} mm) but a maximum of {rf['max'] / 1e3:.1f} m, a mean normal error "
        f"of {rf['normal']:.0f} deg and {rf['flipped_total'] / rf['n']:.0f} flipped triangles per "
        "transfer. The operator expresses each posed vertex in the frame of every incident rest "
        "face (Relative Edge: edge and vertex normals) and rebuilds it from the target's rest "
        "face; where the pose carries a vertex far from its rest position (hands, feet, head) "
        "the small differences between the two rest faces are multiplied by that distance and "
        "neighbouring vertices disagree, so the surface crumples (see the figures)."),
    ]
    lines += [
        "",
        ("Core methods with a prepared `Transfer` (factorised once per subject pair, then reused "
        "for every pose, as the add-on does for shape keys and animation):"),
        "",
        "| method | factorisation per pair (ms, median) | per pose (ms, median) |",
        "|---|---:|---:|",
    ]
    for m in CORE_METHODS:
        lines.append(f"| {LABELS[m]} | {np.median(timing['factor'][m]) * 1e3:.0f} | "
                     f"{np.median(timing['prepared'][m]) * 1e3:.1f} |")
    lines += [
        "",
        "Driver check: with target = a copy of the source, Blender's operator returns the source "
        "pose in every mode (max deviation "
        + ", ".join(f"{k} {v * 1e3:.3g} mm" for k, v in driver_check.items()) + "); its "
        "Offset mode agrees with liedt's offset method to "
        f"{timing['offset_gap'] * 1e3:.2g} mm (largest coordinate difference over all transfers, "
        "float32 shape keys).",
        "",
        "## Per pose",
        "",
        "Mean per-vertex error after rigid alignment (mm), over all subject pairs:",
        "",
        "| pose | " + " | ".join(SHORT_LABELS[m] for m in records) + " |",
        "|---|" + "---:|" * len(records),
    ]
    for q in poses:
        row = [np.mean([r["mean"] for r in records[m] if r["pose"] == q]) * 1e3 for m in records]
        lines.append(f"| {pose_names[q]} | " + " | ".join(f"{v:.2f}" for v in row) + " |")
    lines += [
        "",
        "Mean normal angle error (deg):",
        "",
        "| pose | " + " | ".join(SHORT_LABELS[m] for m in records) + " |",
        "|---|" + "---:|" * len(records),
    ]
    for q in poses:
        row = [np.mean([r["normal"] for r in records[m] if r["pose"] == q]) for m in records]
        lines.append(f"| {pose_names[q]} | " + " | ".join(f"{v:.2f}" for v in row) + " |")
    lines += ["", "Per target subject, mean error (mm):", "",
              "| target | " + " | ".join(SHORT_LABELS[m] for m in records) + " |",
              "|---|" + "---:|" * len(records)]
    for b in subjects:
        row = [np.mean([r["mean"] for r in records[m] if r["tgt"] == b]) * 1e3 for m in records]
        lines.append(f"| {names[b]} | " + " | ".join(f"{v:.2f}" for v in row) + " |")
    if figures:
        lines += ["", "## Figures", ""]
        for caption, rel in figures:
            lines += [f"{caption}", "", f"![{caption}]({rel})", ""]
        lines.append(render_info)
    lines.append("")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        fh.write("\n".join(lines))
    return summaries


# -- figures ---------------------------------------------------------------------------------

def pose_label(name):
    return name.split("_", 1)[1].replace("_", " ") if "_" in name else name


def render_grid(path, rows, faces, pose_names, poses, style, resolution, error_range=None,
                matcap="ceramic_lightbulb.exr", engine="BLENDER_WORKBENCH"):
    """rows: list of (label, {q: verts}, {q: per-vertex error m} or None)."""
    shapes = [[row[1][q] for q in poses] for row in rows]
    layout = render.grid_layout(shapes, yaw_deg=20.0)
    scene = render.new_render_scene("liedt_eval_grid", engine=engine, resolution=resolution)
    try:
        render.set_shading(scene, style, matcap=matcap)
        for r, (label, _, errors) in enumerate(rows):
            for c, q in enumerate(poses):
                colors = None
                if error_range is not None and errors is not None:
                    colors = render.error_colors(errors[q] * 1e3, 0.0, error_range)
                render.add_mesh(scene, f"grid_{r}_{c}", layout.placed[r][c], faces, colors=colors,
                                color=(0.8, 0.8, 0.8))
        text = 0.11
        label_x, top = render.add_grid_labels(
            scene, layout, [pose_label(pose_names[q]) for q in poses],
            [label for label, _, _ in rows], text, 0.12, 0.1)
        lo = [label_x - 1.1, layout.bounds[0][1]]
        hi = [layout.bounds[1][0], top + text]
        if error_range is not None:
            bar_x = hi[0] + 0.25
            bar_h = 0.8 * layout.row_height * (len(rows) - 1)
            render.add_color_bar(scene, 0.0, error_range, (bar_x, -1.0, lo[1]), 0.09, bar_h,
                                 label="error", unit=" mm",
                                 text_size=text)
            hi[0] = bar_x + 0.7
        render.frame_camera(scene, lo, hi, margin=0.02, pixel_width=resolution[0])
        return render.render_to_file(scene, path)
    finally:
        render.remove_render_scene(scene)


def render_chart(path, records, pose_names, poses, resolution):
    methods = list(records)
    series = [(SHORT_LABELS[m], [np.mean([r["mean"] for r in records[m] if r["pose"] == q]) * 1e3
                                 for q in poses]) for m in methods]
    scene = render.new_render_scene("liedt_eval_chart", resolution=resolution)
    try:
        render.set_shading(scene, "flat")
        bounds = render.add_bar_chart(
            scene, [pose_label(pose_names[q]).replace(" ", "\n", 1) for q in poses], series,
            [METHOD_COLORS[m] for m in methods],
            y_label="mean error after rigid alignment (mm)", size=(16.0, 6.0),
            value_format="{:.0f}")
        render.frame_camera(scene, *bounds, margin=0.02)
        return render.render_to_file(scene, path)
    finally:
        render.remove_render_scene(scene)


def make_figures(out_dir, verts, faces, records, figure, figure_pair, summaries, names, pose_names,
                 poses, quick, log):
    fig_dir = os.path.join(out_dir, "figures")
    a, b = figure_pair
    # Offset is what most users run; Relative Face is shown because its normals go wrong.
    row_methods = ["lie", "sumner", "blender_OFFSET", "blender_RELATIVE_FACE"]
    truth = {q: verts[b, q] for q in poses}
    rows = [("ground truth", truth, None)]
    rows += [(ROW_LABELS[m], {q: figure[m][q][0] for q in poses},
              {q: figure[m][q][1] for q in poses}) for m in row_methods]
    scale = 0.5 if quick else 1.0
    grid_res = (int(scale * (270 * len(poses) + 400)), 1)  # height follows the layout
    # The colour range follows the two per-triangle methods so their differences are visible;
    # larger errors (the built-in modes) saturate at the top colour.
    liedt_errors = np.concatenate([figure[m][q][1] for m in ("lie", "sumner") for q in poses])
    error_range = render.nice_step(np.percentile(liedt_errors * 1e3, 99))
    times = {}
    times["grid_shaded"] = render_grid(os.path.join(fig_dir, "grid_shaded.png"), rows, faces,
                                       pose_names, poses, "matcap", grid_res)
    times["grid_error"] = render_grid(os.path.join(fig_dir, "grid_error.png"), rows, faces,
                                      pose_names, poses, "matcap", grid_res,
                                      error_range=error_range, matcap="pearl.exr")
    detail_poses = [q for q in (4, 8) if q in poses]  # squat and sit bend the most
    if detail_poses:
        times["grid_detail"] = render_grid(os.path.join(fig_dir, "grid_detail.png"), rows, faces,
                                           pose_names, detail_poses, "matcap",
                                           (int(1700 * scale), 1))
    times["error_per_pose"] = render_chart(os.path.join(fig_dir, "error_per_pose.png"),
                                           records,
                                           pose_names, poses,
                                           (int(2000 * scale), int(900 * scale)))
    for name, sec in times.items():
        log(f"  rendered {name}.png in {sec:.1f} s")
    pair = f"{names[a]} -> {names[b]}"
    figures = [
        ((f"Transfers from {pair} (columns: poses; rows: ground truth, liedt Lie, liedt Sumner, "
         "Blender's Transfer Shape Key in Offset and Relative Face modes), reflective matcap so "
         "that normal errors show as kinks and noise in the highlights."),
         "figures/grid_shaded.png"),
        ((f"The same transfers coloured by per-vertex error after rigid alignment, 0 to "
          f"{error_range:g} mm (99th percentile of the Lie and Sumner errors shown; larger "
          "errors saturate at the top colour)."), "figures/grid_error.png"),
        ("Mean error per pose and method over all subject pairs.", "figures/error_per_pose.png"),
    ]
    if detail_poses:
        figures.insert(1, (
            "Detail of the shaded grid: " + " and ".join(pose_label(pose_names[q])
                                                          for q in detail_poses) + ".",
            "figures/grid_detail.png"))
    info = ("Rendered headless with bpy " + bpy.app.version_string + ", engine "
            "BLENDER_WORKBENCH (software OpenGL, no GPU): "
            + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()) + ". Cycles (CPU) and "
            "EEVEE render headless here too, more slowly: `bench/evaluate.py --compare-engines` "
            "times all three.")
    return figures, info


def compare_engines(verts, faces, subjects, poses, pose_names, out_dir, log):
    """Render the ground-truth row of the grid with every engine bpy offers here; print seconds."""
    rows = [("ground truth", {q: verts[subjects[0], q] for q in poses}, None)]
    resolution = (330 * len(poses) + 500, 1)  # height follows the layout
    log(f"{'engine':20s} {'seconds':>8s}  (one row of {len(poses)} bodies, {resolution[0]} px "
        f"wide, {machine_description()})")
    for engine in ("BLENDER_WORKBENCH", "CYCLES", "BLENDER_EEVEE"):
        path = os.path.join(out_dir, f"engine_{engine.lower()}.png")
        try:
            seconds = render_grid(path, rows, faces, pose_names, poses, "matcap", resolution,
                                  engine=engine)
            log(f"{engine:20s} {seconds:8.1f}  {os.path.relpath(path, ROOT)}")
        except RuntimeError as err:  # an engine that fails here is the measurement
            log(f"{engine:20s} {'failed':>8s}  {err}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="3 subjects, 3 poses, half-size figures, output to out/quick/")
    parser.add_argument("--data", default=os.path.join(ROOT, "tests", "data",
                                                       "anny_full_13718v.npz"))
    parser.add_argument("--out", default=None,
                        help="output folder for results.md and figures/ (default docs/, or "
                        "out/quick/ with --quick)")
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--smoke", action="store_true",
                        help="as --quick with 2 subjects, no figures and (unless --data) the "
                        "1,229-vertex bodies (the test suite's run; output to --out)")
    parser.add_argument("--compare-engines", action="store_true",
                        help="only time one figure row in Workbench, Cycles (CPU) and EEVEE")
    parser.add_argument("--figure-pair", type=int, nargs=2, default=(0, 2), metavar=("A", "B"),
                        help="subject indices shown in the figures (default 0 -> 2)")
    args = parser.parse_args(argv)
    if args.smoke:
        if args.out is None:
            parser.error("--smoke needs --out (it must not overwrite out/quick or docs)")
        args.quick, args.no_figures, args.figure_pair = True, True, (0, 1)
        if args.data == parser.get_default("data"):
            args.data = os.path.join(ROOT, "tests", "data", "anny_lowres_1229v.npz")
    out_dir = args.out or os.path.join(ROOT, "out", "quick") if args.quick else \
        args.out or os.path.join(ROOT, "docs")

    def log(msg):
        print(msg, flush=True)

    data = np.load(args.data)
    verts, faces = data["verts"], data["faces"]
    names, pose_names = [str(s) for s in data["subjects"]], [str(p) for p in data["poses"]]
    if args.quick:
        # 4 and 8 also cover the alternate-pose table
        subjects, poses = [0, 1, 2][:2 if args.smoke else 3], [1, 4, 8]
    else:
        subjects, poses = list(range(len(names))), list(range(1, len(pose_names)))
    figure_pair = tuple(args.figure_pair)
    if figure_pair[0] not in subjects or figure_pair[1] not in subjects \
            or figure_pair[0] == figure_pair[1]:
        parser.error(f"--figure-pair must be two distinct subjects of {subjects}")

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if args.compare_engines:
        compare_engines(verts, faces, subjects, poses, pose_names,
                        os.path.join(ROOT, "out", "engines"), log)
        return 0
    log(f"{machine_description()}")
    driver_check = check_builtin_driver(verts[0, 0].astype(np.float64),
                                        verts[0, 1:].astype(np.float64), faces)
    log("built-in driver check passed: " + ", ".join(f"{k} {v:.2g} m"
                                                     for k, v in driver_check.items()))
    start = time.perf_counter()
    records, figure, timing = run_protocol(verts, faces, subjects, poses, figure_pair, log)
    log(f"protocol done in {time.perf_counter() - start:.0f} s")
    figures, render_info = [], ""
    standard = standard_poses(poses)
    summaries = {m: summarise([r for r in recs if r["pose"] in standard])
                 for m, recs in records.items()}
    if not args.no_figures:
        figures, render_info = make_figures(out_dir, verts, faces, records, figure, figure_pair,
                                            summaries, names, pose_names, poses, args.quick, log)
    write_report(os.path.join(out_dir, "results.md"), records, timing, names, pose_names,
                 subjects, poses, verts.shape[2], len(faces), figures, args, render_info,
                 driver_check)
    log("")
    log(f"standard protocol, poses {standard}, {summaries['lie']['n']} transfers per method; "
        "errors in mm")
    log(f"{'method':44s} {'mean':>7s} {'median':>7s} {'max':>7s} {'paper':>8s} {'normal':>7s} "
        f"{'flip':>5s} {'ms':>6s}")
    for m, s in summaries.items():
        log(f"{LABELS[m]:44s} {s['mean']:7.2f} {s['median']:7.2f} {s['max']:7.1f} "
            f"{s['paper']:8.4g} {s['normal']:7.2f} {s['flipped_total']:5d} "
            f"{s['seconds'] * 1e3:6.0f}")
    log(f"wrote {os.path.join(out_dir, 'results.md')}")
    # Across topologies: its own script and page (the peer's rows need LIEDT_PEER_CHECKOUT/_PYTHON).
    cross_topology_eval.main(["--quick"] if args.quick else ["--write", "--out", out_dir])
    return 0


if __name__ == "__main__":
    sys.exit(main())
