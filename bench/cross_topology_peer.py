# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Runner for the public peer, mickare/Deformation-Transfer-for-Triangle-Meshes (Sumner's method,
marker-based), in its own virtual environment; called by bench/cross_topology_eval.py.

The peer's code is never part of this repository: this script imports it from a checkout given
on the command line and writes only arrays and times.

    <peer venv>/bin/python bench/cross_topology_peer.py CHECKOUT JOB.npz RESULT.npz

JOB.npz holds ``n_jobs`` and, per job i, ``i_source_rest``, ``i_source_faces``, ``i_target_rest``,
``i_target_faces``, ``i_markers`` (Q, 2: source vertex, target vertex) and ``i_poses``
(K, Vs, 3). RESULT.npz gets, per job, the transferred poses of two variants:

- ``published``: the peer exactly as published. Its ``match_triangles`` calls
  ``get_closest_triangles(..., radius)`` with the radius in the position of ``max_angle``, so the
  normal test compares angles (radians) with a length and the search radius stays infinite;
- ``fixed``: the same inflated source matched as the signature means it: the normal test at the
  function's default 90 degrees, the search within the radius (neighbours the bounded query
  does not find are dropped; the peer's loop would index past its arrays with them).

and the times (correspondence, setup, per pose) and the target triangles left without a match.
The peer caches matrices under ``.cache`` in the working directory: every correspondence runs in a
fresh temporary directory so that no job reuses another's work.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np


def _load_peer(checkout):
    checkout = os.path.abspath(checkout)
    sys.path.insert(0, checkout)
    os.environ.setdefault("TQDM_DISABLE", "1")  # the peer's progress bars would fill the log
    here = os.getcwd()
    os.chdir(checkout)  # its config module loads a default marker file by a relative path
    try:
        import correspondence  # the peer's modules
        import meshlib
        import transformation
    finally:
        os.chdir(here)
    return correspondence, meshlib, transformation


def _closest_triangles(src_normals, tgt_normals, src_centroids, tgt_centroids, radius,
                       max_angle=np.pi / 2, k=500):
    """The peer's get_closest_triangles with the radius in effect: a query bounded by a radius
    pads missing neighbours with index len(tgt), which the peer's loop would index with."""
    from scipy.spatial import cKDTree

    _, neighbours = cKDTree(tgt_centroids).query(src_centroids, min(len(tgt_centroids), k),
                                                 distance_upper_bound=radius)
    pairs = set()
    for i, ind in enumerate(neighbours):
        ind = ind[ind < len(tgt_centroids)]
        if len(ind):
            ok = np.arccos(np.clip(tgt_normals[ind] @ src_normals[i], -1.0, 1.0)) < max_angle
            if ok.any():
                pairs.add((i, int(ind[ok][0])))
    return pairs


def _fixed_match(correspondence, source, target, factor=2):
    """The peer's match_triangles with ``radius`` used as a radius (see the module docstring)."""
    radius = max(correspondence.max_triangle_length(source),
                 correspondence.max_triangle_length(target)) * factor
    sn, tn, sc, tc = source.normals(), target.normals(), source.get_centroids(), \
        target.get_centroids()
    triangles = _closest_triangles(sn, tn, sc, tc, radius)
    triangles.update((t[1], t[0]) for t in _closest_triangles(tn, sn, tc, sc, radius))
    return np.array(sorted(triangles))


def run_job(peer, job):
    correspondence, meshlib, transformation = peer
    source = meshlib.Mesh(vertices=np.array(job["source_rest"], np.float64),
                          faces=np.array(job["source_faces"], np.int64))
    target = meshlib.Mesh(vertices=np.array(job["target_rest"], np.float64),
                          faces=np.array(job["target_faces"], np.int64))
    markers = np.ascontiguousarray(job["markers"], dtype=np.int64)
    captured = {}
    published_match = correspondence.match_triangles

    def capturing_match(inflated, tgt, *args, **kwargs):
        captured["inflated"] = inflated
        return published_match(inflated, tgt, *args, **kwargs)

    correspondence.match_triangles = capturing_match
    here = os.getcwd()
    try:
        with tempfile.TemporaryDirectory(prefix="peer_cache_") as scratch:
            os.chdir(scratch)
            start = time.perf_counter()
            mapping = correspondence.compute_correspondence(source, target, markers)
            corr_seconds = time.perf_counter() - start
    finally:
        os.chdir(here)
        correspondence.match_triangles = published_match
    start = time.perf_counter()
    fixed_mapping = _fixed_match(correspondence, captured["inflated"], target)
    fixed_match_seconds = time.perf_counter() - start
    out = {"correspondence_seconds": corr_seconds, "fixed_match_seconds": fixed_match_seconds}
    for name, mp in (("published", mapping), ("fixed", fixed_mapping)):
        start = time.perf_counter()
        solver = transformation.Transformation(source, target, mp)
        out[f"{name}_setup_seconds"] = time.perf_counter() - start
        results, seconds = [], []
        for pose in job["poses"]:
            posed = meshlib.Mesh(vertices=np.array(pose, np.float64), faces=source.faces)
            start = time.perf_counter()
            results.append(solver(posed).vertices)
            seconds.append(time.perf_counter() - start)
        out[f"{name}_poses"] = np.array(results)
        out[f"{name}_pose_seconds"] = np.array(seconds)
        out[f"{name}_unmatched"] = len(target.faces) - len(np.unique(mp[:, 1]))
        out[f"{name}_pairs"] = len(mp)
    return out


def main(argv):
    if len(argv) != 3:
        print(__doc__.split("\n\n")[2], file=sys.stderr)
        return 2
    checkout, job_path, result_path = argv
    peer = _load_peer(checkout)
    data = np.load(job_path)
    out = {"load_average": np.array(os.getloadavg())}
    for i in range(int(data["n_jobs"])):
        job = {k: data[f"{i}_{k}"] for k in ("source_rest", "source_faces", "target_rest",
                                             "target_faces", "markers", "poses")}
        res = run_job(peer, job)
        for k, v in res.items():
            out[f"{i}_{k}"] = np.asarray(v)
        print(f"peer job {i}: correspondence {res['correspondence_seconds']:.1f} s, setup "
              f"{res['published_setup_seconds']:.1f} s, pose "
              f"{np.median(res['published_pose_seconds']):.2f} s, unmatched "
              f"{res['published_unmatched']} (fixed {res['fixed_unmatched']})", flush=True)
    np.savez(result_path, **out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
