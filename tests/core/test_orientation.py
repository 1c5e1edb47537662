"""Relative orientation (core.orientation): pieces of either mesh that face the other way are turned
over before the correspondence compares normals; the expected windings are built here by reversing
known pieces of the Anny bodies, never read from the code under test."""

import numpy as np
import pytest

from liedt_addon.core.orientation import agreeing_faces, outward_faces, pieces


def reversed_rows(faces, rows):
    out = faces.copy()
    out[rows] = out[rows][:, ::-1]
    return out


def same_winding(a, b):
    """Row by row: the same triangle wound the same way round (any cyclic rotation)."""
    return np.array([any(np.array_equal(x, np.roll(y, r)) for r in range(3)) for x, y in zip(a, b)])


@pytest.fixture(scope="module")
def bodies(anny_full, anny_low):
    # Subject 0 at full resolution, subject 1 at low resolution, both at rest: near each other.
    return (anny_full["verts"][0, 0].astype(float), anny_full["faces"].astype(np.int64),
            anny_low["verts"][1, 0].astype(float), anny_low["faces"].astype(np.int64))


def test_pieces_are_joined_by_shared_vertices():
    # Two triangles sharing a vertex are one piece; a third apart is another.
    faces = np.array([[0, 1, 2], [2, 3, 4], [5, 6, 7]])
    assert pieces(faces, 8).tolist() == [0, 0, 1]


def test_agreeing_meshes_are_left_as_they_are(bodies):
    fv, ff, lv, lf = bodies
    s, t, ns, nt, _ = agreeing_faces(lv, lf, fv, ff)
    assert (ns, nt) == (0, 0)
    assert s is lf and t is ff


def test_a_reversed_target_is_turned_back(bodies):
    fv, ff, lv, lf = bodies
    s, t, ns, nt, _ = agreeing_faces(lv, lf, fv, ff[:, ::-1].copy())
    # The body, and the mouth piece and the two eyes (inside the head they meet surfaces facing
    # both ways, undecided: they follow the body).
    assert (ns, nt) == (0, 4)
    assert same_winding(t, ff).all()
    assert s is lf


def test_one_reversed_piece_is_turned_and_only_that_one(anny_low):
    # Two bodies side by side in each mesh (subject 0 onto subject 1, one topology); the source's
    # second body is wound the other way round. Only the relative orientation matters: the
    # target's second body (decided first) is turned to agree, nothing else.
    v, f = anny_low["verts"].astype(float), anny_low["faces"].astype(np.int64)
    shift = np.array([1.5, 0.0, 0.0])
    sv, tv = np.vstack([v[0, 0], v[0, 0] + shift]), np.vstack([v[1, 0], v[1, 0] + shift])
    faces = np.vstack([f, f + v.shape[2]])
    second = np.arange(len(faces)) >= len(f)
    source = reversed_rows(faces, second)
    s, t, ns, nt, _ = agreeing_faces(sv, source, tv, faces)
    assert (ns, nt) == (0, 1)
    assert s is source
    assert same_winding(t, source).all()


def test_outward_faces_turn_each_inside_out_piece_and_only_it(bodies):
    # The full body's four closed pieces wind outward; with the body and one eye (pieces 0 and 2)
    # inside out, exactly those two come back outward.
    fv, ff, _, _ = bodies
    assert outward_faces(fv, ff) is ff
    label = pieces(ff, len(fv))
    inside_out = np.flatnonzero(np.isin(label, [0, 2]))
    turned = outward_faces(fv, reversed_rows(ff, inside_out))
    assert same_winding(turned, ff).all()
