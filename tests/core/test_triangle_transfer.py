# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""triangle_transfer: the per-pose gathers in the order the triangles first use the vertices."""

import numpy as np
import pytest

from liedt_addon.core import Transfer, lie_group, triangle_transfer


def test_the_pose_order_lists_each_used_vertex_once_where_the_triangles_first_use_it():
    faces = np.array([[4, 2, 7], [2, 4, 0], [7, 0, 5]])  # 1, 3 and 6 are loose
    order, corners = triangle_transfer._pose_order(lie_group.corner_indices(faces), 8)
    assert order.tolist() == [4, 2, 7, 0, 5]
    renumbered = np.stack(corners, axis=1)
    assert renumbered.tolist() == [[0, 1, 2], [1, 0, 3], [2, 3, 4]]
    np.testing.assert_array_equal(order[renumbered], faces)  # the same vertices, renumbered


def test_vertices_already_in_that_order_are_gathered_as_given():
    faces = np.array([[0, 1, 2], [2, 1, 3]])
    corners = lie_group.corner_indices(faces)
    order, same = triangle_transfer._pose_order(corners, 4)
    assert order is None and same is corners


@pytest.mark.parametrize("method", ["lie", "sumner"])
def test_poses_gathered_in_the_pose_order_are_bit_for_bit_the_same(anny_low, monkeypatch, method):
    """Above POSE_ORDER_MIN_VERTICES the kernel gathers posed vertices renumbered by first use; the
    arithmetic is the same, so are the poses (also in batches and at other strengths)."""
    V, F = anny_low["verts"], anny_low["faces"]
    rng = np.random.default_rng(2)
    shuffled = F[rng.permutation(len(F))]  # a triangle order far from the vertex order
    plain = Transfer(V[0, 0], V[1, 0], shuffled, method=method)
    assert plain._pair.kernel._vertex_order is None  # 1.2k vertices: below the threshold
    monkeypatch.setattr(triangle_transfer, "POSE_ORDER_MIN_VERTICES", 0)
    ordered = Transfer(V[0, 0], V[1, 0], shuffled, method=method)
    assert ordered._pair.kernel._vertex_order is not None
    np.testing.assert_array_equal(ordered(V[0, 1:6]), plain(V[0, 1:6]))
    np.testing.assert_array_equal(ordered(V[0, 3], strength=0.4), plain(V[0, 3], strength=0.4))
