# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-triangle deformation transfer: target edges for every triangle, before reconstruction.

``LieTriangleTransfer`` is the paper's eq. 9, T11 = (A R01)^T P S R10 T10 with A = R10 R00^T, read
as "apply the source's in-plane deformation P S to the target triangle in its own canonical frame,
then the world rotation W = R01^T R00 that carried the source triangle from rest to pose".
``SumnerTriangleTransfer`` is Sumner & Popovic 2004 (fourth vertex, Q = V' V^-1) as the baseline.

Both prepare everything that depends only on the rest shapes once. Per call they take posed sources
component-first, ``Pv`` (3, K, V), and return target edges ``T4`` (3, 2, N, K): coordinate, edge
(e1 or e2), triangle, pose. Each pose is computed on contiguous (3, N) arrays that fit in cache,
which is what makes a pose cost a few milliseconds. ``strength`` per triangle scales the
deformation: on the group (geodesic) for the Lie method, linearly (I + t (Q - I)) for Sumner, which
has no group structure. Triangles degenerate in a rest shape (and, for the Lie method, collapsed by
the pose, which the group cannot represent) copy the source's edge offsets instead; those degenerate
in the target rest also get zero weight in the solve.
"""

from __future__ import annotations

from functools import cached_property, partial

import numpy as np

from . import threads
from .fits import kabsch_rotation
from .joint_weights import log_ratio
from .lie_group import (
    DEGENERATE_SINE,
    canonical_axes,
    canonical_coordinates,
    canonical_frames,
    corner_indices,
    cross,
    deformation_power,
    dot,
    edges,
    inplane_deformation,
)

# Triangles per block of the per-pose arithmetic: (3, 16384) float64 temporaries are 384 KiB, so the
# dozen alive at once fit in a 2 MiB L2 cache.
TRIANGLE_BLOCK = 16384
# From this many vertices the posed positions no longer fit a core's L2 cache (24 bytes each), and
# each pose first gathers them in the order the triangles first use them (``_pose_order``).
POSE_ORDER_MIN_VERTICES = 100_000
# Blocks per work thread at least (``threads.in_parts``): a 27k-triangle pose (2 blocks) gained
# nothing from two threads, a 110k one (7 blocks) 13% of its kernel time.
THREAD_MIN_BLOCKS = 3


def _apply(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", M, v)


def _first(v: np.ndarray) -> np.ndarray:
    """(N, 3) rest vectors as component-first (3, N)."""
    return np.ascontiguousarray(v.T)


def _pose_order(corners, n_vertices: int):
    """(order, corners): the used vertices in the order the triangles first reference them, and
    the corner index arrays renumbered into it; (None, corners) when that is the vertices' own
    order. Consecutive triangles then gather nearby positions: on the 1.75M-triangle subdivided
    body a pose's nine corner gathers took 63-65 ms instead of 153-195 ms, for 27-29 ms more to
    gather the posed vertices into the order once."""
    flat = np.stack(corners, axis=1).ravel()  # triangle by triangle, corners in order
    position = np.arange(len(flat), dtype=np.intp)
    # One of each vertex's positions in ``flat`` (the first, as numpy assigns in order; any one
    # keeps the order valid, only less local), then each vertex once, at that position.
    first = np.full(n_vertices, -1, dtype=np.intp)
    first[flat[::-1]] = position[::-1]
    order = flat[first[flat] == position]
    del flat, position, first
    if len(order) == n_vertices and (order == np.arange(n_vertices)).all():
        return None, corners
    renumber = np.empty(n_vertices, dtype=np.intp)
    renumber[order] = np.arange(len(order), dtype=np.intp)
    return order, [np.take(renumber, c) for c in corners]


def first_edges(positions: np.ndarray, corners) -> tuple[np.ndarray, np.ndarray]:
    """Edges e1, e2 of every triangle, component-first (3, N), from positions (V, 3) and the
    faces' corner index arrays: gathered straight into the layout the arithmetic uses."""
    P = np.ascontiguousarray(positions.T)
    p0 = np.take(P, corners[0], axis=1)
    return np.take(P, corners[1], axis=1) - p0, np.take(P, corners[2], axis=1) - p0


def valid_triangles(rest: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N,) mask of triangles of ``rest`` that have a canonical frame (not degenerate)."""
    return canonical_coordinates(*first_edges(rest, corner_indices(faces)))[-1]


def _frame_matrices(axes) -> np.ndarray:
    """Rotations (N, 3, 3) with rows x, y, z from component-first axes (3, N)."""
    return np.stack([a.T for a in axes[:3]], axis=1)


class _TriangleTransfer:
    # Whether ``_prepare`` reads the target rest's canonical axes; else only which triangles have
    # one is needed, which the solver knows already (``target_valid``).
    USES_TARGET_AXES = True

    def __init__(self, source_rest: np.ndarray, target_rest: np.ndarray, faces: np.ndarray,
                 target_valid: np.ndarray | None = None, distinct: np.ndarray | None = None):
        """``target_valid``: ``valid_triangles(target_rest, faces)`` if the caller has it.
        ``distinct``: (V,) mask of the vertices a fit over the whole rest shapes counts (a split
        mesh's seams count each point once, :mod:`.seams`); None: all."""
        self.faces = faces
        self._corners = corner_indices(faces)
        # Rest edges component-first (3, N) only: every other per-triangle array derives from them
        # (3x3 frames are rebuilt from them on demand, ``R00``).
        self.src_f1, self.src_f2 = first_edges(source_rest, self._corners)
        self.tgt_f1, self.tgt_f2 = first_edges(target_rest, self._corners)
        src_axes = canonical_axes(self.src_f1, self.src_f2)
        tgt_axes = None
        if self.USES_TARGET_AXES or target_valid is None:
            tgt_axes = canonical_axes(self.tgt_f1, self.tgt_f2)
            target_valid = tgt_axes[-1]
        # Per pose the corners index the posed vertices gathered into _vertex_order (None: as
        # given).
        self._vertex_order = None
        if len(source_rest) >= POSE_ORDER_MIN_VERTICES:
            self._vertex_order, self._corners = _pose_order(self._corners, len(source_rest))
        # The solve's weights may depend on the target rest only (the factorisation is cached per
        # target and reused with other source bases); source-degenerate triangles keep their weight
        # and copy offsets.
        self.target_valid = target_valid
        self.rest_valid = src_axes[-1] & self.target_valid
        self._prepare(src_axes, tgt_axes)

    @cached_property
    def R00(self) -> np.ndarray:
        """Canonical rotations (N, 3, 3) of the source rest triangles (rows x, y, z), built on
        first use (strength paths, deformation matrices)."""
        return _frame_matrices(canonical_axes(self.src_f1, self.src_f2))

    @cached_property
    def R10(self) -> np.ndarray:
        """Canonical rotations (N, 3, 3) of the target rest triangles, built on first use."""
        return _frame_matrices(canonical_axes(self.tgt_f1, self.tgt_f2))

    # Whether ``target_edges`` can also give each triangle's in-plane distortion (``distortion``).
    MEASURES_DISTORTION = False

    def target_edges(self, Pv: np.ndarray, t: np.ndarray | None = None,
                     distortion: np.ndarray | None = None) -> np.ndarray:
        """Target edges T4 (3, 2, N, K) for posed sources Pv (3, K, V); ``t`` None or (N,)
        strengths. T4[c] reshaped to (2N, K) is the right-hand side layout of the solve, with no
        copy. ``distortion`` (N, K), where ``MEASURES_DISTORTION``: filled with each source
        triangle's in-plane distortion rest -> posed at full strength
        (:func:`.joint_weights.log_ratio`), from the same pass."""
        n_tris = len(self._corners[0])
        T4 = np.empty((3, 2, n_tris, Pv.shape[1]))
        n_blocks = -(-n_tris // TRIANGLE_BLOCK)
        # One pose and one block of triangles at a time: the (3, block) temporaries stay in cache
        # (measured: a 120k-triangle pose in one piece took 19 ms, about twice the blocked time).
        # Large meshes share a pose's blocks between the work threads.
        for k in range(Pv.shape[1]):
            P = Pv[:, k] if self._vertex_order is None else np.take(Pv[:, k], self._vertex_order,
                                                                    axis=1)
            d = None if distortion is None else distortion[:, k]
            threads.in_parts(partial(self._blocks, P, t, T4[..., k], d), n_blocks,
                             n_blocks // THREAD_MIN_BLOCKS)
        return T4

    def _blocks(self, P: np.ndarray, t, out4: np.ndarray, dist, first: int, stop: int) -> None:
        """Target edges of one pose's triangle blocks first..stop-1 into out4 (3, 2, N), from its
        posed vertices P (3, V) in the corners' order (and distortions into ``dist`` (N,), or
        None)."""
        f0, f1, f2 = self._corners
        for start in range(first * TRIANGLE_BLOCK, stop * TRIANGLE_BLOCK, TRIANGLE_BLOCK):
            sl = slice(start, start + TRIANGLE_BLOCK)
            p0 = np.take(P, f0[sl], axis=1)
            pe1, pe2 = np.take(P, f1[sl], axis=1) - p0, np.take(P, f2[sl], axis=1) - p0
            out = out4[:, :, sl]
            tk = None if t is None else np.asarray(t)[sl]
            ok = (self._transfer(pe1, pe2, tk, out, sl) if dist is None
                  else self._transfer(pe1, pe2, tk, out, sl, dist[sl]))
            bad = np.flatnonzero(~(ok & self.rest_valid[sl]))
            if len(bad):
                # Copied offsets at those triangles only (the whole block through np.where cost
                # about 1 ms a pose on a body whose eyes' re-sampled triangles are degenerate).
                tt = 1.0 if tk is None else tk[bad]
                at = start + bad
                for j, (pe, se, te) in enumerate(((pe1, self.src_f1, self.tgt_f1),
                                                  (pe2, self.src_f2, self.tgt_f2))):
                    out[:, j, bad] = te[:, at] + tt * (pe[:, bad] - se[:, at])


class LieTriangleTransfer(_TriangleTransfer):
    """The paper's transfer on SO(3) x G_P x G_S (6 DoF per triangle, determinant > 0)."""

    MEASURES_DISTORTION = True

    def _prepare(self, src_axes, tgt_axes):
        x0, y0, z0, self.a1, self.a2, self.b2, self.source_ok = src_axes
        x1, y1, _, self.p1, self.p2, self.q2, _ = tgt_axes
        # Target canonical axes seen from the source rest frame: R00 x10 and R00 y10. With them the
        # full transfer W R10^T P S R10 T10 = R01^T (R00 R10^T P S C10) needs no 3x3 products per
        # pose.
        self.alpha = np.stack([dot(x0, x1), dot(y0, x1), dot(z0, x1)])
        self.beta = np.stack([dot(x0, y1), dot(y0, y1), dot(z0, y1)])

    @property
    def stretch_frame(self) -> np.ndarray:
        """Frame (rows) in which the source's P S acts on the target: eq. 9's target canonical
        frame."""
        return self.R10

    def group_elements(self, pe1, pe2, sl=slice(None)):
        """(W, S, F, H, valid) of the source deformation rest -> posed for edges (..., N, 3) of
        the triangles ``sl``."""
        R01, c1, c2, d2, ok = canonical_frames(pe1, pe2)
        S, F, H = inplane_deformation(self.a1[sl], self.a2[sl], self.b2[sl], c1, c2, d2)
        return np.swapaxes(R01, -1, -2) @ self.R00[sl], S, F, H, ok

    def _posed_terms(self, pe1, pe2, sl):
        """Per-triangle scalars of the full-strength path for posed edges (3, n): the posed normal
        n = e1 x e2, c2, 1/c1, 1/d2 of its canonical triangle, the in-plane deformation (S, F, H)
        and the validity mask (degenerate triangles get unit placeholders, replaced by the
        caller)."""
        n = cross(pe1, pe2)
        l11, l22, nn = dot(pe1, pe1), dot(pe2, pe2), dot(n, n)
        # |n| = |e1| |e2| sin(angle): the same degeneracy test as canonical_axes.
        ok = (l11 > 0) & (nn > DEGENERATE_SINE**2 * l11 * l22)
        if not ok.all():
            l11, nn = np.where(ok, l11, 1.0), np.where(ok, nn, 1.0)
        c1 = np.sqrt(l11)
        inv_c1 = 1.0 / c1
        c2 = dot(pe1, pe2) * inv_c1
        d2 = np.sqrt(nn) * inv_c1
        S, F, H = inplane_deformation(self.a1[sl], self.a2[sl], self.b2[sl], c1, c2, d2)
        return n, c2, inv_c1, 1.0 / d2, S, F, H, ok

    def _distortion(self, F, H, ok, sl, out) -> None:
        """The joint distortion of the triangles ``sl`` into ``out`` from their in-plane shear
        and stretch (F, H) (posed-degenerate ones: from the canonical coordinates' placeholders
        (1, 0, 1), as :class:`.joint_weights.JointWeights` measures them)."""
        if not ok.all():
            # Placeholder posed coordinates (1, 0, 1): S = 1/a1, F = -a2/b2, H = a1/b2.
            a1, a2, b2 = self.a1[sl], self.a2[sl], self.b2[sl]
            F, H = np.where(ok, F, -a2 / b2), np.where(ok, H, a1 / b2)
        out[:] = np.where(self.source_ok[sl], log_ratio(F, H), 0.0)

    def _transfer(self, pe1, pe2, t, T4, sl, dist=None):
        p1, p2, q2 = self.p1[sl], self.p2[sl], self.q2[sl]
        if t is not None:
            # Strength: scale the group element's log, then apply it (3x3 products, per pose).
            W, S, F, H, ok = self.group_elements(pe1.T, pe2.T, sl)
            if dist is not None:
                self._distortion(F, H, ok, sl, dist)
            W, S, F, H = deformation_power(W, S, F, H, t)
            tx, ty = self.R10[sl, 0, :], self.R10[sl, 1, :]
            u1 = (S * p1)[..., None] * tx
            u2 = (S * (p2 + F * q2))[..., None] * tx + (S * H * q2)[..., None] * ty
            T4[:, 0] = _apply(W, u1).T
            T4[:, 1] = _apply(W, u2).T
            return ok
        # Full strength, written as combinations of e1, e2 and n = e1 x e2 of the posed triangle:
        # its canonical axes are x = e1/c1, y = (e2 - (c2/c1) e1)/d2, z = n/(c1 d2), so every
        # R01^T v needs only per-triangle scalars, no normalised vectors.
        n, c2, inv_c1, inv_d2, S, F, H, ok = self._posed_terms(pe1, pe2, sl)
        if dist is not None:
            self._distortion(F, H, ok, sl, dist)
        k1, k2, k3 = S * p1, S * (p2 + F * q2), S * H * q2
        al, be = self.alpha[:, sl], self.beta[:, sl]
        # R01^T alpha = ae e1 + af e2 + an n, likewise beta.
        ae = (al[0] - al[1] * c2 * inv_d2) * inv_c1
        af = al[1] * inv_d2
        an = al[2] * inv_c1 * inv_d2
        bee = (be[0] - be[1] * c2 * inv_d2) * inv_c1
        bef = be[1] * inv_d2
        ben = be[2] * inv_c1 * inv_d2
        for j, (ce, cf, cn) in enumerate(((k1 * ae, k1 * af, k1 * an),
                                          (k2 * ae + k3 * bee, k2 * af + k3 * bef,
                                           k2 * an + k3 * ben))):
            out = T4[:, j]
            np.multiply(pe1, ce, out=out)
            out += cf * pe2
            out += cn * n
        return ok

    def deformation_matrices(self, posed: np.ndarray) -> np.ndarray:
        """World-space 3x3 deformations D with D T10 = T11 (normal direction scaled by S)."""
        pe1, pe2 = edges(posed, self.faces)
        W, S, F, H, _ = self.group_elements(pe1, pe2)
        P3 = np.zeros(S.shape + (3, 3))
        P3[..., 0, 0] = P3[..., 2, 2] = S
        P3[..., 0, 1] = S * F
        P3[..., 1, 1] = S * H
        return W @ np.swapaxes(self.stretch_frame, -1, -2) @ P3 @ self.stretch_frame


def _fourth_edge(e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """Sumner's fourth edge n / sqrt|n|, n = e1 x e2 (component-first); n = 0 stays 0."""
    n = cross(e1, e2)
    ln = np.sqrt(np.sqrt(dot(n, n)))
    return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)


def _fourth_vertex_frame(e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """Sumner's V = [e1, e2, n / sqrt|n|] as columns, (N, 3, 3), for edges (N, 3)."""
    e4 = _fourth_edge(e1.T, e2.T).T
    return np.stack([e1, e2, e4], axis=-1)


class SumnerTriangleTransfer(_TriangleTransfer):
    """Sumner & Popovic 2004 deformation gradients with identity correspondence."""

    USES_TARGET_AXES = False

    def _prepare(self, src_axes, tgt_axes):
        src_e1, src_e2, tgt_e1, tgt_e2 = (f.T for f in (self.src_f1, self.src_f2, self.tgt_f1,
                                                         self.tgt_f2))
        V = _fourth_vertex_frame(src_e1, src_e2)
        # A frame can still be singular in floating point (fourth edge underflowing at absurd
        # scales): such triangles copy offsets like degenerate ones instead of failing the inverse.
        singular = ~self.rest_valid | (np.linalg.det(V) == 0.0)
        self.rest_valid = self.rest_valid & ~singular
        V[singular] = np.eye(3)
        self.V_inv = np.linalg.inv(V)
        # Q T10 = V' (V^-1 T10): the target edges in source-rest frame coordinates, once.
        self.g1 = _first(_apply(self.V_inv, tgt_e1))
        self.g2 = _first(_apply(self.V_inv, tgt_e2))

    def deformation_matrices(self, posed: np.ndarray) -> np.ndarray:
        pe1, pe2 = edges(posed, self.faces)
        return _fourth_vertex_frame(pe1, pe2) @ self.V_inv

    def _transfer(self, pe1, pe2, t, T4, sl):
        pe4 = _fourth_edge(pe1, pe2)
        for j, (g, te) in enumerate(((self.g1, self.tgt_f1), (self.g2, self.tgt_f2))):
            g, te = g[:, sl], te[:, sl]
            E = g[0] * pe1 + g[1] * pe2 + g[2] * pe4
            if t is not None:
                # Euclidean blend I + t (Q - I): Sumner has no group structure to follow.
                E = te + np.asarray(t) * (E - te)
            T4[:, j] = E
        return np.ones(pe1.shape[1:], dtype=bool)


class GlobalFrameLieTriangleTransfer(LieTriangleTransfer):
    """The Lie transfer with the source's frame carried to the target by one rotation G, the best
    rotation (Kabsch) of the whole source rest onto the target rest, instead of each target
    triangle's own first-edge frame (eq. 9's A = R10 R00^T):

        T11 = W G R00^T P3 R00 G^T T10,   W = R01^T R00,  P3 = P S on the plane, S on the normal.

    Same group element per triangle (6 DoF, det > 0, geodesic strength); the in-plane deformation
    keeps the directions it had on the source instead of being re-anchored to the target's first
    edge, which on two bodies in the same rest pose is what makes the paper's frame lose accuracy
    (docs/quality.md, 160 Anny transfers: 9.16 -> 8.39 mm, Sumner 8.34). G = I for a target that is
    a translated or scaled copy of the source, so every exactness property of eq. 9 holds."""

    USES_TARGET_AXES = False

    def __init__(self, source_rest, target_rest, faces, target_valid=None, distinct=None):
        self.G = (kabsch_rotation(source_rest, target_rest) if distinct is None else
                  kabsch_rotation(source_rest[distinct], target_rest[distinct]))
        super().__init__(source_rest, target_rest, faces, target_valid)

    def _prepare(self, src_axes, tgt_axes):
        x0, y0, z0, self.a1, self.a2, self.b2, self.source_ok = src_axes
        # Carried frame Rc = R00 G^T, whose rows are G x0, G y0, G z0; the target edges in it, and
        # the basis R00 G R00^T (entry a, b: axis_a . G axis_b) whose columns turn carried
        # coordinates into source-rest canonical ones. All component-first, no 3x3 products.
        axes = (x0, y0, z0)
        turned = [self.G @ a for a in axes]
        self.c1 = np.stack([dot(g, self.tgt_f1) for g in turned])
        self.c2 = np.stack([dot(g, self.tgt_f2) for g in turned])
        g0, g1, g2 = (np.stack([dot(a, g) for a in axes]) for g in turned)
        # Per pose v = basis P3 c = S (u + F w + H h) for each target edge c (see _transfer): the
        # pose-independent products, once.
        self._uwh = [(c[0] * g0 + c[2] * g2, c[1] * g0, c[1] * g1) for c in (self.c1, self.c2)]

    @cached_property
    def Rc(self) -> np.ndarray:
        """The carried frames (N, 3, 3), rows R00 G^T, built on first use (strength paths)."""
        return self.R00 @ self.G.T

    @property
    def stretch_frame(self) -> np.ndarray:
        return self.Rc

    def _transfer(self, pe1, pe2, t, T4, sl, dist=None):
        if t is not None:
            W, S, F, H, ok = self.group_elements(pe1.T, pe2.T, sl)
            if dist is not None:
                self._distortion(F, H, ok, sl, dist)
            W, S, F, H = deformation_power(W, S, F, H, t)
            Rc = self.Rc[sl]
            for j, c in enumerate((self.c1, self.c2)):
                c = c[:, sl]
                pc = np.stack([S * (c[0] + F * c[1]), S * H * c[1], S * c[2]], axis=-1)
                T4[:, j] = _apply(W, np.einsum("kji,kj->ki", Rc, pc)).T
            return ok
        # Full strength, as in the parent: R01^T v written as combinations of the posed e1, e2, n,
        # v = R00 G R00^T P3 c (carried coordinates c of the target edge) a vector in the source's
        # canonical frame, v = S (u + F w + H h) with P3 = S [[1, F, 0], [0, H, 0], [0, 0, 1]].
        n, c2, inv_c1, inv_d2, S, F, H, ok = self._posed_terms(pe1, pe2, sl)
        if dist is not None:
            self._distortion(F, H, ok, sl, dist)
        q = S * inv_c1
        m = q * c2 * inv_d2
        r = S * inv_d2
        qd = q * inv_d2
        for j, (u, w, h) in enumerate(self._uwh):
            v = F * w[:, sl]
            v += u[:, sl]
            v += H * h[:, sl]
            out = T4[:, j]
            np.multiply(pe1, q * v[0] - m * v[1], out=out)
            out += (r * v[1]) * pe2
            out += (qd * v[2]) * n
        return ok
