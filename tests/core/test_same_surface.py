# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""One surface at two resolutions (core/same_surface.py): recognised wherever it is placed,
aligned onto itself rather than fitted, bound directly, exact where the maths says so and close to
the ground truth; and nothing else is taken for it (other subjects, a part of the body)."""

import numpy as np
import pytest

from liedt_addon.core import (
    Correspondence,
    CrossTopologyTransfer,
    correspond,
    metrics,
    same_surface,
)
from liedt_addon.core.alignment import align, rotation_angle


@pytest.fixture(scope="module")
def bodies(anny_low, anny_full):
    """(low verts (5, 9, 1229, 3), low faces, full verts (5, 9, 13718, 3), full faces), float64:
    the same five subjects at two resolutions, one world frame."""
    return (anny_low["verts"].astype(np.float64), anny_low["faces"].astype(np.int64),
            anny_full["verts"].astype(np.float64), anny_full["faces"].astype(np.int64))


def refined(src, sf, tgt, tf):
    return same_surface.refined(src, sf, tgt, tf, align(src, sf, tgt, tf).similarity)


def test_one_body_at_two_resolutions_is_one_surface_in_both_directions(bodies):
    lv, lf, fv, ff = bodies
    for sim in (refined(lv[0, 0], lf, fv[0, 0], ff), refined(fv[0, 0], ff, lv[0, 0], lf)):
        assert sim is not None
        # The two resolutions share a frame: the identity, to well under what a pose carries
        # (the alignment alone is 0.01-0.06 degrees and 7e-4 of scale off).
        assert np.degrees(rotation_angle(sim.R)) < 2e-3
        assert abs(sim.scale - 1.0) < 2e-5
        assert np.abs(sim.t).max() < 3e-5


def test_other_subjects_and_parts_of_the_body_are_not(bodies):
    lv, lf, fv, ff = bodies
    for b in range(1, 5):
        assert refined(lv[0, 0], lf, fv[b, 0], ff) is None
        assert refined(fv[b, 0], ff, lv[0, 0], lf) is None
    # The upper half of either mesh (its vertices all still there, unused below) against the
    # whole other one: the full body's legs beyond the low-res half, or the low-res legs on no
    # part of the full half.
    def upper(v, f):
        return f[(v[f][:, :, 2] > np.median(v[:, 2])).all(axis=1)]

    assert refined(lv[0, 0], upper(lv[0, 0], lf), fv[0, 0], ff) is None
    assert refined(lv[0, 0], lf, fv[0, 0], upper(fv[0, 0], ff)) is None


def test_it_is_found_wherever_the_target_is_placed(bodies):
    lv, lf, fv, ff = bodies
    angle = np.radians(40.0)
    R = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0],
                  [0.0, 0.0, 1.0]])
    shift = np.array([2.0, 0.3, 0.1])
    corr = correspond(lv[0, 0], lf, 1.7 * fv[0, 0] @ R.T + shift, ff)
    assert corr.same_surface
    scale, R_found, t_found = corr.similarity
    assert abs(scale - 1.7) < 1e-4 and np.abs(R_found - R).max() < 1e-4
    assert np.abs(t_found - shift).max() < 1e-4


def test_the_correspondence_says_so_and_keeps_it_through_a_file(bodies, tmp_path):
    lv, lf, fv, ff = bodies
    corr = correspond(lv[0, 0], lf, fv[0, 0], ff)
    assert corr.same_surface
    # Not fitted: the source is only aligned.
    scale, R, t = corr.similarity
    assert np.allclose(corr.fitted_source, scale * lv[0, 0] @ R.T + t, rtol=0, atol=1e-12)
    assert corr.residual < 1e-3
    loaded = Correspondence.load(corr.save(tmp_path / "same.npz"))
    assert loaded.same_surface
    other = correspond(lv[0, 0], lf, fv[1, 0], ff)
    assert not other.same_surface
    assert not Correspondence.load(other.save(tmp_path / "other.npz")).same_surface
    # A file written before the flag existed reads as a fitted correspondence.
    with np.load(tmp_path / "same.npz") as d:
        old = {k: d[k] for k in d.files if k != "same_surface"}
    np.savez(tmp_path / "old.npz", **old)
    assert not Correspondence.load(tmp_path / "old.npz").same_surface


def test_transfer_on_one_surface_is_exact_and_close_to_the_truth(bodies):
    lv, lf, fv, ff = bodies
    size = np.linalg.norm(fv[0, 0].max(0) - fv[0, 0].min(0))
    for (sv, sf, tv, tf, bound) in ((lv, lf, fv, ff, 1.0e-3), (fv, ff, lv, lf, 0.2e-3)):
        t = CrossTopologyTransfer(sv[0, 0], sf, tv[0, 0], tf)
        assert t.correspondence.same_surface
        assert np.abs(t(sv[0, 0]) - tv[0, 0]).max() < 1e-9 * size
        # A rigid motion of the source: the same motion of the target, up to its placement.
        angle = np.radians(25.0)
        R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(angle), -np.sin(angle)],
                      [0.0, np.sin(angle), np.cos(angle)]])
        moved = t(sv[0, 0] @ R.T + np.array([0.4, -0.2, 0.3]))
        assert metrics.rigid_error(moved, tv[0, 0]) < 1e-9 * size
        # The held-out squat and sit, against the ground truth at the target's resolution
        # (measured 0.86-0.87 mm low -> full, 0.10-0.12 mm full -> low; fitted as two shapes
        # they were 1.36-1.47 mm and 0.39-0.46 mm).
        for pose in (4, 8):
            assert metrics.rigid_error(t(sv[0, pose]), tv[0, pose]) < bound
