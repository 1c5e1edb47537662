# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Connected components of the solve and their placement: each is solved up to a translation.

The normal matrix of the least-squares solve is a graph Laplacian, singular once per connected
component of the weighted triangles: one anchor vertex per component is held at the origin
(``least_squares``) and the component is translated afterwards (``ComponentPlacement``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .fits import scale_ratio, similarity_fit

# Placement of a secondary component uses this many nearby vertices of larger components.
NEIGHBOURHOOD_SIZE = 24


def used_vertices(faces: np.ndarray, mask: np.ndarray, n_vertices: int) -> np.ndarray:
    """(V,) mask of the vertices of the triangles ``mask``."""
    used = np.zeros(n_vertices, dtype=bool)
    used[faces[mask].ravel()] = True
    return used


def mesh_components(faces: np.ndarray, mask: np.ndarray, n_vertices: int, links=None):
    """Vertex index arrays of the connected components of the triangles ``mask``, largest first,
    and the (V,) mask of vertices in any of them. ``links``: (a, b) index arrays of vertex pairs
    that also connect (a split mesh's seams, :mod:`.seams`; their vertices count as used)."""
    used = used_vertices(faces, mask, n_vertices)
    weighted = faces[mask]
    rows, cols = weighted.ravel(), weighted[:, [1, 2, 0]].ravel()
    if links is not None:
        used[links[0]] = used[links[1]] = True
        rows, cols = np.concatenate([rows, links[0]]), np.concatenate([cols, links[1]])
    adj = sp.csr_matrix(
        (np.ones(len(rows), dtype=np.int32), (rows, cols)),
        shape=(n_vertices, n_vertices),
    )
    del weighted
    _, labels = connected_components(adj, directed=False)
    del adj
    used_idx = np.flatnonzero(used)
    lab = labels[used_idx]
    order = np.argsort(lab, kind="stable")
    split = np.searchsorted(lab[order], np.unique(lab)[1:])
    comps = np.split(used_idx[order], split) if len(used_idx) else []
    return sorted(comps, key=len, reverse=True), used


class ComponentPlacement:
    """Places solved components (each known up to translation) so each follows its source motion.

    - The largest component keeps the target rest centroid moved by the source's centroid motion,
      scaled by the target/source size ratio.
    - Every other component is attached to nearby vertices of larger, already placed components:
      its centroid offset from that neighbourhood is carried by the neighbourhood's best similarity
      motion in the result, plus what the source's own similarity motion did not explain (carried
      into the target's frame and scaled by size). This is exact for identity transfers, uniformly
      scaled targets, rigid motions or uniform scalings of the source, and every strength of those.
    - Vertices in no weighted triangle copy their source offset, scaled by the whole mesh's size
      ratio.

    ``distinct``: (V,) mask of the vertices that count in the means, sizes and neighbourhoods (the
    duplicates of a split mesh's seams left out, :mod:`.seams`: each point counts once, as on the
    unsplit mesh); None: all. The duplicates are still placed with their component.
    """

    def __init__(self, components: list[np.ndarray], used: np.ndarray, target_rest: np.ndarray,
                 distinct: np.ndarray | None = None):
        n = len(target_rest)
        self.components = components
        self.loose = np.flatnonzero(~used)
        label = np.full(n, -1, dtype=np.int64)
        for i, comp in enumerate(components):
            label[comp] = i
        self.label = np.maximum(label, 0)  # loose vertices are overwritten after the shift
        if distinct is not None:
            components = [c[distinct[c]] for c in components]
            used = used & distinct
        # The vertices of each component that count (all of them without seams).
        self._counted = components
        sizes = np.array([len(c) for c in components], dtype=float)
        idx = np.flatnonzero(used)
        self.mean_op = sp.csr_matrix((1.0 / sizes[label[idx]], (label[idx], idx)),
                                     shape=(len(components), n)) if len(components) else None
        # The nearest vertices among all larger components, from one KD-tree per component merged
        # by distance: one tree build per vertex in all (a tree of the growing placed set per
        # component cost O(components x vertices), seconds for a mesh with hundreds of pieces).
        self.neighbourhoods: list[np.ndarray] = []
        trees: list[cKDTree] = []
        for ci, comp in enumerate(components):
            if ci:
                centre = target_rest[comp].mean(axis=0)
                dist, near = [], []
                for tree, placed in zip(trees, components[:ci]):
                    d, j = tree.query(centre, k=min(NEIGHBOURHOOD_SIZE, len(placed)))
                    dist.append(np.atleast_1d(d))
                    near.append(placed[np.atleast_1d(j)])
                dist, near = np.concatenate(dist), np.concatenate(near)
                self.neighbourhoods.append(
                    near[np.argsort(dist, kind="stable")[:NEIGHBOURHOOD_SIZE]])
            if ci < len(components) - 1:
                trees.append(cKDTree(target_rest[comp]))
        # The whole mesh's size ratio is that of every vertex that counts (the loop above once
        # overwrote this with the last component's neighbourhood).
        self.mesh = idx if len(idx) else np.arange(n)

    def rest_terms(self, source_rest, target_rest) -> dict:
        """Quantities of :meth:`place` that depend only on the two rest shapes (compute once)."""
        mesh = self.mesh
        # The whole mesh's size ratio: loose vertices' offsets and the seams' (``seams.Seams``).
        terms = {"mesh_scale": scale_ratio(target_rest[mesh], source_rest[mesh])}
        if self.components:
            terms["src_c"] = self.mean_op @ source_rest
            terms["tgt_c"] = self.mean_op @ target_rest
            root = self._counted[0]
            terms["root_sigma"] = scale_ratio(target_rest[root], source_rest[root])
            children = []
            for ci, nb in enumerate(self.neighbourhoods, start=1):
                pts = np.concatenate([nb, self._counted[ci]])
                children.append((
                    nb, scale_ratio(target_rest[pts], source_rest[pts]),
                    terms["src_c"][ci] - source_rest[nb].mean(axis=0),
                    terms["tgt_c"][ci] - target_rest[nb].mean(axis=0),
                ))
            terms["children"] = children
        return terms

    def place(self, Xv: np.ndarray, source_rest: np.ndarray, Pv: np.ndarray,
              target_rest: np.ndarray, vertex_strength: np.ndarray, terms: dict) -> np.ndarray:
        """Placed vertices (K, V, 3) from solved components Xv (V, 3, K), posed sources Pv
        (3, K, V).

        ``vertex_strength`` (V,) is the transfer strength of each vertex (strength times mask);
        ``terms`` come from :meth:`rest_terms` for the same rest shapes.
        """
        n, _, K = Xv.shape
        if not self.components:
            out = np.repeat(target_rest[None], K, axis=0)
        else:
            A = self.mean_op
            cX = (A @ Xv.reshape(n, 3 * K)).reshape(-1, 3, K).transpose(2, 0, 1)  # (K, nc, 3)
            posed_flat = Pv.transpose(2, 0, 1).reshape(n, 3 * K)
            cP = (A @ posed_flat).reshape(-1, 3, K).transpose(2, 0, 1)
            s_c = A @ vertex_strength
            shift = np.empty_like(cX)
            shift[:, 0] = (terms["tgt_c"][0] + s_c[0] * terms["root_sigma"]
                           * (cP[:, 0] - terms["src_c"][0]) - cX[:, 0])
            for ci, (nb, sigma, o_src, o_tgt) in enumerate(terms["children"], start=1):
                Xn = np.moveaxis(Xv[nb], 2, 0) + shift[:, self.label[nb]]  # placed neighbourhood
                Pn = Pv[..., nb].transpose(1, 2, 0)
                Rs, cs = similarity_fit(source_rest[nb], Pn)
                Rt, ct = similarity_fit(target_rest[nb], Xn)
                # What the neighbourhood's similarity motion does not explain of the source
                # component's motion, carried into the target's frame and size.
                carried = Pn.mean(axis=1) + cs[:, None] * np.einsum("kij,j->ki", Rs, o_src)
                residual = np.einsum("kji,kj->ki", Rs, cP[:, ci] - carried)
                centre = Xn.mean(axis=1) + np.einsum(
                    "kij,kj->ki", Rt, ct[:, None] * o_tgt + s_c[ci] * sigma * residual)
                shift[:, ci] = centre - cX[:, ci]
            out = np.moveaxis(Xv, 2, 0) + shift[:, self.label]
        if len(self.loose):
            lv = self.loose
            out[:, lv] = target_rest[lv] + (terms["mesh_scale"] * vertex_strength[lv])[:, None] * (
                Pv[..., lv].transpose(1, 2, 0) - source_rest[lv])
        return out


def pin_masked(placed: np.ndarray, target_rest: np.ndarray, weights: np.ndarray,
               distinct: np.ndarray | None = None) -> np.ndarray:
    """``placed`` (K, V, 3) or (V, 3) pinned by its mask ``weights`` (V,), as Blender's shape-key
    vertex groups pin: weight 0 stays exactly at the target rest (an artist's mask protects a
    region), weight 1 is the transfer, and the result follows the weights as smoothly as they are
    painted.

    The solve scales each triangle's deformation by the mask, so a masked region comes out
    undeformed but moved with the rest of the body (up to a metre when the pose travels). First
    the whole result is moved rigidly so that the masked region, weighted by 1 - weight, best sits
    at the rest (the body is placed by what is held, not by the pose's travel); then each vertex's
    remaining displacement is scaled by its weight. Without the first step the band between
    masked and free vertices would have to absorb the travel. ``distinct``: (V,) mask of the
    vertices the fit counts (a split mesh's seams count each point once); None: all."""
    held = 1.0 - weights
    if distinct is not None:
        held = np.where(distinct, held, 0.0)
    if held.sum() <= 0.0:
        return placed
    single = placed.ndim == 2
    batch = placed[None] if single else placed
    out = np.empty_like(batch)
    w = weights[:, None]
    for k, x in enumerate(batch):
        rotation, shift = _rigid_fit(x, target_rest, held)
        out[k] = target_rest + w * (x @ rotation.T + shift - target_rest)
    return out[0] if single else out


def _rigid_fit(x: np.ndarray, y: np.ndarray, weights: np.ndarray):
    """Rotation R and translation t minimising sum weights * |R x + t - y|^2 (weighted Kabsch)."""
    total = weights.sum()
    cx = weights @ x / total
    cy = weights @ y / total
    h = (x - cx).T @ ((y - cy) * weights[:, None])
    u, _s, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, cy - cx @ rotation.T
