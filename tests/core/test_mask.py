# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""A mask pins: weight 0 keeps the target rest exactly (as Blender's shape-key vertex groups do),
the transition follows the painted weights, and weight 1 is the transfer. Measured on the
1,229-vertex body with a head mask feathered over a few edge rings (as an artist protects a
region)."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from liedt_addon.core import Transfer

SOLVED = ["lie", "sumner"]


def _edges(faces):
    pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(pairs, axis=1), axis=0)


def head_mask(rest, faces, held=4, free=9):
    """0 within ``held`` edge hops of the top vertex, 1 beyond ``free``, smoothstep between."""
    edges = _edges(faces)
    n = len(rest)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    hops = shortest_path(graph, directed=False, unweighted=True,
                         indices=int(np.argmax(rest[:, 2])))
    t = np.clip((hops - held) / (free - held), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


@pytest.fixture(scope="module")
def bodies(anny_low):
    verts = anny_low["verts"].astype(np.float64)
    return verts, anny_low["faces"]


@pytest.mark.parametrize("method", SOLVED)
def test_weight_zero_stays_at_the_target_rest_and_the_band_is_smooth(bodies, method):
    verts, faces = bodies
    source, target = verts[0, 0], verts[1, 0]
    weights = head_mask(target, faces)
    held, band = weights == 0.0, (weights > 0.0) & (weights < 1.0)
    assert 10 < held.sum() < 200 and band.sum() > 20  # a real region and a real transition
    edges = _edges(faces)
    rest_length = np.linalg.norm(target[edges[:, 0]] - target[edges[:, 1]], axis=1)
    in_band = band[edges[:, 0]] | band[edges[:, 1]]
    transfer = Transfer(source, target, faces, method=method)
    moved = []
    for pose in range(1, 9):
        masked = transfer(verts[0, pose], weights=weights)
        moved.append(np.abs(transfer(verts[0, pose])[held] - target[held]).max())
        # Exactly the rest: no drift of the protected region.
        assert np.abs(masked[held] - target[held]).max() == 0.0, pose
        # The transition stretches edges about as little as the unmasked transfer does (measured:
        # median 0.8% over the 8 poses and 2 methods), not a seam.
        length = np.linalg.norm(masked[edges[:, 0]] - masked[edges[:, 1]], axis=1)
        strain = np.abs(length / rest_length - 1.0)
        assert np.median(strain[in_band]) < 0.05, pose
        assert np.isfinite(masked).all()
    assert max(moved) > 0.05  # unmasked, the poses do move the protected region


def test_weight_one_everywhere_is_the_transfer_and_a_batch_pins_each_pose(bodies):
    verts, faces = bodies
    source, target = verts[0, 0], verts[1, 0]
    transfer = Transfer(source, target, faces)
    np.testing.assert_allclose(transfer(verts[0, 3], weights=np.ones(len(target))),
                               transfer(verts[0, 3]), rtol=0, atol=1e-12)
    weights = head_mask(target, faces)
    batch = transfer(verts[0, 1:4], weights=weights)
    for k, pose in enumerate(range(1, 4)):
        np.testing.assert_allclose(batch[k], transfer(verts[0, pose], weights=weights), rtol=0,
                                   atol=1e-9)
