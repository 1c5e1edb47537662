# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""A target bound in place (``correspond(..., in_place=True)``): a garment or a cage's render mesh
already placed on the source follows it, exact where the maths says so and close to an exact
answer built independently of the binding; a target that is not on the source, or markers given
with it, are refused with one message; the mode survives a file."""

import numpy as np
import pytest
from core_meshes import centred, random_rotation
from test_correspondence import render_mesh

from liedt_addon.core import (
    Correspondence,
    CorrespondenceError,
    CrossTopologyTransfer,
    correspond,
    metrics,
    placed_on_source,
)
from liedt_addon.core.closest_point import vertex_normals

SHIRT_OFFSET = 0.02  # metres off the body


@pytest.fixture(scope="module")
def bodies(anny_low, anny_full):
    return (anny_low["verts"].astype(np.float64), anny_low["faces"].astype(np.int64),
            anny_full["verts"].astype(np.float64), anny_full["faces"].astype(np.int64))


def shirt_of(rest, faces):
    """(make, triangles): a shirt of another topology, the body's triangles between 45% and 75%
    of its height pushed 2 cm out along its normals. ``make(P)`` builds it on any pose P of the
    body: its exact posed shape, by a rule that is not the binding's."""
    z = rest[:, 2]
    centre = rest[faces].mean(axis=1)[:, 2]
    kept = faces[(centre > z.min() + 0.45 * np.ptp(z)) & (centre < z.min() + 0.75 * np.ptp(z))]
    used, corners = np.unique(kept, return_inverse=True)

    def make(P):
        return (P + SHIRT_OFFSET * vertex_normals(P, faces))[used]
    return make, corners.reshape(kept.shape)


@pytest.fixture(scope="module")
def shirt(bodies):
    """The shirt of the full-resolution body s0 (``shirt_of``)."""
    _, _, fv, ff = bodies
    return shirt_of(fv[0, 0], ff)


def test_a_shirt_follows_the_body_it_was_placed_on(bodies, shirt):
    lv, lf, fv, _ = bodies
    make, faces = shirt
    rest = make(fv[0, 0])
    # Fitting it as another character is refused: it is not a body.
    with pytest.raises(CorrespondenceError, match="do not overlap"):
        correspond(lv[0, 0], lf, rest, faces)
    corr = correspond(lv[0, 0], lf, rest, faces, in_place=True)
    assert corr.in_place and not corr.same_surface
    assert abs(np.mean(corr.distance) - SHIRT_OFFSET) < 0.01  # 2 cm off a body 1-3 mm off
    t = CrossTopologyTransfer(lv[0, 0], lf, rest, faces, correspondence=corr)
    # The squat and the sit (held-out poses): 2.13 / 2.47 mm measured, the shirt 2 cm off a
    # coarse body of 49 mm edges; the unposed shirt is 90-200 mm off.
    for q in (4, 8):
        error = metrics.rigid_error(t(lv[0, q]), make(fv[0, q]))
        assert error < 3e-3
        assert error < 0.05 * metrics.rigid_error(rest, make(fv[0, q]))


def test_bound_in_place_the_rest_rigid_motions_and_scalings_are_exact(bodies, shirt):
    lv, lf, fv, _ = bodies
    make, faces = shirt
    rest = make(fv[0, 0])
    t = CrossTopologyTransfer(lv[0, 0], lf, rest, faces,
                              correspondence=correspond(lv[0, 0], lf, rest, faces, in_place=True))
    np.testing.assert_allclose(t(lv[0, 0]), rest, atol=1e-9)
    R = random_rotation(np.random.default_rng(5))
    np.testing.assert_allclose(centred(t(lv[0, 0] @ R.T + 2.0)), centred(rest @ R.T), atol=1e-9)
    np.testing.assert_allclose(centred(t(1.5 * lv[0, 0])), 1.5 * centred(rest), atol=1e-9)
    np.testing.assert_allclose(t(lv[0, 5], strength=0.0), rest, atol=1e-9)


def test_a_coarse_target_bound_in_place_keeps_its_offsets(bodies):
    """The full body as the source, the low-res one as the target (coarser, 1-3 mm off the fine
    surface): bound in place, its rest comes back exactly, a rigid motion moves it rigidly (a
    fitted binding reads a coarser target without offsets) and the squat lands 0.117 mm from the
    low-res body's own (0.115 as one surface at two resolutions, the default here)."""
    lv, lf, fv, ff = bodies
    corr = correspond(fv[1, 0], ff, lv[1, 0], lf, in_place=True)
    t = CrossTopologyTransfer(fv[1, 0], ff, lv[1, 0], lf, correspondence=corr)
    np.testing.assert_allclose(t(fv[1, 0]), lv[1, 0], atol=1e-9)
    R = random_rotation(np.random.default_rng(6))
    np.testing.assert_allclose(centred(t(fv[1, 0] @ R.T)), centred(lv[1, 0] @ R.T), atol=1e-9)
    assert metrics.rigid_error(t(fv[1, 4]), lv[1, 4]) < 0.3e-3


def test_a_render_mesh_bound_in_place_is_closer_than_fitted(bodies):
    """A cage's render mesh: midpoint subdivision of the low-res body, then two Laplacian steps
    (4.7 mm inside the cage), posed by the same stencil. Bound in place the squat and the sit
    measured 1.01 / 0.95 mm; fitted (the default) 2.75 / 2.51 mm."""
    lv, lf, _, _ = bodies
    render, fine_faces = render_mesh(lv[1, 0], lf)
    rest = render(lv[1, 0])

    def error(corr):
        t = CrossTopologyTransfer(lv[1, 0], lf, rest, fine_faces, correspondence=corr)
        return np.mean([metrics.rigid_error(t(lv[1, q]), render(lv[1, q])) for q in (4, 8)])
    in_place = error(correspond(lv[1, 0], lf, rest, fine_faces, in_place=True))
    assert in_place < 1.5e-3
    assert in_place < 0.6 * error(correspond(lv[1, 0], lf, rest, fine_faces))


def test_a_garment_or_half_a_body_is_refused_by_the_fit_naming_binding_in_place(bodies):
    """A shirt made from the low-res body passes the alignment's overlap bound, and the fit then
    dragged the whole body onto it (97 mm off the shirt's own posed shape); half a body against a
    whole one likewise. Both are refused: they do not cover each other after the alignment."""
    lv, lf, _, _ = bodies
    rest = lv[0, 0]
    make, shirt_faces = shirt_of(rest, lf)
    shirt_rest = make(rest)
    upper = lf[rest[lf].mean(axis=1)[:, 2] > np.median(rest[:, 2])]
    kept, upper_corners = np.unique(upper, return_inverse=True)
    for pair in ((rest, lf, shirt_rest, shirt_faces),
                 (rest, lf, rest[kept], upper_corners.reshape(upper.shape)),
                 (rest[kept], upper_corners.reshape(upper.shape), lv[1, 0], lf)):
        with pytest.raises(CorrespondenceError,
                           match=r"lie farther than 5% .* not two whole characters .* bound in "
                                 r"place instead of fitted"):
            correspond(*pair)
    assert correspond(rest, lf, shirt_rest, shirt_faces, in_place=True).in_place


def test_a_target_off_the_source_or_markers_are_refused(bodies, shirt):
    lv, lf, fv, _ = bodies
    make, faces = shirt
    rest = make(fv[0, 0])
    with pytest.raises(CorrespondenceError, match="not placed on the source.*limit 10%"):
        correspond(lv[0, 0], lf, rest + [1.0, 0.0, 0.0], faces, in_place=True)
    with pytest.raises(CorrespondenceError, match="leave the markers out"):
        correspond(lv[0, 0], lf, rest, faces, markers=[[0, 0], [1, 1], [2, 2]], in_place=True)


def test_the_mode_survives_a_file_and_older_files_read_as_fitted(bodies, shirt, tmp_path):
    lv, lf, fv, _ = bodies
    make, faces = shirt
    rest = make(fv[0, 0])
    corr = correspond(lv[0, 0], lf, rest, faces, in_place=True)
    loaded = Correspondence.load(corr.save(tmp_path / "shirt.npz"))
    assert loaded.in_place
    a = CrossTopologyTransfer(lv[0, 0], lf, rest, faces, correspondence=corr)(lv[0, 4])
    b = CrossTopologyTransfer(lv[0, 0], lf, rest, faces, correspondence=loaded)(lv[0, 4])
    np.testing.assert_array_equal(a, b)
    with np.load(tmp_path / "shirt.npz") as d:
        older = {k: d[k] for k in d.files if k != "in_place"}
    np.savez(tmp_path / "older.npz", **older)
    assert not Correspondence.load(tmp_path / "older.npz").in_place


def test_what_is_placed_on_the_source_is_told_from_another_character(bodies, shirt):
    """``placed_on_source`` (Correspondence: Auto): a part sitting on the source is bound in
    place; another character is fitted wherever it stands, and so is a whole render mesh."""
    lv, lf, fv, ff = bodies
    make, faces = shirt
    low_make, low_faces = shirt_of(lv[2, 0], lf)
    assert placed_on_source(fv[0, 0], ff, make(fv[0, 0]), faces)
    assert placed_on_source(lv[2, 0], lf, low_make(lv[2, 0]), low_faces)
    assert placed_on_source(100.0 * fv[0, 0], ff, 100.0 * make(fv[0, 0]), faces)  # centimetres
    # Another character at the same place, turned there too, or the same body at another
    # resolution.
    for b in range(1, 5):
        assert not placed_on_source(lv[0, 0], lf, fv[b, 0], ff)
        for angle in (0.8, np.pi / 2):
            c, s = np.cos(angle), np.sin(angle)
            turned = fv[b, 0] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
            assert not placed_on_source(lv[0, 0], lf, turned, ff)
    assert not placed_on_source(lv[0, 0], lf, fv[0, 0], ff)
    render, fine_faces = render_mesh(lv[1, 0], lf)
    assert not placed_on_source(lv[1, 0], lf, render(lv[1, 0]), fine_faces)
    # A shirt off the body is not on it (the fit then refuses it as not a whole character).
    assert not placed_on_source(fv[0, 0], ff, make(fv[0, 0]) + [1.0, 0.0, 0.0], faces)
