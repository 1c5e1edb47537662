# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""One surface at two resolutions, checked on meshes that are not in the repository: Blender's
Decimate (collapse) of the full Anny body s0 and Blender's Subdivision Surface (Catmull-Clark)
of the low-res body, each posed by an exact ground truth; writes docs/same-surface.md.

- Decimate: each decimated vertex is embedded in the full rest body (``cross_topology_eval.
  Embedding``: nearest surface point plus the offset in that triangle's frame) and read on the
  full body's poses. Sources: the full body itself and the low-res body of the same subject.
  From the full body this truth is what Surface Deform computes (a binding to the same mesh),
  so those rows favour it by construction; the low-res rows do not.
- Subdivision: the same modifier on the posed low-res body is the exact answer (the subdivided
  vertices are fixed combinations of the cage's). Source: that low-res body.

Rows: liedt as it runs (``correspondence.same_surface`` decides), liedt with the one-surface
check switched off (the fitted path), liedt with ``sampling="frames"`` (the binding read by the
frames of the nearest source triangles), Blender's Surface Deform (bound at rest, default
settings); held-out poses p02, p04, p06, p08. Error: mean per-vertex distance after rigid
alignment (``metrics.rigid_error``).

    .venv-bpy45/bin/python bench/same_surface_checks.py            # prints the table
    .venv-bpy45/bin/python bench/same_surface_checks.py --write    # docs/same-surface.md
    .venv-bpy45/bin/python bench/same_surface_checks.py --smoke    # one of each, one pose
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for _path in (str(ROOT), str(Path(__file__).resolve().parent)):
    if _path not in sys.path:
        sys.path.insert(0, _path)

import numpy as np
from cross_topology_eval import Embedding, SurfaceDeform, checks_main, modified

from liedt_addon.core import CrossTopologyTransfer, metrics, same_surface

POSES = (2, 4, 6, 8)
DECIMATIONS = (0.5, 0.2, 0.1, 0.05)
SUBDIVISION_LEVELS = (1, 2)
SUBDIVIDED_SUBJECTS = (0, 3)


def liedt_error(source, sf, target, tf, posed, truths, one_surface=True, sampling="binding"):
    """(mean error over the poses, whether the pair was taken as one surface)."""
    real = same_surface.refined
    if not one_surface:
        same_surface.refined = lambda *args, **kwargs: None
    try:
        t = CrossTopologyTransfer(source, sf, target, tf, sampling=sampling)
    finally:
        same_surface.refined = real
    errors = [metrics.rigid_error(t(p), truth) for p, truth in zip(posed, truths)]
    return float(np.mean(errors)), t.correspondence.same_surface


def cases(full, low, smoke=False):
    """(label, source rest, faces, target rest, faces, posed sources, ground truths)."""
    fv, ff, lv, lf = full.verts, full.faces, low.verts, low.faces
    poses = POSES[:1] if smoke else POSES
    for ratio in DECIMATIONS[:1] if smoke else DECIMATIONS:
        target, tf = modified(fv[0, 0], ff, [("DECIMATE", {"ratio": ratio})])
        embedding = Embedding(target, fv[0, 0], ff)
        truths = [embedding.read(fv[0, q]) for q in poses]
        for name, sv, sf in (("full", fv, ff), ("low-res", lv, lf)):
            yield (f"Decimate {ratio:.0%} of full s0 ({len(target)} vertices), from {name} s0",
                   sv[0, 0], sf, target, tf, [sv[0, q] for q in poses], truths)
    for s in SUBDIVIDED_SUBJECTS[:1] if smoke else SUBDIVIDED_SUBJECTS:
        for level in SUBDIVISION_LEVELS[:1] if smoke else SUBDIVISION_LEVELS:
            settings = [("SUBSURF", {"levels": level})]
            target, tf = modified(lv[s, 0], lf, settings)
            truths = [modified(lv[s, q], lf, settings)[0] for q in poses]
            yield ((f"Subdivision Surface level {level} of low-res s{s} ({len(target)} vertices), "
                   f"from low-res s{s}"), lv[s, 0], lf, target, tf, [lv[s, q] for q in poses],
                   truths)


def row(label, src, sf, tgt, tf, posed, truths):
    error, same = liedt_error(src, sf, tgt, tf, posed, truths)
    fitted, _ = liedt_error(src, sf, tgt, tf, posed, truths, one_surface=False)
    frames, _ = liedt_error(src, sf, tgt, tf, posed, truths, sampling="frames")
    sd = SurfaceDeform.mean_error(src, sf, tgt, tf, posed, truths)
    return (f"| {label} | {'yes' if same else 'no'} | {1e3 * error:.3f} | {1e3 * fitted:.3f} | "
            f"{1e3 * frames:.3f} | {1e3 * sd:.3f} |")


def main():
    return checks_main(
        __doc__, "same-surface.md",
        "One surface at two resolutions: checks on meshes not in the repository",
        "What the check is and how it was chosen: [cross-topology.md](cross-topology.md), step 1.",
        "one decimation, one subdivision, one pose (the test suite's run)",
        [("| target, source | one surface | liedt (mm) | liedt, fitted (mm) | "
          'liedt, sampling="frames" (mm) | Surface Deform (mm) |'),
         "|---|:---:|---:|---:|---:|---:|"], cases, row)


if __name__ == "__main__":
    from liedt_addon.cli import leave

    leave(main())
