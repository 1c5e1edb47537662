# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Real-mesh trouble: several components, loose and duplicate vertices, zero-area triangles."""

import numpy as np
import pytest
from core_meshes import grid_mesh

from liedt_addon.core import Transfer, metrics, transfer


@pytest.mark.parametrize("method", ["lie", "sumner"])
def test_multi_component_body_is_finite_and_every_component_follows(anny_full, method):
    V = anny_full["verts"].astype(np.float64)
    F, label = anny_full["faces"], anny_full["component_label"]
    t = Transfer(V[0, 0], V[1, 0], F, method=method)
    assert t.n_components == 4
    X = t(V[0, 6])
    assert np.isfinite(X).all()
    # Each component (body, mouth piece, eyes) lands near its ground truth after the body's own
    # rigid alignment: a misplaced eye would be centimetres off.
    R = metrics.rigid_align(X, V[1, 6])
    for c in range(4):
        err = np.linalg.norm(R[label == c] - V[1, 6][label == c], axis=1).mean()
        assert err < 0.03, (c, err)


def test_loose_vertices_follow_their_offset():
    P, F = grid_mesh(5, 5)
    loose = np.array([[10.0, 0, 0], [11.0, 1, 0]])
    S00 = np.vstack([P, loose])
    S01 = S00.copy()
    S01[:25] += [0.0, 0.0, 0.5]
    S01[25:] += [[0.1, 0.2, 0.3], [-0.3, 0.0, 0.0]]
    X = transfer(S00, S01, S00, F)  # same shapes: the loose vertices move by their own offsets
    np.testing.assert_allclose(X[25:], S01[25:], atol=1e-12)
    X = transfer(S00, S01, S00 + [1.0, 2.0, 3.0], F)
    np.testing.assert_allclose(X[25:], S01[25:] + [1.0, 2.0, 3.0], atol=1e-12)


def test_loose_vertices_scale_with_the_whole_mesh_beside_several_components():
    """A loose vertex moves by the source's offset scaled by the target's size over the source's
    (RMS radius of all the vertices that are in triangles), also when the mesh has several
    pieces: it was the ratio of the last piece's neighbourhood alone. Here the first piece is
    twice its source's size about its own centre and the second as it was, the pieces apart as in
    the source, so the neighbourhood's ratio (2) and the whole mesh's differ."""
    P, F = grid_mesh(5, 5)
    second = P + [5.0, 0.0, 0.0]
    loose = np.array([[2.0, 8.0, 0.0]])
    source = np.vstack([P, second, loose])
    faces = np.vstack([F, F + len(P)])
    target = source.copy()
    centre = P.mean(axis=0)
    target[:len(P)] = centre + 2.0 * (P - centre)
    moved = source.copy()
    moved[-1] += [0.0, 0.0, 1.0]  # only the loose vertex moves
    used = np.arange(2 * len(P))

    def rms(points):
        return np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).mean())

    ratio = rms(target[used]) / rms(source[used])
    assert abs(ratio - 2.0) > 0.3  # the whole mesh's ratio is not the first piece's
    X = transfer(source, moved, target, faces)
    np.testing.assert_allclose(X[-1], target[-1] + [0.0, 0.0, ratio], atol=1e-9)


def test_duplicate_vertices_and_seams_are_fine():
    """A seam: the grid cut along a column, with that column duplicated (as a UV split does)."""
    P, F = grid_mesh(6, 5)
    seam = np.arange(2 * 5, 3 * 5)  # column u = 2
    dup = np.arange(len(P), len(P) + len(seam))
    remap = np.arange(len(P))
    remap[seam] = dup
    P2 = np.vstack([P, P[seam]])
    F2 = F.copy()
    right = (P[F].mean(axis=1)[:, 0] > 2.0)  # triangles right of the seam use the duplicates
    F2[right] = remap[F[right]]
    rng = np.random.default_rng(1)
    S01 = P2 + 0.05 * rng.standard_normal(P2.shape)
    S01[dup] = S01[seam]
    X = transfer(P2, S01, P2 * 1.3, F2)
    assert np.isfinite(X).all()
    np.testing.assert_allclose(X[dup], X[seam], atol=1e-12)  # the seam stays shut


def _collapse(shape, face):
    out = shape.copy()
    out[face] = shape[face].mean(axis=0)  # three corners merged: a zero-area triangle
    return out


@pytest.mark.parametrize("method", ["lie", "sumner"])
@pytest.mark.parametrize("where", ["target_rest", "both"])
def test_zero_area_target_triangle_gets_zero_weight(anny_low, method, where):
    """A triangle without area in the target rest has no canonical frame and no weight: it must
    act exactly as if it were not there (same result as the mesh without that face), with no NaN
    and no singular matrix."""
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    k = 100
    S00, S01, T10 = V[0, 0], V[0, 2], _collapse(V[1, 0], F[k])
    if where == "both":
        S00 = _collapse(S00, F[k])
    X = transfer(S00, S01, T10, F, method=method)
    without = transfer(S00, S01, T10, np.delete(F, k, axis=0), method=method)
    assert np.isfinite(X).all()
    np.testing.assert_allclose(X, without, atol=1e-9, rtol=0)


@pytest.mark.parametrize("method", ["lie", "sumner"])
def test_zero_area_source_triangle_does_not_change_the_factorisation(anny_low, method):
    """A triangle degenerate only in the source rest copies its edge offsets but keeps its target
    weight, so a Transfer prepared with another source base (the add-on's cache, relative shape
    keys) gives exactly the same answer as a fresh one."""
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    degenerate = _collapse(V[0, 0], F[100])
    fresh = transfer(degenerate, V[0, 2], V[1, 0], F, method=method)
    reused = Transfer(V[0, 0], V[1, 0], F, method=method)(V[0, 2], source_rest=degenerate)
    assert np.isfinite(fresh).all()
    np.testing.assert_allclose(reused, fresh, atol=1e-12, rtol=0)


@pytest.mark.parametrize("weighting", ["area", "gradient", "uniform"])
@pytest.mark.parametrize("eps", [1e-9, 1e-10, 1e-11, 1e-13])
def test_needle_triangles_neither_crash_nor_nan(weighting, eps):
    """A vertex held only by a needle (corner sine ~eps, as float32 mirror seams make): the Gram
    form of the area cancels to zero there; the factorisation must not become singular."""
    P = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, -eps, 0]])
    F = np.array([[0, 1, 2], [0, 2, 3], [0, 4, 1]])
    posed = P * [1.0, 1.0, 1.0] + [[0, 0, 0], [0, 0, 0.1], [0, 0, 0.2], [0, 0, 0.1], [0, 0, 0.05]]
    for method in ("lie", "sumner"):
        X = transfer(P, posed, P * 1.5, F, method=method, weighting=weighting)
        assert np.isfinite(X).all()


@pytest.mark.parametrize("method", ["lie", "sumner"])
def test_triangle_collapsed_by_the_pose_stays_local(anny_low, method):
    """The Lie group cannot represent a collapse (det > 0): that triangle copies the source's edge
    offsets. The result stays finite and close to the uncollapsed one."""
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    clean = transfer(V[0, 0], V[0, 2], V[1, 0], F, method=method)
    X = transfer(V[0, 0], _collapse(V[0, 2], F[100]), V[1, 0], F, method=method)
    assert np.isfinite(X).all()
    diff = np.linalg.norm(metrics.rigid_align(X, clean) - clean, axis=1)
    assert diff.mean() < 2e-3 and metrics.flipped_triangles(X, clean, F) <= 6


def test_fully_degenerate_mesh_stays_finite():
    P, F = grid_mesh(4, 4)
    flat = np.zeros_like(P)  # every triangle has zero area
    X = transfer(flat, flat + 1.0, flat, F)
    np.testing.assert_allclose(X, flat + 1.0)  # every vertex is loose: it follows its offset


def test_sliver_triangle_does_not_flip_neighbours(anny_full):
    """The full body's smallest triangle has area ~1e-8 m^2; the transfer must not flip triangles
    around it, whatever weighting is used."""
    V = anny_full["verts"].astype(np.float64)
    F = anny_full["faces"]
    for weighting in ("area", "gradient", "uniform"):
        X = Transfer(V[0, 0], V[2, 0], F, weighting=weighting)(V[0, 2])
        assert metrics.flipped_triangles(X, V[2, 2], F) < 0.01 * len(F)


@pytest.mark.parametrize("adaptive", [False, True])
def test_the_callers_poses_and_bases_are_only_read(anny_low, adaptive):
    # The poses are validated without a copy: the engine must never write into them.
    V, F = anny_low["verts"], anny_low["faces"]
    t = Transfer(V[0, 0], V[1, 0], F, adaptive=adaptive)
    arrays = {"single": V[0, 3].copy(), "batch": V[0, 1:6].copy(), "base": V[0, 1].copy(),
              "target base": V[1, 0].copy() * 1.01}
    before = {k: a.copy() for k, a in arrays.items()}
    t(arrays["single"])
    t(arrays["batch"], strength=0.6, weights=np.linspace(0, 1, len(V[0, 0])))
    t(arrays["single"], source_rest=arrays["base"], target_rest=arrays["target base"])
    for name, a in arrays.items():
        np.testing.assert_array_equal(a, before[name], err_msg=name)
