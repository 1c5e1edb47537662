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
