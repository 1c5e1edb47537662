# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The triangle deformation group G_T = SO(3) x G_P x G_S of Lie Bodies, vectorised.

A triangle with edges e1 = v1 - v0, e2 = v2 - v0 has a canonical rotation R (rows x, y, z) with
R e1 = (a1, 0, 0), R e2 = (a2, b2, 0), a1 > 0, b2 > 0. Between two canonical triangles there is a
unique in-plane deformation P S, P = [[1, F], [0, H]], H > 0, S > 0. Every function broadcasts over
any number of leading axes (triangles, poses).

log/exp avoid fixed epsilons: sinc-style factors are evaluated with numpy's ``sinc`` and ``expm1``,
which are exact at and near zero, and the SO(3) log switches to the symmetric part of R for angles
above pi/2, where the antisymmetric part loses the axis.
"""

from __future__ import annotations

import numpy as np

# Relative size of |e1 x e2| against |e1| |e2| (the sine of the corner angle) below which a triangle
# has no meaningful canonical frame. float32 input carries ~1e-7 relative precision, so a sine
# of 1e-12 computed in float64 is pure noise: such triangles are treated as degenerate, never
# divided by.
DEGENERATE_SINE = 1e-12


def corner_indices(faces: np.ndarray) -> list[np.ndarray]:
    """The faces' three corner index arrays, each contiguous: np.take with them is 2.5-5x faster
    than indexing with the strided faces[:, i] (edges() at 1.75M triangles: 0.15-0.33 against
    0.58-0.74 s), with the same values."""
    return [np.ascontiguousarray(faces[:, i], dtype=np.intp) for i in range(3)]


def edges(positions: np.ndarray, faces: np.ndarray, corners=None) -> tuple[np.ndarray, np.ndarray]:
    """Edge vectors e1 = v1 - v0 and e2 = v2 - v0, shape (..., N, 3) for positions (..., V, 3);
    ``corners``: ``corner_indices(faces)`` if the caller keeps them."""
    v0, v1, v2 = (np.take(positions, c, axis=-2) for c in corners or corner_indices(faces))
    return v1 - v0, v2 - v0


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products of component-first vectors (3, ...): contiguous per component, which is what
    makes the per-triangle arithmetic memory-bound rather than stride-bound. einsum does it in one
    pass (measured 20 us against 33 us for three products and two sums on 16k triangles)."""
    return np.einsum("i...,i...->...", a, b)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of component-first vectors (3, ...)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a[1] * b[2], a[2] * b[1], out=out[0])
    np.subtract(a[2] * b[0], a[0] * b[2], out=out[1])
    np.subtract(a[0] * b[1], a[1] * b[0], out=out[2])
    return out


def _first_axis(e1: np.ndarray, e2: np.ndarray):
    """(|e1|, x, a2, r, b2, valid) of component-first edges: the canonical x axis, e2's coordinate
    along it, e2's part r orthogonal to it and its length b2 (no placeholders yet)."""
    len1 = np.sqrt(dot(e1, e1))
    x = e1 * (1.0 / np.where(len1 > 0, len1, 1.0))
    a2 = dot(x, e2)
    r = e2 - a2 * x
    b2 = np.sqrt(dot(r, r))
    # b2 = |e2| sin(corner angle), so b2 / |e2| is the corner's sine.
    valid = (len1 > 0) & (b2 > DEGENERATE_SINE * np.sqrt(dot(e2, e2)))
    return len1, x, a2, r, b2, valid


def canonical_coordinates(e1: np.ndarray, e2: np.ndarray):
    """``(a1, a2, b2, valid)`` of :func:`canonical_axes`, the same values, without building the
    axes (degenerate triangles get the same unit placeholders)."""
    a1, _, a2, _, b2, valid = _first_axis(e1, e2)
    if not valid.all():
        a1, a2, b2 = np.where(valid, a1, 1.0), np.where(valid, a2, 0.0), np.where(valid, b2, 1.0)
    return a1, a2, b2, valid


def canonical_axes(e1: np.ndarray, e2: np.ndarray):
    """Canonical axes and coordinates of triangles given by component-first edges (3, ...).

    x = e1/|e1|, y = the unit part of e2 orthogonal to x, z = x cross y, so that R = [x; y; z] maps
    e1 to (a1, 0, 0) and e2 to (a2, b2, 0) with a1, b2 > 0.
    Returns ``(x, y, z, a1, a2, b2, valid)``; degenerate triangles (``valid`` False) get the
    identity frame and unit coordinates, never NaN.
    """
    len1, x, a2, r, b2, valid = _first_axis(e1, e2)
    if valid.all():
        y = r * (1.0 / b2)
    else:
        bad = ~valid
        y = r * (1.0 / np.where(valid, b2, 1.0))
        x[0][bad], x[1][bad], x[2][bad] = 1.0, 0.0, 0.0
        y[0][bad], y[1][bad], y[2][bad] = 0.0, 1.0, 0.0
        len1 = np.where(valid, len1, 1.0)
        a2 = np.where(valid, a2, 0.0)
        b2 = np.where(valid, b2, 1.0)
    return x, y, cross(x, y), len1, a2, b2, valid


def canonical_frames(e1: np.ndarray, e2: np.ndarray):
    """Canonical rotations R (..., 3, 3) (rows x, y, z) of edges given as (..., 3), plus
    ``(a1, a2, b2, valid)`` as in :func:`canonical_axes`."""
    x, y, z, a1, a2, b2, valid = canonical_axes(np.moveaxis(e1, -1, 0), np.moveaxis(e2, -1, 0))
    R = np.stack([np.moveaxis(x, 0, -1), np.moveaxis(y, 0, -1), np.moveaxis(z, 0, -1)], axis=-2)
    return R, a1, a2, b2, valid


def inplane_deformation(a1, a2, b2, c1, c2, d2):
    """(S, F, H) with C_b = P S C_a, canonical triangles C_a = (a1, a2, b2), C_b = (c1, c2, d2)."""
    S = c1 / a1
    Sb2 = S * b2
    return S, (c2 - S * a2) / Sb2, d2 / Sb2


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices [w]_x, shape (..., 3, 3)."""
    K = np.zeros(w.shape[:-1] + (3, 3), dtype=w.dtype)
    K[..., 0, 1], K[..., 0, 2] = -w[..., 2], w[..., 1]
    K[..., 1, 0], K[..., 1, 2] = w[..., 2], -w[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -w[..., 1], w[..., 0]
    return K


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrices from axis-angle vectors (Rodrigues), exact at w = 0."""
    theta = np.sqrt(np.einsum("...i,...i->...", w, w))
    a = np.sinc(theta / np.pi)  # sin(t)/t
    b = 0.5 * np.sinc(theta / (2 * np.pi)) ** 2  # (1 - cos t)/t^2
    K = hat(w)
    R = a[..., None, None] * K + b[..., None, None] * (K @ K)
    R[..., 0, 0] += 1.0
    R[..., 1, 1] += 1.0
    R[..., 2, 2] += 1.0
    return R


def so3_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors of rotation matrices, angle in [0, pi], accurate near 0 and near pi."""
    s = 0.5 * np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    cos_t = np.clip(0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    sin_t = np.sqrt(np.einsum("...i,...i->...", s, s))
    theta = np.arctan2(sin_t, cos_t)
    # Small and medium angles: w = s * theta / sin(theta), exact limit 1 at theta = 0.
    w = s / np.sinc(theta / np.pi)[..., None]
    large = cos_t < 0.0
    if np.any(large):
        # Near pi the antisymmetric part vanishes; (R + R^T)/2 - cos I = (1 - cos) a a^T recovers
        # the axis from the column with the largest diagonal entry, its sign from s.
        Rl, cl, sl, tl = R[large], cos_t[large], s[large], theta[large]
        B = 0.5 * (Rl + np.swapaxes(Rl, -1, -2)) - cl[:, None, None] * np.eye(3)
        B /= (1.0 - cl)[:, None, None]
        j = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        col = np.take_along_axis(B, j[:, None, None], axis=-1)[..., 0]
        axis = col / np.sqrt(np.take_along_axis(np.diagonal(B, axis1=-2, axis2=-1), j[:, None], -1))
        sign = np.where(np.einsum("ki,ki->k", axis, sl) < 0.0, -1.0, 1.0)
        w[large] = (sign * tl)[:, None] * axis
    return w


def _expm1_over_x(h: np.ndarray) -> np.ndarray:
    """(e^h - 1) / h with its limit 1 at h = 0; expm1 keeps full precision for tiny h."""
    return np.divide(np.expm1(h), h, out=np.ones_like(h), where=h != 0.0)


def gp_log(F: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lie algebra coordinates (f, h) of P = [[1, F], [0, H]]: log P = [[0, f], [0, h]]."""
    h = np.log(H)
    return F / _expm1_over_x(h), h


def gp_exp(f: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`gp_log`: (F, H) of exp([[0, f], [0, h]])."""
    return f * _expm1_over_x(h), np.exp(h)


def deformation_power(W, S, F, H, t):
    """Geodesic scaling g^t of per-triangle group elements g = (W, P(F, H), S); t broadcasts.

    t = 0 gives the identity, t = 1 gives g, other values interpolate or extrapolate on the group.
    """
    t = np.asarray(t, dtype=float)
    f, h = gp_log(F, H)
    Ft, Ht = gp_exp(t * f, t * h)
    return so3_exp(t[..., None] * so3_log(W)), np.exp(t * np.log(S)), Ft, Ht
