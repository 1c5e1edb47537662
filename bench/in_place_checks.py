# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Targets bound in place (``correspond(..., in_place=True)``, the Blender option Correspondence:
Bind in Place) on meshes that are not in the repository, each posed by an exact ground truth built
without the binding; Blender's Surface Deform (bound at rest, default settings) beside; writes
docs/in-place.md.

- A cage's render mesh: Blender's Subdivision Surface (Catmull-Clark, levels 1 and 2) of the
  low-res Anny body; the same modifier on the posed body is the exact answer. Source: that
  low-res body.
- A shirt: the full-resolution body's triangles between 45% and 75% of its height, pushed 2 cm
  out along the body's vertex normals; the same rule on the posed full body is the exact answer.
  Sources: the low-res body of the same subject, and the full body itself.

Rows: liedt fitted (the default, as another character; "refused" when the fit refuses the pair),
liedt bound in place, Surface Deform; subjects s0 and s3, held-out poses p02, p04, p06, p08.
Error: mean per-vertex distance after rigid alignment (``metrics.rigid_error``).

    .venv-bpy45/bin/python bench/in_place_checks.py            # prints the table
    .venv-bpy45/bin/python bench/in_place_checks.py --write    # docs/in-place.md
    .venv-bpy45/bin/python bench/in_place_checks.py --smoke    # one of each, one pose
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for _path in (str(ROOT), str(Path(__file__).resolve().parent)):
    if _path not in sys.path:
        sys.path.insert(0, _path)

import numpy as np
from cross_topology_eval import SurfaceDeform, checks_main, modified

from liedt_addon.core import CorrespondenceError, CrossTopologyTransfer, correspond, metrics
from liedt_addon.core.closest_point import vertex_normals

POSES = (2, 4, 6, 8)
SUBJECTS = (0, 3)
SUBDIVISION_LEVELS = (1, 2)
SHIRT_BAND = (0.45, 0.75)  # shares of the body's height
SHIRT_OFFSET = 0.02  # metres out along the normals


class Shirt:
    """The shirt rule on a full body's rest: ``on(P)`` builds it on any pose P of that body."""

    def __init__(self, rest, faces):
        z = rest[:, 2]
        low, high = (z.min() + share * np.ptp(z) for share in SHIRT_BAND)
        centre = rest[faces].mean(axis=1)[:, 2]
        kept = faces[(centre > low) & (centre < high)]
        self.used, corners = np.unique(kept, return_inverse=True)
        self.faces, self.body_faces = corners.reshape(kept.shape), faces

    def on(self, P):
        return (P + SHIRT_OFFSET * vertex_normals(P, self.body_faces))[self.used]


def liedt_error(source, sf, target, tf, posed, truths, in_place):
    try:
        corr = correspond(source, sf, target, tf, in_place=in_place)
    except CorrespondenceError:
        return None
    t = CrossTopologyTransfer(source, sf, target, tf, correspondence=corr)
    return float(np.mean([metrics.rigid_error(t(p), g) for p, g in zip(posed, truths)]))


def cases(full, low, smoke=False):
    """(label, source rest, faces, target rest, faces, posed sources, ground truths)."""
    poses = POSES[:1] if smoke else POSES
    subjects = SUBJECTS[:1] if smoke else SUBJECTS
    for s in subjects:
        for level in SUBDIVISION_LEVELS[:1] if smoke else SUBDIVISION_LEVELS:
            settings = [("SUBSURF", {"levels": level})]
            target, tf = modified(low.verts[s, 0], low.faces, settings)
            truths = [modified(low.verts[s, q], low.faces, settings)[0] for q in poses]
            label = (f"Subdivision Surface level {level} of low-res s{s} ({len(target)} "
                     f"vertices), from low-res s{s}")
            yield (label, low.verts[s, 0], low.faces, target, tf,
                   [low.verts[s, q] for q in poses], truths)
    if smoke:  # one subdivision is the smoke run
        return
    for s in subjects:
        shirt = Shirt(full.verts[s, 0], full.faces)
        target = shirt.on(full.verts[s, 0])
        truths = [shirt.on(full.verts[s, q]) for q in poses]
        for name, mesh in (("low-res", low), ("full", full)):
            yield (f"Shirt of full s{s} ({len(target)} vertices, 2 cm out), from {name} s{s}",
                   mesh.verts[s, 0], mesh.faces, target, shirt.faces,
                   [mesh.verts[s, q] for q in poses], truths)


def _mm(value):
    return "refused" if value is None else f"{1e3 * value:.3f}"


def row(label, src, sf, tgt, tf, posed, truths):
    fitted = liedt_error(src, sf, tgt, tf, posed, truths, in_place=False)
    in_place = liedt_error(src, sf, tgt, tf, posed, truths, in_place=True)
    sd = SurfaceDeform.mean_error(src, sf, tgt, tf, posed, truths)
    return f"| {label} | {_mm(fitted)} | {_mm(in_place)} | {_mm(sd)} |"


def main():
    return checks_main(
        __doc__, "in-place.md", "Targets bound in place: checks on meshes not in the repository",
        "What binding in place is: [cross-topology.md](cross-topology.md).",
        "one subdivision, one pose (the test suite's run)",
        ["| target, source | liedt fitted (mm) | liedt bound in place (mm) | Surface Deform (mm) |",
         "|---|---:|---:|---:|"], cases, row)


if __name__ == "__main__":
    from liedt_addon.cli import leave

    leave(main())
