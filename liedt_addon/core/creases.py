# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Crease repair: triangles that fold in the solved result are re-solved as turned rest triangles.

Where the folds come from (measured in docs/quality.md): the least-squares result folds at a few
triangles of the bent joints, where the pose-adaptive joint weights have freed them, and mostly not
where the ground truth itself is creased. A folded triangle is "locally inverted" as
:func:`.metrics.locally_inverted_mask` defines it: its normal points against the target-rest normal
carried by the best rotation R (Kabsch) of its neighbourhood, the triangle's vertices and their
one-rings, from the target rest to the result.

The repair takes the triangles folded in the result but not in the source pose (the source's own
creases are meant to transfer: onto the source's own rest a transfer stays the source pose), and
replaces their target edges (and those of ``rings`` rings of triangles around them) by their
target-rest edges turned by that R, which cannot be folded against R; then it solves again with the
same factorisation: one more back-substitution for a pose that folds, none for one that does not,
whose result is returned untouched (bit-identical, so every exactness property of the transfer
holds wherever nothing folds). The test runs on every triangle of every pose (with adaptive joint
weights: on those the pose distorts most, ``FOLD_CANDIDATE``) without a 3x3 SVD per triangle: R is
the polar factor of the neighbourhood's cross-covariance, found by scaled Newton iterations that
stop per triangle as soon as the sign of the test is certain. With adaptive joint weights the
second solve corrects the result on the target's one factor
(``least_squares.IteratedSystem.repair_solve``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from . import metrics
from .errors import ParameterError
from .lie_group import corner_indices, cross, dot, edges

# Chosen on the tuning split of the Anny protocol (bench/quality.py, docs/quality.md): repair
# passes (each a detection and, where something folds, one more back-substitution) and rings of
# neighbouring triangles repaired with the folded ones.
CREASE_PASSES = 1
CREASE_RINGS = 0
# With pose-adaptive joint weights, folds are looked for only among the triangles whose joint factor
# is below this: those the pose measurably distorts (in-plane distortion above about 0.0016) or
# that lie within the weights' smoothing rings of one; rigidly moved ones, transferred exactly at
# full weight, are skipped (a third to a tenth of the triangles are looked at on the Anny poses).
# The Joint-Aware solve also counts the factors from this one up as exactly 1
# (``solver.TargetSolver._reweighted``).
JOINT_CANDIDATE = 0.999
# Folds are looked for among the triangles whose joint factor is below this (about 60% of the
# joint candidates above on the Anny poses): every folded triangle measured had a factor below 0.16
# (docs/quality.md; 0.158 at most over the 48 tuning-split poses with the iterated solve).
FOLD_CANDIDATE = 0.5

# Newton iterations of the polar factor: the scaled iteration converges quadratically (a few steps
# for the conditioning of a surface patch); rows still undecided after this many use an SVD.
_NEWTON_STEPS = 12
# Cross-covariances with det(H) <= this x |H|^3 (reflections, flat or collinear neighbourhoods)
# go straight to the SVD, whose sign-corrected Kabsch rotation the Newton iteration cannot give.
_FLAT = 1e-9


def _neighbourhoods(faces: np.ndarray, n_vertices: int, dropped: np.ndarray) -> sp.csr_matrix:
    """(N, V) 0/1 rows: triangle k's vertices and their one-ring neighbours (as in
    :func:`.metrics.triangle_neighbourhoods`), without the vertices ``dropped``."""
    n = len(faces)
    T = sp.csr_matrix((np.ones(3 * n), (np.repeat(np.arange(n), 3), faces.ravel())),
                      shape=(n, n_vertices))
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    A = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    A = (A + A.T + sp.identity(n_vertices, format="csr")).tocsr()
    N = (T @ A).tocsr()
    N.data[:] = 1.0
    if len(dropped):
        keep = np.ones(n_vertices)
        keep[dropped] = 0.0
        N = (N @ sp.diags(keep)).tocsr()
        N.eliminate_zeros()
    return N


def _normals(P: np.ndarray, corners) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals, component-first (3, N), and the mask of triangles with one, for positions P
    given component-first (3, V) and the corner index arrays."""
    p0 = np.take(P, corners[0], axis=1)
    n = cross(np.take(P, corners[1], axis=1) - p0, np.take(P, corners[2], axis=1) - p0)
    ln = np.sqrt(dot(n, n))
    ok = ln > 0
    return n * (1.0 / np.where(ok, ln, 1.0)), ok


def _cofactors(z):
    """Cofactors of row-major 3x3 matrices given as 9 arrays: cof(Z) = det(Z) Z^-T."""
    z00, z01, z02, z10, z11, z12, z20, z21, z22 = z
    return [z11 * z22 - z12 * z21, z12 * z20 - z10 * z22, z10 * z21 - z11 * z20,
            z02 * z21 - z01 * z22, z00 * z22 - z02 * z20, z01 * z20 - z00 * z21,
            z01 * z12 - z02 * z11, z02 * z10 - z00 * z12, z00 * z11 - z01 * z10]


def _sum_squares(z):
    out = z[0] * z[0]
    for v in z[1:]:
        out += v * v
    return out


def _newton_step(z):
    """One scaled Newton step Z <- (g Z + Z^-T / g) / 2 of the polar factor (g: Frobenius
    scaling, |Z^-1|_F / |Z|_F = g^4), for matrices with det(Z) > 0 (9 arrays)."""
    cof = _cofactors(z)
    det = z[0] * cof[0] + z[1] * cof[1] + z[2] * cof[2]
    g = np.sqrt(np.sqrt(_sum_squares(cof) / _sum_squares(z)) / det)
    h = 0.5 / (g * det)
    g *= 0.5
    return [g * zi + h * ci for zi, ci in zip(z, cof)]


def _orthogonality_defect(z):
    """|Z^T Z - I|_F for 9 arrays."""
    c = [(z[i], z[3 + i], z[6 + i]) for i in range(3)]  # columns
    total = None
    for i in range(3):
        for k in range(i, 3):
            gik = c[i][0] * c[k][0] + c[i][1] * c[k][1] + c[i][2] * c[k][2]
            if i == k:
                gik -= 1.0
                term = gik * gik
            else:
                term = 2.0 * gik * gik
            total = term if total is None else total + term
    return np.sqrt(total)


def _carried_dot(z, a, b):
    """(Z a) . b for 9 arrays z and vectors as 3 arrays."""
    return ((z[0] * a[0] + z[1] * a[1] + z[2] * a[2]) * b[0]
            + (z[3] * a[0] + z[4] * a[1] + z[5] * a[2]) * b[1]
            + (z[6] * a[0] + z[7] * a[1] + z[8] * a[2]) * b[2])


def carried_normal_sign(z, a, b) -> np.ndarray:
    """sign((R a) . b) per row, (n,) in {-1, 0, 1}, for unit vectors a, b (3 arrays (n,) each) and
    R the rotation nearest to M (9 arrays (n,), row-major) with a reflection excluded: for M = H^T,
    H = sum a b^T the cross-covariance of a centred rest and result, R is their Kabsch rotation
    U diag(1, 1, det) V^T of M = U S V^T. For det(M) > 0 it is the polar factor of M, which
    Newton's iteration keeps while making Z orthogonal; |Z - R|_2 <= |Z^T Z - I|_F = eps, so a row
    is decided once |(Z a) . b| > eps. Other rows, and rows undecided after ``_NEWTON_STEPS``,
    use the SVD."""
    n = len(z[0])
    sign = np.zeros(n)
    M, A, B = z, a, b
    cof = _cofactors(z)
    det = z[0] * cof[0] + z[1] * cof[1] + z[2] * cof[2]
    fro2 = _sum_squares(z)
    with np.errstate(invalid="ignore"):
        newton = np.isfinite(det) & (det > _FLAT * fro2 * np.sqrt(fro2))
    rows = np.flatnonzero(newton)
    # The first step from the cofactors at hand (one step decides almost nothing: no test).
    if len(rows) < n:
        z, cof, det, fro2, a, b = ([v[rows] for v in u] if isinstance(u, list) else u[rows]
                                   for u in (z, cof, det, fro2, a, b))
    if len(rows):
        g = np.sqrt(np.sqrt(_sum_squares(cof) / fro2) / det)
        h = 0.5 / (g * det)
        g *= 0.5
        z = [g * zi + h * ci for zi, ci in zip(z, cof)]
    for _ in range(_NEWTON_STEPS - 1):
        if not len(rows):
            break
        z = _newton_step(z)
        s = _carried_dot(z, a, b)
        done = np.abs(s) > _orthogonality_defect(z)
        sign[rows[done]] = np.sign(s[done])
        keep = np.flatnonzero(~done)
        rows = rows[keep]
        if len(keep) < len(done):
            z, a, b = ([v[keep] for v in u] for u in (z, a, b))
    rest = np.concatenate([np.flatnonzero(~newton), rows])
    if len(rest):
        Mr = np.stack([v[rest] for v in M], axis=-1).reshape(-1, 3, 3)
        Mr[~np.isfinite(Mr).all(axis=(1, 2))] = 0.0
        U, _, Vt = np.linalg.svd(Mr)
        d = np.sign(np.linalg.det(U @ Vt))
        U[..., :, 2] *= np.where(d == 0, 1.0, d)[:, None]
        R = U @ Vt
        ar = np.stack([v[rest] for v in A], axis=-1)
        br = np.stack([v[rest] for v in B], axis=-1)
        sign[rest] = np.sign(np.einsum("kij,kj,ki->k", R, ar, br))
    return sign


class CreaseRepair:
    """Detection and repair of locally inverted triangles for one topology (see the module
    docstring). ``faces`` (N, 3); ``loose`` vertices (in no weighted triangle: not solved, placed
    afterwards) take no part in the neighbourhoods. The neighbourhood operator costs about 12
    nonzeros per triangle."""

    def __init__(self, faces: np.ndarray, n_vertices: int, loose=(), passes: int = CREASE_PASSES,
                 rings: int = CREASE_RINGS, welded_faces: np.ndarray | None = None):
        """``welded_faces``: the faces with the duplicates of a split mesh's seams replaced by
        their representatives (:mod:`.seams`): the neighbourhoods reach across the seams, as on
        the unsplit mesh (None: ``faces``)."""
        self.faces, self.n_vertices = faces, n_vertices
        self._corners = corner_indices(faces)
        self.passes, self.rings = passes, rings
        self.neighbourhoods = _neighbourhoods(faces if welded_faces is None else welded_faces,
                                              n_vertices, np.asarray(loose, dtype=np.intp))
        self.count = np.asarray(self.neighbourhoods.sum(axis=1)).ravel()
        self.inv_count = np.divide(1.0, self.count, out=np.zeros_like(self.count),
                                   where=self.count > 0)
        self._adjacency = None  # triangles sharing a vertex, built when rings are repaired
        # ((rest, its terms), ...), newest first: the target rest and the source rest a repair
        # tests the source's own creases against. One tuple, so threads see whole entries.
        self._rest_terms = ()

    def _terms(self, rest: np.ndarray):
        """What :meth:`folded` needs of the rest shape (kept for the last two rests seen): its
        neighbourhood sums and unit normals component-first, and its edges."""
        cached = self._rest_terms
        for seen, terms in cached:
            if seen is rest:
                return terms
        n_rest, ok = _normals(np.ascontiguousarray(rest.T), self._corners)
        terms = (np.ascontiguousarray((self.neighbourhoods @ rest).T), n_rest, ok,
                 *edges(rest, self.faces, self._corners))
        self._rest_terms = ((rest, terms),) + cached[:1]
        return terms

    def folded(self, rest: np.ndarray, X: np.ndarray, among: np.ndarray | None = None
               ) -> np.ndarray:
        """(N,) mask of the triangles of X (V, 3) locally inverted against ``rest``, looking only
        at the triangles ``among`` (a mask; None: all)."""
        sa, n_rest, ok_rest, _, _ = self._terms(rest)
        P = np.ascontiguousarray(X.T)
        mask = np.zeros(len(self.faces), dtype=bool)
        idx = None
        if among is None:
            n_x, ok_x = _normals(P, self._corners)
            cand = ok_rest & ok_x & (self.count > 0)
            if not cand.all():
                idx = np.flatnonzero(cand)
                n_x = n_x[:, idx]
        else:
            # The result's normals of the candidates only (a tenth to a third of the mesh).
            idx = np.flatnonzero(ok_rest & (self.count > 0) & among)
            n_x, ok_x = _normals(P, [np.take(c, idx) for c in self._corners])
            idx, n_x = idx[ok_x], n_x[:, ok_x]
        if idx is not None and not len(idx):
            return mask
        # Neighbourhood sums of X and of the products rest_i X_j in one pass, over the vertices
        # the tested neighbourhoods touch only (a few for a pose that barely folds).
        if idx is None:
            N, inv_count, a, b = self.neighbourhoods, self.inv_count, rest, X
        else:
            N, (a, b) = metrics.touched_columns(self.neighbourhoods[idx], rest, X)
            sa, n_rest, inv_count = (v[..., idx] for v in (sa, n_rest, self.inv_count))
        prod = np.empty((len(b), 12))
        prod[:, :9] = (a[:, :, None] * b[:, None, :]).reshape(len(b), 9)
        prod[:, 9:] = b
        sums = np.ascontiguousarray((N @ prod).T)
        # M = H^T, H = sum a b^T - (sum a)(sum b)^T / n: M_ij = H_ji.
        sbc = sums[9:] * inv_count
        z = [sums[3 * j + i] - sa[j] * sbc[i] for i in range(3) for j in range(3)]
        folded = carried_normal_sign(z, list(n_rest), list(n_x)) < 0.0
        if idx is None:
            return folded
        mask[idx] = folded
        return mask

    def repair(self, system, T4: np.ndarray, X: np.ndarray, rest: np.ndarray,
               source_rest: np.ndarray, posed: np.ndarray, joint=None,
               offsets=None) -> np.ndarray:
        """X (V, 3, K) = system.solve(T4) for posed sources ``posed`` (K, V, 3) of
        ``source_rest``, with the triangles that fold in X but not in their source pose (the
        source's own creases are meant to transfer) repaired; X itself when none does.
        ``rest``: the target rest of the transfer. ``joint``: the poses' joint factors (K, N) of an
        adaptive solve, or None; with them only the triangles below ``FOLD_CANDIDATE`` are
        looked at. ``offsets``: the seams' (``system.solve``), or None."""
        among = None if joint is None else np.asarray(joint) < FOLD_CANDIDATE
        todo = list(range(X.shape[2]))
        out = X
        replaced = None
        for _ in range(self.passes):
            fixes = []
            for k in todo:
                mask = self.folded(rest, out[:, :, k], None if among is None else among[k])
                if mask.any():
                    # The source's own creases are meant to transfer: keep them (the same test on
                    # the source pose, among the folds found).
                    mask &= ~self.folded(source_rest, posed[k], mask)
                if mask.any():
                    fixes.append((k, mask))
            if not fixes:
                break
            if replaced is None:
                replaced, out = T4.copy(), X.copy()
            cols = [k for k, _ in fixes]
            regions = []
            for k, mask in fixes:
                regions.append(self._grow(mask))
                self._replace(replaced[..., k], regions[-1], out[:, :, k], rest)
            seamed = () if offsets is None else (np.ascontiguousarray(offsets[..., cols]),)
            out[:, :, cols] = system.repair_solve(np.ascontiguousarray(replaced[..., cols]),
                                                  out[:, :, cols], regions, cols, *seamed)
            todo = cols
        return out

    def _grow(self, mask: np.ndarray) -> np.ndarray:
        """``mask`` and ``rings`` rings of triangles around it (sharing a vertex)."""
        if self.rings and self._adjacency is None:
            n = len(self.faces)
            T = sp.csr_matrix((np.ones(3 * n), (np.repeat(np.arange(n), 3), self.faces.ravel())),
                              shape=(n, self.n_vertices))
            self._adjacency = (T @ T.T).tocsr()
        region = mask
        for _ in range(self.rings):
            region = (self._adjacency @ region.astype(np.float64)) > 0
        return region

    def _replace(self, T: np.ndarray, region: np.ndarray, X: np.ndarray, rest: np.ndarray):
        """Target edges T (3, 2, N) of the triangles ``region``: their rest edges turned by the
        Kabsch rotation of their neighbourhood from ``rest`` to the current result X."""
        e1, e2 = self._terms(rest)[3:]
        idx = np.flatnonzero(region)
        R = metrics.neighbourhood_rotations(X, rest, self.neighbourhoods, idx)
        T[:, 0, idx] = np.einsum("kij,kj->ik", R, e1[idx])
        T[:, 1, idx] = np.einsum("kij,kj->ik", R, e2[idx])


def solve(system, T4: np.ndarray, repair: CreaseRepair | None, target_rest: np.ndarray,
          source_rest: np.ndarray, posed: np.ndarray, joint=None, offsets=None) -> np.ndarray:
    """``system.solve(T4, offsets)`` for the posed sources ``posed`` (K, V, 3), repaired by
    ``repair`` (None: as solved; see :meth:`CreaseRepair.repair`, also for ``joint``;
    ``offsets``: the seams', :meth:`.least_squares.LeastSquaresSystem.solve`)."""
    X = system.solve(T4) if offsets is None else system.solve(T4, offsets)
    return X if repair is None else repair.repair(system, T4, X, target_rest, source_rest, posed,
                                                  joint, offsets)


def checked(repair_creases, adaptive: bool) -> bool:
    """The ``repair_creases`` option validated; None: on with the adaptive joint weights (where the
    per-pose factorisation dwarfs the detection, and the freed joint triangles fold), off without
    (where the detection would triple the cost of a pose; docs/quality.md)."""
    if repair_creases is None:
        return bool(adaptive)
    if not isinstance(repair_creases, (bool, np.bool_)):
        raise ParameterError(
            f"repair_creases must be True, False or None, got {repair_creases!r}")
    return bool(repair_creases)
