# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Study variants of the transfer for bench/quality.py, built on the core's own pieces (the core's
files are not modified here): a ``Transfer``'s target solver (``tr.solver``: its
``LeastSquaresSystem`` ``_system`` and ``ComponentPlacement`` ``_placement``) and prepared pair
(``tr._pair``: kernel and placement rest terms).

- frame variants of the Lie kernel (``PolarFrameLie``, ``Polar3FrameLie``, ``WorldFrameLie``,
  ``GlobalFrameLie``, ``PatchFrameLie``): the source's canonical frame carried to the target by
  other rotations than the paper's first-edge frames;
- ``run``: a few ARAP-style local/global iterations after the solve, toward the transferred
  per-triangle rotations, reusing the factorisation;
- ``mixed_system`` / ``run_adaptive``: reconstructions with area and gradient weights mixed, and
  the adaptive-weighting grid (the study's own distortion and smoothing, chosen before the core's
  ``joint_weights`` existed).
"""

from __future__ import annotations

import numpy as np

from liedt_addon.core import Transfer
from liedt_addon.core.fits import kabsch_rotation
from liedt_addon.core.least_squares import LeastSquaresSystem, edge_weights
from liedt_addon.core.lie_group import deformation_power, edges
from liedt_addon.core.triangle_transfer import LieTriangleTransfer


def _first(v):
    return np.ascontiguousarray(v.T)


class _RestEdges:
    """The rest edges (N, 3) of a core kernel, which keeps them component-first (3, N) only."""

    src_e1 = property(lambda self: self.src_f1.T)
    src_e2 = property(lambda self: self.src_f2.T)
    tgt_e1 = property(lambda self: self.tgt_f1.T)
    tgt_e2 = property(lambda self: self.tgt_f2.T)


def inplane_polar_angle(a1, a2, b2, p1, p2, q2):
    """Angle of the rotation part (polar decomposition) of the 2x2 map C10 C00^-1 between canonical
    triangles C00 = [[a1, a2], [0, b2]] (source rest) and C10 = [[p1, p2], [0, q2]]
    (target rest)."""
    # M = C10 C00^-1 = [[p1/a1, (p2 - p1 a2/a1)/b2], [0, q2/b2]]; the closest rotation to
    # [[m00, m01], [m10, m11]] has angle atan2(m10 - m01, m00 + m11).
    m00, m01, m11 = p1 / a1, (p2 - p1 * a2 / a1) / b2, q2 / b2
    return np.arctan2(-m01, m00 + m11)


class PolarFrameLie(_RestEdges, LieTriangleTransfer):
    """T11 = W R'^T P S R' T10 with R' = Q^T R10, Q the in-plane rotation part of C10 C00^-1: the
    source's canonical frame carried to the target triangle by the best rotation of the rest-to-rest
    map, instead of the target's own first-edge frame. Same group, same exactness (Q = I when the
    target is a similarity of the source)."""

    def __init__(self, source_rest, target_rest, faces):
        super().__init__(source_rest, target_rest, faces)
        th = inplane_polar_angle(self.a1, self.a2, self.b2, self.p1, self.p2, self.q2)
        c, s = np.cos(th), np.sin(th)
        x, y = self.R10[:, 0, :], self.R10[:, 1, :]
        # Rows of Q^T R10: Q = [[c, -s], [s, c]] in the (x, y) plane.
        xr = c[:, None] * x + s[:, None] * y
        yr = -s[:, None] * x + c[:, None] * y
        self.tx, self.ty = xr, yr
        # Target rest edges in the new frame.
        self.c1 = (np.einsum("ki,ki->k", xr, self.tgt_e1), np.einsum("ki,ki->k", yr, self.tgt_e1))
        self.c2 = (np.einsum("ki,ki->k", xr, self.tgt_e2), np.einsum("ki,ki->k", yr, self.tgt_e2))

    def _transfer(self, pe1, pe2, t, T4, sl):
        W, S, F, H, ok = self.group_elements(pe1.T, pe2.T, sl)
        if t is not None:
            W, S, F, H = deformation_power(W, S, F, H, t)
        tx, ty = self.tx[sl], self.ty[sl]
        for j, (x, y) in enumerate((self.c1, self.c2)):
            x, y = x[sl], y[sl]
            u = (S * (x + F * y))[:, None] * tx + (S * H * y)[:, None] * ty
            T4[:, j] = np.einsum("kij,kj->ki", W, u).T
        return ok


def _polar_rotation(M):
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def _frame3(e1, e2):
    """[e1, e2, n/sqrt|n|] as columns (..., 3, 3) for edges (..., 3)."""
    n = np.cross(e1, e2)
    ln = np.sqrt(np.linalg.norm(n, axis=-1, keepdims=True))
    return np.stack([e1, e2, np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)], axis=-1)


def transferred_rotations(kernel, posed):
    """Per-triangle rotation W (N, 3, 3) the kernel transfers for one posed source (V, 3)."""
    pe1, pe2 = edges(posed, kernel.faces)
    if isinstance(kernel, LieTriangleTransfer):
        return kernel.group_elements(pe1, pe2)[0]
    return _polar_rotation(kernel.deformation_matrices(posed))


def run(tr: Transfer, posed: np.ndarray, kernel=None, iterations: int = 0, lam: float = 1.0):
    """Transfer of a batch ``posed`` (K, V, 3) with an optional kernel replacing ``tr``'s and
    ``iterations`` local/global refinement steps: local, per triangle the rotation
    R = polar(E_x S^T + lam * area * W) between the current result's edges E_x and the transferred
    rotation-free edges S = W^T T (both with Sumner's normal column); global, solve for the
    edges R S."""
    kernel = tr._pair.kernel if kernel is None else kernel
    system = getattr(tr, "study_system", tr.solver._system)
    src, tgt = tr.source_rest, tr.target_rest
    vs = np.ones(tr.n_vertices)
    out = np.empty_like(posed)
    faces = tr.faces
    for k in range(len(posed)):
        Pv = np.ascontiguousarray(posed[k:k + 1].transpose(2, 0, 1))
        T4 = kernel.target_edges(Pv)
        X = system.solve(T4)
        if iterations:
            W = transferred_rotations(kernel, posed[k])
            T = np.stack([T4[:, 0, :, 0].T, T4[:, 1, :, 0].T], axis=-1)  # (N, 3, 2)
            Sf = _frame3(*(np.einsum("kji,kj->ki", W, T[..., j]) for j in range(2)))
            # Weight of the rotation prior against the edge fit, per triangle: its own squared size.
            size = np.einsum("kij,kij->k", Sf, Sf)[:, None, None]
            for _ in range(iterations):
                Xk = X[:, :, 0]
                Ex = _frame3(*edges(Xk, faces))
                R = _polar_rotation(Ex @ np.swapaxes(Sf, -1, -2) + lam * size * W)
                Tn = R @ Sf[..., :2]
                T4 = np.ascontiguousarray(Tn.transpose(1, 2, 0))[..., None]
                X = system.solve(T4)
        out[k] = tr.solver._placement.place(X, src, Pv, tgt, vs, tr._pair.terms)[0]
    return out


class Polar3FrameLie(_RestEdges, LieTriangleTransfer):
    """T11 = W U (R00^T P3 R00) U^T T10 with U the rotation of the polar decomposition of the 3D map
    V10 V00^-1 between the rest triangles (Sumner's fourth-vertex frames, so normals count): the
    source's in-plane deformation carried to the target by the best rotation between the rest
    triangles instead of the first-edge frames (U = R10^T R00 gives the paper's eq. 9). P3 is P S on
    the plane and S on the normal."""

    def __init__(self, source_rest, target_rest, faces):
        super().__init__(source_rest, target_rest, faces)
        M = _frame3(self.tgt_e1, self.tgt_e2) @ np.linalg.inv(_frame3(self.src_e1, self.src_e2))
        self._carry(_polar_rotation(M))

    def _carry(self, U):
        """The source canonical frame carried to the target by rotations U (N, 3, 3): rows of
        R00 U^T, and the target rest edges in it."""
        self.Rc = self.R00 @ np.swapaxes(U, -1, -2)
        self.c1 = np.einsum("kij,kj->ki", self.Rc, self.tgt_e1)
        self.c2 = np.einsum("kij,kj->ki", self.Rc, self.tgt_e2)

    def _transfer(self, pe1, pe2, t, T4, sl):
        W, S, F, H, ok = self.group_elements(pe1.T, pe2.T, sl)
        if t is not None:
            W, S, F, H = deformation_power(W, S, F, H, t)
        Rc = self.Rc[sl]
        for j, c in enumerate((self.c1, self.c2)):
            c = c[sl]
            pc = np.stack([S * (c[:, 0] + F * c[:, 1]), S * H * c[:, 1], S * c[:, 2]], -1)
            u = np.einsum("kji,kj->ki", Rc, pc)
            T4[:, j] = np.einsum("kij,kj->ki", W, u).T
        return ok


def _minimal_rotation(a, b):
    """Rotations (N, 3, 3) turning unit vectors a to b about a x b (Rodrigues)."""
    v = np.cross(a, b)
    c = np.einsum("ki,ki->k", a, b)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K -= np.swapaxes(K, -1, -2)
    return np.eye(3) + K + (K @ K) / (1.0 + c)[:, None, None]


class WorldFrameLie(Polar3FrameLie):
    """As Polar3FrameLie with U the minimal rotation from the source rest normal to the target
    rest normal: the source canonical frame parallel-transported to the target plane in world
    space (not rotation-invariant in the target: a target turned against the source changes it)."""

    def __init__(self, source_rest, target_rest, faces):
        LieTriangleTransfer.__init__(self, source_rest, target_rest, faces)
        U = _minimal_rotation(self.R00[:, 2], self.R10[:, 2])
        self._carry(U)


def mixed_weights(tr: Transfer, alpha: float):
    """(m00, m01, m11) of (1 - alpha) M_area + alpha M_gradient for ``tr``'s target, each normalised
    to mean trace 1 (both are dimensionless, but differently scaled); the mask of the solve."""
    mask = tr._pair.kernel.target_valid
    *ma, m = edge_weights(tr.target_rest, tr.faces, "area", mask)
    *mg, _ = edge_weights(tr.target_rest, tr.faces, "gradient", mask)
    ta, tg = (ma[0] + ma[2])[m].mean(), (mg[0] + mg[2])[m].mean()
    return [(1 - alpha) * a / ta + alpha * g / tg for a, g in zip(ma, mg)]


def mixed_system(tr: Transfer, alpha: float, reweightable: bool = False) -> LeastSquaresSystem:
    """A LeastSquaresSystem for ``tr``'s target (same solved vertices) with ``mixed_weights``."""
    return LeastSquaresSystem(tr.faces, tr.n_vertices, mixed_weights(tr, alpha),
                              tr.solver._system.solved, reweightable=reweightable)


class GlobalFrameLie(Polar3FrameLie):
    """As Polar3FrameLie with U = the one best rotation (Kabsch) from the whole source rest to the
    target rest: the source's group element acts on the target in the
    source's own canonical frame, carried rigidly. Invariant to rotating the target; U = I for
    targets that are translated/scaled copies or that stand like the source."""

    def __init__(self, source_rest, target_rest, faces):
        LieTriangleTransfer.__init__(self, source_rest, target_rest, faces)
        self._carry(np.broadcast_to(kabsch_rotation(source_rest, target_rest), (len(faces), 3, 3)))


class PatchFrameLie(Polar3FrameLie):
    """As Polar3FrameLie with U per triangle the Kabsch rotation of its ``rings``-ring vertex
    neighbourhood from the source rest to the target rest: a frame carried by the local rest-to-
    rest rotation, which follows a target limb that stands differently but ignores per-triangle
    shape noise."""

    rings = 1

    def __init__(self, source_rest, target_rest, faces):
        import scipy.sparse as sp

        from liedt_addon.core import metrics

        LieTriangleTransfer.__init__(self, source_rest, target_rest, faces)
        n = len(source_rest)
        N = metrics.triangle_neighbourhoods(faces, n)
        if self.rings > 1:
            e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
            A = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
            A = A + A.T + sp.identity(n, format="csr")
            for _ in range(self.rings - 1):
                N = N @ A
            N.data[:] = 1.0
        cnt = np.asarray(N.sum(axis=1)).ravel()
        a, b = source_rest, target_rest
        sa, sb = N @ a, N @ b
        sab = (N @ (a[:, :, None] * b[:, None, :]).reshape(n, 9)).reshape(-1, 3, 3)
        H = sab - sa[:, :, None] * sb[:, None, :] / cnt[:, None, None]
        Uh, _, Vt = np.linalg.svd(H)
        d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(Uh, -1, -2)))
        Uh[..., :, 2] *= d[:, None]
        U = np.swapaxes(Vt, -1, -2) @ np.swapaxes(Uh, -1, -2)
        self._carry(U)


def patch_frame(rings):
    return type(f"PatchFrameLie{rings}", (PatchFrameLie,), {"rings": rings})


def inplane_distortion(source_rest, posed, faces):
    """|log(s1 / s2)| of the singular values of each triangle's in-plane map rest -> posed (2x2
    C01 C00^-1 between canonical triangles): 0 for a rigid or uniformly scaled triangle, independent
    of the triangle's orientation, size and corner order."""
    from liedt_addon.core.lie_group import canonical_frames

    _, a1, a2, b2, _ = canonical_frames(*edges(source_rest, faces))
    _, c1, c2, d2, _ = canonical_frames(*edges(posed, faces))
    # M = [[c1, c2], [0, d2]] [[a1, a2], [0, b2]]^-1 = [[c1/a1, (c2 - c1 a2/a1)/b2], [0, d2/b2]].
    m00, m01, m11 = c1 / a1, (c2 - c1 * a2 / a1) / b2, d2 / b2
    # Singular values of an upper-triangular 2x2: s1 s2 = |m00 m11|, s1^2 + s2^2 = |M|_F^2.
    fro = m00**2 + m01**2 + m11**2
    det = np.abs(m00 * m11)
    ratio = (fro + np.sqrt(np.maximum(fro**2 - 4 * det**2, 0.0))) / (2 * det)  # s1^2 / (s1 s2)
    return np.log(ratio)


def smooth_over_triangles(f, faces, n_vertices, steps):
    """``steps`` rounds of averaging a per-triangle field over triangles sharing a vertex."""
    import scipy.sparse as sp

    n = len(faces)
    T = sp.csr_matrix((np.ones(3 * n), (np.repeat(np.arange(n), 3), faces.ravel())),
                      shape=(n, n_vertices))
    A = T @ T.T
    A = sp.diags(1.0 / np.asarray(A.sum(axis=1)).ravel()) @ A
    for _ in range(steps):
        f = A @ f
    return f


def adaptive_factors(tr: Transfer, posed, delta0: float, smooth: int = 0):
    """The study's per-triangle weight factors 1 / (1 + (d / delta0)^2), d the source triangle's
    in-plane distortion, averaged ``smooth`` times: triangles the pose bends non-rigidly (joints,
    where the deformation depends on the body's shape) count less than the rigidly moving ones."""
    f = 1.0 / (1.0 + (inplane_distortion(tr.source_rest, posed, tr.faces) / delta0) ** 2)
    if smooth:
        f = smooth_over_triangles(f, tr.faces, tr.n_vertices, smooth)
    return f


def run_adaptive(tr: Transfer, posed, delta0, alpha=0.0, kernel=None, smooth=0):
    """Transfer of a batch with the study's adaptive factors on weights mixed by ``alpha``: a
    reweightable system per target (the core's fast path: the same solve as a fresh system with the
    re-weighted triangles, to round-off), re-weighted per pose."""
    kernel = tr._pair.kernel if kernel is None else kernel
    system = mixed_system(tr, alpha, reweightable=True)
    out = np.empty_like(posed)
    vs = np.ones(tr.n_vertices)
    for k in range(len(posed)):
        solver = system.reweighted(adaptive_factors(tr, posed[k], delta0, smooth))
        Pv = np.ascontiguousarray(posed[k:k + 1].transpose(2, 0, 1))
        X = solver.solve(kernel.target_edges(Pv))
        out[k] = tr.solver._placement.place(X, tr.source_rest, Pv, tr.target_rest, vs,
                                            tr._pair.terms)[0]
    return out


def run_lowpass_blend(tr_plain: Transfer, tr_adaptive: Transfer, posed, tau: float):
    """X = X_plain + S (X_adaptive - X_plain), S = (M + tau h^2 L)^-1 M the implicit Laplacian
    smoothing of the target rest (h: its RMS radius, so tau is scale-free): the adaptive solve's
    low-frequency drift correction without its high-frequency creases. S is factorised once per
    target."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    from liedt_addon.core import metrics

    rest = tr_plain.target_rest
    L, mass = metrics.cotangent_laplacian(rest, tr_plain.faces)
    h2 = float(np.mean(np.sum((rest - rest.mean(0)) ** 2, axis=1)))
    mass = np.where(mass > 0, mass, mass[mass > 0].mean())
    A = (sp.diags(mass) + tau * h2 * L).tocsc()
    lu = splu(A)
    Xp, Xa = tr_plain(posed), tr_adaptive(posed)
    out = np.empty_like(Xp)
    for k in range(len(posed)):
        D = Xa[k] - Xp[k]
        out[k] = Xp[k] + lu.solve(mass[:, None] * D)
    return out


# -- Crease repair variants (core: liedt_addon.core.creases) ---------------------------------------

def crease_core(passes: int, rings: int, **options):
    """The core's crease repair (``repair_creases=True``) with other passes / rings."""
    def build(src, tgt, faces):
        tr = Transfer(src, tgt, faces, repair_creases=True, **options)
        tr.solver._creases.passes, tr.solver._creases.rings = passes, rings
        return tr
    return build


def _shape_targets(T, idx, R, e1, e2):
    """Target edges T (3, 2, N) of triangles ``idx``: the transferred triangle's own shape, turned
    into the plane of its rest triangle carried by R (neighbourhood rotation) and rotated in that
    plane to fit it best: its deformation kept, its orientation the neighbourhood's."""
    A1, A2 = np.einsum("kij,kj->ki", R, e1[idx]), np.einsum("kij,kj->ki", R, e2[idx])
    T1, T2 = T[:, 0, idx].T, T[:, 1, idx].T

    def frame(a, b):
        x = a / np.linalg.norm(a, axis=1)[:, None]
        z = np.cross(a, b)
        z /= np.linalg.norm(z, axis=1)[:, None]
        return x, np.cross(z, x)

    (xa, ya), (xt, yt) = frame(A1, A2), frame(T1, T2)
    dot = lambda u, v: np.einsum("ki,ki->k", u, v)
    ua, va = [dot(v, xa) for v in (A1, A2)], [dot(v, ya) for v in (A1, A2)]
    ut, vt = [dot(v, xt) for v in (T1, T2)], [dot(v, yt) for v in (T1, T2)]
    th = np.arctan2(sum(ut[j] * va[j] - vt[j] * ua[j] for j in range(2)),
                    sum(ut[j] * ua[j] + vt[j] * va[j] for j in range(2)))
    c, s = np.cos(th), np.sin(th)
    for j in range(2):
        u, v = c * ut[j] - s * vt[j], s * ut[j] + c * vt[j]
        T[:, j, idx] = (u[:, None] * xa + v[:, None] * ya).T


def run_crease_variant(tr: Transfer, posed, passes=2, rings=1, target="rest", weight=None):
    """Adaptive transfer of a batch with a crease repair the core does not do: the same detection
    (folded in the result, not in the source pose), then for the folded triangles and ``rings``
    rings around them target edges ``target`` ("rest": rest edges turned by the neighbourhood's
    rotation, as the core; "shape": the transferred triangle turned, see ``_shape_targets``;
    None: unchanged) and joint factor raised to at least ``weight`` (None: unchanged; a new
    factorisation), ``passes`` times."""
    from liedt_addon.core import metrics

    solver, pair = tr.solver, tr._pair
    cr, faces = solver._creases, tr.faces
    src, tgt = tr.source_rest, tr.target_rest
    e1, e2 = cr._terms(tgt)[3:5]
    out = np.empty_like(posed)
    vs = np.ones(tr.n_vertices)
    for k in range(len(posed)):
        Pv = np.ascontiguousarray(posed[k:k + 1].transpose(2, 0, 1))
        T4 = pair.kernel.target_edges(Pv)
        f = pair.joint(posed[k])
        system = solver._reweighted(f)
        X = system.solve(T4)
        for _ in range(passes):
            mask = cr.folded(tgt, X[:, :, 0])
            if mask.any():
                idx = np.flatnonzero(mask)
                mask[idx[metrics.locally_inverted_mask(posed[k], src, faces, cr.neighbourhoods,
                                                       idx)]] = False
            if not mask.any():
                break
            cr.rings = rings
            region = cr._grow(mask)
            idx = np.flatnonzero(region)
            if target is not None:
                T4 = T4.copy()
                R = metrics.neighbourhood_rotations(X[:, :, 0], tgt, cr.neighbourhoods, idx)
                if target == "rest":
                    T4[:, 0, idx, 0] = np.einsum("kij,kj->ik", R, e1[idx])
                    T4[:, 1, idx, 0] = np.einsum("kij,kj->ik", R, e2[idx])
                else:
                    _shape_targets(T4[..., 0], idx, R, e1, e2)
            if weight is not None:
                f = f.copy()
                f[idx] = np.maximum(f[idx], weight)
                system = solver._reweighted(f)
            X = system.solve(T4)
        out[k] = solver._placement.place(X, src, Pv, tgt, vs, pair.terms)[0]
    return out


def crease_variant(**kw):
    def build(src, tgt, faces):
        tr = Transfer(src, tgt, faces, adaptive=True, repair_creases=True)
        return lambda posed: run_crease_variant(tr, posed, **kw)
    return build
