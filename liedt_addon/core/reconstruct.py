"""Vertices from per-triangle target edges: one sparse factorisation, many back-substitutions.

The energy is sum_k tr((E_k(x) - T_k) M_k (E_k(x) - T_k)^T) over triangles k, where E_k(x) is the
3x2 edge matrix of triangle k in the unknown mesh, T_k its target edges and M_k a 2x2 weight that
depends only on the target rest triangle:
- ``"area"`` (default): the residuals of all three edges (e1, e2, e2 - e1, so the energy does not
  depend on which corner is v0), weighted by area_k / mean area. Slivers get almost no weight.
- ``"gradient"``: M_k = area_k (G_k)^-1 with G_k the rest edge Gram matrix, the area-weighted
  deformation-gradient energy of Sumner & Popovic / Botsch et al. (normal matrix = cotangent
  Laplacian).
- ``"uniform"``: the residuals of all three edges, unweighted (what several public ports do).
Measured on the Anny protocol (bench/weighting.py, 160 transfers): mean per-vertex error lie / sumner
9.16 / 8.34 mm with "area", 9.89 / 8.98 with "gradient", 9.34 / 8.49 with "uniform"; "gradient" has
the lowest normal error (1.08 vs 1.20 degrees for lie). Vertex accuracy decides the default.
The normal matrix is a graph Laplacian, singular once per connected component: one anchor vertex per
component is held at the origin and the component is translated afterwards (``ComponentPlacement``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from .errors import ParameterError, TopologyError
from .lie_group import canonical_frames, edges

WEIGHTINGS = ("gradient", "area", "uniform")

# Right-hand sides per SuperLU solve call. Measured on an idle 2-core machine (ms per column):
# 13.7k-vertex body 0.53 / 0.44 / 0.40 / 0.41 and 60k-vertex torus 5.2 / 4.1 / 3.6 / 3.5 for
# 3 / 6 / 12 / 24 columns. (Under heavy load from other processes wide blocks looked slower.)
SOLVE_COLUMNS = 12


# Placement of a secondary component uses this many nearby vertices of larger components.
NEIGHBOURHOOD_SIZE = 24


def edge_weights(rest: np.ndarray, faces: np.ndarray, weighting: str, mask: np.ndarray):
    """Per-triangle 2x2 weights M_k (N, 2, 2) and the mask of triangles that got a weight (``mask``
    without those whose area is exactly zero); zero weights elsewhere."""
    if weighting not in WEIGHTINGS:
        raise ParameterError(f"unknown weighting {weighting!r}; expected one of {', '.join(WEIGHTINGS)}")
    e1, e2 = edges(rest, faces)
    g11 = np.einsum("ki,ki->k", e1, e1)
    g12 = np.einsum("ki,ki->k", e1, e2)
    g22 = np.einsum("ki,ki->k", e2, e2)
    # |e1 x e2|, not sqrt(g11 g22 - g12^2): the Gram form cancels to 0 for corner sines below ~1e-8
    # and left vertices with an all-zero row (a singular factor).
    twice_area = np.linalg.norm(np.cross(e1, e2), axis=1)
    m = mask & (twice_area > 0)
    M = np.zeros((len(faces), 2, 2))
    if weighting == "gradient":
        # area * G^-1 = adj(G) / (2 * twice_area): finite for every masked-in (non-degenerate) triangle.
        scale = np.zeros_like(twice_area)
        scale[m] = 1.0 / (2.0 * twice_area[m])
        M[:, 0, 0], M[:, 0, 1], M[:, 1, 1] = g22 * scale, -g12 * scale, g11 * scale
        M[:, 1, 0] = M[:, 0, 1]
    else:
        # All three edges: |a|^2 + |b|^2 + |b - a|^2 = tr(D [[2, -1], [-1, 2]] D^T).
        if weighting == "area":
            mean = twice_area[m].mean() if m.any() else 1.0
            w = np.where(m, twice_area / mean, 0.0)
        else:
            w = m.astype(float)
        M[:, 0, 0] = M[:, 1, 1] = 2.0 * w
        M[:, 0, 1] = M[:, 1, 0] = -w
    return M, m


# Pose-adaptive weights (``joint_weights``), chosen on a tuning split of the Anny protocol and
# measured on held-out subject pairs and poses in docs/quality.md (bench/quality.py).
JOINT_DISTORTION = 0.05
JOINT_SMOOTHING = 3


class JointWeights:
    """Per-triangle weight factors in (0, 1] for posed sources of one source rest (call it with a
    posed (V, 3)): 1 / (1 + (d / distortion)^2), d = |log(s1 / s2)| of the singular values of the
    source triangle's in-plane map rest -> posed (0 for a rigidly moved or uniformly scaled
    triangle, whatever its orientation, size or corner order), then averaged ``smoothing`` times
    over the triangles sharing a vertex. Triangles the pose moves rigidly (bones) keep full weight;
    those it bends (joints, whose deformation depends on the body's shape and so transfers least
    well) count less, which removes most of the drift of hands and feet (docs/quality.md).
    Triangles outside ``mask`` (no weight in the solve) take no part in the averaging, so such a
    triangle acts exactly as if it were absent; triangles degenerate in the source rest have no
    distortion to measure and count as rigid. Everything but the posed frames is computed once."""

    def __init__(self, source_rest, faces, mask=None, distortion: float = JOINT_DISTORTION,
                 smoothing: int = JOINT_SMOOTHING):
        n = len(faces)
        self.faces, self.distortion, self.smoothing = faces, distortion, smoothing
        self.mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        _, self.a1, self.a2, self.b2, self.source_ok = canonical_frames(*edges(source_rest, faces))
        self.average = None
        if smoothing:
            rows = np.repeat(np.arange(n), 3)
            T = sp.csr_matrix((self.mask[rows].astype(float), (rows, faces.ravel())),
                              shape=(n, len(source_rest)))
            A = (T @ T.T).tocsr()
            deg = np.asarray(A.sum(axis=1)).ravel()
            self.average = sp.diags(np.divide(1.0, deg, out=np.zeros(n), where=deg > 0)) @ A

    def __call__(self, posed) -> np.ndarray:
        _, c1, c2, d2, _ = canonical_frames(*edges(posed, self.faces))
        # C01 C00^-1 is upper triangular [[m00, m01], [0, m11]] with m00, m11 > 0 (degenerate
        # triangles have unit placeholder coordinates): s1 s2 = m00 m11, s1^2 + s2^2 = |M|_F^2.
        m00, m01, m11 = c1 / self.a1, (c2 - c1 * self.a2 / self.a1) / self.b2, d2 / self.b2
        fro, det = m00**2 + m01**2 + m11**2, m00 * m11
        d = np.log((fro + np.sqrt(np.maximum(fro**2 - 4.0 * det**2, 0.0))) / (2.0 * det))
        f = np.where(self.source_ok, 1.0 / (1.0 + (d / self.distortion) ** 2), 1.0)
        for _ in range(self.smoothing):
            f = np.where(self.mask, self.average @ f, f)
        return f


def joint_weights(source_rest, posed, faces, distortion: float = JOINT_DISTORTION,
                  smoothing: int = JOINT_SMOOTHING, mask: np.ndarray | None = None) -> np.ndarray:
    """:class:`JointWeights` for one posed source in one call."""
    return JointWeights(source_rest, faces, mask, distortion, smoothing)(posed)


class LeastSquaresReconstruction:
    """Factorised normal equations for one topology, one target rest shape and one weighting;
    ``triangle_scale`` (N,) > 0 optionally multiplies each triangle's weight (``JointWeights``)."""

    def __init__(self, faces: np.ndarray, n_vertices: int, rest: np.ndarray, weighting: str,
                 mask: np.ndarray, triangle_scale: np.ndarray | None = None):
        self.n_vertices = n_vertices
        n_tris = len(faces)
        M, mask = edge_weights(rest, faces, weighting, mask)
        if triangle_scale is not None:
            M = M * triangle_scale[:, None, None]
        f0, f1, f2 = faces[:, 0], faces[:, 1], faces[:, 2]

        # Local stiffness c M c^T with c = [[-1, -1], [1, 0], [0, 1]] (rows: v0, v1, v2).
        m00, m01, m11 = M[:, 0, 0], M[:, 0, 1], M[:, 1, 1]
        k = {
            (0, 0): m00 + 2 * m01 + m11, (1, 1): m00, (2, 2): m11,
            (0, 1): -(m00 + m01), (0, 2): -(m01 + m11), (1, 2): m01,
        }
        corners = (f0, f1, f2)
        rows, cols, vals = [], [], []
        for (i, j), v in k.items():
            rows.append(corners[i]), cols.append(corners[j]), vals.append(v)
            if i != j:
                rows.append(corners[j]), cols.append(corners[i]), vals.append(v)
        L = sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(n_vertices, n_vertices),
        )

        # B = G^T M: right-hand side operator from stacked target edges (2N rows) to vertices.
        # Column j*N + k holds edge j of triangle k: -(M0j + M1j) at v0, M0j at v1, M1j at v2.
        col = np.arange(n_tris)
        b_rows = np.concatenate([f0, f0, f1, f1, f2, f2])
        b_cols = np.concatenate([col, col + n_tris] * 3)
        b_vals = np.concatenate([
            -(M[:, 0, 0] + M[:, 1, 0]), -(M[:, 0, 1] + M[:, 1, 1]),
            M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1],
        ])
        self.B = sp.csr_matrix((b_vals, (b_rows, b_cols)), shape=(n_vertices, 2 * n_tris))

        # Vertices touched by a weighted triangle are solved; the rest follow their offsets.
        used = np.zeros(n_vertices, dtype=bool)
        used[faces[mask].ravel()] = True
        self.used = used
        weighted = faces[mask]
        adj = sp.csr_matrix(
            (np.ones(3 * len(weighted)),
             (np.concatenate([weighted[:, 0], weighted[:, 1], weighted[:, 2]]),
              np.concatenate([weighted[:, 1], weighted[:, 2], weighted[:, 0]]))),
            shape=(n_vertices, n_vertices),
        )
        _, labels = connected_components(adj, directed=False)
        labels = np.where(used, labels, -1)
        comp_ids = np.unique(labels[used])
        used_idx = np.flatnonzero(used)
        # Components as vertex index arrays, largest first (the root of the placement).
        order = np.argsort(labels[used], kind="stable")
        split = np.searchsorted(labels[used][order], comp_ids[1:])
        comps = np.split(used_idx[order], split) if len(used_idx) else []
        self.components = sorted(comps, key=len, reverse=True)
        anchors = np.array([c[0] for c in self.components], dtype=np.int64)
        free = used.copy()
        free[anchors] = False
        self.solved = np.flatnonzero(free)
        self._lu = None
        if len(self.solved):
            Lr = L[self.solved][:, self.solved].tocsc()
            # The reduced Laplacian is symmetric positive definite: symmetric ordering, no pivoting.
            try:
                self._lu = splu(Lr, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                options={"SymmetricMode": True})
            except RuntimeError as exc:  # a singular factor: say so in the engine's own terms
                raise TopologyError(
                    f"the least-squares system of this mesh is singular ({exc}); the target rest "
                    "probably has triangles too thin for float64") from None

    def solve(self, T4: np.ndarray) -> np.ndarray:
        """Vertices (V, 3, K) best matching target edges T4 (3, 2, N, K) (coordinate, edge,
        triangle, pose). Each component comes out with its anchor at the origin; unused vertices
        are zero."""
        N, K = T4.shape[2], T4.shape[3]
        rhs = np.concatenate([self.B @ T4[c].reshape(2 * N, K) for c in range(3)], axis=1)
        X = np.zeros((self.n_vertices, 3 * K))
        if self._lu is not None:
            b = np.asfortranarray(rhs[self.solved])
            x = np.empty_like(b)
            step = SOLVE_COLUMNS
            for c in range(0, b.shape[1], step):
                x[:, c:c + step] = self._lu.solve(b[:, c:c + step])
            X[self.solved] = x
        return X.reshape(self.n_vertices, 3, K)


def _rms_radius(P: np.ndarray) -> np.ndarray:
    """Root-mean-square distance of points (..., n, 3) from their centroid."""
    c = P - P.mean(axis=-2, keepdims=True)
    return np.sqrt(np.einsum("...ni,...ni->...", c, c) / P.shape[-2])


def _scale_ratio(target: np.ndarray, source: np.ndarray) -> float:
    rs = _rms_radius(source)
    return float(_rms_radius(target) / rs) if rs > 0 else 1.0


def similarity_fit(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (..., 3, 3) and scale c (...) minimising |c R (A - mean A) - (B - mean B)|
    (Umeyama), batched over leading axes; reflections are excluded."""
    A = A - A.mean(axis=-2, keepdims=True)
    B = B - B.mean(axis=-2, keepdims=True)
    U, sv, Vt = np.linalg.svd(np.swapaxes(A, -1, -2) @ B)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros(d.shape + (3, 3))
    D[..., 0, 0] = D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    var = np.einsum("...ni,...ni->...", A, A)
    trace = sv[..., 0] + sv[..., 1] + d * sv[..., 2]
    scale = np.divide(trace, var, out=np.ones_like(trace), where=var > 0)
    return np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2), scale


def kabsch_rotation(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Rotations R (..., 3, 3) minimising |R (A - mean A) - (B - mean B)|, batched over leading axes."""
    return similarity_fit(A, B)[0]


class ComponentPlacement:
    """Places solved components (each known up to translation) so that each follows its source motion.

    - The largest component keeps the target rest centroid moved by the source's centroid motion,
      scaled by the target/source size ratio.
    - Every other component is attached to nearby vertices of larger, already placed components:
      its centroid offset from that neighbourhood is carried by the neighbourhood's best similarity
      motion in the result, plus what the source's own similarity motion did not explain (carried
      into the target's frame and scaled by size). This is exact for identity transfers, uniformly
      scaled targets, rigid motions or uniform scalings of the source, and every strength of those.
    - Vertices in no weighted triangle copy their source offset, scaled by the whole mesh's size ratio.
    """

    def __init__(self, components: list[np.ndarray], used: np.ndarray, target_rest: np.ndarray):
        n = len(target_rest)
        self.components = components
        self.loose = np.flatnonzero(~used)
        label = np.full(n, -1, dtype=np.int64)
        for i, comp in enumerate(components):
            label[comp] = i
        self.label = np.maximum(label, 0)  # loose vertices are overwritten after the shift
        sizes = np.array([len(c) for c in components], dtype=float)
        idx = np.flatnonzero(used)
        self.mean_op = sp.csr_matrix((1.0 / sizes[label[idx]], (label[idx], idx)),
                                     shape=(len(components), n)) if len(components) else None
        self.neighbourhoods: list[np.ndarray] = []
        placed = components[0] if components else np.zeros(0, dtype=np.int64)
        for comp in components[1:]:
            k = min(NEIGHBOURHOOD_SIZE, len(placed))
            _, nearest = cKDTree(target_rest[placed]).query(target_rest[comp].mean(axis=0), k=k)
            self.neighbourhoods.append(placed[np.atleast_1d(nearest)])
            placed = np.concatenate([placed, comp])
        self.mesh = idx if len(idx) else np.arange(n)

    def rest_terms(self, source_rest, target_rest) -> dict:
        """Quantities of :meth:`place` that depend only on the two rest shapes (compute once)."""
        mesh = self.mesh
        terms = {"loose_scale": _scale_ratio(target_rest[mesh], source_rest[mesh])}
        if self.components:
            terms["src_c"] = self.mean_op @ source_rest
            terms["tgt_c"] = self.mean_op @ target_rest
            root = self.components[0]
            terms["root_sigma"] = _scale_ratio(target_rest[root], source_rest[root])
            children = []
            for ci, nb in enumerate(self.neighbourhoods, start=1):
                pts = np.concatenate([nb, self.components[ci]])
                children.append((
                    nb, _scale_ratio(target_rest[pts], source_rest[pts]),
                    terms["src_c"][ci] - source_rest[nb].mean(axis=0),
                    terms["tgt_c"][ci] - target_rest[nb].mean(axis=0),
                ))
            terms["children"] = children
        return terms

    def place(self, Xv: np.ndarray, source_rest: np.ndarray, Pv: np.ndarray,
              target_rest: np.ndarray, vertex_strength: np.ndarray, terms: dict) -> np.ndarray:
        """Placed vertices (K, V, 3) from solved components Xv (V, 3, K); posed sources Pv (3, K, V).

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
            out[:, lv] = target_rest[lv] + (terms["loose_scale"] * vertex_strength[lv])[:, None] * (
                Pv[..., lv].transpose(1, 2, 0) - source_rest[lv])
        return out
