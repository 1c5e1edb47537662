# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender meshes <-> numpy arrays and polygon topology.

Only float32 buffers are passed to foreach_get/foreach_set: that is the memcpy fast path (float64
buffers are ~200x slower). Triangles come from the polygon topology plus one reference shape through
the core, never from ``loop_triangles``, whose split of quads depends on each mesh's geometry.
"""

import hashlib
import os
from dataclasses import dataclass

import numpy as np

from .. import core

# -- positions ---------------------------------------------------------------------------------


def read_positions(mesh):
    """(V, 3) float32 vertex positions of a Mesh datablock."""
    buf = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    if buf.size:  # an empty mesh has no "position" attribute at all
        mesh.attributes["position"].data.foreach_get("vector", buf)
    return buf.reshape(-1, 3)


def write_positions(mesh, positions):
    buf = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1)
    mesh.attributes["position"].data.foreach_set("vector", buf)
    mesh.update()


def read_shape_key(key_block):
    """(V, 3) float32 coordinates of a ShapeKey (absolute positions, as Blender stores them)."""
    buf = np.empty(len(key_block.points) * 3, dtype=np.float32)
    key_block.points.foreach_get("co", buf)
    return buf.reshape(-1, 3)


def write_shape_key(key_block, positions):
    buf = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1)
    key_block.points.foreach_set("co", buf)
    key_block.id_data.update_tag()


def rest_positions(obj):
    """The undeformed shape of a mesh object: its reference shape key if it has keys, else the mesh
    positions (the two normally agree; the reference key is what Blender displays at all-zero)."""
    keys = obj.data.shape_keys
    if keys is not None and keys.reference_key is not None:
        return read_shape_key(keys.reference_key)
    return read_positions(obj.data)


def evaluated_mesh_data(obj, depsgraph):
    """Positions and topology of ``obj`` with modifiers, armature and shape keys applied."""
    obj_eval = obj.evaluated_get(depsgraph)
    mesh = obj_eval.to_mesh()
    try:
        return read_positions(mesh), mesh_topology(mesh)
    finally:
        obj_eval.to_mesh_clear()


def vertex_group_weights(obj, group_name):
    """(V,) float64 weights of a vertex group, 0 where a vertex is not in the group.

    Blender has no bulk accessor for vertex-group weights, so this walks the vertices once.
    """
    index = obj.vertex_groups[group_name].index
    weights = np.zeros(len(obj.data.vertices), dtype=np.float64)
    for vertex in obj.data.vertices:
        for element in vertex.groups:
            if element.group == index:
                weights[vertex.index] = element.weight
                break
    return weights


# -- topology ----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Topology:
    """Polygon connectivity of a mesh: Blender's offset arrays, int32."""

    n_vertices: int
    loop_start: np.ndarray
    loop_total: np.ndarray
    corner_vert: np.ndarray

    @property
    def n_polygons(self):
        return len(self.loop_start)

    @property
    def n_triangles(self):
        """Triangles of the polygons (an n-gon has n - 2)."""
        return int(self.loop_total.sum(dtype=np.int64)) - 2 * self.n_polygons

    def digest(self):
        h = hashlib.blake2b(digest_size=16)
        h.update(np.int64(self.n_vertices).tobytes())
        for arr in (self.loop_start, self.loop_total, self.corner_vert):
            h.update(np.int64(arr.size).tobytes())
            h.update(arr.tobytes())
        return h.digest()


def mesh_topology(mesh):
    n_poly = len(mesh.polygons)
    loop_start = np.empty(n_poly, dtype=np.int32)
    loop_total = np.empty(n_poly, dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", loop_start)
    mesh.polygons.foreach_get("loop_total", loop_total)
    corner_vert = np.empty(len(mesh.loops), dtype=np.int32)
    if corner_vert.size:
        attribute = mesh.attributes.get(".corner_vert")
        if attribute is not None:
            attribute.data.foreach_get("value", corner_vert)
        else:  # same array through the older loop API
            mesh.loops.foreach_get("vertex_index", corner_vert)
    return Topology(len(mesh.vertices), loop_start, loop_total, corner_vert)


def _canonical_corners(topo):
    """Corner vertices in polygon order (loop_start is normally already sorted; this makes the
    comparison independent of how corners are laid out in memory)."""
    if topo.n_polygons == 0:
        return topo.corner_vert[:0]
    idx = np.repeat(topo.loop_start - np.concatenate(([0], np.cumsum(topo.loop_total)[:-1])),
                    topo.loop_total) + np.arange(int(topo.loop_total.sum()))
    return topo.corner_vert[idx]


def first_differing_polygon(a, b):
    """Index of the first polygon whose size or corner vertices differ between two topologies,
    or None when they are identical (vertex counts are compared separately)."""
    n_common = min(a.n_polygons, b.n_polygons)
    total_a, total_b = a.loop_total[:n_common], b.loop_total[:n_common]
    size_diff = np.flatnonzero(total_a != total_b)
    # Up to the first size mismatch both corner lists have the same polygon boundaries.
    n_same_size = int(size_diff[0]) if size_diff.size else n_common
    n_corners = int(total_a[:n_same_size].sum())
    corners_a = _canonical_corners(a)[:n_corners]
    corners_b = _canonical_corners(b)[:n_corners]
    corner_diff = np.flatnonzero(corners_a != corners_b)
    if corner_diff.size:
        bounds = np.cumsum(total_a[:n_same_size])
        return int(np.searchsorted(bounds, corner_diff[0], side="right"))
    if n_same_size < n_common:
        return n_same_size
    if a.n_polygons != b.n_polygons:
        return n_common
    return None


def same_mesh(a, b):
    """The two topologies have the same vertices and polygons: a transfer between them is direct
    (otherwise it goes through a correspondence)."""
    return a.n_vertices == b.n_vertices and first_differing_polygon(a, b) is None


def triangulate(topology, reference_positions):
    return core.triangulate_polygons(topology.loop_start, topology.loop_total,
                                     topology.corner_vert, reference_positions)


def new_mesh(name, verts, faces):
    """A Mesh datablock from (V, 3) vertices and (N, k) polygons of one size k, through the
    foreach fast paths (from_pydata goes through Python lists)."""
    import bpy

    verts = np.ascontiguousarray(verts, dtype=np.float32)
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.ravel())
    mesh.polygons.add(len(faces))
    starts = np.arange(0, faces.size, faces.shape[1], dtype=np.int32)
    mesh.polygons.foreach_set("loop_start", starts)
    mesh.update()
    return mesh


def new_mesh_object(name, verts, faces, collection=None):
    """A mesh object from arrays (see :func:`new_mesh`), linked to ``collection`` (default: the
    scene's master collection)."""
    import bpy

    obj = bpy.data.objects.new(name, new_mesh(name, verts, faces))
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def import_mesh_file(filepath):
    """Run Blender's importer for ``filepath`` by its suffix: .obj, .ply, else glTF/GLB. Raises
    what the importer raises (a RuntimeError carrying its report)."""
    import bpy

    suffix = os.path.splitext(filepath)[1].lower()
    if suffix == ".obj":
        bpy.ops.wm.obj_import(filepath=filepath)
    elif suffix == ".ply":
        bpy.ops.wm.ply_import(filepath=filepath)
    else:
        bpy.ops.import_scene.gltf(filepath=filepath)
