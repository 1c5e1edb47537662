"""Automatic landmarks of a rest mesh for the correspondence: geodesic extremities (the ends of
the limbs, the head, a tail) and geodesic descriptors relative to them.

A surface fit that only matches closest points slides along smooth parts (a torso, a limb): the
surfaces meet, but a chest point lands at the belly. The geodesic distances of a point to the ends
of the body say where along the body it is, whatever the mesh and its proportions, so the fit is
given pairs matched on them (:func:`guide_pairs`).

Everything runs on the edge graph of the mesh's largest connected piece (by area): geodesics do not
cross into eyes or a mouth piece, and those pieces get no descriptor. ``scipy.sparse.csgraph``
does the shortest paths.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from .closest_point import triangle_normals

# Farthest-point samples on geodesic distance that seed the extremities; each climbs to the local
# maximum of the distance from the body's geodesic centre within ``TIP_RADIUS`` of the largest
# such distance (tips closer than that merge).
SEEDS = 12
TIP_RADIUS = 0.2
# Extremities of the two meshes pair when mutually nearest in the aligned frame and closer than
# this share of the target's bounding-box diagonal.
PAIR_LIMIT = 0.12
# Target vertices averaged into one guide's goal (``guide_pairs``): 4 tied with 1 on the tuning
# split (transfer ratio 1.163 against 1.155 low -> full, 1.132 against 1.142 full -> low, 8 pairs).
GUIDE_NEIGHBOURS = 1
# Meshes above this many vertices are measured on a graph of about this many nodes.
GEODESIC_NODES = 2500


def edge_graph(vertices: np.ndarray, faces: np.ndarray, diagonals: bool = False) -> sp.csr_matrix:
    """(V, V) symmetric CSR of edge lengths (``diagonals``: with the diagonals below)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    if diagonals:
        # Each edge's two opposite corners joined too (the diagonal of the two triangles, when
        # its straight line stays near the surface): edge-graph paths zig-zag less.
        key = np.sort(e, axis=1)
        opposite = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
        order = np.lexsort((key[:, 1], key[:, 0]))
        k, o = key[order], opposite[order]
        same = (k[1:] == k[:-1]).all(axis=1)
        d = np.stack([o[:-1][same], o[1:][same]], axis=1)
        mid = 0.5 * (vertices[k[:-1][same, 0]] + vertices[k[:-1][same, 1]])
        chord = 0.5 * (vertices[d[:, 0]] + vertices[d[:, 1]])
        span = np.linalg.norm(vertices[d[:, 0]] - vertices[d[:, 1]], axis=1)
        flat = np.linalg.norm(mid - chord, axis=1) <= 0.25 * span
        e = np.concatenate([e, d[flat]])
    e = e[e[:, 0] != e[:, 1]]
    length = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    # A zero-length edge (welded duplicates) still connects: the smallest positive length.
    length = np.maximum(length, 1e-12 * max(float(length.max(initial=0.0)), 1e-300))
    n = len(vertices)
    # An edge listed several times (once per triangle) keeps its length: sums over counts.
    rows, cols = np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])
    G = sp.csr_matrix((np.tile(length, 2), (rows, cols)), shape=(n, n))
    count = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    G.sum_duplicates()
    count.sum_duplicates()
    G.data /= count.data
    return G


def main_piece(vertices: np.ndarray, faces: np.ndarray, graph: sp.csr_matrix):
    """(Boolean (V,) of the vertices of the connected piece with the largest surface area, its
    share of the whole surface area)."""
    _, labels = csgraph.connected_components(graph, directed=False)
    _, area = triangle_normals(vertices, faces)
    piece_area = np.bincount(labels[faces[:, 0]], weights=area, minlength=labels.max() + 1)
    best = int(np.argmax(piece_area))
    return labels == best, float(piece_area[best] / max(piece_area.sum(), 1e-300))


class Geodesics:
    """Geodesic quantities of one rest mesh: its main piece (``piece``, and ``piece_share`` of
    the surface area), its geodesic centre and its extremities (vertex indices). Meshes above
    ``GEODESIC_NODES`` vertices are measured on a graph of about that many nodes (geodesic
    Voronoi cells of grid-spread node vertices, joined where the mesh's edges cross between
    cells), a vertex at its node's distance plus its own to the node: the same cost at any
    resolution, and two resolutions of one shape see similar graphs."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = vertices
        n = len(vertices)
        # Diagonals where the mesh is the graph (a node graph's lengths are straight already).
        graph = edge_graph(vertices, faces, diagonals=n <= GEODESIC_NODES)
        self.piece, self.piece_share = main_piece(vertices, faces, graph)
        if n > GEODESIC_NODES:
            area = float(triangle_normals(vertices, faces)[1].sum())
            cell = np.sqrt(area / GEODESIC_NODES)
            _, first = np.unique(np.floor(vertices / cell).astype(np.int64), axis=0,
                                 return_index=True)
            # Every connected piece needs a node of its own, or its vertices have no owner
            # (dijkstra's -9999): a small piece (an eye, a loose triangle) whose cells all start
            # with another piece's vertices would have none.
            _, labels = csgraph.connected_components(graph, directed=False)
            _, piece_first = np.unique(labels, return_index=True)
            nodes = np.union1d(first, piece_first[~np.isin(np.arange(len(piece_first)),
                                                           labels[first])])
            offset, _, owner = csgraph.dijkstra(graph, directed=False, indices=nodes,
                                                min_only=True, return_predecessors=True)
            slot = np.full(n, -1, dtype=np.int64)
            slot[nodes] = np.arange(len(nodes))
            self.node_of = slot[owner]
            G = graph.tocoo()
            a, b = self.node_of[G.row], self.node_of[G.col]
            cross = a != b
            a, b = a[cross], b[cross]
            length = np.linalg.norm(vertices[nodes[a]] - vertices[nodes[b]], axis=1)
            length = np.maximum(length, 1e-12 * max(float(length.max(initial=0.0)), 1e-300))
            m = len(nodes)
            Gn = sp.csr_matrix((length, (a, b)), shape=(m, m))
            count = sp.csr_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
            Gn.sum_duplicates()
            count.sum_duplicates()
            Gn.data /= count.data
            self._graph, self._nodes, self._offset = Gn, nodes, offset
        else:
            self.node_of = np.arange(n)
            self._graph, self._nodes, self._offset = graph, np.arange(n), np.zeros(n)
        self._piece = self.piece[self._nodes]
        tips, self.centre = self._extremities()
        self.tips = self._nodes[tips]

    def distances(self, sources) -> np.ndarray:
        """(len(sources), V) geodesic distances from these vertices (inf off the main piece)."""
        D = self._node_distances(self.node_of[np.asarray(sources)])
        return D[:, self.node_of] + self._offset

    def _node_distances(self, nodes) -> np.ndarray:
        return np.atleast_2d(csgraph.dijkstra(self._graph, directed=False, indices=nodes))

    def _extremities(self):
        members = np.flatnonzero(self._piece)
        start = int(members[0])
        # Farthest-point sampling on geodesic distance.
        first = self._node_distances([start])[0]
        seeds = [int(np.argmax(np.where(self._piece, first, -1.0)))]
        rows = [self._node_distances(seeds)[0]]
        nearest = rows[0].copy()
        for _ in range(min(SEEDS, len(members)) - 1):
            far = np.where(self._piece, nearest, -1.0)
            nxt = int(np.argmax(far))
            if far[nxt] <= 0:
                break
            seeds.append(nxt)
            rows.append(self._node_distances([nxt])[0])
            nearest = np.minimum(nearest, rows[-1])
        D = np.array(rows)
        # The geodesic centre: the node whose farthest seed is nearest.
        centre = int(np.argmin(np.where(self._piece, D.max(axis=0), np.inf)))
        g = np.where(self._piece, self._node_distances([centre])[0], -1.0)
        # Climb along edges to the local maximum of the distance from the centre (pointer
        # jumping over each node's highest neighbour), on to the highest within the radius, and
        # keep them highest first, none within the radius of another.
        G = self._graph.tocoo()
        order = np.lexsort((g[G.col], G.row))
        rows_, cols = G.row[order], G.col[order]
        last = np.r_[rows_[1:] != rows_[:-1], True]
        best = np.arange(len(g))
        best[rows_[last]] = cols[last]
        best = np.where(g[best] > g, best, np.arange(len(g)))
        for _ in range(64):
            nxt = best[best]
            if np.array_equal(nxt, best):
                break
            best = nxt
        radius = TIP_RADIUS * float(g.max())
        candidates = np.unique(best[np.array(seeds)])
        for _ in range(8):
            # A local maximum on a flank climbs on to the highest node within the radius.
            near = csgraph.dijkstra(self._graph, directed=False, indices=candidates, limit=radius)
            top = np.argmax(np.where(np.isfinite(near), g[None, :], -np.inf), axis=1)
            if np.array_equal(np.unique(top), candidates):
                break
            candidates = np.unique(top)
        candidates = candidates[np.argsort(-g[candidates])]
        near = csgraph.dijkstra(self._graph, directed=False, indices=candidates, limit=radius)
        tips = []
        for i, c in enumerate(candidates):
            if all(not np.isfinite(near[k, c]) for k in tips):
                tips.append(i)
        return np.array([int(candidates[i]) for i in tips], dtype=np.int64), \
            int(self._nodes[centre])


def paired_tips(source: Geodesics, target: Geodesics, aligned_source: np.ndarray,
                diag: float) -> np.ndarray:
    """(k, 2) (source tip, target tip) vertex pairs: mutually nearest in the aligned frame and
    within ``PAIR_LIMIT`` of the diagonal."""
    if not len(source.tips) or not len(target.tips):
        return np.zeros((0, 2), dtype=np.int64)
    a, b = aligned_source[source.tips], target.vertices[target.tips]
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    fwd, back = d.argmin(axis=1), d.argmin(axis=0)
    keep = [(i, int(j)) for i, j in enumerate(fwd)
            if back[j] == i and d[i, j] <= PAIR_LIMIT * diag]
    return np.array([(source.tips[i], target.tips[j]) for i, j in keep],
                    dtype=np.int64).reshape(-1, 2)


def descriptors(geo: Geodesics, tips: np.ndarray) -> np.ndarray:
    """(V, k) geodesic distances to the tips over their mean pairwise distance (scale-free; the
    same body at other proportions keeps roughly its values); NaN off the main piece."""
    D = geo.distances(tips)
    pair = D[:, tips]
    scale = pair[np.triu_indices(len(tips), 1)].mean() if len(tips) > 1 else D[0].max()
    out = (D / max(float(scale), 1e-300)).T
    out[~geo.piece] = np.nan
    return out


def guide_pairs(source_points: np.ndarray, source_desc: np.ndarray, target_points: np.ndarray,
                target_desc: np.ndarray, weight: float, samples: np.ndarray) -> tuple:
    """(source vertices, goals (n, 3)): for each source sample, the target vertices nearest in
    position and descriptor together, |x - z|^2 + weight^2 |g_x - g_z|^2 (positions in the
    target's frame, ``weight`` a length), the ``GUIDE_NEIGHBOURS`` nearest averaged with inverse
    squared distances (a goal between a coarse target's vertices, not on one). Samples and
    vertices without a descriptor take no part."""
    t_ok = np.flatnonzero(np.isfinite(target_desc).all(axis=1))
    s_ok = samples[np.isfinite(source_desc[samples]).all(axis=1)]
    tree = cKDTree(np.hstack([target_points[t_ok], weight * target_desc[t_ok]]))
    k = min(GUIDE_NEIGHBOURS, len(t_ok))
    d, j = tree.query(np.hstack([source_points[s_ok], weight * source_desc[s_ok]]), k=k)
    d, j = d.reshape(len(s_ok), k), j.reshape(len(s_ok), k)
    w = 1.0 / np.maximum(d, 1e-9 * (float(d.max(initial=0.0)) + weight)) ** 2
    w /= w.sum(axis=1, keepdims=True)
    return s_ok, np.einsum("nk,nkc->nc", w, target_points[t_ok][j])
