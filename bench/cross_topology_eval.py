# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Across topologies: liedt's correspondence transfer against Blender's Surface Deform and the
public peer, in one run, on the same pairs, with the same error measure.

Data: the repository's Anny bodies at two resolutions of different topology (tests/data: 13,718
and 1,229 vertices, 5 subjects x 9 poses, exact ground truth). Subject A's rest -> pose q is
transferred onto subject B's rest at another resolution (or onto a voxel remesh of B's full
body); the exact answer is B at pose q. Poses p01, p03, p05, p07 are the engine's tuning part;
this script reports the held-out poses p02, p04, p06, p08 only. Error: mean per-vertex distance
after rigid (Kabsch) alignment, ``liedt_addon.core.metrics``.

    .venv-bpy45/bin/python bench/cross_topology_eval.py --write    # docs/cross-topology-results.md
    .venv-bpy45/bin/python bench/cross_topology_eval.py --quick    # one pair, one pose; prints
    ... --peer /work/peer/src --peer-python /work/peer/venv/bin/python  # adds the peer's rows

The peer (github mickare/Deformation-Transfer-for-Triangle-Meshes) runs in its own venv through
bench/cross_topology_peer.py; its code is never part of this repository. Without ``--peer`` (or
the LIEDT_PEER_CHECKOUT / LIEDT_PEER_PYTHON variables) its rows are left out and the report says so.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _path in (os.path.join(ROOT, "bench"), os.path.join(ROOT, "tools"), ROOT):
    if _path not in sys.path:
        sys.path.insert(0, _path)

import bpy
import numpy as np
from cross_topology_core import (  # bench/cross_topology_core.py
    farthest_points,
    pelvis_vertices,
    placed_markers,
)
from machine import describe as describe_machine  # bench/machine.py
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from liedt_addon.blender import mesh_io
from liedt_addon.core import Transfer, metrics, threads

HELD_OUT = (2, 4, 6, 8)
TUNING = (1, 3, 5, 7)
VARIANTS = (("lie", False), ("lie", True), ("sumner", False), ("sumner", True))
VARIANT_LABELS = {("lie", False): "Lie", ("lie", True): "Lie, Joint-Aware",
                  ("sumner", False): "Sumner", ("sumner", True): "Sumner, Joint-Aware"}
N_MARKERS = 32
MARKER_CASES = ("low_to_full", "full_to_low")  # where the marker-based peer runs
# Markers a rigger places on the pelvis by hand (cross_topology_core.pelvis_vertices, each 1-2 cm
# off its place), on every case across subjects.
N_PELVIS, PELVIS_JITTER = 6, 0.02
PELVIS_CASES = ("low_to_full", "full_to_low", "low_to_remesh", "full_to_remesh")
VOXEL_SIZE = 0.012  # metres: 17k-25k vertices on the five Anny bodies
FULL_FILE = os.path.join(ROOT, "tests", "data", "anny_full_13718v.npz")
LOW_FILE = os.path.join(ROOT, "tests", "data", "anny_lowres_1229v.npz")
DOC_NAME = "cross-topology-results.md"
FIGURE_NAME = "cross_topology.png"


def log(msg=""):
    print(msg, flush=True)


def load_average():
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


# -- data ----------------------------------------------------------------------------------------

class Meshes:
    """One resolution of the Anny data: verts (subjects, poses, V, 3) float64, faces (N, 3)."""

    def __init__(self, path, label):
        data = np.load(path)
        self.label = label
        self.verts = data["verts"].astype(np.float64)
        self.faces = data["faces"].astype(np.int64)
        self.subjects = [str(s) for s in data["subjects"]]
        self.poses = [str(p) for p in data["poses"]]
        self.component = data.get("component_label")
        body = data.get("body_vertex_ids")
        self.body_vertices = np.arange(self.verts.shape[2]) if body is None else body


class Embedding:
    """Each vertex of another mesh placed on the full-resolution rest body: nearest surface point
    (triangle, barycentric coordinates) plus the vertex's offset from it in that triangle's
    orthonormal frame (edge, in-plane normal, normal). Read on the rest body it gives the vertices
    back exactly; read on a posed body, the ground truth (the offset turns with its triangle)."""

    def __init__(self, points, rest, faces):
        from mathutils.bvhtree import BVHTree

        tree = BVHTree.FromPolygons(rest.tolist(), faces.tolist(), all_triangles=True)
        tri = np.empty(len(points), np.int64)
        near = np.empty((len(points), 3))
        for i, p in enumerate(points):
            location, _normal, index, _dist = tree.find_nearest(p)
            tri[i], near[i] = index, location
        self.tri, self.faces = tri, faces
        corners = rest[faces[tri]]
        self.bary = _barycentric(near, corners)
        # Offsets through the barycentric point (not BVHTree's float32 location).
        base = np.einsum("ij,ijk->ik", self.bary, corners)
        self.offset = np.einsum("ijk,ik->ij", _frames(corners), points - base)
        self.distance = np.linalg.norm(points - base, axis=1)

    def read(self, body):
        corners = body[self.faces[self.tri]]
        return np.einsum("ij,ijk->ik", self.bary, corners) + \
            np.einsum("ijk,ij->ik", _frames(corners), self.offset)


def _frames(corners):
    """(N, 3, 3) rows: unit first edge, unit in-plane normal to it, unit triangle normal."""
    e1 = corners[:, 1] - corners[:, 0]
    n = np.cross(e1, corners[:, 2] - corners[:, 0])
    e1 = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    return np.stack([e1, np.cross(n, e1), n], axis=1)


def _barycentric(p, corners):
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    return np.stack([1.0 - w1 - w2, w1, w2], axis=1)


def component_labels(n_vertices, faces):
    f = np.asarray(faces)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, n_vertices))
    return connected_components(graph, directed=False)[1]


def voxel_remesh(rest, faces, voxel_size):
    """Blender's Remesh modifier (voxel mode) then Triangulate, evaluated headless:
    (V, 3) vertices, (N, 3) triangles."""
    return modified(rest, faces, [("REMESH", {"mode": "VOXEL", "voxel_size": voxel_size})])


def modified(rest, faces, modifiers):
    """The mesh ``rest``/``faces`` through Blender's modifiers (``[(type, {setting: value})]``)
    then Triangulate, evaluated headless: (V, 3) vertices, (N, 3) triangles."""
    obj = mesh_io.new_mesh_object("liedt_modified_input", rest, faces)
    try:
        for kind, settings in modifiers:
            modifier = obj.modifiers.new(kind.lower(), kind)
            for name, value in settings.items():
                setattr(modifier, name, value)
        obj.modifiers.new("triangulate", "TRIANGULATE")
        depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        try:
            verts = mesh_io.read_positions(mesh)
            tris = np.empty(len(mesh.polygons) * 3, np.int32)
            sizes = np.empty(len(mesh.polygons), np.int32)
            mesh.polygons.foreach_get("loop_total", sizes)
            if not (sizes == 3).all():
                raise RuntimeError("Triangulate left polygons that are not triangles")
            mesh.polygons.foreach_get("vertices", tris)
        finally:
            evaluated.to_mesh_clear()
    finally:
        data = obj.data
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(data)
    return np.asarray(verts, np.float64), tris.reshape(-1, 3).astype(np.int64)


class RemeshTarget:
    """Subject b's full rest body voxel-remeshed, with the embedding that gives its ground truth."""

    def __init__(self, full, b, voxel_size):
        self.rest, self.faces = voxel_remesh(full.verts[b, 0], full.faces, voxel_size)
        self.embedding = Embedding(self.rest, full.verts[b, 0], full.faces)
        sizes = np.bincount(component_labels(len(self.rest), self.faces))
        self.components = len(sizes)
        self.island_sizes = sorted(int(s) for s in sizes if s < sizes.max())
        # Which of the full body's pieces the remeshed surface lies on: the body, the mouth piece
        # or the eyes (README: labels by size, the body the largest, the mouth piece next).
        pieces = np.argsort(-np.bincount(full.component)) if full.component is not None else [0]
        labels = full.component[full.faces[self.embedding.tri, 0]] \
            if full.component is not None else np.zeros(len(self.rest), np.int64)
        self.on_mouth = int((labels == pieces[1]).sum()) if len(pieces) > 1 else 0
        self.on_eyes = int(np.isin(labels, pieces[2:]).sum())
        self.max_offset = float(self.embedding.distance.max())
        back = self.embedding.read(full.verts[b, 0])
        self.rest_gap = float(np.abs(back - self.rest).max())


# -- markers for the peer --------------------------------------------------------------------------

def peer_markers(src, tgt, a):
    """32 marker pairs (source vertex, target vertex): well-spread vertices of source subject a's
    body (not the eyes or mouth piece), each paired with the nearest vertex of the same subject's
    rest at the target's resolution; indices name the same places on every subject."""
    body = src.body_vertices
    picked = body[farthest_points(src.verts[a, 0, body], N_MARKERS)]
    _, nearest = cKDTree(tgt.verts[a, 0]).query(src.verts[a, 0, picked])
    return np.stack([picked, nearest], axis=1).astype(np.int64)


# -- Blender's Surface Deform, headless ------------------------------------------------------------

class SurfaceDeform:
    """Surface Deform as a user runs it: the target bound to the source at rest, then the source
    moved to each pose and the evaluated target read (default modifier settings)."""

    def __init__(self, source_rest, source_faces, target_rest, target_faces):
        self.source_rest = source_rest
        self.source = mesh_io.new_mesh_object("liedt_sd_source", source_rest, source_faces)
        self.target = mesh_io.new_mesh_object("liedt_sd_target", target_rest, target_faces)
        self.modifier = self.target.modifiers.new("surface_deform", "SURFACE_DEFORM")
        self.modifier.target = self.source
        view_layer = bpy.context.view_layer
        view_layer.objects.active = self.target
        start = time.perf_counter()
        with bpy.context.temp_override(object=self.target, active_object=self.target):
            status = bpy.ops.object.surfacedeform_bind(modifier=self.modifier.name)
        bpy.context.evaluated_depsgraph_get()  # the bind happens on evaluation
        self.bind_seconds = time.perf_counter() - start
        if status != {"FINISHED"} or not self.modifier.is_bound:
            self.close()
            raise RuntimeError(f"Surface Deform did not bind ({status})")

    def __call__(self, source_posed):
        mesh_io.write_positions(self.source.data, source_posed)
        self.source.data.update()
        depsgraph = bpy.context.evaluated_depsgraph_get()
        depsgraph.update()
        return np.asarray(mesh_io.read_positions(self.target.evaluated_get(depsgraph).data),
                          np.float64)

    def close(self):
        for obj in (self.target, self.source):
            data = obj.data
            bpy.data.objects.remove(obj)
            bpy.data.meshes.remove(data)

    @classmethod
    def mean_error(cls, source_rest, source_faces, target_rest, target_faces, posed, truths):
        """Surface Deform's mean ``metrics.rigid_error`` over the poses against their truths."""
        sd = cls(source_rest, source_faces, target_rest, target_faces)
        try:
            return float(np.mean([metrics.rigid_error(sd(p), truth)
                                  for p, truth in zip(posed, truths)]))
        finally:
            sd.close()


def write_checks_page(path, title, link, docstring, machine, seconds, table):
    """A generated page of checks: its title, where the method is described (``link``), the
    bench's docstring between its first paragraph and its commands, the machine, the table."""
    path.write_text(
        f"# {title}\n\nWritten by `bench/{Path(sys.argv[0]).name}`; do not edit by hand. "
        f"{link}\n\n"
        + docstring.split("\n\n", 1)[1].split("\n\n    .venv")[0].strip() + "\n\n"
        f"Machine: {machine}; run took {seconds:.0f} s (1-minute load average "
        f"{os.getloadavg()[0]:.1f} at the end).\n\n" + table + "\n")
    print(f"wrote {path}")


def checks_main(docstring, page, title, link, smoke_help, header, cases, row):
    """The command line of a checks bench (``same_surface_checks``, ``in_place_checks``):
    ``--write`` docs/``page``, ``--smoke`` (``smoke_help``); the Anny meshes loaded, one table
    row ``row(*case)`` per case of ``cases(full, low, smoke)`` printed as it is measured, under
    the ``header`` rows; the table printed, or written with :func:`write_checks_page`."""
    parser = argparse.ArgumentParser(description=docstring.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write docs/{page}")
    parser.add_argument("--smoke", action="store_true", help=smoke_help)
    args = parser.parse_args()
    if args.smoke and args.write:
        parser.error("--smoke does not write the page")
    data = Path(ROOT) / "tests" / "data"
    full = Meshes(data / "anny_full_13718v.npz", "full")
    low = Meshes(data / "anny_lowres_1229v.npz", "low")
    machine, start = describe_machine(), time.perf_counter()
    rows = list(header)
    for case in cases(full, low, args.smoke):
        rows.append(row(*case))
        print(rows[-1], flush=True)
    table = "\n".join(rows)
    if not args.write:
        print(table)
        return 0
    write_checks_page(Path(ROOT) / "docs" / page, title, link, docstring, machine,
                      time.perf_counter() - start, table)
    return 0


# -- the run ---------------------------------------------------------------------------------------

class Row:
    """One method's transfers in one case: per-transfer mean errors and times."""

    def __init__(self, label, kind, reference=None):
        self.label, self.kind, self.reference = label, kind, reference
        self.errors = {}  # (a, b, q) -> mean error (m)
        self.max_vertex = 0.0
        self.correspondence, self.setup, self.per_pose = [], [], []
        self.notes = []

    def add(self, key, X, truth):
        err = metrics.per_vertex_rigid_error(X, truth)
        if not np.isfinite(err).all():
            raise RuntimeError(f"{self.label}: non-finite result for {key}")
        self.errors[key] = float(err.mean())
        self.max_vertex = max(self.max_vertex, float(err.max()))
        return err

    def mean(self, keys=None):
        keys = self.errors if keys is None else keys
        return float(np.mean([self.errors[k] for k in keys]))


class Case:
    def __init__(self, key, title, source, target, pairs, reference_kind, variants):
        self.key, self.title, self.variants = key, title, variants
        self.source, self.target = source, target  # "full", "low", "remesh"
        self.pairs, self.reference_kind = pairs, reference_kind
        self.rows = {}


class Evaluation:
    def __init__(self, args):
        self.args = args
        self.full = Meshes(FULL_FILE, "full")
        self.low = Meshes(LOW_FILE, "low")
        self.subjects = [0, 1] if args.quick else \
            args.subjects or list(range(len(self.full.subjects)))
        self.poses = [4] if args.quick else args.poses or list(HELD_OUT)
        self.variants = VARIANTS[:1] if args.quick else VARIANTS
        self.remesh = {}
        self.references = {}  # (kind, a, b, variant, q) -> (X on the target, seconds)
        self.reference_setup = {}
        self.figure = {}
        self.peer_info = None
        self.started = time.perf_counter()

    # meshes by kind
    def mesh(self, kind):
        return self.full if kind == "full" else self.low

    def rest(self, kind, s):
        if kind == "remesh":
            return self.remesh[s].rest
        return (self.full if kind == "full" else self.low).verts[s, 0]

    def faces(self, kind, s):
        if kind == "remesh":
            return self.remesh[s].faces
        return (self.full if kind == "full" else self.low).faces

    def posed(self, kind, s, q):
        return (self.full if kind == "full" else self.low).verts[s, q]

    def truth(self, kind, b, q):
        if kind == "remesh":
            return self.remesh[b].embedding.read(self.full.verts[b, q])
        return self.posed(kind, b, q)

    def cases(self):
        across = [(a, b) for a in self.subjects for b in self.subjects if a != b]
        if self.args.quick:
            return [Case("low_to_full", "Low-res A -> full B (different subjects)", "low", "full",
                         across[:1], "full", self.variants)]
        same = [(a, a) for a in self.subjects]
        # Every option across subjects; the same-subject and remeshed cases with the defaults
        # (what the targets name), which keeps a full run within the hour under load.
        default = VARIANTS[:1]
        cases = [
            Case("low_to_full", "Low-res A -> full B (different subjects)", "low", "full",
                 across, "full", self.variants),
            Case("full_to_low", "Full A -> low-res B (different subjects)", "full", "low",
                 across, "low", self.variants),
            Case("same_low_to_full", "Same subject, low-res -> full", "low", "full", same, None,
                 default),
            Case("same_full_to_low", "Same subject, full -> low-res", "full", "low", same, None,
                 default),
            Case("low_to_remesh", "Low-res A -> voxel-remeshed B", "low", "remesh", across,
                 "remesh", default),
            Case("full_to_remesh", "Full A -> voxel-remeshed B", "full", "remesh", across,
                 "remesh", default),
        ]
        return [c for c in cases if not self.args.cases or c.key in self.args.cases]

    def reference(self, kind, a, b, variant, q):
        """The same-topology transfer (A -> B on one mesh) on the case's target; a remeshed target
        reads the full-resolution transfer through its embedding."""
        key = (kind, a, b, variant, q)
        if key not in self.references:
            mesh = self.low if kind == "low" else self.full
            pair = (kind, a, b, variant)
            if pair not in self.reference_setup:
                start = time.perf_counter()
                solver = Transfer(mesh.verts[a, 0], mesh.verts[b, 0], mesh.faces,
                                  method=variant[0], adaptive=variant[1])
                self.reference_setup[pair] = (solver, time.perf_counter() - start)
            solver = self.reference_setup[pair][0]
            start = time.perf_counter()
            X = solver(mesh.verts[a, q])
            seconds = time.perf_counter() - start
            if kind == "remesh":
                X = self.remesh[b].embedding.read(X)
            self.references[key] = (X, seconds)
        return self.references[key]

    def run(self, after_case=None):
        """All cases; ``after_case(done, pending)`` is called as each case ends."""
        args = self.args
        if any(c.target == "remesh" for c in self.cases()):
            for b in self.subjects:
                start = time.perf_counter()
                self.remesh[b] = RemeshTarget(self.full, b, args.voxel_size)
                r = self.remesh[b]
                log(f"remesh {self.full.subjects[b]}: {len(r.rest)} vertices, {len(r.faces)} "
                    f"triangles, {r.components} component(s) (islands {r.island_sizes}), "
                    f"{r.on_eyes} vertices on eye triangles, {r.on_mouth} on the mouth piece's, "
                    f"max offset {r.max_offset * 1e3:.2f} mm, "
                    f"{time.perf_counter() - start:.1f} s")
        cases = self.cases()
        for i, case in enumerate(cases):
            log(f"\n{case.title}: {len(case.pairs)} pairs x {len(self.poses)} poses")
            if "liedt" in args.rows:
                self.run_liedt(case)
            if "surface_deform" in args.rows:
                self.run_surface_deform(case)
            if case.reference_kind and "reference" in args.rows:
                self.run_reference(case)
            if after_case is not None:
                after_case(cases[:i + 1], cases[i + 1:])
        if args.peer and "peer" in args.rows:
            self.run_peer([c for c in cases if c.key in MARKER_CASES])
        return cases

    def run_liedt(self, case):
        try:
            from liedt_addon.core import CrossTopologyTransfer, correspond
        except ImportError as err:
            raise SystemExit(f"this checkout's engine has no cross-topology transfer ({err}); "
                             "run with --rows surface_deform,reference,peer to leave liedt out")
        rows = {v: case.rows.setdefault(f"liedt_{v[0]}_{int(v[1])}", Row(
            f"liedt {VARIANT_LABELS[v]}", "liedt", reference=f"reference_{v[0]}_{int(v[1])}"))
            for v in case.variants}
        for a, b in case.pairs:
            src_rest, src_faces = self.rest(case.source, a), self.faces(case.source, a)
            tgt_rest, tgt_faces = self.rest(case.target, b), self.faces(case.target, b)
            start = time.perf_counter()
            corr = correspond(src_rest, src_faces, tgt_rest, tgt_faces)
            corr_seconds = time.perf_counter() - start
            covered = uncovered_triangles(corr)
            for v, row in rows.items():
                row.correspondence.append(corr_seconds)
                row.notes.append((getattr(corr, "residual", float("nan")), covered))
                start = time.perf_counter()
                solver = CrossTopologyTransfer(src_rest, src_faces, tgt_rest, tgt_faces,
                                               method=v[0], adaptive=v[1], correspondence=corr)
                row.setup.append(time.perf_counter() - start)
                for q in self.poses:
                    start = time.perf_counter()
                    X = solver(self.posed(case.source, a, q))
                    row.per_pose.append(time.perf_counter() - start)
                    err = row.add((a, b, q), X, self.truth(case.target, b, q))
                    if case.key == "low_to_full" and v == VARIANTS[0]:
                        self.figure[("liedt", a, b, q)] = (X, err)
            log(f"  liedt {self.name(a)}->{self.name(b)}: correspondence {corr_seconds:.2f} s; "
                + ", ".join(f"{VARIANT_LABELS[v]} {row.mean(self.keys(a, b)) * 1e3:.2f} mm"
                            for v, row in rows.items()))
            if case.key in MARKER_CASES and not self.args.quick:
                # The peer's 32 markers, default options: like with like beside the peer.
                self.run_liedt_markers(case, a, b, "liedt_markers",
                                       f"liedt Lie, the peer's {N_MARKERS} markers",
                                       peer_markers(self.mesh(case.source),
                                                    self.mesh(case.target), a))
            if case.key in PELVIS_CASES and not self.args.quick:
                self.run_liedt_markers(case, a, b, "liedt_pelvis",
                                       f"liedt Lie, {N_PELVIS} markers on the pelvis placed by "
                                       "hand (1-2 cm off)", self.pelvis_markers(case, a, b))

    def pelvis_markers(self, case, a, b):
        """A rigger's few markers on the pelvis: subject a's pelvis vertices at the source's
        resolution, each paired with a target vertex 1-2 cm from where that vertex truly is on
        subject b (b's own vertex at the source's resolution, on its surface to 1-2 mm)."""
        src = self.mesh(case.source)
        picked = pelvis_vertices(src.verts[a, 0], src.body_vertices, N_PELVIS)
        placed = placed_markers(src.verts[b, 0, picked], self.rest(case.target, b),
                                PELVIS_JITTER, 7 * a + b)
        return np.stack([picked, placed], axis=1)

    def run_liedt_markers(self, case, a, b, key, label, markers):
        """liedt with these markers, default options, as row ``key``."""
        from liedt_addon.core import CrossTopologyTransfer, correspond

        row = case.rows.setdefault(key, Row(label, "liedt", reference="reference_lie_0"))
        src = self.mesh(case.source)
        src_rest, tgt_rest = src.verts[a, 0], self.rest(case.target, b)
        tgt_faces = self.faces(case.target, b)
        start = time.perf_counter()
        corr = correspond(src_rest, src.faces, tgt_rest, tgt_faces, markers=markers)
        row.correspondence.append(time.perf_counter() - start)
        row.notes.append((getattr(corr, "residual", float("nan")), uncovered_triangles(corr)))
        start = time.perf_counter()
        solver = CrossTopologyTransfer(src_rest, src.faces, tgt_rest, tgt_faces,
                                       correspondence=corr)
        row.setup.append(time.perf_counter() - start)
        for q in self.poses:
            start = time.perf_counter()
            X = solver(src.verts[a, q])
            row.per_pose.append(time.perf_counter() - start)
            row.add((a, b, q), X, self.truth(case.target, b, q))

    def run_surface_deform(self, case):
        row = case.rows.setdefault("surface_deform", Row("Blender Surface Deform", "blender"))
        for a, b in case.pairs:
            modifier = SurfaceDeform(self.rest(case.source, a), self.faces(case.source, a),
                                     self.rest(case.target, b), self.faces(case.target, b))
            try:
                row.setup.append(modifier.bind_seconds)
                for q in self.poses:
                    start = time.perf_counter()
                    X = modifier(self.posed(case.source, a, q))
                    row.per_pose.append(time.perf_counter() - start)
                    err = row.add((a, b, q), X, self.truth(case.target, b, q))
                    if case.key == "low_to_full":
                        self.figure[("surface_deform", a, b, q)] = (X, err)
            finally:
                modifier.close()
            log(f"  Surface Deform {self.name(a)}->{self.name(b)}: "
                f"{row.mean(self.keys(a, b)) * 1e3:.2f} mm")

    def run_reference(self, case):
        kind = case.reference_kind
        where = {"full": "full -> full", "low": "low-res -> low-res",
                 "remesh": "full -> full, read through the embedding"}[kind]
        for v in case.variants:
            row = case.rows.setdefault(f"reference_{v[0]}_{int(v[1])}", Row(
                f"same topology ({where}), liedt {VARIANT_LABELS[v]}", "reference"))
            for a, b in case.pairs:
                for q in self.poses:
                    X, seconds = self.reference(kind, a, b, v, q)
                    row.per_pose.append(seconds)
                    row.add((a, b, q), X, self.truth(case.target, b, q))
                row.setup.append(self.reference_setup[(kind, a, b, v)][1])
            log(f"  {row.label}: {row.mean() * 1e3:.2f} mm")

    def run_peer(self, cases):
        """All the peer's transfers in one subprocess of its own venv
        (bench/cross_topology_peer.py)."""
        jobs, where = {}, []
        for case in cases:
            src, tgt = self.mesh(case.source), self.mesh(case.target)
            for a, b in case.pairs:
                i = len(where)
                jobs.update({f"{i}_source_rest": src.verts[a, 0], f"{i}_source_faces": src.faces,
                             f"{i}_target_rest": tgt.verts[b, 0], f"{i}_target_faces": tgt.faces,
                             f"{i}_markers": peer_markers(src, tgt, a),
                             f"{i}_poses": src.verts[a, list(self.poses)]})
                where.append((case, a, b))
        jobs["n_jobs"] = np.array(len(where))
        digest = hashlib.sha256()
        for k in sorted(jobs):
            digest.update(k.encode())
            digest.update(np.ascontiguousarray(jobs[k]).tobytes())
        cache = os.path.join(ROOT, "out", "cross_topology", f"peer-{digest.hexdigest()[:16]}.npz")
        if self.args.peer_reuse and not os.path.exists(cache) and self.args.peer_wait > 0:
            log(f"\npeer: waiting up to {self.args.peer_wait:.0f} s for {cache} (a peer run of "
                "the same jobs in progress)")
            deadline = self.started + self.args.peer_wait
            while not os.path.exists(cache) and time.perf_counter() < deadline:
                time.sleep(10)
            time.sleep(2)  # the runner writes the file once, at its end
            if not os.path.exists(cache):
                log("peer: its results did not arrive in time; its rows are left out")
                return
        if not (self.args.peer_reuse and os.path.exists(cache)):
            os.makedirs(os.path.dirname(cache), exist_ok=True)
            with tempfile.TemporaryDirectory(prefix="liedt_peer_") as scratch:
                job_path = os.path.join(scratch, "job.npz")
                np.savez(job_path, **jobs)
                log(f"\npeer: {len(where)} correspondences in {self.args.peer_python}")
                subprocess.run([self.args.peer_python,
                                os.path.join(ROOT, "bench", "cross_topology_peer.py"),
                                self.args.peer, job_path, cache], check=True)
            reused = False
        else:
            reused = True
            log(f"\npeer: results reused from {os.path.relpath(cache, ROOT)}")
        res = np.load(cache)
        self.peer_info = {"load": float(res["load_average"][0]), "reused": reused,
                          "cache": os.path.relpath(cache, ROOT)}
        for i, (case, a, b) in enumerate(where):
            for variant, label in (("published", "peer as published (32 markers)"),
                                   ("fixed", "peer, radius fixed (32 markers)")):
                row = case.rows.setdefault(f"peer_{variant}", Row(label, "peer"))
                row.correspondence.append(float(res[f"{i}_correspondence_seconds"]) + (
                    float(res[f"{i}_fixed_match_seconds"]) if variant == "fixed" else 0.0))
                row.setup.append(float(res[f"{i}_{variant}_setup_seconds"]))
                row.per_pose += list(res[f"{i}_{variant}_pose_seconds"])
                row.notes.append(int(res[f"{i}_{variant}_unmatched"]))
                for k, q in enumerate(self.poses):
                    row.add((a, b, q), res[f"{i}_{variant}_poses"][k],
                            self.truth(case.target, b, q))
        for case in cases:
            for variant in ("published", "fixed"):
                row = case.rows[f"peer_{variant}"]
                log(f"  {case.key} {row.label}: {row.mean() * 1e3:.2f} mm")

    def name(self, s):
        return self.full.subjects[s]

    def keys(self, a, b):
        return [(a, b, q) for q in self.poses]


def uncovered_triangles(corr):
    """Target triangles the correspondence gives no source place (None: it does not say)."""
    triangle_map = getattr(corr, "triangle_map", None)
    if triangle_map is None:
        return None
    return int((np.diff(triangle_map.tocsr().indptr) == 0).sum())


# -- report ----------------------------------------------------------------------------------------

def _median(values, scale=1.0, fmt="{:.2f}"):
    return fmt.format(np.median(values) * scale) if len(values) else ""


def table(case):
    """Markdown lines of one case's table."""
    lines = [("| method | mean (mm) | x same topology | worst transfer (mm) | max vertex (mm) "
              "| correspondence (s) | setup (s) | per pose (ms) |"),
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for row in case.rows.values():
        ratio = ""
        ref = case.rows.get(row.reference) if row.reference else None
        if ref is None and row.kind in ("blender", "peer"):
            ref = case.rows.get("reference_lie_0")  # compared with the default options
        if ref is not None and row.kind != "reference":
            ratio = f"{row.mean() / ref.mean(list(row.errors)):.2f}"
        worst = max(row.errors.values())
        lines.append(
            f"| {row.label} | {row.mean() * 1e3:.2f} | {ratio} | {worst * 1e3:.1f} | "
            f"{row.max_vertex * 1e3:.0f} | {_median(row.correspondence)} | "
            f"{_median(row.setup, fmt='{:.3f}')} | {_median(row.per_pose, 1e3, '{:.0f}')} |")
    return lines


def liedt_fit(case):
    """One sentence on the correspondences of a case: fit residual and coverage."""
    row = case.rows.get("liedt_lie_0") or next(
        (r for r in case.rows.values() if r.kind == "liedt"), None)
    if row is None or not row.notes:
        return ""
    residuals = np.array([n[0] for n in row.notes]) * 100
    uncovered = [n[1] for n in row.notes]
    text = (f"liedt's correspondences: fit residual {np.nanmedian(residuals):.3f}% of the "
            f"target's bounding-box diagonal (median; at most {np.nanmax(residuals):.3f}%)")
    if all(u is not None for u in uncovered):
        text += (f"; target triangles without a source place: {sum(uncovered)} in all "
                 f"{len(uncovered)} pairs")
    return text


def peer_unmatched(case):
    parts = []
    for key in ("peer_published", "peer_fixed"):
        if key in case.rows:
            n = case.rows[key].notes
            parts.append(f"{case.rows[key].label}: {sum(1 for x in n if x)} of {len(n)} pairs "
                         f"leave target triangles without a match (at most {max(n)})")
    return "; ".join(parts)


def targets(ev, cases):
    """(target, measured, met) lines for the issue's targets that this run measures."""
    by = {c.key: c for c in cases}
    out = []

    def ratio(case, key):
        row, ref = case.rows.get(key), case.rows.get(case.rows[key].reference)
        return row.mean() / ref.mean(list(row.errors))

    if "low_to_full" in by and "liedt_lie_0" in by["low_to_full"].rows \
            and "reference_lie_0" in by["low_to_full"].rows:
        c = by["low_to_full"]
        r = ratio(c, "liedt_lie_0")
        out.append(("low-res -> full, no markers: <= 1.10x same topology", f"{r:.2f}x", r <= 1.10))
        if "surface_deform" in c.rows:
            k = c.rows["surface_deform"].mean() / c.rows["liedt_lie_0"].mean()
            out.append(("low-res -> full: at least 4x better than Surface Deform",
                        f"{k:.1f}x better", k >= 4.0))
        if "liedt_markers" in c.rows:
            mk, lie = c.rows["liedt_markers"].mean(), c.rows["liedt_lie_0"].mean()
            out.append(("low-res -> full: with markers better still",
                        f"{mk * 1e3:.2f} vs {lie * 1e3:.2f} mm without", mk < lie))
        if "peer_published" in c.rows:
            p = c.rows["peer_published"].mean()
            lie = c.rows["liedt_lie_0"].mean()
            out.append(("low-res -> full: better than the peer with 32 markers",
                        f"{lie * 1e3:.2f} vs {p * 1e3:.2f} mm", lie < p))
    if "full_to_low" in by and "liedt_lie_0" in by["full_to_low"].rows \
            and "reference_lie_0" in by["full_to_low"].rows:
        r = ratio(by["full_to_low"], "liedt_lie_0")
        out.append(("full -> low-res: <= 1.2x low-res -> low-res", f"{r:.2f}x", r <= 1.2))
    for key, title in (("same_low_to_full", "same subject, low-res -> full"),
                       ("same_full_to_low", "same subject, full -> low-res")):
        if key in by and "liedt_lie_0" in by[key].rows:
            m = by[key].rows["liedt_lie_0"].mean() * 1e3
            out.append((f"{title}: <= 0.5 mm", f"{m:.2f} mm", m <= 0.5))
    for key in ("low_to_remesh", "full_to_remesh"):
        if key in by and "liedt_lie_0" in by[key].rows and "reference_lie_0" in by[key].rows:
            r = ratio(by[key], "liedt_lie_0")
            out.append((f"{by[key].title}: <= 1.25x same topology through the embedding",
                        f"{r:.2f}x", r <= 1.25))
    for key in ("low_to_full", "low_to_remesh", "full_to_remesh"):
        if key in by and "liedt_lie_0" in by[key].rows:
            t = float(np.median(by[key].rows["liedt_lie_0"].correspondence))
            out.append((f"correspondence, {by[key].title}: <= 2 s", f"{t:.2f} s (median)",
                        t <= 2.0))
    timed = getattr(ev, "pose_times", None)
    if timed is not None:
        # Interleaved call by call (the tables' per-pose column is not: each row is timed in its
        # own loop, and its ratio moved from 1.20x to 1.49x between runs of the same code).
        r = timed["default"] / timed["same"]
        out.append(("per pose <= 1.2x the same-topology path at the same target size (full)",
                    (f"{r:.2f}x ({timed['default']:.1f} against {timed['same']:.1f} ms, "
                     f"medians of {timed['repeats']} interleaved calls)"), r <= 1.2))
    return out


def interleaved_pose_times(repeats=31):
    """Per pose, cross low -> full against the shared mesh at the same target, interleaved
    (bench/cross_topology_core.py's timing: low-res s0 onto full s1)."""
    import cross_topology_core

    times = cross_topology_core.pose_times(cross_topology_core.load(), repeats)
    return {**times, "repeats": repeats}


def print_tables(ev, cases):
    for case in cases:
        log(f"\n{case.title} ({len(case.pairs)} pairs x {len(ev.poses)} poses, errors in mm)")
        for line in table(case):
            log(line)
    for name, measured, met in targets(ev, cases):
        log(f"target {name}: {measured} -> {'met' if met else 'NOT met'}")


def write_report(ev, cases, path, command, start_load, end_load, figure_note, seconds,
                 pending=()):
    names = ev.full.subjects
    n_pairs = len(ev.subjects) * (len(ev.subjects) - 1)
    blas = (f"{threads.BLAS_THREADS} (threadpoolctl)" if threads.CONTROLLED
            else "not controlled (no threadpoolctl)")
    lines = [
        "# Across topologies: liedt against Surface Deform and the public peer",
        "",
        f"Written by `bench/cross_topology_eval.py`; do not edit by hand. Command: `{command}`.",
        "",
        (f"Machine: {describe_machine()}; BLAS threads {blas}, engine work threads "
         f"{threads.work_threads()}; 1-minute load average {start_load:.1f} at start, "
         f"{end_load:.1f} at the end (a shared machine: times are under load); run took "
         f"{seconds / 60:.0f} min."),
        "",
        *([f"**Partial run**: written after {len(cases)} of {len(cases) + len(pending)} cases; "
           "still running then: " + ", ".join(c.title for c in pending) + ".", ""]
          if pending else []),
        "## Protocol",
        "",
        (f"Anny bodies (CC0, `tests/data/`): {ev.full.verts.shape[2]} vertices / "
         f"{len(ev.full.faces)} triangles (four closed components: body, mouth piece, two eyes) "
         f"and {ev.low.verts.shape[2]} / {len(ev.low.faces)} (one closed piece), two "
         f"topologies of the same {len(names)} subjects in the same 9 poses. For subjects A and "
         "B and a pose q, A's rest `p00_rest` -> A at q is transferred onto B's rest at another "
         "resolution; the exact answer is B at q. Held-out poses only: "
         + ", ".join(ev.full.poses[q] for q in ev.poses)
         + " (the engine was tuned on " + ", ".join(ev.full.poses[q] for q in TUNING) + "). "
         f"Different subjects: all {n_pairs} ordered pairs ({n_pairs * len(ev.poses)} transfers "
         f"per row); same subject: the {len(ev.subjects)} subjects "
         f"({len(ev.subjects) * len(ev.poses)} transfers)."),
        "",
        ("Error: per-vertex distance after rigid (Kabsch) alignment of each result to its "
         "ground truth (`liedt_addon.core.metrics.per_vertex_rigid_error`), mean per transfer, "
         "then the mean over the row's transfers; worst transfer: the largest of those means; "
         "max vertex: the largest single vertex distance. x same topology: the row's mean over "
         "the mean of the same-topology liedt transfer with the same options on the same pairs "
         "and poses (Surface Deform and the peer against liedt Lie with default options). "
         "Times are medians: correspondence per pair, setup per pair (liedt: "
         "`CrossTopologyTransfer` given the correspondence; same topology: `Transfer`; Surface "
         "Deform: the bind; peer: building its transfer matrices), per pose one call, each row "
         "in a loop of its own; the per-pose target below is timed apart, the cross-topology and "
         "the shared-mesh calls interleaved (`bench/cross_topology_core.py`'s timing)."),
        "",
        ("liedt: `correspond()` then `CrossTopologyTransfer(..., correspondence=...)`, without "
         "markers, default options except the method and Joint-Aware (`adaptive=True`) as named. "
         f"The row with {N_PELVIS} markers on the pelvis: what a rigger's few markers give "
         "(`cross_topology_core.pelvis_vertices`: farthest points of A's body between 35% and "
         "55% of its height, the hands left out), each paired with a target vertex "
         f"{PELVIS_JITTER * 50:.0f}-{PELVIS_JITTER * 100:.0f} cm from where that vertex truly "
         "is on B, as a hand places it (the nearest vertex where none is that near). "
         "Surface Deform: Blender's modifier with its default settings, the target bound to the "
         "source at rest, then the source moved to the pose and the evaluated target read, "
         f"headless (bpy {bpy.app.version_string})."),
        "",
    ]
    if any(c.target == "remesh" for c in cases):
        counts = [len(ev.remesh[b].rest) for b in ev.subjects]
        tris = [len(ev.remesh[b].faces) for b in ev.subjects]
        islands = [n for b in ev.subjects for n in ev.remesh[b].island_sizes]
        eyes = [ev.remesh[b].on_eyes for b in ev.subjects]
        mouth = [ev.remesh[b].on_mouth for b in ev.subjects]
        lines += [
            (f"Voxel remesh: Blender's Remesh modifier (voxel mode, voxel size "
             f"{ev.args.voxel_size * 1e3:g} mm) then Triangulate, on each subject's full rest "
             f"body: {min(counts)}-{max(counts)} vertices, {min(tris)}-{max(tris)} triangles. "
             "The remesh fills the voxels inside the closed surfaces, so the four pieces do not "
             "survive as pieces: the eyes and the mouth piece are dropped, the remeshed surface "
             f"passing over them ({min(eyes)}-{max(eyes)} remeshed vertices lie nearest to an "
             f"eye triangle, {min(mouth)}-{max(mouth)} to a mouth-piece triangle)"
             + (f"; {len(islands)} islands of {min(islands)}-{max(islands)} vertices split off "
                "the fingertips, which are thinner than the voxels (the targets are therefore "
                "not one piece)" if islands else "") + ". "
             "Ground truth: each remeshed vertex is embedded in B's full rest body (nearest "
             "surface point: triangle and barycentric coordinates, found with mathutils' "
             "BVHTree, plus the vertex's offset from that point in the triangle's orthonormal "
             "frame, which turns with the triangle; offsets at most "
             f"{max(ev.remesh[b].max_offset for b in ev.subjects) * 1e3:.1f} mm) and read on B's "
             "posed full body; read on the rest body it gives the remeshed vertices back to "
             f"{max(ev.remesh[b].rest_gap for b in ev.subjects):.0e} m. The "
             "reference row reads the same-topology full A -> full B result through the same "
             "embedding."),
            "",
        ]
    if ev.peer_info is not None:
        lines += [
            ("Peer: mickare/Deformation-Transfer-for-Triangle-Meshes (Python port of Sumner and "
             "Popovic 2004), commit 5809c92, in its own venv (numpy 1.23, scipy 1.10), run by "
             "`bench/cross_topology_peer.py` on the same pairs and poses. 32 markers per pair: "
             "well-spread vertices of A's body at the source resolution (farthest-point "
             "sampling from the top of the head, eyes and mouth piece left out), each paired "
             "with the nearest vertex of A's own rest at the target resolution (an index that "
             "names the same place on B). **As published** its `match_triangles` passes "
             "`radius` into `get_closest_triangles`' `max_angle` by position, so the normal "
             "test compares angles in radians with a length and the search radius stays "
             'infinite; the row "radius fixed" matches the same inflated source with the '
             "normal test at the function's 90-degree default and the search within the "
             "radius (neighbours the bounded search does not find are dropped; the peer's loop "
             "would index past its arrays with them). Each correspondence runs in a fresh "
             "working directory, so the peer's disk cache never serves a later pair. Its "
             "per-pose solve factorises again for every pose (as published). "
             "1-minute load average at the start of the peer's run (it is not sampled later; "
             f"a long run under load sees more): {ev.peer_info['load']:.1f}"
             + ("; its results were reused from an earlier run of the same jobs "
                f"(`{ev.peer_info['cache']}`)." if ev.peer_info["reused"] else ".")),
            "",
        ]
    else:
        lines += ["The peer's rows are not in this run (no `--peer` checkout given).", ""]
    for case in cases:
        lines += [f"## {case.title}", "",
                  f"{len(case.pairs)} pairs x {len(ev.poses)} poses.", "", *table(case), ""]
        for note in (liedt_fit(case), peer_unmatched(case)):
            if note:
                lines += [note + ".", ""]
    checks = targets(ev, cases)
    if checks:
        lines += ["## Targets", "", "| target | measured | met |", "|---|---:|:---:|"]
        lines += [f"| {n} | {m} | {'yes' if ok else 'no'} |" for n, m, ok in checks]
        lines.append("")
    if figure_note:
        lines += ["## Figure", "", figure_note, "", f"![cross-topology](figures/{FIGURE_NAME})",
                  ""]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        fh.write("\n".join(lines))


# -- figure ----------------------------------------------------------------------------------------

def make_figure(ev, path, pair, poses):
    import render  # tools/render.py

    a, b = pair
    columns = ["source (low-res A, posed)", "target (full B, rest)", "liedt Lie",
               "Surface Deform", "ground truth"]
    liedt_err = np.concatenate([ev.figure[("liedt", a, b, q)][1] for q in poses])
    error_range = render.nice_step(np.percentile(liedt_err * 1e3, 99))
    shapes, meta = [], []
    for q in poses:
        lie, sd = ev.figure[("liedt", a, b, q)], ev.figure[("surface_deform", a, b, q)]
        shapes.append([ev.low.verts[a, q], ev.full.verts[b, 0], lie[0], sd[0], ev.full.verts[b, q]])
        meta.append([(ev.low.faces, None), (ev.full.faces, None), (ev.full.faces, lie[1]),
                     (ev.full.faces, sd[1]), (ev.full.faces, None)])
    layout = render.grid_layout(shapes, yaw_deg=20.0)
    scene = render.new_render_scene("liedt_cross_figure", resolution=(1800, 1))
    try:
        render.set_shading(scene, "matcap", matcap="pearl.exr")
        for r, row in enumerate(meta):
            for c, (faces, err) in enumerate(row):
                colors = None if err is None else render.error_colors(err * 1e3, 0.0, error_range)
                render.add_mesh(scene, f"cell_{r}_{c}", layout.placed[r][c], faces, colors=colors)
        text = 0.09
        label_x, top = render.add_grid_labels(
            scene, layout, columns,
            [ev.full.poses[q].split("_", 1)[1].replace("_", " ") for q in poses], text, 0.12, 0.1)
        bar_x = layout.bounds[1][0] + 0.25
        lo = [label_x - 0.9, layout.bounds[0][1]]
        render.add_color_bar(scene, 0.0, error_range, (bar_x, -1.0, lo[1]), 0.09,
                             0.8 * layout.row_height * max(1, len(poses) - 1) + 0.6,
                             label="error", unit=" mm", text_size=text)
        hi = [bar_x + 0.7, top + text]
        render.frame_camera(scene, lo, hi, margin=0.02, pixel_width=1800)
        seconds = render.render_to_file(scene, path)
    finally:
        render.remove_render_scene(scene)
    per = {q: (ev.figure[("liedt", a, b, q)][1].mean() * 1e3,
               ev.figure[("surface_deform", a, b, q)][1].mean() * 1e3) for q in poses}
    return (f"Subject {ev.name(a)} at low resolution -> subject {ev.name(b)} at full resolution, "
            "rows: " + ", ".join(f"{ev.full.poses[q]} (liedt {per[q][0]:.1f} mm, Surface Deform "
                                 f"{per[q][1]:.1f} mm)" for q in poses)
            + f". Colours: per-vertex error after rigid alignment, 0 to {error_range:g} mm (the "
            "99th percentile of liedt's errors shown; larger errors saturate at the top colour). "
            f"Rendered headless with bpy {bpy.app.version_string}, Workbench, in {seconds:.0f} s.")


# -- main ------------------------------------------------------------------------------------------

ROWS = ("liedt", "surface_deform", "reference", "peer")


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="one pair, one pose, low-res -> full, liedt Lie, Surface Deform and "
                        "the same-topology reference; prints the table; no peer, no figure")
    parser.add_argument("--write", action="store_true",
                        help=f"write {DOC_NAME} and figures/{FIGURE_NAME} into --out")
    parser.add_argument("--out", default=os.path.join(ROOT, "docs"))
    parser.add_argument("--no-figure", action="store_true")
    parser.add_argument("--peer", default=os.environ.get("LIEDT_PEER_CHECKOUT"),
                        help="checkout of mickare/Deformation-Transfer-for-Triangle-Meshes")
    parser.add_argument("--peer-python", default=os.environ.get("LIEDT_PEER_PYTHON"),
                        help="the peer venv's python (numpy < 1.24: the peer uses np.int)")
    parser.add_argument("--peer-reuse", action="store_true",
                        help="reuse the peer's results of the same jobs from out/cross_topology/")
    parser.add_argument("--peer-wait", type=float, default=0.0,
                        help="with --peer-reuse: wait until this many seconds after the start "
                        "for the cached results of a peer run of the same jobs in progress")
    parser.add_argument("--voxel-size", type=float, default=VOXEL_SIZE)
    parser.add_argument("--cases", type=lambda s: s.split(","), default=None,
                        help="only these cases (comma-separated keys, e.g. low_to_full)")
    parser.add_argument("--rows", type=lambda s: s.split(","), default=list(ROWS),
                        help=f"only these rows (comma-separated of {', '.join(ROWS)})")
    parser.add_argument("--subjects", type=lambda s: [int(x) for x in s.split(",")],
                        default=None, help="only these subject indices (default all 5)")
    parser.add_argument("--poses", type=lambda s: [int(x) for x in s.split(",")], default=None,
                        help=f"only these held-out poses (of {', '.join(map(str, HELD_OUT))})")
    parser.add_argument("--figure-pair", type=int, nargs=2, default=(0, 2), metavar=("A", "B"))
    args = parser.parse_args(argv)
    unknown = set(args.rows) - set(ROWS)
    if unknown:
        parser.error(f"--rows: unknown {', '.join(sorted(unknown))}; choose from {', '.join(ROWS)}")
    if args.poses and not set(args.poses) <= set(HELD_OUT):
        parser.error(f"--poses: only held-out poses {HELD_OUT} are reported (the engine is tuned "
                     f"on {TUNING})")
    if args.quick:
        args.peer, args.no_figure = None, True
    if args.peer and not args.peer_python:
        parser.error("--peer needs --peer-python (the peer's own venv)")
    return args


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    start_load, started = load_average(), time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    log(f"{describe_machine()}; BLAS threads {threads.BLAS_THREADS}, work threads "
        f"{threads.work_threads()}")
    ev = Evaluation(args)
    paths = {args.peer: "PEER_CHECKOUT", args.peer_python: "PEER_PYTHON"}
    command = (".venv-bpy45/bin/python bench/cross_topology_eval.py "
               + " ".join(paths.get(a, a) for a in argv)).strip()
    path = os.path.join(args.out, DOC_NAME)
    figure = {"note": ""}

    def report(done, pending):
        """The page after every case, so that a long run stopped early leaves what it measured."""
        if not args.write:
            return
        if not figure["note"] and not args.no_figure and "liedt" in args.rows \
                and "surface_deform" in args.rows and any(c.key == "low_to_full" for c in done):
            figure["note"] = make_figure(ev, os.path.join(args.out, "figures", FIGURE_NAME),
                                         tuple(args.figure_pair), [4, 8])
        write_report(ev, done, path, command, start_load, load_average(), figure["note"],
                     time.perf_counter() - started, pending)
        log(f"wrote {path}" + (f" ({len(pending)} cases to go)" if pending else ""))

    cases = ev.run(after_case=report)
    if "liedt" in args.rows and not args.quick:
        ev.pose_times = interleaved_pose_times()
    print_tables(ev, cases)
    log(f"load average {start_load:.1f} at start, {load_average():.1f} at the end")
    report(cases, [])
    return 0


if __name__ == "__main__":
    from liedt_addon.cli import leave

    leave(main())
