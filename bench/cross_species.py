"""Cross-species transfer on Sumner & Popovic's own meshes: the cat's poses onto the lion.

The meshes are Sumner & Popovic's published data (cat 7,207 vertices, lion 5,000: two species,
two topologies), with the cat-lion marker pairs the public Python port of their method ships
(mickare/Deformation-Transfer-for-Triangle-Meshes, ``models/highpoly``). Their licences are not
the project's: the meshes, and any figure of them, stay outside the repository (``--figure``
writes where it is told; the default folder ``out/`` is ignored by git).

There is no ground truth across species. What is measured: the correspondence (seconds, fit
residual), per pose the distance of liedt's lion to the lion Sumner & Popovic published for the
same cat pose (``lion-0q.obj``, their method's own result: agreement with the original, not
accuracy), and the locally inverted (creased) triangles of each result.

    .venv-bpy45/bin/python bench/cross_species.py --data DIR --markers FILE
    .venv-bpy45/bin/python bench/cross_species.py --data DIR --markers FILE --figure out/x.png

``DIR`` holds ``cat-poses/`` and ``lion-poses/`` (Sumner's archives unpacked); ``FILE`` is
``markers-cat-lion.yml``. ``--write`` puts the table into docs/cross-species.md. ``--smoke`` (the
test suite's run) writes two Anny bodies in that layout into a temporary folder and measures
them: the low-res subject 0 as the cat, subject 1 on the subdivided mesh as the lion, two poses.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "tools"))

from machine import describe

from liedt_addon.core import CorrespondenceError, CrossTopologyTransfer, correspond, metrics

POSES = range(1, 10)
FIGURE_POSES = (2, 5, 8)
SMOKE_POSES = range(1, 3)


def read_obj(path):
    """(vertices (V, 3) float64, triangles (N, 3) int64) of an OBJ file; polygons fan-split."""
    verts, faces = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                corner = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                corner = [c - 1 if c > 0 else len(verts) + c for c in corner]
                faces += [[corner[0], corner[i], corner[i + 1]] for i in range(1, len(corner) - 1)]
    return np.asarray(verts, np.float64), np.asarray(faces, np.int64)


def read_markers(path):
    """(M, 2) (source vertex, target vertex) pairs from the port's YAML (``- "s:t"`` lines)."""
    pairs = re.findall(r'^\s*-\s*"(\d+):(\d+)"', Path(path).read_text(), flags=re.MULTILINE)
    return np.asarray(pairs, np.int64)


def load(data, poses=POSES):
    data = Path(data)
    cat_rest, cat_faces = read_obj(data / "cat-poses" / "cat-reference.obj")
    lion_rest, lion_faces = read_obj(data / "lion-poses" / "lion-reference.obj")
    cats = np.stack([read_obj(data / "cat-poses" / f"cat-{q:02d}.obj")[0] for q in poses])
    lions = np.stack([read_obj(data / "lion-poses" / f"lion-{q:02d}.obj")[0] for q in poses])
    return cat_rest, cat_faces, cats, lion_rest, lion_faces, lions


def write_obj(path, verts, faces):
    with open(path, "w") as fh:
        fh.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in verts)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)


def write_smoke_data(folder):
    """The --smoke case in the layout of Sumner's data; returns (data folder, marker file)."""
    from bench_core import subdivide

    d = np.load(ROOT / "tests" / "data" / "anny_lowres_1229v.npz")
    verts, faces = d["verts"].astype(np.float64), d["faces"].astype(np.int64)
    lion, lion_faces = subdivide(verts[1], faces)
    folder = Path(folder)
    for name, shapes, tris in (("cat", verts[0], faces), ("lion", lion, lion_faces)):
        (folder / f"{name}-poses").mkdir(parents=True)
        write_obj(folder / f"{name}-poses" / f"{name}-reference.obj", shapes[0], tris)
        for q in SMOKE_POSES:
            write_obj(folder / f"{name}-poses" / f"{name}-{q:02d}.obj", shapes[q], tris)
    markers = folder / "markers.yml"
    # The subdivision keeps the original vertices first: vertex i is the same point on both.
    markers.write_text("markers:\n" + "".join(f'  - "{i}:{i}"\n' for i in (0, 400, 800)))
    return folder, markers


def measure(meshes, markers):
    cat_rest, cat_faces, cats, lion_rest, lion_faces, lions = meshes
    diag = float(np.linalg.norm(lion_rest.max(axis=0) - lion_rest.min(axis=0)))
    rows, results = [], {}
    for label, m in ((f"{len(markers)} markers", markers), ("no markers", None)):
        t0 = time.perf_counter()
        try:
            corr = correspond(cat_rest, cat_faces, lion_rest, lion_faces, markers=m)
        except CorrespondenceError as err:
            rows.append({"case": label, "refused": str(err)})
            continue
        seconds = time.perf_counter() - t0
        for method, adaptive in (("lie", False), ("lie", True), ("sumner", False)):
            t = CrossTopologyTransfer(cat_rest, cat_faces, lion_rest, lion_faces, method=method,
                                      adaptive=adaptive, correspondence=corr)
            t(cats[0])
            t0 = time.perf_counter()
            X = t(cats)
            per_pose = (time.perf_counter() - t0) / len(cats)
            method = f"{method}, Joint-Aware" if adaptive else method
            results[label, method] = X
            agreement = [metrics.rigid_error(X[i], lions[i]) / diag for i in range(len(cats))]
            creased = [metrics.locally_inverted_triangles(X[i], lion_rest, lion_faces)
                       for i in range(len(cats))]
            rows.append({"case": label, "method": method, "corr_s": seconds,
                         "residual": corr.residual, "per_pose_ms": 1e3 * per_pose,
                         "agreement": float(np.mean(agreement)),
                         "agreement_max": float(np.max(agreement)),
                         "creased": float(np.mean(creased))})
    published = [metrics.locally_inverted_triangles(lions[i], lion_rest, lion_faces)
                 for i in range(len(cats))]
    return rows, results, float(np.mean(published)), diag


def table(rows, published_creased, diag, poses) -> str:
    lines = [("| markers | method | correspondence (s) | fit residual (% of diagonal) | per pose "
             "(ms) | distance to the published lion (% of diagonal, mean / worst pose) | creased "
             "triangles per pose |"), "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        if "refused" in r:
            lines.append(f"| {r['case']} | refused: {r['refused']} | | | | | |")
            continue
        lines.append(f"| {r['case']} | liedt {r['method']} | {r['corr_s']:.2f} | "
                     f"{100 * r['residual']:.3f} | {r['per_pose_ms']:.0f} | "
                     f"{100 * r['agreement']:.2f} / {100 * r['agreement_max']:.2f} | "
                     f"{r['creased']:.1f} |")
    lines.append(f"| | Sumner & Popovic's published lions | | | | 0 | {published_creased:.1f} |")
    return "\n".join(lines) + (
        f"\n\nThe lion's bounding-box diagonal is {diag:.3g} units; cat poses {poses[0]:02d}-"
        f"{poses[-1]:02d}. Distances "
        "after rigid alignment (`metrics.rigid_error`). Creased: locally inverted triangles "
        "(`metrics.locally_inverted_triangles`) against the lion's rest.")


def z_up(X):
    """Sumner's meshes are Y-up; the renderer lays meshes out Z-up."""
    return np.stack([X[..., 0], -X[..., 2], X[..., 1]], axis=-1)


def figure(meshes, results, path):
    import render  # tools/render.py

    cat_rest, cat_faces, cats, lion_rest, lion_faces, lions = meshes
    ours = next(X for (label, method), X in results.items() if method == "lie")
    columns = ["cat (source, posed)", "liedt Lie (lion)", "Sumner & Popovic's lion"]
    shapes, faces = [], [cat_faces, lion_faces, lion_faces]
    for q in FIGURE_POSES:
        i = q - 1
        # Both species at one height: the lion's scale (the cat is about a third of it).
        s = np.ptp(lion_rest[:, 1]) / np.ptp(cat_rest[:, 1])
        shapes.append([z_up(s * cats[i]), z_up(ours[i]), z_up(lions[i])])
    scale = 1.0 / max(np.ptp(np.concatenate([x for row in shapes for x in row]), axis=0))
    shapes = [[scale * x for x in row] for row in shapes]
    layout = render.grid_layout(shapes, yaw_deg=-35.0)
    scene = render.new_render_scene("liedt_cross_species", resolution=(1500, 1))
    try:
        render.set_shading(scene, "matcap", matcap="pearl.exr")
        for r in range(len(shapes)):
            for c in range(3):
                render.add_mesh(scene, f"cell_{r}_{c}", layout.placed[r][c], faces[c])
        text = 0.05
        label_x, top = render.add_grid_labels(scene, layout, columns,
                                              [f"pose {q:02d}" for q in FIGURE_POSES], text,
                                              0.08, 0.05)
        render.frame_camera(scene, [label_x - 0.4, layout.bounds[0][1]],
                            [layout.bounds[1][0] + 0.05, top + text], margin=0.02,
                            pixel_width=1500)
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        render.render_to_file(scene, path)
    finally:
        render.remove_render_scene(scene)


def write(text):
    doc = ROOT / "docs" / "cross-species.md"
    doc.write_text(
        "# Cross-species transfer: Sumner & Popovic's cat onto their lion\n\n"
        "Generated by `bench/cross_species.py` (its docstring says where the meshes come from; "
        "they are not in the repository, nor is any figure of them). There is no ground truth "
        "across species: the distance column is the agreement with the lions Sumner & Popovic "
        "published for the same cat poses (their method's result), not an error.\n\n"
        f"{text}\n")
    print(f"wrote {doc}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", help="folder with cat-poses/ and lion-poses/")
    ap.add_argument("--markers", help="markers-cat-lion.yml")
    ap.add_argument("--smoke", action="store_true", help="two Anny bodies instead (see above)")
    ap.add_argument("--figure", help="also render a figure to this PNG (outside the repository)")
    ap.add_argument("--write", action="store_true", help="write docs/cross-species.md")
    args = ap.parse_args(argv)
    if args.smoke:
        import tempfile

        with tempfile.TemporaryDirectory() as folder:
            data, marker_file = write_smoke_data(folder)
            meshes, markers = load(data, SMOKE_POSES), read_markers(marker_file)
        poses = SMOKE_POSES
    elif not (args.data and args.markers):
        ap.error("--data and --markers are needed (or --smoke)")
    else:
        poses = POSES
        meshes, markers = load(args.data, poses), read_markers(args.markers)
    print(f"{describe()}; {len(markers)} markers; cat {len(meshes[0])} vertices / "
          f"{len(meshes[1])} triangles, lion {len(meshes[3])} / {len(meshes[4])}", flush=True)
    rows, results, published, diag = measure(meshes, markers)
    text = (f"{describe()}; 1-minute load average after: {os.getloadavg()[0]:.1f}.\n\n"
            + table(rows, published, diag, poses))
    print(text)
    if args.write:
        write(text)
    if args.figure:
        figure(meshes, results, args.figure)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    code = main()
    try:
        from liedt_addon.cli import leave
    except ImportError:
        sys.exit(code)
    leave(code)
