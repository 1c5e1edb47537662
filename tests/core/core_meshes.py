# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Small synthetic meshes and transforms for the core tests, and a target's solver parts."""

import numpy as np

from liedt_addon.core.least_squares import edge_weights
from liedt_addon.core.placement import mesh_components
from liedt_addon.core.triangle_transfer import valid_triangles


def solver_parts(rest, faces, weighting):
    """(edge weights, solved vertices) of a target as TargetSolver builds them: one anchor per
    component left out of the unknowns."""
    mask = valid_triangles(rest, faces)
    weights = edge_weights(rest, faces, weighting, mask)
    components, used = mesh_components(faces, weights[-1], len(rest))
    free = used.copy()
    free[[c[0] for c in components]] = False
    return weights, np.flatnonzero(free)


def grid_mesh(n=6, m=5, seed=0, jitter=0.1):
    """A jittered, gently curved n x m vertex grid triangulated into 2 (n-1)(m-1) triangles."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(n, dtype=float), np.arange(m, dtype=float), indexing="ij")
    P = np.stack([u, v, 0.1 * (u - n / 2) ** 2 - 0.05 * (v - m / 2) ** 2], axis=-1).reshape(-1, 3)
    P += jitter * rng.standard_normal(P.shape)
    idx = np.arange(n * m).reshape(n, m)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return P, faces


def random_rotation(rng):
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def centred(X):
    return X - X.mean(axis=-2, keepdims=True)
