"""Meshes as they come from other tools, through the correspondence: wound the other way round, or
not quite manifold. Each is compared with the same body as a clean mesh, and with the ground truth
of the Anny bodies (low-res subject 0 -> low-res subject 1, pose 4)."""

import numpy as np
import pytest
from test_correspondence import subdivided

from liedt_addon.core import CrossTopologyTransfer, metrics

POSE = 4


@pytest.fixture(scope="module")
def pair(anny_low):
    v, f = anny_low["verts"].astype(np.float64), anny_low["faces"].astype(np.int64)
    clean = CrossTopologyTransfer(v[0, 0], f, v[1, 0], f)(v[0, POSE])
    return v, f, clean


def test_a_target_wound_the_other_way_round_transfers_as_the_clean_one(pair):
    # The correspondence's normal tests would pass over every compatible point (measured before
    # the orientation vote: 28.1 against 16.2 mm).
    v, f, clean = pair
    reversed_faces = f[:, ::-1].copy()
    X = CrossTopologyTransfer(v[0, 0], f, v[1, 0], reversed_faces)(v[0, POSE])
    truth = v[1, POSE]
    assert metrics.rigid_error(X, truth) < 1.02 * metrics.rigid_error(clean, truth)
    assert np.linalg.norm(X - clean, axis=1).mean() < 1e-3


def test_a_source_with_a_fin_and_a_doubled_face_transfers_as_the_clean_one(pair):
    # Non-manifold: a triangle hung on an edge (three triangles on it) and a face given twice.
    v, f, clean = pair

    def with_fin(P):  # the fin stands 2 cm off the middle of an edge, along its triangle's normal
        a, b, c = f[100]
        normal = np.cross(P[b] - P[a], P[c] - P[a])
        return np.vstack([P, 0.5 * (P[a] + P[b]) + 0.02 * normal / np.linalg.norm(normal)])
    a, b, _ = f[100]
    rest, posed = with_fin(v[0, 0]), with_fin(v[0, POSE])
    faces = np.vstack([f, [[a, b, len(v[0, 0])]], f[:1]])
    X = CrossTopologyTransfer(rest, faces, v[1, 0], f)(posed)
    assert np.isfinite(X).all()
    truth = v[1, POSE]
    assert metrics.rigid_error(X, truth) < 1.02 * metrics.rigid_error(clean, truth)
    # The extra triangle moves the fit a little (0.7 mm measured), nothing more.
    assert np.linalg.norm(X - clean, axis=1).mean() < 2e-3


def test_a_coarse_source_wound_inside_out_transfers_as_the_clean_one(anny_low):
    # Onto a finer target the binding offsets each target vertex along the source's normals and
    # caps offsets *below* the source: that side must not depend on how the source was wound
    # (before, the cap acted above a source exported inside out: up to 5-19 mm apart per vertex).
    v, f = anny_low["verts"].astype(np.float64), anny_low["faces"].astype(np.int64)
    target, target_faces = subdivided(v[1, 0], f)
    clean = CrossTopologyTransfer(v[0, 0], f, target, target_faces)
    assert clean._binding.active  # the source is the coarser mesh: the offsets are in play
    inside_out = CrossTopologyTransfer(v[0, 0], f[:, ::-1].copy(), target, target_faces)
    X, Y = clean(v[0, POSE]), inside_out(v[0, POSE])
    assert np.abs(X - Y).max() < 1e-9
