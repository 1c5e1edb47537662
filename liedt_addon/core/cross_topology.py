# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Deformation transfer between meshes of different topology, through a correspondence.

    t = CrossTopologyTransfer(source_rest, source_faces, target_rest, target_faces)
    X = t(source_posed)        # (Vs, 3) -> (Vt, 3); (K, Vs, 3) -> (K, Vt, 3)

As Sumner & Popovic 2004 (section 5) do for meshes of different connectivity, carried out on the
Lie-body manifold; the target's own least-squares solve (:class:`~.solver.TargetSolver`,
factorised once per target), crease repair and component placement finish every pose, and where
those read per-vertex source positions (placement, joint weights, crease detection) they read the
source's posed vertices carried to the target's vertices by
:attr:`~.correspondence.Correspondence.vertex_map`. Where each target triangle's deformation comes
from (``SAMPLINGS``):

- "binding" (the default, :class:`SurfaceBinding`): where the source is the coarser mesh, each
  target vertex bound to the source as Blender's Surface Deform binds (barycentric point plus a
  normal offset, so the re-sampled rest lies on the target's surface instead of the source's flat
  triangles) and carried by a smooth field of per-vertex gradients (on one surface at two
  resolutions half by it, half by the frame of the nearest source triangle); then as
  "vertices". A source as fine as the target or finer is read exactly as "vertices" reads it.
- "frames": the same binding, each bound point carried instead by the frames of its nearest
  source triangles (:func:`frame_read`, Surface Deform's kind of read): 40% closer on a cage's
  subdivided render mesh, 1% further on the Anny bodies across subjects.
- "vertices": the source re-sampled at the target's vertices by ``vertex_map``,
  then the same-topology kernel from the re-sampled source rest; target triangles that land on a
  degenerate or nearly degenerate re-sampled triangle take the blend below
  (:class:`ResampledTransfer`; the binding takes its own field's gradient, :class:`FieldFallback`).
- "triangles" (:class:`BlendedTransfer`): per pose, on the source, each source triangle's
  deformation rest -> posed as a group element, rotation W (as a unit quaternion), scale S and
  in-plane affine P (their logs). Each target triangle takes the blend on the manifold of the
  source elements its row of :attr:`~.correspondence.Correspondence.triangle_map` names, in
  sparse products: the weighted chordal mean of the rotations (quaternions sign-aligned to the
  row's heaviest source, then normalised: the rotation stays a rotation), and the weighted mean of
  the logs of scale and in-plane affine, exponentiated (determinants stay positive). A row with one
  source is just that source's element. The blended element acts on the target triangle's own rest
  edges.

The in-plane log in the "global" frame (the default) is the source triangle's log of P S written in
world coordinates of the source rest, L = log S I + f x y^T + h y y^T (x, y its canonical axes),
which is what conjugating the group's log by the triangle's frame gives; blended L are read in the
plane of the target triangle carried into the source's orientation by the alignment's rotation
(as :class:`~.triangle_transfer.GlobalFrameLieTriangleTransfer` does with its Kabsch rotation),
and the 2x2 matrix exponential (closed form) gives the in-plane deformation. "canonical" blends
the paper's (log S, f, h) as numbers and applies them in each target triangle's own first-edge
frame (eq. 9). Sumner's method blends deformation gradients Q linearly (it has no group), its
rotation part carried like the Lie method's.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import scipy.sparse as sp

from . import creases, memory, threads, validation
from .correspondence import Correspondence, correspond
from .errors import CorrespondenceError
from .lie_group import (
    canonical_axes,
    corner_indices,
    cross,
    dot,
    gp_exp,
    gp_log,
    inplane_deformation,
)
from .orientation import outward_faces
from .same_surface import mean_edge_length
from .seams import representatives
from .solver import (
    _TRIANGLE_TRANSFERS,
    POSE_CHUNK,
    PreparedPair,
    TargetSolver,
    checked_options,
    digest,
)
from .triangle_transfer import _fourth_edge, first_edges

__all__ = ["CrossTopologyTransfer"]

# Where each target triangle's deformation comes from: "binding" (the default), the source bound
# at the target's vertices with normal offsets and carried by a smooth field where it is the
# coarser mesh, else as "vertices"; "vertices", the source re-sampled at the target's vertices by
# vertex_map, then the same-topology kernel; "triangles", the blend on the manifold of the source
# triangles its triangle_map row names (worse, docs/cross-topology.md). Chosen on the tuning split
# (docs/cross-topology-sampling.md): binding 1.11x the same-topology error low -> full against
# 1.12x for vertices, the same subject 0.42 mm against 0.76 mm; full -> low one path (1.14x).
SAMPLINGS = ("binding", "frames", "vertices", "triangles")

# A re-sampled triangle whose shape quality (_shape_quality) is below this share of its target
# triangle's is read from the fallback, as a degenerate one is.
NEAR_DEGENERATE = 1e-4

# Bases (source rest, target rest) prepared besides the constructor's, as TargetSolver keeps them.
BASES_CACHE_SIZE = 8

# sampling="frames": each bound point follows its FRAME_TRIANGLES nearest source triangles,
# weighted by 1 / max(distance, FRAME_FLOOR h)^FRAME_POWER (h the source's mean edge length).
# Chosen on the tuning split (k 4-16, power 2-4, floor 0.05-0.2; docs/cross-topology-sampling.md):
# Blender's Subdivision Surface of the low-res cage 0.85-0.96 mm with the binding's smooth field,
# 0.55-0.68 with these (the k nearest by exact distance among 8 candidates; the k nearest
# centroids gave 0.54-0.72); k = 8 the same, at 0.14 ms more a pose at a 13.7k target.
FRAME_TRIANGLES = 4
FRAME_POWER = 4
FRAME_FLOOR = 0.1
# On one surface at two resolutions the binding reads this share by the frame of each point's
# nearest source triangle, the rest by the smooth field (see SurfaceBinding).
SAME_SURFACE_FRAMES = 0.5


# -- unit quaternions, component-first (4, n): w, x, y, z --------------------------------------

def quaternions(x, y, z) -> np.ndarray:
    """Unit quaternions (4, n) of the rotations whose matrix has rows x, y, z (3, n each)
    (Shepperd's method: the largest of the four candidates, so never a division by ~0)."""
    r00, r01, r02 = x
    r10, r11, r12 = y
    r20, r21, r22 = z
    tr = r00 + r11 + r22
    choice = np.argmax(np.stack([tr, r00, r11, r22]), axis=0)
    q = np.empty((4,) + tr.shape)
    for case, (big, a, b, c) in enumerate((
            (1 + tr, r21 - r12, r02 - r20, r10 - r01),
            (1 + r00 - r11 - r22, r21 - r12, r01 + r10, r02 + r20),
            (1 - r00 + r11 - r22, r02 - r20, r01 + r10, r12 + r21),
            (1 - r00 - r11 + r22, r10 - r01, r02 + r20, r12 + r21))):
        m = choice == case
        if not m.any():
            continue
        s = 0.5 * np.sqrt(np.maximum(big[m], 0.0))
        f = 0.25 / s
        others = (a[m] * f, b[m] * f, c[m] * f)
        slots = {0: (0, 1, 2, 3), 1: (1, 0, 2, 3), 2: (2, 0, 1, 3), 3: (3, 0, 1, 2)}[case]
        q[slots[0], m] = s
        for slot, value in zip(slots[1:], others):
            q[slot, m] = value
    return q


def quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a b of quaternions (4, n)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])[:, None]


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v (3, n) rotated by unit quaternions q (4, n)."""
    u = q[1:]
    t = 2.0 * cross(u, v)
    return v + q[0] * t + cross(u, t)


def quaternion_power(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """q^t (geodesic from the identity) of unit quaternions (4, n), t (n,)."""
    q = np.where(q[0] < 0, -q, q)
    s = np.sqrt(dot(q[1:], q[1:]))
    phi = np.arctan2(s, q[0])
    # sin(t phi) / sin(phi), exact limit t at phi = 0.
    ratio = t * np.sinc(t * phi / np.pi) / np.sinc(phi / np.pi)
    return np.concatenate([np.cos(t * phi)[None], ratio * q[1:]])


def exp2(a, b, c, d):
    """exp of 2x2 matrices [[a, b], [c, d]] (arrays), closed form: e^m (C I + Sh B) with
    m = (a + d) / 2, B = A - m I, C and Sh cosh/sinh-over (or cos/sin-over) of sqrt(-det B)."""
    m = 0.5 * (a + d)
    p = 0.5 * (a - d)
    delta2 = p * p + b * c
    r = np.sqrt(np.abs(delta2))
    hyper = delta2 >= 0
    C = np.where(hyper, np.cosh(r), np.cos(r))
    with np.errstate(invalid="ignore", divide="ignore"):
        sh = np.where(r > 0, np.sinh(r) / np.where(r > 0, r, 1.0), 1.0)
    Sh = np.where(hyper, sh, np.sinc(r / np.pi))
    e = np.exp(m)
    return e * (C + Sh * p), e * Sh * b, e * Sh * c, e * (C - Sh * p)


# -- the per-pose kernel ----------------------------------------------------------------------

class BlendedTransfer:
    """Target edges of every target triangle for posed sources (the solver's kernel interface:
    ``target_edges(Pv (3, K, Vs), t (Nt,) or None) -> T4 (3, 2, Nt, K)``)."""

    def __init__(self, source_rest, source_faces, target_rest, target_faces, triangle_map,
                 vertex_map, rotation, method: str = "lie", frame: str = "global"):
        """``vertex_map`` (Vt, Vs) puts source positions on the target's vertices (for rows with
        no valid source); ``rotation`` the alignment's, source -> target."""
        self.method, self.frame = method, frame
        # The source rest on the target's vertices, component-first (3, Vt).
        self.mapped_rest = np.ascontiguousarray((vertex_map @ source_rest).T)
        self._corners = corner_indices(source_faces)
        self.src_f1, self.src_f2 = first_edges(source_rest, self._corners)
        self.tgt_f1, self.tgt_f2 = first_edges(target_rest, corner_indices(target_faces))
        x0, y0, z0, self.a1, self.a2, self.b2, self.source_valid = canonical_axes(self.src_f1,
                                                                                  self.src_f2)
        xt, yt, _, self.p1, self.p2, self.q2, self.target_valid = canonical_axes(self.tgt_f1,
                                                                                 self.tgt_f2)
        self.xt, self.yt = xt, yt
        M = sp.csr_matrix(triangle_map)
        self.M = M
        self.vertex_map = vertex_map
        self.target_faces = target_faces
        self._rows = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
        # The heaviest source of each row: the hemisphere its quaternions are aligned to.
        self._dominant = np.asarray(M.argmax(axis=1)).ravel()
        self._dominant_nnz = self._dominant[self._rows]
        self.G = np.asarray(rotation, dtype=np.float64)
        self._turned = not np.allclose(self.G, np.eye(3), rtol=0.0, atol=1e-12)
        if method == "lie":
            self.q00 = quaternions(x0, y0, z0)
            if frame == "global":
                # Target axes carried into the source's orientation.
                self.Xt, self.Yt = self.G.T @ xt, self.G.T @ yt
                self._x0, self._y0 = x0, y0
        else:  # sumner
            V = np.stack([self.src_f1, self.src_f2, _fourth_edge(self.src_f1, self.src_f2)])
            Vm = np.moveaxis(V, -1, 0).transpose(0, 2, 1)  # (Ns, 3 comps, 3 columns)
            singular = ~self.source_valid | (np.linalg.det(Vm) == 0.0)
            Vm[singular] = np.eye(3)
            self.source_valid = self.source_valid & ~singular
            self.V_inv = np.linalg.inv(Vm)

    def target_edges(self, Pv: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        n_t = len(self.p1)
        T4 = np.empty((3, 2, n_t, Pv.shape[1]))
        for k in range(Pv.shape[1]):
            P = Pv[:, k]
            pe1 = np.take(P, self._corners[1], axis=1) - np.take(P, self._corners[0], axis=1)
            pe2 = np.take(P, self._corners[2], axis=1) - np.take(P, self._corners[0], axis=1)
            if self.method == "lie":
                e1, e2, bad = self._lie(pe1, pe2, t)
            else:
                e1, e2, bad = self._sumner(pe1, pe2, t)
            if bad is not None:
                # Rows whose every source is degenerate (in the rest or the pose): the target
                # triangle copies the offsets of its vertices' images, as degenerate triangles do on
                # a shared mesh.
                e1[:, bad], e2[:, bad] = self._copied_offsets(P, t, bad)
            T4[:, 0, :, k], T4[:, 1, :, k] = e1, e2
        return T4

    def _weights(self, valid: np.ndarray):
        """(M, rows with no valid source or None): M with the invalid sources' columns left out
        and its rows renormalised."""
        if valid.all():
            return self.M, None
        data = self.M.data * valid[self.M.indices]
        total = np.bincount(self._rows, weights=data, minlength=self.M.shape[0])
        bad = total <= 0
        scale = np.divide(1.0, total, out=np.zeros_like(total), where=~bad)
        M = sp.csr_matrix((data * scale[self._rows], self.M.indices, self.M.indptr),
                          shape=self.M.shape)
        return M, (np.flatnonzero(bad) if bad.any() else None)

    def _copied_offsets(self, P, t, rows):
        posed = (self.vertex_map @ P.T).T
        f = self.target_faces[rows]
        tt = 1.0 if t is None else np.asarray(t)[rows]
        out = []
        for j, te in enumerate((self.tgt_f1, self.tgt_f2)):
            pe = posed[:, f[:, j + 1]] - posed[:, f[:, 0]]
            se = self.mapped_rest[:, f[:, j + 1]] - self.mapped_rest[:, f[:, 0]]
            out.append(te[:, rows] + tt * (pe - se))
        return out

    def _lie(self, pe1, pe2, t):
        x1, y1, z1, c1, c2, d2, ok = canonical_axes(pe1, pe2)
        valid = ok & self.source_valid
        qW = quaternion_product(conjugate(quaternions(x1, y1, z1)), self.q00)
        S, F, H = inplane_deformation(self.a1, self.a2, self.b2, c1, c2, d2)
        lam = np.log(S)
        f, h = gp_log(F, H)
        M, bad = self._weights(valid)
        # Rotations: sign-aligned to the row's heaviest source, weighted, normalised.
        sign = np.sign(np.einsum("ij,ij->j", qW[:, M.indices], qW[:, self._dominant_nnz]))
        sign[sign == 0] = 1.0
        Ms = sp.csr_matrix((M.data * sign, M.indices, M.indptr), shape=M.shape)
        q = np.ascontiguousarray((Ms @ qW.T).T)
        norm = np.sqrt(dot(q, q))
        q /= np.where(norm > 0, norm, 1.0)
        q[0][norm == 0] = 1.0
        if self.frame == "global":
            x0, y0 = self._x0, self._y0
            # L = f x y^T + h y y^T in world coordinates, blended, then read in the carried target
            # plane: n_ab = A . L B for A, B in (Xt, Yt).
            logs = np.empty((10, len(lam)))
            logs[0] = lam
            for i in range(3):
                for j in range(3):
                    logs[1 + 3 * i + j] = (f * x0[i] + h * y0[i]) * y0[j]
            B = (M @ logs.T).T
            lam_t = B[0]
            L = B[1:].reshape(3, 3, -1)
            Xt, Yt = self.Xt, self.Yt
            LX = np.einsum("ijn,jn->in", L, Xt)
            LY = np.einsum("ijn,jn->in", L, Yt)
            n00, n01, n10, n11 = dot(Xt, LX), dot(Xt, LY), dot(Yt, LX), dot(Yt, LY)
            if t is not None:
                q = quaternion_power(q, t)
                lam_t, n00, n01, n10, n11 = (v * t for v in (lam_t, n00, n01, n10, n11))
            E00, E01, E10, E11 = exp2(n00, n01, n10, n11)
            s = np.exp(lam_t)
            u1 = (s * E00 * self.p1, s * E10 * self.p1)
            u2 = (s * (E00 * self.p2 + E01 * self.q2), s * (E10 * self.p2 + E11 * self.q2))
        else:
            B = (M @ np.stack([lam, f, h], axis=1)).T
            lam_t, f_t, h_t = B
            if t is not None:
                q = quaternion_power(q, t)
                lam_t, f_t, h_t = lam_t * t, f_t * t, h_t * t
            Ft, Ht = gp_exp(f_t, h_t)
            s = np.exp(lam_t)
            u1 = (s * self.p1, np.zeros_like(s))
            u2 = (s * (self.p2 + Ft * self.q2), s * Ht * self.q2)
        e1 = rotate(q, u1[0] * self.xt + u1[1] * self.yt)
        e2 = rotate(q, u2[0] * self.xt + u2[1] * self.yt)
        return e1, e2, bad

    def _sumner(self, pe1, pe2, t):
        Vp = np.stack([pe1, pe2, _fourth_edge(pe1, pe2)])          # (3 columns, 3 comps, Ns)
        Q = np.einsum("jin,njk->nik", Vp, self.V_inv)              # (Ns, 3, 3) = V' V^-1
        n = np.sqrt(dot(cross(pe1, pe2), cross(pe1, pe2)))
        M, bad = self._weights(self.source_valid & (n > 0))
        Qt = (M @ Q.reshape(len(Q), 9)).reshape(-1, 3, 3)
        if self._turned:
            # The rotation part in the world, the rest carried by the alignment's rotation.
            U, _, Vt = np.linalg.svd(Qt)
            d = np.sign(np.linalg.det(U @ Vt))
            U[..., :, 2] *= np.where(d == 0, 1.0, d)[:, None]
            R = U @ Vt
            Qt = R @ self.G @ np.swapaxes(R, -1, -2) @ Qt @ self.G.T
        if t is not None:
            Qt = np.eye(3) + np.asarray(t)[:, None, None] * (Qt - np.eye(3))
        e1 = np.einsum("nij,jn->in", Qt, self.tgt_f1)
        e2 = np.einsum("nij,jn->in", Qt, self.tgt_f2)
        return e1, e2, bad


def _shape_quality(positions, faces) -> np.ndarray:
    """(N,) 4 sqrt(3) area / sum of squared edge lengths: 1 for an equilateral triangle, 0 for a
    degenerate one (0 for a point)."""
    a, b, c = (positions[faces[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    squares = ((b - a) ** 2 + (c - a) ** 2 + (c - b) ** 2).sum(axis=1)
    return np.divide(4.0 * np.sqrt(3.0) * area, squares, out=np.zeros(len(faces)),
                     where=squares > 0)


def _mean_edge_lengths(rest, faces, n_vertices) -> np.ndarray:
    """(V,) mean length of the triangle edges at each vertex (0 for a vertex no triangle uses)."""
    length = np.linalg.norm(rest[np.roll(faces, -1, axis=1)] - rest[faces], axis=2)
    # Corner i of a triangle touches its edges i (to i + 1) and i - 1.
    total = np.bincount(faces.ravel(), weights=(length + np.roll(length, 1, axis=1)).ravel(),
                        minlength=n_vertices)
    count = 2.0 * np.bincount(faces.ravel(), minlength=n_vertices)
    return np.divide(total, count, out=np.zeros(n_vertices), where=count > 0)


def frame_read(points, rest, faces, k: int = 0) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """(A (V, Vs), B (V, N)): ``points`` (V, 3) bound to the mesh ``rest`` (Vs, 3), ``faces``
    (N, 3) as Surface Deform binds to its polygons, read on a pose P as ``A @ P + B @ F`` with F
    (N, 3) the posed triangles' fourth edges (Sumner's n / sqrt|n|).

    Each point is written in the frames (e1, e2, n / sqrt|n|) of its ``k`` (default
    ``FRAME_TRIANGLES``) nearest triangles (by exact point-triangle distance, among at least
    ``closest_point.CANDIDATES`` nearest centroids), x = a + u e1 +
    v e2 + w n4, and follows the weighted mean of what those frames give on the pose: the
    deformation of each triangle, its rotation, stretch and the turn of its normal, carries the
    point whatever its distance from the surface. Linear in the posed positions but for F. Exact
    for rigid motions and uniform scalings (each frame turns or scales with them). Triangles of
    shape quality below 1e-3 (slivers, whose frames would magnify any bend) are left out while
    others exist."""
    from scipy.spatial import cKDTree

    from .closest_point import CANDIDATES, project_on_triangles

    a, b, c = (rest[faces[:, i]] for i in range(3))
    quality = _shape_quality(rest, faces)
    usable = np.flatnonzero(quality >= 1e-3)
    if not len(usable):
        usable = np.flatnonzero(quality > 0)
    if not len(usable):
        raise CorrespondenceError("the source rest has no triangle with an area")
    k = min(k or FRAME_TRIANGLES, len(usable))
    m = min(max(k, CANDIDATES), len(usable))
    _, near = cKDTree(((a + b + c) / 3.0)[usable]).query(points, m)
    tri = usable[np.asarray(near).reshape(len(points), m)].ravel()
    x = np.repeat(points, m, axis=0)
    u, v, w = project_on_triangles(x.T, a[tri].T, b[tri].T, c[tri].T)
    foot = u[:, None] * a[tri] + v[:, None] * b[tri] + w[:, None] * c[tri]
    gap = np.linalg.norm(x - foot, axis=1).reshape(-1, m)
    nearest = np.argsort(gap, axis=1, kind="stable")[:, :k]
    tri = np.take_along_axis(tri.reshape(-1, m), nearest, axis=1).ravel()
    x = np.repeat(points, k, axis=0)
    h = mean_edge_length(rest, faces)
    distance = np.maximum(np.take_along_axis(gap, nearest, axis=1), FRAME_FLOOR * h)
    weight = distance ** -float(FRAME_POWER)
    weight /= weight.sum(axis=1, keepdims=True)
    # Frames of a thousandth of the weight change nothing but the cost of a pose.
    weight[weight < 1e-3] = 0.0
    weight = (weight / weight.sum(axis=1, keepdims=True)).ravel()
    e1, e2 = b[tri] - a[tri], c[tri] - a[tri]
    frames = np.stack([e1, e2, _fourth_edge(e1.T, e2.T).T], axis=2)       # (V k, 3, 3) columns
    coef = np.linalg.solve(frames, (x - a[tri])[:, :, None])[:, :, 0]     # (u, v, w) per frame
    rows = np.repeat(np.arange(len(points)), k)
    A = sp.csr_matrix((np.concatenate([weight * (1.0 - coef[:, 0] - coef[:, 1]),
                                       weight * coef[:, 0], weight * coef[:, 1]]),
                       (np.tile(rows, 3), np.concatenate([faces[tri, i] for i in range(3)]))),
                      shape=(len(points), len(rest)))
    B = sp.csr_matrix((weight * coef[:, 2], (rows, tri)), shape=(len(points), len(faces)))
    return A, B


class SurfaceBinding:
    """The source's posed vertices put on the target's for ``sampling="binding"`` (``binding @
    P``: (Vs, 3) -> (Vt, 3); :meth:`many` for (K, Vs, 3)), where the source is the coarser mesh.

    A coarse source's flat triangles cut under a curved body by 1-3 mm, and its deformation jumps
    at their edges; a finer target samples both. So each target vertex is bound as Blender's
    Surface Deform binds: its barycentric point x on the source plus its signed offset d along the
    source's smooth normal there, measured once from the fitted source surface to the target rest
    (the correspondence's frame, divided by its scale into the source's): the re-sampled rest lies
    on the target's own surface. The bound point x + d n then moves with a smooth field, sum_b
    w_b (P_b + Q_b (x + d n - S_b)) over the source vertices b of its barycentric row, Q_b the
    area-weighted mean of the deformation gradients (Sumner's, with the fourth vertex) of the
    valid source triangles around b (around the nearest valid triangle where none is): the
    gradient varies inside each source triangle instead of jumping at its edges. With ``frames``
    (and bound in place) it moves with the frames of its nearest source triangles instead
    (:func:`frame_read`, Surface Deform's kind of read: each triangle's rotation, stretch and the
    turn of its normal carry the point); on one surface at two resolutions with the mean of the
    two, ``SAME_SURFACE_FRAMES`` of it by the frame of its nearest source triangle. Measured: the
    field is the closer on the Anny bodies across subjects (held out: 1.25x the same-topology
    error against 1.27x, the largest vertex error 146 against 180 mm), the frames on a cage's
    subdivided render mesh (held out: 1.20-1.31 mm against 2.03-2.21), the mean of the two on one
    surface (the same subject low -> full, tuning poses: 0.230 mm, the field 0.270, the frames
    0.310; shares 0.3 / 0.7: 0.234 / 0.248; held out 0.632 -> 0.548 mm).

    Two limits, both chosen on the tuning split (docs/cross-topology-sampling.md):

    - an offset below the source surface is kept only down to the source's own chord gap there
      (Phong's estimate from the smooth normals): deeper, the target is thinner than the source,
      not under its chords, and inward offsets fold where the source bends (the heavy subject
      onto slimmer ones lost 35-55% with them);
    - both act in proportion to how much coarser the source is, clip(median(h_s / h_t) - 1, 0,
      1) over the target's vertices of the mean edge lengths there (source in the target's units;
      one number, as a per-vertex ratio is noisy on irregular meshes): a source as fine as the
      target or finer is read as "vertices" reads it (there the fit's gap is the fit's own error,
      and the smooth field measured worse).

    One surface at two resolutions (``correspondence.same_surface``, no fit): the whole offset is
    kept instead, tangential part and depth alike, so the re-sampled rest is the target's own,
    and offsets and field act with clip(2 median(h_s / h_t) - 1, 0, 1): in full from a source as
    coarse as the target (the limits above are for a source fitted onto another shape).

    Exact for the identity pose, rigid motions and uniform scalings of the source (Q_b and each
    frame's map are then I, R or cI, the offsets constants)."""

    def __init__(self, correspondence: Correspondence, source_rest, source_faces, target_rest,
                 target_faces, frames: bool = False):
        W = self.vertex_map = correspondence.vertex_map
        # The share of the read made by the frames (of how many nearest triangles; 0: the
        # default), the rest by the field. Bound in place the offsets are the placement itself
        # (a garment 1-5 cm off the body), read by frames: a cage's render mesh 0.50-0.57 mm so,
        # 1.54-1.75 by the field.
        self.frames, self.frame_triangles = 0.0, 0
        if frames or correspondence.in_place:
            self.frames = 1.0
        elif correspondence.same_surface:
            # One triangle: a mesh onto its own rest then reads every vertex back exactly.
            self.frames, self.frame_triangles = float(SAME_SURFACE_FRAMES), 1
        # Normals out of the source whichever way it was wound: "below the surface" (the cap
        # below) is then the same side for a source exported inside out.
        self.source_faces = outward_faces(source_rest, source_faces)
        self._corners = corner_indices(self.source_faces)
        n_target, n_source = W.shape
        scale = correspondence.similarity[0]
        h_target = _mean_edge_lengths(target_rest, target_faces, n_target)
        used = h_target > 0
        coarser = scale * (W @ _mean_edge_lengths(source_rest, source_faces, n_source))[used]
        ratio = float(np.median(coarser / h_target[used]))
        if correspondence.in_place:
            # Bound in place: the offsets are where the target is, whatever the resolutions.
            weight = 1.0
        elif correspondence.same_surface:
            # One surface: the offsets are exact, not a fit's gap, so they and the field act in
            # full from a source as coarse as the target (Decimate of the full body to 10-20%,
            # from the low-res one, tuning poses: 0.75 / 0.51 -> 0.37 / 0.38 mm), and not for a
            # source twice as fine (full -> low-res: 0.04 mm, 0.07 with them).
            weight = float(np.clip(2.0 * ratio - 1.0, 0.0, 1.0))
        else:
            weight = float(np.clip(ratio - 1.0, 0.0, 1.0))
        # A source as fine as the target comes out a rounding error coarser (6.7e-16 onto its
        # own rest): read as "vertices", as promised, not through a field of weight 1e-16.
        self.weight = weight if weight > 1e-6 else 0.0
        self.active = self.weight > 0
        if not self.active:
            return
        rows = np.concatenate(self._corners)
        representative = representatives(source_rest)
        if representative is not None:
            # A source split at seams: each point's normal and gradient average the triangles of
            # every side (the correspondence reads representatives only, see correspond()); the
            # triangles keep their own corners, so a pose that opens a seam is read as it is.
            rows = representative[rows]
        self._incidence = sp.csr_matrix((np.ones(len(rows)), (rows, np.tile(
            np.arange(len(source_faces)), 3))), shape=(n_source, len(source_faces)))
        if correspondence.same_surface or correspondence.in_place:
            # One surface, or bound in place: each target vertex bound where it is, its whole
            # offset from the source's surface kept (Surface Deform's binding, through the refined
            # similarity or none), so the re-sampled rest is the target's own.
            _, R, t = correspondence.similarity
            self.shift = self.weight * ((target_rest - t) @ R / scale - W @ source_rest)
            return
        self.shift = None
        fitted = correspondence.fitted_source
        normal = self._normals(fitted)
        offset = np.einsum("ij,ij->i", target_rest - W @ fitted, normal) / scale
        self.offsets = self.weight * np.maximum(offset, -self._chord_gap(source_rest))

    def _chord_gap(self, rest) -> np.ndarray:
        """(Vt,) Phong's estimate of how far the source's smooth surface lies from its flat
        triangle at each target vertex's point: |sum_b w_b ((x - S_b) . n_b) n_b|."""
        W = sp.coo_matrix(self.vertex_map)
        a = rest[self._corners[1]] - rest[self._corners[0]]
        b = rest[self._corners[2]] - rest[self._corners[0]]
        N = self._incidence @ np.cross(a, b)
        N /= np.maximum(np.linalg.norm(N, axis=1), np.finfo(float).tiny)[:, None]
        x = self.vertex_map @ rest
        height = np.einsum("ij,ij->i", x[W.row] - rest[W.col], N[W.col])
        gap = np.zeros_like(x)
        np.add.at(gap, W.row, (W.data * height)[:, None] * N[W.col])
        return np.linalg.norm(gap, axis=1)

    def bound(self, source_rest) -> SurfaceBinding:
        """This binding with ``source_rest`` as the rest its poses are read against."""
        other = object.__new__(type(self))
        other.__dict__.update(self.__dict__)
        other._rest = source_rest
        other.kept_gradients = None
        if self.shift is not None:
            points = self.vertex_map @ source_rest + self.shift
        else:
            points = (self.vertex_map @ source_rest
                      + self.offsets[:, None] * self._normals(source_rest))
        W = sp.csr_matrix(self.vertex_map)
        share, g = self.frames, self.weight
        # Both reads are linear in fixed blocks of the pose, so they are one fixed sparse matrix
        # against [P; Q_1; Q_2; Q_3; F] (the blocks each uses), one product a pose, stored by
        # columns (0.38 against 0.62 ms by rows at 13.7k target vertices, for the field).
        blocks = [sp.csr_matrix(W.shape)]
        if share < 1:
            # The bound points x do not move: the field's read is sum_b w_b p_b + g sum_j sum_b
            # w_b (x_j - S_bj) Q_b[:, j] (g the weight).
            blocks[0] = blocks[0] + (1.0 - share) * W
            blocks += [(1.0 - share) * g * (sp.diags(points[:, j]) @ W
                                            - W @ sp.diags(source_rest[:, j])) for j in range(3)]
        if share > 0:
            # The frames': A p + B F (frame_read), F the posed fourth edges.
            A, B = frame_read(points, source_rest, self.source_faces, self.frame_triangles)
            blocks[0] = blocks[0] + share * (g * A + (1.0 - g) * W)
            blocks.append(share * g * B)
        other._read = sp.hstack(blocks, format="csc")
        # The field's gradients also serve FieldFallback, either way.
        other._prepare_field(source_rest)
        return other

    def _prepare_field(self, rest):
        e1, e2 = first_edges(rest, self._corners)
        V = np.stack([e1, e2, _fourth_edge(e1, e2)])           # (3 columns, 3 comps, Ns)
        Vm = np.moveaxis(V, -1, 0).transpose(0, 2, 1)           # (Ns, comps, columns)
        area = np.sqrt(dot(cross(e1, e2), cross(e1, e2)))
        det = np.linalg.det(Vm)
        valid = (area > 0) & np.isfinite(det) & (np.abs(det) > 0)
        if not valid.any():
            raise CorrespondenceError("the source rest has no triangle with an area")
        Vm[~valid] = np.eye(3)
        # Rows j, columns k, triangles last.
        self._v_inv_t = np.ascontiguousarray(np.linalg.inv(Vm).transpose(1, 2, 0))
        weights = self._incidence @ sp.diags(np.where(valid, area, 0.0))
        total = np.asarray(weights.sum(axis=1)).ravel()
        lonely = np.flatnonzero(total <= 0)
        if len(lonely):
            # Vertices with no valid triangle around them take the nearest valid one's gradient.
            from scipy.spatial import cKDTree
            centroids = rest[self.source_faces].mean(axis=1)[valid]
            nearest = np.flatnonzero(valid)[cKDTree(centroids).query(rest[lonely])[1]]
            weights = (weights + sp.csr_matrix((np.ones(len(lonely)), (lonely, nearest)),
                                               shape=weights.shape)).tocsr()
            total = np.asarray(weights.sum(axis=1)).ravel()
        self._average = sp.csr_matrix(sp.diags(1.0 / total) @ weights)

    def _normals(self, P) -> np.ndarray:
        """(Vt, 3) unit smooth normals of the source at ``P`` (Vs, 3) read at the target's
        vertices; zero where the area vectors cancel (the offset is then dropped)."""
        a = P[self._corners[1]] - P[self._corners[0]]
        b = P[self._corners[2]] - P[self._corners[0]]
        # Vertex normals as the sums of their triangles' area vectors, read at the target's.
        N = self.vertex_map @ (self._incidence @ np.cross(a, b))
        length = np.sqrt(np.einsum("ij,ij->i", N, N))
        return N / np.where(length > 0, length, 1.0)[:, None]

    def triangle_gradients(self, p, triangles=slice(None)) -> np.ndarray:
        """(n, 9) Sumner's Q = V' V^-1 of the source ``triangles`` posed at ``p`` (Vs, 3) (of a
        :meth:`bound` binding), row-major."""
        corners = [c[triangles] for c in self._corners]
        e1, e2 = first_edges(p, corners)
        # Component-first (3, 3, n): batched 3x3 products measured 5-10x slower.
        V = np.stack([e1, e2, _fourth_edge(e1, e2)])
        Q = (V[:, :, None, :] * self._v_inv_t[:, None, :, triangles]).sum(axis=0)
        return Q.reshape(9, -1).T

    def vertex_gradients(self, p) -> np.ndarray:
        """(Vs, 3, 3) Q_b of the source posed at ``p`` (Vs, 3) (of a :meth:`bound` binding): the
        area-weighted means of :meth:`triangle_gradients` at the source's vertices."""
        return (self._average @ self.triangle_gradients(p)).reshape(-1, 3, 3)

    def __matmul__(self, P):
        return self.many(np.asarray(P)[None])[0]

    def many(self, P: np.ndarray) -> np.ndarray:
        """``binding @ P`` for a batch (K, Vs, 3) (of a :meth:`bound` binding)."""
        n = len(self._rest)
        field, frames = self.frames < 1, self.frames > 0
        columns = np.empty((n + 3 * n * field + len(self.source_faces) * frames, 3 * len(P)))
        for k, p in enumerate(P):
            cols = columns[:, 3 * k:3 * k + 3]
            cols[:n] = p
            if field:  # Q_b's columns
                Qv = self.vertex_gradients(p)
                # Kept for FieldFallback, which reads the same pose next. Replaced whole, never
                # edited: a call on another thread sees an old or a new pair.
                self.kept_gradients = (np.array(p), Qv)
                cols[n:4 * n] = Qv.transpose(2, 0, 1).reshape(3 * n, 3)
            if frames:  # the fourth edges
                cols[len(cols) - len(self.source_faces):] = \
                    _fourth_edge(*first_edges(p, self._corners)).T
        read = self._read @ columns                                         # (Vt, 3K)
        return read.reshape(len(read), len(P), 3).transpose(1, 0, 2)


class RememberedMap:
    """A map of the source's posed vertices onto the target's (``vertex_map`` or a
    :class:`SurfaceBinding`) that keeps its last few results: the solver maps every pose once
    (placement, joint weights, creases read them) and :class:`ResampledTransfer`, which reads the
    source's own vertices for its fallback rows, finds the mapped ones instead of mapping again."""

    def __init__(self, mapping, size: int):
        self.mapping, self.size = mapping, size
        self._kept: tuple = ()

    def __matmul__(self, p):
        for source, mapped in self._kept:
            if np.array_equal(source, p):
                return mapped
        mapped = self.mapping @ p
        # Replaced whole, never edited: a call on another thread sees an old or a new tuple.
        self._kept = ((np.array(p), mapped),) + self._kept[:self.size - 1]
        return mapped

    def many(self, P: np.ndarray) -> np.ndarray:
        """The map of a batch (K, Vs, 3)."""
        return np.stack([self @ p for p in P])


class FieldFallback:
    """The binding's kernel for target triangles on degenerate re-sampled ones (the
    :class:`ResampledTransfer` fallback): the smooth field's own gradient there, sum_b w_b Q_b
    averaged over the triangle's corners, acting on the target triangle's rest edges (strength:
    along the geodesic of its polar parts, R^t (U)^t). A pose costs one small sparse product,
    where the blend measured about 1 ms of Python overhead for any number of rows. Exact for the
    identity, rigid motions and uniform scalings, as the field is. It takes the binding's own
    vertex gradients of the pose where the binding's read made them (the field's), else reads
    only the source triangles around its rows' source vertices (147 rows of a 13.7k body: the
    gradients of all 2.5k source triangles cost 0.27 ms a pose)."""

    def __init__(self, binding: SurfaceBinding, target_rest, faces):
        used, corners = np.unique(faces, return_inverse=True)
        self.binding = binding
        self._vertex_map = sp.csr_matrix(binding.vertex_map[used])
        # The rows' vertices' mean gradient straight from the source triangles' (map @ average).
        reach = sp.csr_matrix(self._vertex_map @ binding._average)
        self._triangles = np.unique(reach.indices)
        self._map = sp.csr_matrix(reach[:, self._triangles])
        self._corners = corners.reshape(faces.shape)
        self.edges = first_edges(target_rest, corner_indices(faces))

    def target_edges(self, Pv: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        n = len(self._corners)
        T4 = np.empty((3, 2, n, Pv.shape[1]))
        for k in range(Pv.shape[1]):
            p = np.ascontiguousarray(Pv[:, k].T)
            kept = self.binding.kept_gradients
            if kept is not None and np.array_equal(kept[0], p):
                at_vertices = (self._vertex_map @ kept[1].reshape(-1, 9)).reshape(-1, 3, 3)
            else:
                Q = self.binding.triangle_gradients(p, self._triangles)
                at_vertices = (self._map @ Q).reshape(-1, 3, 3)
            Q = at_vertices[self._corners].mean(axis=1)               # (n, 3, 3)
            if t is not None:
                Q = _geodesic_power(Q, np.broadcast_to(np.asarray(t, float), (n,)))
            for j, e in enumerate(self.edges):
                T4[:, j, :, k] = np.einsum("nij,jn->in", Q, e)
        return T4


def _geodesic_power(Q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(n, 3, 3) (R U)^t = R^t U^t of the polar parts of Q (n, 3, 3), t (n,); a rank-deficient
    Q keeps a zero stretch along its null direction (t > 0) or the identity there (t <= 0)."""
    U, s, Vt = np.linalg.svd(Q)
    flip = np.linalg.det(U @ Vt) < 0
    U[flip, :, 2] *= -1.0
    s[flip, 2] *= -1.0
    R = U @ Vt
    q = quaternion_power(quaternions(*(R[:, i, :].T for i in range(3))), t)
    Rt = np.stack([rotate(q, np.eye(3)[:, [j]].repeat(len(t), axis=1)) for j in range(3)],
                  axis=2).transpose(1, 0, 2)                          # (n, 3, 3), columns R^t e_j
    st = np.where(s > 0, np.abs(s) ** t[:, None], np.where(t[:, None] <= 0, 1.0, 0.0))
    stretch = np.einsum("nki,nk,nkj->nij", Vt, st, Vt)
    return Rt @ stretch


class ResampledTransfer:
    """``sampling="vertices"`` with a fallback: the same-topology kernel ``inner`` on the source
    re-sampled at the target's vertices, and the triangles ``rows`` from ``fallback`` (a
    :class:`BlendedTransfer` of those rows). Takes the source's own posed vertices."""

    def __init__(self, inner, vertex_map: RememberedMap, rows, fallback):
        self.inner, self.vertex_map, self.rows, self.fallback = inner, vertex_map, rows, fallback

    def target_edges(self, Pv: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        mapped = self.vertex_map.many(Pv.transpose(1, 2, 0)).transpose(2, 0, 1)
        T4 = self.inner.target_edges(np.ascontiguousarray(mapped), t)
        T4[:, :, self.rows] = self.fallback.target_edges(
            Pv, None if t is None else np.asarray(t)[self.rows])
        return T4


# -- the public object --------------------------------------------------------------------------

class CrossTopologyTransfer:
    """Deformation transfer from a source mesh onto a target mesh of another topology.

    >>> t = CrossTopologyTransfer(source_rest, source_faces, target_rest, target_faces)
    >>> X = t(source_posed)        # doctest: +SKIP

    ``correspondence``: a :class:`~.correspondence.Correspondence` of these two rest meshes (made
    with :func:`~.correspondence.correspond` and ``markers`` when None; one built for other meshes
    is refused). ``method`` "lie" (default) or "sumner"; ``weighting``, ``frame``, ``adaptive``,
    ``repair_creases``, ``release_gil`` as in :class:`~.transfer.Transfer`, on the target.
    ``sampling``: one of ``SAMPLINGS`` ("binding", the default; "frames", for a cage's subdivided
    render mesh; "vertices"; "triangles").
    ``progress(stage, fraction)``: the correspondence's stages, then the solver's; raising from it
    cancels (nothing is built).
    """

    METHODS = ("lie", "sumner", "offset")

    def __init__(self, source_rest, source_faces, target_rest, target_faces,
                 method: str = "lie", weighting: str | None = None, frame: str = "global",
                 adaptive: bool = False, repair_creases: bool | None = None,
                 correspondence: Correspondence | None = None, markers=None, progress=None,
                 release_gil: bool = False, sampling: str = "binding"):
        self.method, self.weighting, self.frame, self.adaptive = checked_options(
            method, weighting, frame, adaptive)
        self.sampling = validation.choice("sampling", sampling, SAMPLINGS)
        self.repair_creases = creases.checked(repair_creases, self.adaptive)
        self.source_rest = validation.vertices("source_rest", source_rest)
        self.source_faces = validation.faces(source_faces, len(self.source_rest))
        self.target_rest = validation.vertices("target_rest", target_rest)
        self.target_faces = validation.faces(target_faces, len(self.target_rest))
        if correspondence is None:
            # The correspondence's stages, without its "done": the solver's setup follows.
            stages = None if progress is None else (
                lambda stage, fraction: None if stage == "done" else progress(stage, fraction))
            correspondence = correspond(self.source_rest, self.source_faces, self.target_rest,
                                        self.target_faces, markers=markers, progress=stages)
        elif not isinstance(correspondence, Correspondence):
            raise CorrespondenceError(
                f"correspondence must be a Correspondence, got {type(correspondence).__name__}")
        else:
            correspondence.check(self.source_rest, self.source_faces, self.target_rest,
                                 self.target_faces)
        self.correspondence = correspondence
        self.n_source_vertices = len(self.source_rest)
        self.n_vertices = len(self.target_rest)
        self.solver = TargetSolver._validated(self.target_rest, self.target_faces, self.method,
                                              self.weighting, progress, self.frame,
                                              self.adaptive, self.repair_creases, release_gil)
        self._bases: OrderedDict = OrderedDict()
        self._binding: SurfaceBinding | None = None
        self._pair = self._prepare(self.source_rest, self.target_rest)
        if progress is not None:
            progress("done", 1.0)
        self.solver._progress = None

    @property
    def n_components(self) -> int:
        """Connected components of the target's solve (0 for the offset method)."""
        return self.solver.n_components

    def _prepare(self, source_rest, target_rest) -> PreparedPair:
        """The prepared pair for these (validated) bases; the correspondence stays the rest
        meshes' own."""
        corr = self.correspondence
        source_map = corr.vertex_map
        if self.sampling in ("binding", "frames"):
            if self._binding is None:
                self._binding = SurfaceBinding(corr, self.source_rest, self.source_faces,
                                               self.target_rest, self.target_faces,
                                               frames=self.sampling == "frames")
            if self._binding.active:
                source_map = self._binding.bound(source_rest)
        mapped = source_map @ source_rest
        solver = self.solver
        with memory.guard("preparing the rest shapes"), threads.limited():
            if self.method == "offset":
                return PreparedPair(None, None, mapped, target_rest, source_map=source_map)
            if self.sampling == "triangles":
                kernel = BlendedTransfer(source_rest, self.source_faces, target_rest,
                                         self.target_faces, corr.triangle_map, corr.vertex_map,
                                         corr.similarity[1], self.method, self.frame)
            else:
                kernel = _TRIANGLE_TRANSFERS[self.method, self.frame](
                    mapped, target_rest, self.target_faces,
                    solver._target_valid if target_rest is self.target_rest else None,
                    solver.distinct())
                # Target triangles whose vertices land on a degenerate triangle of the source
                # (two on one point, or in a line) have no deformation to read there: they take
                # the blend of the source triangles their triangle_map row names instead, which
                # keeps rigid motions and scalings exact.
                # Nearly degenerate ones too: their frames are valid but ill-conditioned (a
                # rigid motion of the source moved a 13.7k target by up to 0.2-0.5% of its size).
                thin = (_shape_quality(mapped, self.target_faces) < NEAR_DEGENERATE
                        * _shape_quality(target_rest, self.target_faces))
                rows = np.flatnonzero(kernel.target_valid & (~kernel.rest_valid | thin))
                if len(rows):
                    # The kernel's own fallback for them (copied offsets, a second pass over the
                    # block) would be overwritten: skip it (its placeholder frames stay finite).
                    kernel.rest_valid = kernel.rest_valid.copy()
                    kernel.rest_valid[rows] = True
                    if isinstance(source_map, SurfaceBinding):
                        # The binding's field has a gradient everywhere: its own, cheaper.
                        fallback = FieldFallback(source_map, target_rest, self.target_faces[rows])
                    else:
                        # Only the source triangles those rows name (a pose then costs next to
                        # nothing more).
                        M = corr.triangle_map[rows]
                        cols = np.unique(M.indices)
                        fallback = BlendedTransfer(
                            source_rest, self.source_faces[cols], target_rest,
                            self.target_faces[rows], M[:, cols], corr.vertex_map,
                            corr.similarity[1], self.method, self.frame)
                    source_map = RememberedMap(source_map, POSE_CHUNK)
                    kernel = ResampledTransfer(kernel, source_map, rows, fallback)
            joint = solver.joint_weights(mapped) if self.adaptive else None
            pair = PreparedPair(kernel, solver._placement.rest_terms(mapped, target_rest),
                                mapped, target_rest, joint, source_map=source_map)
            # Else the solver hands the kernel the posed vertices it has already put on the
            # target's: one sparse product per pose.
            pair.kernel_on_target = not isinstance(kernel, (BlendedTransfer, ResampledTransfer))
            return pair

    def _pair_for(self, source_rest, target_rest) -> PreparedPair:
        if source_rest is None and target_rest is None:
            return self._pair
        key = (digest(source_rest), digest(target_rest))
        pair = self._bases.get(key) if None not in key else None
        if pair is not None:
            self._bases.move_to_end(key)
            return pair
        src = self.source_rest if source_rest is None else validation.vertices(
            "source_rest", source_rest, self.n_source_vertices, reference="the source rest")
        tgt = self.target_rest if target_rest is None else validation.vertices(
            "target_rest", target_rest, self.n_vertices, reference="the target rest")
        pair = self._prepare(src, tgt)
        if None not in key:
            self._bases[key] = pair
            while len(self._bases) > BASES_CACHE_SIZE:
                self._bases.popitem(last=False)
        return pair

    def __call__(self, source_posed, strength: float = 1.0, weights=None, source_rest=None,
                 target_rest=None) -> np.ndarray:
        """Target posed for ``source_posed`` (Vs, 3) or (K, Vs, 3): (Vt, 3) or (K, Vt, 3) float64.

        ``strength`` in [-1, 2] along the geodesic (0: the target rest); ``weights`` (Vt,) in
        [0, 1] per target vertex; ``source_rest``/``target_rest``: other bases (relative shape
        keys) reusing the factorisation and the correspondence of the rest meshes."""
        posed = validation.vertices("source_posed", source_posed, self.n_source_vertices,
                                    batched=True, reference="the source rest", copy=False)
        s = validation.strength(strength)
        w = None if weights is None else validation.weights(weights, self.n_vertices)
        pair = self._pair_for(source_rest, target_rest)
        return self.solver._transfer(pair, posed, s, w)
