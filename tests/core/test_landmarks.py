"""Automatic landmarks of the correspondence (core/landmarks.py): geodesic extremities, their
pairing between meshes, and the geodesic descriptors."""

import numpy as np
import pytest
from core_meshes import random_rotation

from liedt_addon.core import landmarks


@pytest.fixture(scope="module")
def body(anny_low):
    return anny_low["verts"][0, 0].astype(np.float64), anny_low["faces"].astype(np.int64)


def octahedron(centre, size):
    v = centre + size * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1],
                                  [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5],
                  [0, 3, 5]])
    return v, f


def test_extremities_of_a_body_are_its_hands_feet_and_head(body):
    v, f = body
    geo = landmarks.Geodesics(v, f)
    tips = v[geo.tips]
    # The A-pose body (Z up, +X left): the two lowest tips are the feet, the two widest the
    # hands, the highest the head.
    by_z = np.argsort(tips[:, 2])
    assert len(tips) >= 5
    assert (tips[by_z[:2], 2] < v[:, 2].min() + 0.05).all()
    assert tips[by_z[-1], 2] > v[:, 2].max() - 0.2
    by_x = np.argsort(tips[:, 0])
    assert tips[by_x[0], 0] < v[:, 0].min() + 0.05 and tips[by_x[-1], 0] > v[:, 0].max() - 0.05


def test_a_detached_piece_changes_no_tip_and_gets_no_descriptor(body):
    v, f = body
    eye_v, eye_f = octahedron(np.array([0.03, -0.1, 0.75]), 0.01)
    v2, f2 = np.vstack([v, eye_v]), np.vstack([f, eye_f + len(v)])
    geo, geo2 = landmarks.Geodesics(v, f), landmarks.Geodesics(v2, f2)
    assert not geo2.piece[len(v):].any() and geo2.piece[:len(v)].all()
    assert sorted(geo2.tips) == sorted(geo.tips)
    desc = landmarks.descriptors(geo2, geo2.tips)
    assert np.isnan(desc[len(v):]).all() and np.isfinite(desc[:len(v)]).all()


def test_tips_pair_across_a_turn_and_descriptors_do_not_depend_on_size(body):
    v, f = body
    R = random_rotation(np.random.default_rng(5))
    moved = 2.5 * v @ R.T + 1.0
    geo, geo_m = landmarks.Geodesics(v, f), landmarks.Geodesics(moved, f)
    # Aligned (the source mapped into the target's frame), the tips pair with themselves.
    pairs = landmarks.paired_tips(geo, geo_m, 2.5 * v @ R.T + 1.0,
                                  np.linalg.norm(np.ptp(moved, axis=0)))
    assert len(pairs) == len(geo.tips) and (pairs[:, 0] == pairs[:, 1]).all()
    d, d_m = landmarks.descriptors(geo, pairs[:, 0]), landmarks.descriptors(geo_m, pairs[:, 1])
    assert np.allclose(d, d_m, atol=1e-9)
    # A vertex's own descriptor is nearest: guide pairs of a mesh with itself are the identity.
    s, goals = landmarks.guide_pairs(v, d, v, d, 0.5, np.arange(0, len(v), 7))
    assert np.array_equal(s, np.arange(0, len(v), 7)) and np.allclose(goals, v[s], atol=1e-9)


def test_far_tips_do_not_pair(body):
    v, f = body
    geo = landmarks.Geodesics(v, f)
    shifted = v + np.array([0.0, 0.0, 1.0])  # half the body's height off
    assert len(landmarks.paired_tips(geo, geo, shifted, np.linalg.norm(np.ptp(v, axis=0)))) == 0


def test_a_small_piece_in_the_main_pieces_cells_still_has_a_node(anny_low):
    # Above GEODESIC_NODES vertices the graph is coarsened to grid cells, each cell's first vertex
    # its node. A small piece whose cells all start with the body's vertices (a loose triangle
    # listed last, as Blender's Decimate left an eye of the full body) had no node: its vertices'
    # owner was dijkstra's -9999, an IndexError below 9,999 vertices and a wrong node above.
    from test_correspondence import subdivided

    from liedt_addon.core import correspond

    v, f = subdivided(anny_low["verts"][1, 0].astype(np.float64),
                      anny_low["faces"].astype(np.int64))
    assert landmarks.GEODESIC_NODES < len(v) < 9999
    n = len(v)
    V = np.concatenate([v, v[100] + 1e-4 * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]])])
    F = np.concatenate([f, [[n, n + 1, n + 2]]])
    geo = landmarks.Geodesics(V, F)
    assert (geo.node_of >= 0).all()
    # The loose triangle's vertices belong to a node of their own piece.
    assert (geo._nodes[geo.node_of[n:]] >= n).all()
    # And the correspondence that measures it (another subject: fitted, guided) goes through.
    corr = correspond(anny_low["verts"][0, 0].astype(np.float64),
                      anny_low["faces"].astype(np.int64), V, F)
    assert not corr.same_surface and corr.vertex_map.shape == (n + 3, 1229)
