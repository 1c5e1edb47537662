# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The correspondence between rest meshes of different topology (core/correspondence.py and the
modules it uses: alignment, surface_fit, closest_point)."""

import numpy as np
import pytest
import scipy.sparse as sp
from core_meshes import random_rotation

from liedt_addon.core import Correspondence, CorrespondenceError, CrossTopologyTransfer, correspond
from liedt_addon.core.closest_point import ClosestPoints, project_on_triangles


def subdivided(vertices, faces):
    """Midpoint subdivision (4 triangles per triangle): the same surface, another topology."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    mid = len(vertices) + inverse.reshape(3, -1)  # midpoints of edges 01, 12, 20 per face
    verts = np.concatenate([vertices, 0.5 * (vertices[unique[:, 0]] + vertices[unique[:, 1]])])
    a, b, c = faces.T
    m01, m12, m20 = mid
    new = np.concatenate([np.stack([a, m01, m20], 1), np.stack([m01, b, m12], 1),
                          np.stack([m20, m12, c], 1), np.stack([m01, m12, m20], 1)])
    return verts, new


def render_mesh(rest, faces):
    """(render(P), triangles): a cage's render mesh made by a fixed linear stencil, midpoint
    subdivision then two Laplacian steps (on the low-res body 4.7 mm inside the cage on average,
    as a subdivision surface lies); ``render(P)`` is it on any pose P of the cage, exactly."""
    import scipy.sparse as sp

    fine_faces = subdivided(rest, faces)[1]
    edges = np.concatenate([fine_faces[:, [0, 1]], fine_faces[:, [1, 2]], fine_faces[:, [2, 0]]])
    n = int(fine_faces.max()) + 1
    adjacency = sp.csr_matrix((np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())),
                              shape=(n, n))
    adjacency.data[:] = 1.0
    step = 0.5 * sp.identity(n) + 0.5 * sp.diags(1.0 / adjacency.sum(axis=1).A1) @ adjacency

    def render(P):
        return step @ (step @ subdivided(P, faces)[0])
    return render, fine_faces


def cube_surface(n=6, size=0.4):
    """A closed cube of 6 n x n grids (vertices not welded along the edges)."""
    g = np.linspace(-1.0, 1.0, n)
    U, V = (x.ravel() for x in np.meshgrid(g, g, indexing="ij"))
    one = np.ones_like(U)
    sides = [np.stack(s, 1) for s in ((U, V, one), (V, U, -one), (one, U, V), (-one, V, U),
                                       (V, one, U), (U, -one, V))]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), \
        idx[:-1, 1:].ravel()
    quad = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    faces = np.concatenate([quad + i * n * n for i in range(6)])
    return size * np.concatenate(sides), faces


@pytest.fixture(scope="module")
def low_body(anny_low):
    return anny_low["verts"][0, 0].astype(np.float64), anny_low["faces"].astype(np.int64)


@pytest.fixture(scope="module")
def fine_body(low_body):
    return subdivided(*low_body)


@pytest.fixture(scope="module")
def low_to_fine(low_body, fine_body):
    return correspond(*low_body, *fine_body)


def test_projection_is_the_nearest_point_of_each_triangle():
    rng = np.random.default_rng(3)
    a, b, c, p = (rng.standard_normal((3, 400)) for _ in range(4))
    c[:, :20] = a[:, :20]                      # degenerate: an edge
    b[:, 20:40] = c[:, 20:40] = a[:, 20:40]    # degenerate: a point
    u, v, w = project_on_triangles(p, a, b, c)
    assert (np.stack([u, v, w]) >= -1e-12).all()
    assert np.allclose(u + v + w, 1.0)
    d = np.linalg.norm(u * a + v * b + w * c - p, axis=0)
    s = np.linspace(0.0, 1.0, 81)
    S, T = np.meshgrid(s, s)
    inside = S + T <= 1
    S, T = S[inside], T[inside]
    for i in range(0, 400, 7):
        ai = a[:, i, None]
        pts = ai + S * (b[:, i, None] - ai) + T * (c[:, i, None] - ai)
        assert d[i] <= np.linalg.norm(pts - p[:, i, None], axis=0).min() + 1e-12


def test_closest_points_lie_on_the_surface_and_prefer_compatible_normals():
    # Two parallel sheets 1 apart facing opposite ways: a point just above the lower sheet (nearer
    # to it) asking for an upward normal gets the upper sheet, whose normal points up.
    g = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1]], float)
    faces = np.array([[0, 2, 1], [3, 4, 5]])  # lower sheet's normal -z, upper's +z
    cp = ClosestPoints(g, faces)
    p = np.array([[0.2, 0.2, 0.1]])
    tri, bary, point, dist, ok = cp.query(p)
    assert tri[0] == 0 and np.isclose(dist[0], 0.1)
    tri, bary, point, dist, ok = cp.query(p, normals=np.array([[0.0, 0.0, 1.0]]), max_angle=60)
    assert tri[0] == 1 and ok[0] and np.isclose(dist[0], 0.9)
    assert np.allclose(point, bary @ g[faces[tri[0]]])


def test_same_surface_of_another_topology_embeds_exactly(low_body, fine_body, low_to_fine):
    corr = low_to_fine
    src, sf = low_body
    tgt, tf = fine_body
    assert corr.vertex_map.shape == (len(tgt), len(src))
    assert corr.triangle_map.shape == (len(tf), len(sf))
    size = np.linalg.norm(tgt.max(0) - tgt.min(0))
    # The fine mesh's vertices lie on the coarse surface: the embedding reproduces them.
    assert np.abs(corr.vertex_map @ src - tgt).max() < 2e-3 * size
    assert corr.residual < 1e-4
    scale, R, _t = corr.similarity
    assert abs(scale - 1.0) < 1e-3 and np.abs(R - np.eye(3)).max() < 1e-3


def test_maps_are_stochastic_and_cover_every_target_triangle(low_to_fine, fine_body):
    for M in (low_to_fine.triangle_map, low_to_fine.vertex_map):
        assert isinstance(M, sp.csr_matrix)
        assert (M.data >= 0).all()
        assert np.allclose(np.asarray(M.sum(axis=1)).ravel(), 1.0)
    # Every target triangle has at least one source triangle.
    assert (np.diff(low_to_fine.triangle_map.indptr) >= 1).all()
    assert low_to_fine.distance.shape == (len(fine_body[0]),)


def test_coarse_target_averages_the_fine_source_triangles(low_body, fine_body):
    corr = correspond(*fine_body, *low_body)
    rows = np.diff(corr.triangle_map.indptr)
    # Each coarse triangle is covered by four fine ones: the reverse samples find them.
    assert np.median(rows) >= 4


def test_turned_scaled_and_shifted_target_is_found(low_body, fine_body):
    rng = np.random.default_rng(7)
    R = random_rotation(rng)
    tgt, tf = fine_body
    moved = 1.7 * tgt @ R.T + np.array([2.0, -1.0, 0.5])
    corr = correspond(*low_body, moved, tf)
    scale, Rc, _t = corr.similarity
    assert abs(scale - 1.7) < 0.01
    assert np.degrees(np.arccos(np.clip((np.trace(Rc @ R.T) - 1) / 2, -1, 1))) < 1.0
    size = np.linalg.norm(moved.max(0) - moved.min(0))
    assert np.abs(corr.vertex_map @ low_body[0] - tgt).max() < 5e-3 * size


def test_markers_are_honoured(low_body, fine_body):
    src, sf = low_body
    tgt, tf = fine_body
    # Fine vertices 0..V-1 are the coarse vertices themselves.
    markers = np.array([[10, 10], [500, 500], [900, 900], [1200, 1200]])
    corr = correspond(src, sf, tgt, tf, markers=markers)
    got = corr.vertex_map[markers[:, 1]] @ src
    assert np.linalg.norm(got - src[markers[:, 0]], axis=1).max() < 1e-3


def test_the_markers_asked_for_are_recorded_and_saved(tmp_path, low_body, fine_body,
                                                      low_to_fine):
    """A correspondence says which markers it was made with, in any order, through a file too:
    a saved fit is not taken for one with other markers. A file written before markers were
    recorded reads as made without."""
    markers = np.array([[500, 500], [10, 10]])
    corr = correspond(*low_body, *fine_body, markers=markers)
    assert corr.made_with(markers[::-1]) and not corr.made_with(None)
    assert not corr.made_with(markers[:1]) and not corr.made_with([[10, 10], [500, 501]])
    assert low_to_fine.made_with(None) and low_to_fine.made_with(np.zeros((0, 2), int))
    assert not low_to_fine.made_with(markers)
    back = Correspondence.load(corr.save(tmp_path / "marked"))
    assert back.made_with(markers) and not back.made_with(None)
    with np.load(low_to_fine.save(tmp_path / "plain")) as d:
        older = {k: d[k] for k in d.files if k != "markers"}
    assert "markers" in np.load(tmp_path / "plain.npz").files
    np.savez(tmp_path / "older.npz", **older)
    old = Correspondence.load(tmp_path / "older.npz")
    assert old.markers is None and old.made_with(None) and not old.made_with(markers)


@pytest.mark.parametrize("markers, message", [
    (np.array([[0, 99999]]), "markers: pair 0 names target vertex 99999"),
    (np.array([[-1, 0]]), "markers: pair 0 names source vertex -1"),
    (np.array([0, 1, 2]), "markers: expected an (M, 2) integer array"),
    (np.array([[0.5, 1.0]]), "markers: expected an (M, 2) integer array"),
])
def test_bad_markers_are_refused(low_body, fine_body, markers, message):
    with pytest.raises(CorrespondenceError, match=message.replace("(", r"\(").replace(")", r"\)")):
        correspond(*low_body, *fine_body, markers=markers)


def test_empty_and_degenerate_meshes_are_refused(low_body):
    src, sf = low_body
    with pytest.raises(CorrespondenceError, match="the target mesh is empty: it has no vertices"):
        correspond(src, sf, np.zeros((0, 3)), np.zeros((0, 3), int))
    with pytest.raises(CorrespondenceError, match="the source mesh has no triangles"):
        correspond(src, np.zeros((0, 3), int), src, sf)
    flat = np.zeros_like(src)
    flat[:, 0] = np.arange(len(src))  # every vertex on a line: no area
    with pytest.raises(CorrespondenceError, match="the target mesh is degenerate"):
        correspond(src, sf, flat, sf)


def test_a_body_onto_a_cube_is_refused(low_body):
    cube, cf = cube_surface()
    with pytest.raises(CorrespondenceError, match="do not overlap after alignment"):
        correspond(*low_body, cube, cf)
    with pytest.raises(CorrespondenceError, match="do not overlap after alignment"):
        correspond(cube, cf, *low_body)


def test_save_load_and_matches(tmp_path, low_body, fine_body, low_to_fine):
    path = low_to_fine.save(tmp_path / "pair")
    assert path.endswith(".npz") and [p.name for p in tmp_path.iterdir()] == ["pair.npz"]
    back = Correspondence.load(path)
    for name in ("triangle_map", "vertex_map"):
        a, b = getattr(back, name), getattr(low_to_fine, name)
        assert (a != b).nnz == 0 and a.shape == b.shape
    assert np.array_equal(back.distance, low_to_fine.distance)
    assert back.residual == low_to_fine.residual
    assert all(np.array_equal(x, y) for x, y in zip(back.similarity, low_to_fine.similarity))
    assert back.matches(*low_body, *fine_body)
    # float32 copies of the same meshes are other meshes only if their values change.
    other = low_body[0].copy()
    other[5] += 1e-3
    assert not back.matches(other, low_body[1], *fine_body)
    assert not back.matches(*fine_body, *low_body)
    with pytest.raises(CorrespondenceError, match="built for other rest meshes"):
        back.check(other, low_body[1], *fine_body)


def test_the_triangle_map_is_built_on_first_use_from_the_meshes_as_they_were(
        low_body, fine_body, low_to_fine):
    src, sf = (a.copy() for a in low_body)
    tgt, tf = (a.copy() for a in fine_body)
    corr = correspond(src, sf, tgt, tf)
    held = corr.nbytes
    # The default (binding) transfer never reads it.
    CrossTopologyTransfer(src, sf, tgt, tf, correspondence=corr)(src * 1.5)
    assert corr.nbytes == held
    # Changing the caller's arrays in between changes nothing.
    src += 0.05
    tgt[::2] *= 1.1
    tf[:] = tf[:, [0, 2, 1]]
    sf[:] = sf[::-1]
    M = corr.triangle_map
    assert corr.nbytes == held + M.data.nbytes + M.indices.nbytes + M.indptr.nbytes
    assert corr.shape == (len(src), len(sf), len(tgt), len(tf)) == low_to_fine.shape
    assert M.shape == low_to_fine.triangle_map.shape
    assert (M != low_to_fine.triangle_map).nnz == 0


def test_load_refuses_a_file_that_is_not_a_correspondence(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, something=np.zeros(3))
    with pytest.raises(CorrespondenceError, match="not a readable correspondence file"):
        Correspondence.load(bad)
    with pytest.raises(CorrespondenceError, match="not a readable correspondence file"):
        Correspondence.load(tmp_path / "missing.npz")


def test_inputs_are_not_modified_and_progress_reports_stages(low_body, fine_body):
    src, sf = (a.copy() for a in low_body)
    tgt, tf = (a.copy() for a in fine_body)
    stages = []
    correspond(src, sf, tgt, tf, markers=np.array([[1, 1]]),
               progress=lambda s, f: stages.append((s, f)))
    for a, b in zip((src, sf, tgt, tf), (*low_body, *fine_body)):
        assert np.array_equal(a, b)
    names = [s for s, _ in stages]
    assert names[0] == "alignment" and names[-1] == "done" and "fit" in names and "maps" in names
    fractions = [f for _, f in stages]
    assert fractions == sorted(fractions)


def test_progress_raising_cancels(low_body, fine_body):
    class Stop(Exception):
        pass

    def stop(stage, fraction):
        if stage == "fit":
            raise Stop

    with pytest.raises(Stop):
        correspond(*low_body, *fine_body, progress=stop)


def test_a_mesh_of_equal_separate_pieces_onto_itself_scaled_stays_exact():
    """The cube's six unwelded sides have no main piece for the automatic landmarks to measure
    along (each mesh could pick another side): the fit of the same surface stays exact."""
    cube, faces = cube_surface()
    corr = correspond(cube, faces, 1.1 * cube, faces)
    assert np.abs(corr.fitted_source - 1.1 * cube).max() < 1e-9
