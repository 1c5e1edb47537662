# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Targets split along edges (UV seams, hard edges: coincident vertices, not connected) are solved
as one surface (core/seams.py): their seams stay shut (they opened by up to 9.6 mm on the direct
path, 15 mm through a correspondence), the result is the unsplit mesh's, and duplicates the source
pulls apart still separate."""

import numpy as np
import pytest
import scipy.sparse as sp
from core_meshes import grid_mesh, random_rotation
from scipy.sparse.csgraph import connected_components

from liedt_addon.core import CrossTopologyTransfer, Transfer, correspond, factorisations, solver
from liedt_addon.core.least_squares import LeastSquaresSystem, ReweightedSystem, edge_weights
from liedt_addon.core.seams import SEAM_TOLERANCE, Seams, coincident

# Every seam gap and every difference from the unsplit solve measured here was exactly 0 on the
# direct path and below 1e-15 m through a correspondence; the bounds leave room for other BLAS
# builds' rounding only (a seam that opens, opened by millimetres).
SHUT = 1e-9  # metres
SAME = 1e-9

OPTIONS = [{}, {"adaptive": True}, {"method": "sumner"}, {"repair_creases": True},
           {"frame": "canonical"}, {"method": "sumner", "adaptive": True}]


def sharp_edges(rest, faces, angle=0.5):
    """(E, 2) sorted vertex pairs of the interior edges whose dihedral angle exceeds ``angle``."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    f = np.tile(np.arange(len(faces)), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    e, f = e[order], f[order]
    i = np.flatnonzero((e[1:] == e[:-1]).all(axis=1))
    n = np.cross(rest[faces[:, 1]] - rest[faces[:, 0]], rest[faces[:, 2]] - rest[faces[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", n[f[i]], n[f[i + 1]])
    return e[i[np.arccos(np.clip(cos, -1.0, 1.0)) > angle]]


def split(faces, cut):
    """Blender's Edge Split in NumPy: (faces, original vertex of each new vertex) of the mesh cut
    along the edges ``cut`` (E, 2): each vertex gets one copy per fan of its faces that the cut
    edges separate. The copies of a vertex are numbered next to each other."""
    n = len(faces)
    cutset = set(map(tuple, np.sort(cut, axis=1).tolist()))
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    corner = np.concatenate([np.stack([np.arange(n) * 3 + a, np.arange(n) * 3 + b], 1)
                             for a, b in ((0, 1), (1, 2), (2, 0))])
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    rows, cols = [], []
    for s in np.flatnonzero((key[order][1:] == key[order][:-1]).all(axis=1)):
        a, b = order[s], order[s + 1]
        if tuple(key[a]) in cutset:
            continue
        for x in range(2):  # the corners of the same vertex on both faces are one vertex
            rows.append(corner[a, x])
            cols.append(corner[b, 0 if e[b, 0] == e[a, x] else 1])
    graph = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * n, 3 * n))
    _, label = connected_components(graph, directed=False)
    orig = np.zeros(label.max() + 1, dtype=np.int64)
    orig[label] = faces.ravel()
    o = np.argsort(orig, kind="stable")
    renumber = np.empty_like(o)
    renumber[o] = np.arange(len(o))
    return renumber[label].reshape(n, 3), orig[o]


def seam_gap(X, orig) -> float:
    """Largest distance between copies of one original vertex in X (..., V, 3)."""
    starts = np.flatnonzero(np.r_[True, orig[1:] != orig[:-1]])
    first = np.repeat(starts, np.diff(np.r_[starts, len(orig)]))
    return float(np.linalg.norm(X - X[..., first, :], axis=-1).max())


def split_body(data, subject):
    """(verts, faces, split faces, original vertex of each split vertex): the body split at the
    sharp edges of ``subject``'s rest."""
    V = data["verts"].astype(np.float64)
    F = data["faces"].astype(np.int64)
    faces, orig = split(F, sharp_edges(V[subject, 0], F))
    return V, F, faces, orig


@pytest.fixture(scope="module")
def low(anny_low):
    return split_body(anny_low, 0)


@pytest.fixture(scope="module")
def full_split(anny_full):
    """Subject 1's full-resolution body split at its sharp edges (as t08 of the review)."""
    return split_body(anny_full, 1)


def test_the_split_meshes_have_seams(low, full_split):
    for V, F, faces, orig in (low, full_split):
        assert len(orig) > len(V[0, 0]) + 1000  # 2595 of 1229 vertices, 17442 of 13718
        found = coincident(V[0, 0][orig])
        assert len(found[0]) == len(orig) - len(V[0, 0])
        assert (orig[found[0]] == orig[found[1]]).all()


@pytest.mark.parametrize("options", OPTIONS)
def test_direct_path_seams_stay_shut_and_solve_as_the_unsplit_mesh(low, options):
    """Source, pose and target split the same way (the review's t08b: 9.6 mm open before)."""
    V, F, faces, orig = low
    poses = V[0, [3, 4]]
    split_t = Transfer(V[0, 0][orig], V[1, 0][orig], faces, **options)
    whole = Transfer(V[0, 0], V[1, 0], F, **options)
    assert split_t.n_components == whole.n_components == 1
    out = split_t(poses[:, orig])
    assert seam_gap(out, orig) < SHUT
    np.testing.assert_allclose(out, whole(poses)[:, orig], atol=SAME, rtol=0)
    # With strength and a mask as well (a mask painted differently on the two sides of a seam
    # is averaged over it: the seam stays shut).
    w = np.linspace(0.0, 1.0, len(orig))
    out = split_t(poses[:, orig], strength=0.7, weights=w)
    assert seam_gap(out, orig) < SHUT
    w_whole = np.bincount(orig, w) / np.bincount(orig)
    np.testing.assert_allclose(out, whole(poses, strength=0.7, weights=w_whole)[:, orig],
                               atol=SAME, rtol=0)


@pytest.mark.parametrize("factorisation", factorisations.FACTORISATIONS)
def test_every_factorisation_solves_the_split_mesh(low, factorisation, monkeypatch):
    V, F, faces, orig = low
    whole = Transfer(V[0, 0], V[1, 0], F)(V[0, 3:5])
    monkeypatch.setattr(factorisations, "choose_factorisation", lambda n, r, g: factorisation)
    for release_gil in (False, True):
        t = Transfer(V[0, 0][orig], V[1, 0][orig], faces, release_gil=release_gil)
        assert t.solver.factorisation == factorisation
        out = t(V[0, 3:5][:, orig])
        assert seam_gap(out, orig) < SHUT
        np.testing.assert_allclose(out, whole[:, orig], atol=SAME, rtol=0)


def test_a_reweighted_system_keeps_its_seams(low):
    """The exact re-weighted reference (``LeastSquaresSystem.reweighted``) with seams: as a fresh
    system of the re-weighted triangles with the same seams and offsets."""
    V, _F, faces, orig = low
    rest = V[1, 0][orig]
    seams = Seams.find(rest, faces)
    weights = edge_weights(rest, faces, "area", np.ones(len(faces), dtype=bool))
    free = np.ones(len(rest), dtype=bool)
    free[0] = False
    free[seams.dups] = False
    solved = np.flatnonzero(free)
    rng = np.random.default_rng(3)
    f = rng.uniform(0.05, 1.0, len(faces))
    T4 = rng.standard_normal((3, 2, len(faces), 2))
    offsets = 0.01 * rng.standard_normal((len(seams.dups), 3, 2))
    base = LeastSquaresSystem(faces, len(rest), weights[:3], solved, reweightable=True,
                              seams=seams)
    fresh = LeastSquaresSystem(faces, len(rest), [m * f for m in weights[:3]], solved,
                               seams=seams)
    reweighted = base.reweighted(f)
    assert isinstance(reweighted, ReweightedSystem)
    got, expected = reweighted.solve(T4, offsets), fresh.solve(T4, offsets)
    np.testing.assert_allclose(got, expected, atol=1e-10 * np.abs(expected).max(), rtol=0)
    # Each duplicate sits at its representative plus its offset.
    np.testing.assert_allclose(got[seams.dups] - got[seams.reps], offsets, atol=1e-12, rtol=0)


@pytest.mark.parametrize("sampling", ["binding", "vertices", "triangles"])
@pytest.mark.parametrize("adaptive", [False, True])
def test_seams_stay_shut_through_a_correspondence(anny_low, full_split, sampling, adaptive):
    """Low-res source (unsplit) onto another subject's full-res body split at its sharp edges
    (the review's t08: 15 mm open before). Fitted to the split mesh as it was, the
    correspondence read 546 of the 3724 duplicates at source points away from their
    representative's (up to 58 mm: the fit moved the split pieces apart); it is made between
    the welded meshes now (test below), and those seams stay shut either way."""
    Vl = anny_low["verts"].astype(np.float64)
    Fl = anny_low["faces"].astype(np.int64)
    V, F, faces, orig = full_split
    t = CrossTopologyTransfer(Vl[0, 0], Fl, V[1, 0][orig], faces, sampling=sampling,
                              adaptive=adaptive)
    assert t.n_components == 4  # the body and the eyes and teeth, as unsplit
    out = t(Vl[0, [3, 4]])
    assert seam_gap(out, orig) < SHUT
    # As accurate as onto the unsplit body (the correspondences differ: each is fitted to its
    # own mesh): against subject 1's own poses.
    truth = V[1, [3, 4]][:, orig]
    unsplit = CrossTopologyTransfer(Vl[0, 0], Fl, V[1, 0], F, sampling=sampling,
                                    adaptive=adaptive)(Vl[0, [3, 4]])[:, orig]
    err = np.linalg.norm(out - truth, axis=-1).mean()
    err_unsplit = np.linalg.norm(unsplit - truth, axis=-1).mean()
    assert err < 1.1 * err_unsplit


@pytest.mark.parametrize("sampling", ["binding", "vertices", "triangles"])
def test_a_split_mesh_corresponds_and_transfers_as_its_unsplit_original(anny_low, full_split,
                                                                        sampling):
    """The correspondence is made between the welded meshes: onto a split target its maps are
    the unsplit target's read at every copy (fitted to the split pieces as they were, the fit
    distance of a split decimated body was 5x the unsplit one's), from a split source they read
    the same points, markers are named on the meshes as given, and the transfers through them
    are the unsplit ones at every point."""
    Vl = anny_low["verts"].astype(np.float64)
    Fl = anny_low["faces"].astype(np.int64)
    V, F, faces, orig = full_split
    _, first = np.unique(orig, return_index=True)
    source_faces, source_orig = split(Fl, sharp_edges(Vl[0, 0], Fl))
    # Two markers where they belong: low-res vertices and the nearest full-res vertex of the
    # target subject to the same vertex of its low-res body.
    picked = np.array([5, 600])
    nearest = np.argmin(((V[1, 0][None] - Vl[1, 0][picked][:, None]) ** 2).sum(-1), axis=1)
    markers = np.stack([picked, nearest], axis=1)
    plain = correspond(Vl[0, 0], Fl, V[1, 0], F, markers=markers)
    onto_split = correspond(Vl[0, 0], Fl, V[1, 0][orig], faces,
                            markers=np.stack([picked, first[nearest]], axis=1))
    assert onto_split.matches(Vl[0, 0], Fl, V[1, 0][orig], faces)
    assert (onto_split.vertex_map != plain.vertex_map[orig]).nnz == 0
    np.testing.assert_array_equal(onto_split.distance, plain.distance[orig])
    assert onto_split.residual == plain.residual
    _, source_first = np.unique(source_orig, return_index=True)
    source_markers = np.stack([source_first[markers[:, 0]], markers[:, 1]], axis=1)
    from_split = correspond(Vl[0, 0][source_orig], source_faces, V[1, 0], F,
                            markers=source_markers)
    assert from_split.made_with(source_markers) and not from_split.made_with(markers)
    np.testing.assert_allclose(from_split.vertex_map @ Vl[0, 0][source_orig],
                               plain.vertex_map @ Vl[0, 0], atol=1e-15, rtol=0)
    poses = Vl[0, [3, 4]]
    want = CrossTopologyTransfer(Vl[0, 0], Fl, V[1, 0], F, correspondence=plain,
                                 sampling=sampling)(poses)
    got = CrossTopologyTransfer(Vl[0, 0], Fl, V[1, 0][orig], faces, correspondence=onto_split,
                                sampling=sampling)(poses)
    np.testing.assert_allclose(got[:, first], want, atol=1e-9, rtol=0)
    assert seam_gap(got, orig) < SHUT
    got = CrossTopologyTransfer(Vl[0, 0][source_orig], source_faces, V[1, 0], F,
                                correspondence=from_split, sampling=sampling)(
                                    poses[:, source_orig])
    np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)


def test_seams_stay_shut_on_a_decimated_split_target_through_a_correspondence(anny_low):
    """The other mesh the review used: a coarser body of the same subject (here the low-res body
    subdivided once, then split), through a correspondence."""
    from test_correspondence import subdivided
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"].astype(np.int64)
    rest, sub = subdivided(V[1, 0], F)
    faces, orig = split(sub, sharp_edges(rest, sub, 0.3))
    assert len(orig) > len(rest) + 500
    t = CrossTopologyTransfer(V[0, 0], F, rest[orig], faces)
    out = t(V[0, [3, 4]])
    assert seam_gap(out, orig) < SHUT


def two_pieces(n=8, m=6):
    """A curved grid cut into two pieces along its middle column of vertices: the left piece keeps
    the column, the right one has copies of it (coincident, not connected). (rest, faces, left,
    right, copies (original column, its copies))."""
    P, F = grid_mesh(n, m, seed=4, jitter=0.05)
    idx = np.arange(n * m).reshape(n, m)
    mid = n // 2
    column = idx[mid]
    copies = len(P) + np.arange(m)
    remap = np.arange(len(P))
    remap[column] = copies
    right_face = (P[F, 0].mean(axis=1) > P[column, 0].mean())  # faces right of the column
    F = F.copy()
    F[right_face] = remap[F[right_face]]
    P = np.concatenate([P, P[column]])
    right = np.zeros(len(P), dtype=bool)
    right[np.unique(F[right_face])] = True
    return P, F, ~right, right, (column, copies)


def test_duplicates_the_source_pulls_apart_separate_in_the_target():
    """A closed 'mouth' of coincident, separate vertices that the pose opens: the target's opens
    by what the source's does (scaled by the size ratio), each side moved as the source's; a weld
    of the seam would hold it shut."""
    P, F, _left, right, (column, copies) = two_pieces()
    assert Seams.find(P, F) is not None
    target = 1.7 * P + [0.3, -0.2, 0.5]  # a scaled copy: the answer is exact
    # The right piece swings open about the seam's first vertex (a jaw), the left one stays.
    angle = 0.6
    turn = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0],
                     [0.0, 0.0, 1.0]])  # about the normal: the seam's far end opens most
    hinge = P[copies[0]]
    posed = P.copy()
    posed[right] = (P[right] - hinge) @ turn.T + hinge
    assert np.linalg.norm(posed[copies] - posed[column], axis=1).max() > 0.5  # it opens
    for options in OPTIONS:
        t = Transfer(P, target, F, **options)
        assert t.n_components == 1  # one piece for the placement: joined by the seam
        out = t(posed)
        expected = 1.7 * posed
        expected += (out - expected).mean(axis=0)  # up to where the placement puts it
        np.testing.assert_allclose(out, expected, atol=1e-9, rtol=0, err_msg=str(options))
        opened = np.linalg.norm(out[copies] - out[column], axis=1)
        np.testing.assert_allclose(
            opened, 1.7 * np.linalg.norm(posed[copies] - posed[column], axis=1), atol=1e-9)
        # Half strength opens it along the way (not shut, not all the way).
        half = t(posed, strength=0.5)
        gap = np.linalg.norm(half[copies[-1]] - half[column[-1]])
        assert 0.2 * opened[-1] < gap < 0.8 * opened[-1]


def test_a_separating_mouth_on_a_body(low):
    """The same on the Anny body: the split low-res body as source and target of another
    subject; a pose that moves one side of a seam (the vertices of one of its pieces' fans)
    away. The target's copies follow by the source's separation, not shut."""
    V, _F, faces, orig = low
    src, tgt = V[0, 0][orig], V[1, 0][orig]
    seams = Seams.find(src, faces)
    # One seam's duplicate fan: the faces of the first few duplicates, moved off along the normal.
    posed = V[0, 3][orig].copy()
    moving = np.zeros(len(orig), dtype=bool)
    moving[seams.dups[:40]] = True
    posed[moving] += [0.0, 0.0, 0.01]  # 1 cm
    t = Transfer(src, tgt, faces)
    out = t(posed)
    d, r = seams.dups[:40], seams.reps[:40]
    sep = np.linalg.norm(out[d] - out[r], axis=1)
    scale = t._pair.terms["mesh_scale"]
    np.testing.assert_allclose(sep, scale * np.linalg.norm(posed[d] - posed[r], axis=1),
                               atol=1e-9)
    others = np.setdiff1d(np.arange(len(seams.dups)), np.arange(40))
    assert np.linalg.norm(out[seams.dups[others]] - out[seams.reps[others]], axis=1).max() < SHUT


@pytest.mark.parametrize("options", OPTIONS)
@pytest.mark.parametrize("near", [0.0, 3e-8])
def test_exactness_with_seams(low, options, near):
    """Identity pose -> target rest, rigid motion -> the same rigid motion, strength 0 -> rest,
    on split meshes (direct path). ``near``: a thousand duplicates of the target this far (m) from
    their copies (an exporter's float32 rounding; a float32 step at 1 m is 6e-8 m), still one
    point: the rest and strength 0 stay exact, a rigid motion turns everything but their tiny
    rest offset (measured: an error of 2.8 times ``near``)."""
    V, _F, faces, orig = low
    src, tgt = V[0, 0][orig], V[1, 0][orig].copy()
    seams = Seams.find(tgt, faces)
    tgt[seams.dups[::2]] += near
    t = Transfer(src, tgt, faces, **options)
    assert len(t.solver.seams.dups) == len(orig) - len(V[0, 0])
    size = np.abs(tgt).max()
    np.testing.assert_allclose(t(src), tgt, atol=1e-12 * size, rtol=0)
    np.testing.assert_allclose(t(V[0, 3][orig], strength=0.0), tgt, atol=1e-12 * size, rtol=0)
    R = random_rotation(np.random.default_rng(11))
    shift = np.array([0.4, -1.2, 0.3])
    out = t(src @ R.T + shift)
    expected = tgt @ R.T
    expected += (out - expected).mean(axis=0)
    np.testing.assert_allclose(out, expected, atol=1e-12 * size + 4 * np.sqrt(3) * near, rtol=0)


def test_exactness_with_seams_through_a_correspondence(anny_low):
    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"].astype(np.int64)
    faces, orig = split(F, sharp_edges(V[1, 0], F))
    tgt = V[1, 0][orig]
    corr = correspond(V[0, 0], F, tgt, faces)
    for options in ({}, {"adaptive": True}, {"method": "sumner"}):
        t = CrossTopologyTransfer(V[0, 0], F, tgt, faces, correspondence=corr, **options)
        size = np.abs(tgt).max()
        np.testing.assert_allclose(t(V[0, 0]), tgt, atol=1e-9 * size, rtol=0)
        np.testing.assert_allclose(t(V[0, 3], strength=0.0), tgt, atol=1e-9 * size, rtol=0)
        R = random_rotation(np.random.default_rng(12))
        out = t(V[0, 0] @ R.T + [0.2, 0.1, -0.3])
        expected = tgt @ R.T
        expected += (out - expected).mean(axis=0)
        np.testing.assert_allclose(out, expected, atol=1e-6 * size, rtol=0)
        assert seam_gap(t(V[0, 3:6]), orig) < SHUT


def test_without_coincident_vertices_nothing_changes(anny_full, anny_low, monkeypatch):
    """Meshes without coincident vertices find no seams, and their results are those of the
    solver with the seams left out entirely (bit for bit)."""
    V, F = anny_full["verts"].astype(np.float64), anny_full["faces"].astype(np.int64)
    Vl, Fl = anny_low["verts"].astype(np.float64), anny_low["faces"].astype(np.int64)
    assert coincident(V[1, 0]) is None and coincident(Vl[1, 0]) is None
    cases = [lambda **o: Transfer(V[0, 0], V[1, 0], F, **o),
             lambda **o: CrossTopologyTransfer(Vl[0, 0], Fl, V[1, 0], F, **o)]
    with_seams = []
    for make in cases:
        for options in ({}, {"adaptive": True}, {"method": "sumner"}):
            t = make(**options)
            assert t.solver.seams is None
            with_seams.append(t(Vl[0, 3:5] if isinstance(t, CrossTopologyTransfer)
                                else V[0, 3:5]))
    monkeypatch.setattr(solver.Seams, "find", classmethod(lambda cls, *a, **k: None))
    i = 0
    for make in cases:
        for options in ({}, {"adaptive": True}, {"method": "sumner"}):
            t = make(**options)
            out = t(Vl[0, 3:5] if isinstance(t, CrossTopologyTransfer) else V[0, 3:5])
            assert np.array_equal(out, with_seams[i])
            i += 1


def test_the_tolerance_is_relative_to_the_mesh_size():
    P, _F = grid_mesh(5, 4, seed=1)
    for scale in (1e-3, 1.0, 1e3):
        Q = scale * np.concatenate([P, P[:3] + [0.0, 0.0, 0.2 * SEAM_TOLERANCE],
                                    P[3:4] + [0.0, 0.0, 10 * SEAM_TOLERANCE]])
        dups, reps = coincident(Q)
        assert list(dups) == [20, 21, 22] and list(reps) == [0, 1, 2]


def test_the_search_finds_what_a_kdtree_finds(full_split):
    """``coincident`` sorts along one direction instead of building a KD-tree of every vertex:
    the same groups, also for points crowded on a plane across that direction."""
    from scipy.spatial import cKDTree

    from liedt_addon.core import seams

    V, _F, _faces, orig = full_split
    rng = np.random.default_rng(0)
    u = np.cross(seams._OBLIQUE, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(seams._OBLIQUE, u)
    plane = rng.standard_normal((2000, 1)) * u + rng.standard_normal((2000, 1)) * w
    for P in (V[1, 0][orig], np.concatenate([plane, plane[:5], plane[7:9]])):
        radius = SEAM_TOLERANCE * np.linalg.norm(np.ptp(P, axis=0))
        pairs = cKDTree(P).query_pairs(radius, output_type="ndarray")
        dups, reps = coincident(P)
        # Every KD-tree pair is one group (the same representative), and nothing else is found.
        rep_of = np.arange(len(P))
        rep_of[dups] = reps
        assert (rep_of[pairs[:, 0]] == rep_of[pairs[:, 1]]).all()
        assert np.array_equal(np.unique(pairs), np.unique(np.r_[dups, reps]))
