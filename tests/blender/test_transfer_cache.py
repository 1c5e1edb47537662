# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The one cache of prepared transfers: keyed on topology, target rest, method and the joint-aware
choice; any source rest is passed per call."""

import numpy as np
from bpy_helpers import build_mesh_object

from liedt_addon.blender import mesh_io, transfer_cache
from liedt_addon.core import transfer


def test_prepared_transfer_cache(addon, anny_low):
    verts, faces = anny_low
    obj = build_mesh_object("Body", verts[0, 0], faces)
    topo = mesh_io.mesh_topology(obj.data)
    transfer_cache.clear()
    first = transfer_cache.prepared_transfer(topo, verts[1, 0], "lie")
    assert transfer_cache.prepared_transfer(topo, verts[1, 0], "lie") is first
    assert transfer_cache.prepared_transfer(topo, verts[1, 0], "sumner") is not first
    assert transfer_cache.prepared_transfer(topo, verts[3, 0], "lie") is not first
    joint_aware = transfer_cache.prepared_transfer(topo, verts[1, 0], "lie", adaptive=True)
    assert joint_aware is not first and joint_aware.adaptive and not first.adaptive
    # Offsets have no solve: the joint-aware choice does not make a second entry.
    offset = transfer_cache.prepared_transfer(topo, verts[1, 0], "offset")
    assert transfer_cache.prepared_transfer(topo, verts[1, 0], "offset", adaptive=True) is offset
    assert transfer_cache.size() == 5
    # One cached entry serves any source rest passed per call.
    for subject in (0, 2):
        got = first(verts[subject, 4], source_rest=verts[subject, 0], target_rest=verts[1, 0])
        want = transfer(verts[subject, 0], verts[subject, 4], verts[1, 0], faces)
        np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)
    transfer_cache.clear()
    assert transfer_cache.size() == 0


def _topology(n_vertices, faces):
    faces = np.asarray(faces, np.int32)
    return mesh_io.Topology(n_vertices, np.arange(0, faces.size, 3, dtype=np.int32),
                            np.full(len(faces), 3, np.int32), faces.ravel().copy())


def test_correspondences_cached_by_content_and_counted(addon, anny_low, monkeypatch):
    """One fit per pair of rest meshes and markers, by content (an edited shape or other markers
    fit again); the entry's memory counts in the budget; the prepared cross transfer is cached per
    method on top of it."""
    from liedt_addon import core

    verts, faces = anny_low
    calls = []
    real = core.correspond
    monkeypatch.setattr(core, "correspond", lambda *a, **k: calls.append(1) or real(*a, **k))
    source = _topology(len(verts[0, 0]), faces)
    target = _topology(len(verts[1, 0]), faces[::-1])  # the polygons in another order
    source_rest, target_rest = verts[0, 0].astype(np.float64), verts[1, 0].astype(np.float64)
    transfer_cache.clear()
    fit = transfer_cache.correspondence(source, source_rest, target, target_rest)
    assert fit.origin == "fitted" and len(calls) == 1
    again = transfer_cache.correspondence(source, source_rest.copy(), target, target_rest.copy())
    assert again.origin == "cached" and again.correspondence is fit.correspondence
    assert len(calls) == 1
    moved = source_rest.copy()
    moved[0, 0] += 1e-3  # one vertex of the source rest edited
    assert transfer_cache.correspondence(source, moved, target, target_rest).origin == "fitted"
    marked = transfer_cache.correspondence(source, source_rest, target, target_rest,
                                           markers=np.array([[0, 0]]))
    assert marked.origin == "fitted" and len(calls) == 3
    corr = fit.correspondence
    nbytes = [size for key, (value, size) in transfer_cache._cache.items()
              if key[0] == "correspondence" and value.correspondence is corr]
    # Without a file the triangle map is never built (the Blender layer reads the binding).
    vm = corr.vertex_map
    assert nbytes == [corr.distance.nbytes + corr.fitted_source.nbytes + vm.data.nbytes
                      + vm.indices.nbytes + vm.indptr.nbytes]
    lie, _ = transfer_cache.prepared_cross_transfer(source, source_rest, target, target_rest,
                                                    "lie")
    assert transfer_cache.prepared_cross_transfer(source, source_rest, target, target_rest,
                                                  "lie")[0] is lie
    sumner, _ = transfer_cache.prepared_cross_transfer(source, source_rest, target, target_rest,
                                                       "sumner")
    assert sumner is not lie and lie.correspondence is sumner.correspondence is corr
    assert len(calls) == 3
    # A budget of one entry: storing the next entry leaves only it.
    monkeypatch.setattr(transfer_cache, "limit_bytes", lambda: 1)
    offset, _ = transfer_cache.prepared_cross_transfer(source, source_rest, target, target_rest,
                                                       "offset")
    assert [value for value, _ in transfer_cache._cache.values()] == [offset]
    transfer_cache.clear()
