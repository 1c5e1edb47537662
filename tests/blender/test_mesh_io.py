# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""mesh_io: float32 fast paths, topology comparison, and one triangulation for quad meshes whose
geometry would make Blender's loop_triangles split them differently."""

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, key_co, positions_of
from bpy_helpers import default_transfer as transfer  # the operators' defaults

from liedt_addon.blender import mesh_io
from liedt_addon.core import triangulate_polygons


def quad_grid(n, seed):
    """(verts, quads) of an n x n grid of quads with random heights (non-planar quads)."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(n + 1, dtype=float), np.arange(n + 1, dtype=float))
    z = rng.normal(scale=0.35, size=x.shape)
    verts = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1)
    return verts, quads.reshape(-1, 4)


def loop_triangle_set(obj):
    obj.data.calc_loop_triangles()
    return {tuple(sorted(t.vertices)) for t in obj.data.loop_triangles}


def test_quad_meshes_use_one_triangulation(addon):
    n = 8
    verts_a, quads = quad_grid(n, seed=1)
    verts_b, _ = quad_grid(n, seed=2)
    bend = verts_a.copy()
    bend[:, 2] += 0.05 * (verts_a[:, 0] - n / 2) ** 2  # smooth bend of the source
    a = build_mesh_object("A", verts_a, quads)
    build_mesh_object("A_bent", bend, quads)
    b = build_mesh_object("B", verts_b, quads)
    # The trap is real for these meshes: Blender splits the same quads differently.
    assert loop_triangle_set(a) != loop_triangle_set(b)

    bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_bent", target="B",
                                output_name="result")
    # Triangles from the topology (built here, not read back from Blender) and the target rest.
    loop_total = np.full(len(quads), 4)
    loop_start = np.arange(len(quads)) * 4
    faces = triangulate_polygons(loop_start, loop_total, quads.ravel(), verts_b)
    want = transfer(verts_a, bend, verts_b, faces)
    np.testing.assert_allclose(positions_of(bpy.data.objects["result"]), want, atol=2e-5, rtol=0)


def test_identity_pose_on_quads_returns_target_rest(addon):
    """Source pose = source rest (a separate object): every method gives the target rest back."""
    verts_a, quads = quad_grid(6, seed=3)
    verts_b, _ = quad_grid(6, seed=4)
    build_mesh_object("A", verts_a, quads)
    build_mesh_object("A_copy", verts_a, quads)
    build_mesh_object("B", verts_b, quads)
    for method in ("LIE", "SUMNER", "OFFSET"):
        bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A_copy", target="B",
                                    method=method, output_name=method)
        np.testing.assert_allclose(positions_of(bpy.data.objects[method]), verts_b, atol=1e-5,
                                   rtol=0)


def test_triangulation_depends_only_on_topology_and_reference(addon):
    """Two meshes of one topology read back the same topology; triangulated with one reference
    shape they give identical triangles, whichever mesh the topology came from."""
    verts_a, quads = quad_grid(8, seed=1)
    verts_b, _ = quad_grid(8, seed=2)
    a = build_mesh_object("A", verts_a, quads)
    b = build_mesh_object("B", verts_b, quads)
    topo_a, topo_b = mesh_io.mesh_topology(a.data), mesh_io.mesh_topology(b.data)
    assert topo_a.digest() == topo_b.digest()
    assert mesh_io.first_differing_polygon(topo_a, topo_b) is None
    np.testing.assert_array_equal(mesh_io.triangulate(topo_a, verts_b),
                                  mesh_io.triangulate(topo_b, verts_b))
    assert mesh_io.triangulate(topo_a, verts_b).shape == (2 * len(quads), 3)


def test_positions_and_shape_key_fast_paths_round_trip(addon, anny_low):
    verts, faces = anny_low
    obj = build_mesh_object("Body", verts[0, 0], faces)
    got = mesh_io.read_positions(obj.data)
    assert got.dtype == np.float32 and got.shape == (len(verts[0, 0]), 3)
    np.testing.assert_array_equal(got, verts[0, 0])
    mesh_io.write_positions(obj.data, verts[0, 5].astype(np.float64))
    np.testing.assert_array_equal(positions_of(obj), verts[0, 5])

    obj.shape_key_add(name="Basis")
    key = obj.shape_key_add(name="K")
    mesh_io.write_shape_key(key, verts[0, 7])
    np.testing.assert_array_equal(key_co(key), verts[0, 7])
    read = mesh_io.read_shape_key(key)
    assert read.dtype == np.float32
    np.testing.assert_array_equal(read, verts[0, 7])
    np.testing.assert_array_equal(mesh_io.rest_positions(obj), verts[0, 5])


def test_evaluated_mesh_data(addon, anny_low):
    verts, faces = anny_low
    obj = build_mesh_object("Body", verts[0, 0], faces)
    obj.shape_key_add(name="Basis")
    key = obj.shape_key_add(name="K")
    mesh_io.write_shape_key(key, verts[0, 2])
    key.value = 0.5
    positions, topo = mesh_io.evaluated_mesh_data(obj, bpy.context.evaluated_depsgraph_get())
    np.testing.assert_allclose(positions, 0.5 * (verts[0, 0] + verts[0, 2]), atol=1e-6)
    assert topo.n_vertices == len(verts[0, 0]) and topo.n_polygons == len(faces)
    assert len(bpy.data.meshes) == 1  # the temporary evaluated mesh is freed


def test_vertex_group_weights(addon, anny_low):
    verts, faces = anny_low
    obj = build_mesh_object("Body", verts[0, 0], faces)
    obj.vertex_groups.new(name="other").add([0, 1, 2], 1.0, "REPLACE")
    group = obj.vertex_groups.new(name="g")
    group.add([3, 10, 20], 0.25, "REPLACE")
    group.add([5], 1.0, "REPLACE")
    weights = mesh_io.vertex_group_weights(obj, "g")
    want = np.zeros(len(verts[0, 0]))
    want[[3, 10, 20]] = 0.25
    want[5] = 1.0
    np.testing.assert_array_equal(weights, want)


def _topology(polygons, n_vertices=10):
    sizes = np.array([len(p) for p in polygons], dtype=np.int32)
    starts = np.concatenate(([0], np.cumsum(sizes)[:-1])).astype(np.int32)
    corners = np.concatenate([np.asarray(p) for p in polygons]).astype(np.int32)
    return mesh_io.Topology(n_vertices, starts, sizes, corners)


@pytest.mark.parametrize(("other", "expected"), [
    ([[0, 1, 2], [2, 3, 4, 5], [5, 6, 7]], None),
    ([[0, 1, 2], [2, 3, 4, 6], [5, 6, 7]], 1),       # a corner differs
    ([[0, 1, 2], [2, 3, 4], [5, 6, 7]], 1),          # quad became a triangle
    ([[0, 2, 1], [2, 3, 4, 5], [5, 6, 7]], 0),       # winding flipped
    ([[0, 1, 2], [2, 3, 4, 5], [5, 7, 6]], 2),
    ([[0, 1, 2], [2, 3, 4, 5]], 2),                  # a polygon missing at the end
    ([[0, 1, 2], [2, 3, 4, 5], [5, 6, 7], [7, 8, 9]], 3),
])
def test_first_differing_polygon(other, expected):
    reference = _topology([[0, 1, 2], [2, 3, 4, 5], [5, 6, 7]])
    assert mesh_io.first_differing_polygon(reference, _topology(other)) == expected
    assert mesh_io.first_differing_polygon(_topology(other), reference) == expected


def test_topology_digest_changes_with_connectivity():
    a = _topology([[0, 1, 2], [2, 3, 4, 5]])
    b = _topology([[0, 1, 2], [2, 3, 4, 6]])
    assert a.digest() == _topology([[0, 1, 2], [2, 3, 4, 5]]).digest()
    assert a.digest() != b.digest()
    assert a.digest() != _topology([[0, 1, 2], [2, 3, 4, 5]], n_vertices=11).digest()



def test_topology_counts_the_triangles_of_its_polygons():
    mesh = bpy.data.meshes.new("ngons")
    verts = [(x, y, 0.0) for x in range(4) for y in range(3)]
    # A triangle, a quad and a pentagon: 1 + 2 + 3 triangles.
    mesh.from_pydata(verts, [], [(0, 1, 4), (1, 2, 5, 4), (3, 4, 7, 10, 6)])
    try:
        assert mesh_io.mesh_topology(mesh).n_triangles == 6
    finally:
        bpy.data.meshes.remove(mesh)
