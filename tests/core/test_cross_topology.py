# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Deformation transfer between meshes of different topology (core/cross_topology.py)."""

import numpy as np
import pytest
from core_meshes import centred, random_rotation
from test_correspondence import render_mesh, subdivided

from liedt_addon.core import (
    CorrespondenceError,
    CrossTopologyTransfer,
    ParameterError,
    TopologyError,
    Transfer,
    correspond,
    metrics,
)
from liedt_addon.core.cross_topology import (
    exp2,
    frame_read,
    quaternion_power,
    quaternions,
    rotate,
)


@pytest.fixture(scope="module")
def body(anny_low):
    """Low-res subject 0: rest, poses, faces."""
    v = anny_low["verts"][0].astype(np.float64)
    return v[0], v[1:], anny_low["faces"].astype(np.int64)


@pytest.fixture(scope="module")
def target(anny_low):
    """Another subject (1) on another topology (the low-res mesh subdivided), with its rest and
    its exact posed shapes read through the same subdivision (midpoints)."""
    v = anny_low["verts"][1].astype(np.float64)
    faces = anny_low["faces"].astype(np.int64)
    rest, tf = subdivided(v[0], faces)
    posed = np.stack([subdivided(p, faces)[0] for p in v[1:]])
    return rest, tf, posed


@pytest.fixture(scope="module")
def corr(body, target):
    return correspond(body[0], body[2], target[0], target[1])


@pytest.fixture(scope="module")
def transfers(body, target, corr):
    made = {}

    def get(**options):
        key = tuple(sorted(options.items()))
        if key not in made:
            made[key] = CrossTopologyTransfer(body[0], body[2], target[0], target[1],
                                              correspondence=corr, **options)
        return made[key]
    return get


OPTIONS = [{"method": "lie"}, {"method": "lie", "frame": "canonical"}, {"method": "sumner"},
           {"method": "lie", "adaptive": True}, {"method": "lie", "sampling": "triangles"},
           {"method": "sumner", "sampling": "triangles"},
           {"method": "lie", "frame": "canonical", "sampling": "triangles"},
           {"method": "lie", "sampling": "vertices"}, {"method": "sumner", "sampling": "vertices"},
           {"method": "lie", "sampling": "vertices", "adaptive": True},
           {"method": "lie", "sampling": "frames"}, {"method": "sumner", "sampling": "frames"},
           {"method": "lie", "sampling": "frames", "adaptive": True}]


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def test_quaternions_and_exponential_helpers():
    rng = np.random.default_rng(2)
    Rs = np.stack([random_rotation(rng) for _ in range(50)])
    q = quaternions(*(Rs[:, i, :].T for i in range(3)))
    v = rng.standard_normal((3, 50))
    assert np.allclose(rotate(q, v), np.einsum("nij,jn->in", Rs, v))
    half = quaternion_power(q, np.full(50, 0.5))
    assert np.allclose(rotate(half, rotate(half, v)), rotate(q, v))
    # exp2 against the series on random 2x2 matrices (both branches of sqrt(-det)).
    A = 0.7 * rng.standard_normal((50, 2, 2))
    E = np.stack(exp2(A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]), axis=-1).reshape(50, 2, 2)
    series, term = np.eye(2)[None].repeat(50, 0), np.eye(2)[None].repeat(50, 0)
    for k in range(1, 30):
        term = term @ A / k
        series = series + term
    assert np.allclose(E, series, atol=1e-12)


@pytest.mark.parametrize("options", OPTIONS, ids=lambda o: "-".join(map(str, o.values())))
def test_identity_pose_gives_the_target_rest(transfers, body, target, options):
    t = transfers(**options)
    assert _rel(t(body[0]), target[0]) < 1e-9


@pytest.mark.parametrize("options", OPTIONS, ids=lambda o: "-".join(map(str, o.values())))
def test_rigid_motion_of_the_source_moves_the_target_rest_rigidly(transfers, body, target,
                                                                  options):
    rng = np.random.default_rng(5)
    R = random_rotation(rng)
    X = transfers(**options)(body[0] @ R.T + np.array([0.4, -2.0, 1.0]))
    assert _rel(centred(X), centred(target[0] @ R.T)) < 1e-9


@pytest.mark.parametrize("sampling", ["vertices", "binding", "frames"])
def test_uniform_scale_of_the_pose_scales_the_target(transfers, body, target, sampling):
    X = transfers(method="lie", sampling=sampling)(2.5 * body[0])
    assert _rel(centred(X), 2.5 * centred(target[0])) < 1e-9
    # As on a shared mesh.
    same = Transfer(body[0], body[0] * 1.0, body[2])(2.5 * body[0])
    assert _rel(centred(same), 2.5 * centred(body[0])) < 1e-9


@pytest.mark.parametrize("sampling", ["vertices", "binding", "frames"])
def test_strength_is_geodesic(transfers, body, target, sampling):
    t = transfers(method="lie", sampling=sampling)
    assert _rel(t(body[1][2], strength=0.0), target[0]) < 1e-9
    angle = 1.1
    c, s = np.cos(angle), np.sin(angle)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    c2, s2 = np.cos(angle / 2), np.sin(angle / 2)
    half = np.array([[c2, -s2, 0], [s2, c2, 0], [0, 0, 1]])
    X = t(body[0] @ Rz.T, strength=0.5)
    assert _rel(centred(X), centred(target[0] @ half.T)) < 1e-9


@pytest.mark.parametrize("sampling", ["vertices", "binding", "frames"])
def test_per_vertex_weights_scale_the_transfer(transfers, body, target, sampling):
    t = transfers(method="lie", sampling=sampling)
    posed = body[1][3]
    n = len(target[0])
    assert _rel(t(posed, weights=np.zeros(n)), target[0]) < 1e-9
    assert _rel(t(posed, weights=np.ones(n)), t(posed)) < 1e-9
    half = t(posed, weights=np.where(target[0][:, 2] > 0.0, 1.0, 0.0))
    full = t(posed)
    # The masked half differs from both the full transfer and the rest.
    assert not np.allclose(half, full) and not np.allclose(half, target[0])


@pytest.mark.parametrize("sampling", ["vertices", "binding", "frames"])
def test_batch_equals_single_poses(transfers, body, sampling):
    t = transfers(method="lie", sampling=sampling)
    batch = t(body[1][:5])
    assert batch.shape == (5, len(t.target_rest), 3)
    for k in range(5):
        assert np.allclose(batch[k], t(body[1][k]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("sampling", ["vertices", "binding", "frames"])
def test_other_bases_reuse_the_correspondence(transfers, body, target, sampling):
    t = transfers(method="lie", sampling=sampling)
    # A target base replaced for the call: the identity pose gives that base.
    base = target[0] * 1.01 + 0.002
    assert _rel(t(body[0], target_rest=base), base) < 1e-9
    # A source base: the pose relative to it (posed against itself is the identity).
    assert _rel(t(body[1][0], source_rest=body[1][0]), target[0]) < 1e-9


def test_accuracy_against_the_exact_answer(transfers, target, body):
    """Subject 0 posed onto subject 1 of another topology (the exact answer read through the
    subdivision): close to the shared-mesh transfer's error and far below doing nothing."""
    t = transfers(method="lie")
    n = len(body[0])  # the subdivision keeps the coarse vertices first
    shared = Transfer(body[0], target[0][:n], body[2])
    errors, same, rest = [], [], []
    for k in (1, 3, 5):
        errors.append(metrics.rigid_error(t(body[1][k]), target[2][k]))
        rest.append(metrics.rigid_error(target[0], target[2][k]))
        same.append(metrics.rigid_error(shared(body[1][k]), target[2][k][:n]))
    assert np.mean(errors) < 0.3 * np.mean(rest)
    assert np.mean(errors) < 1.3 * np.mean(same)


@pytest.fixture(scope="module")
def low_to_full(anny_low, anny_full):
    """Low-res subject 3 and full-resolution subject 4: (low verts, low faces, full verts, full
    faces, their correspondence)."""
    low, full = anny_low["verts"].astype(np.float64), anny_full["verts"].astype(np.float64)
    lf, ff = anny_low["faces"], anny_full["faces"]
    return low, lf, full, ff, correspond(low[3, 0], lf, full[4, 0], ff)


def test_held_out_low_to_full_pair(low_to_full):
    """Low-res subject 3 posed (p02, a held-out pose) onto the full-resolution rest of subject 4:
    within 1.3x the same-topology full -> full transfer of the same pair, and far below the
    error of the unposed rest (both from the exact answer)."""
    low, lf, full, ff, corr = low_to_full
    t = CrossTopologyTransfer(low[3, 0], lf, full[4, 0], ff, correspondence=corr)
    assert t.n_components == 4
    X = t(low[3, 2])
    truth = full[4, 2]
    same = Transfer(full[3, 0], full[4, 0], ff)(full[3, 2])
    error = metrics.rigid_error(X, truth)
    assert error < 1.3 * metrics.rigid_error(same, truth)
    assert error < 0.3 * metrics.rigid_error(full[4, 0], truth)


def test_binding_same_subject_low_to_full(anny_low, anny_full):
    """The same body from 1,229 onto 13,718 vertices (four components: body, mouth piece, eyes),
    a held-out pose: the binding puts the re-sampled rest on the fine surface, so the transfer
    lands well inside the coarse mesh's own distance from the fine surface, and the rest, rigid
    motions and the other components stay exact."""
    low, full = anny_low["verts"].astype(np.float64), anny_full["verts"].astype(np.float64)
    lf, ff = anny_low["faces"], anny_full["faces"]
    t = CrossTopologyTransfer(low[0, 0], lf, full[0, 0], ff)  # the default: binding
    assert t.n_components == 4
    assert _rel(t(low[0, 0]), full[0, 0]) < 1e-9
    R = random_rotation(np.random.default_rng(3))
    assert _rel(centred(t(low[0, 0] @ R.T + 1.0)), centred(full[0, 0] @ R.T)) < 1e-9
    # The coarse rest itself is about 1 mm from the fine one (its flat triangles under the curved
    # body): the bound transfer of a pose stays below half of that.
    corr = t.correspondence
    scale, rotation, shift = corr.similarity
    chord = metrics.rigid_error(scale * (corr.vertex_map @ low[0, 0]) @ rotation.T + shift,
                                full[0, 0])
    assert chord > 7e-4
    error = metrics.rigid_error(t(low[0, 2]), full[0, 2])
    assert error < 0.5 * chord
    plain = CrossTopologyTransfer(low[0, 0], lf, full[0, 0], ff, correspondence=corr,
                                  sampling="vertices")
    assert error < 0.5 * metrics.rigid_error(plain(low[0, 2]), full[0, 2])


def _fourth_edges(P, faces):
    """Sumner's n / sqrt|n| of every triangle, written out here (not the engine's helper)."""
    n = np.cross(P[faces[:, 1]] - P[faces[:, 0]], P[faces[:, 2]] - P[faces[:, 0]])
    return n / np.sqrt(np.linalg.norm(n, axis=1))[:, None]


def test_frame_read_carries_points_off_the_surface_with_rigid_motions_and_scalings(anny_low):
    """Points up to two edge lengths off the body follow a rigid motion and a uniform scaling of
    it exactly, and a point on a triangle's plane far inside the body keeps its rest position."""
    v, f = anny_low["verts"][0, 0].astype(np.float64), anny_low["faces"].astype(np.int64)
    rng = np.random.default_rng(7)
    points = v[rng.choice(len(v), 300)] + rng.normal(scale=0.04, size=(300, 3))
    A, B = frame_read(points, v, f)
    assert np.allclose(A @ np.ones(len(v)), 1.0)  # the corners' weights are affine
    np.testing.assert_allclose(A @ v + B @ _fourth_edges(v, f), points, atol=1e-12)
    R = random_rotation(rng)
    moved = 1.7 * v @ R.T + [0.3, -1.0, 2.0]
    np.testing.assert_allclose(A @ moved + B @ _fourth_edges(moved, f),
                               1.7 * points @ R.T + [0.3, -1.0, 2.0], atol=1e-12)


def test_frames_read_a_smoothed_subdivision_closer_than_the_field(anny_low):
    """A render mesh made from the low-res body by a fixed linear stencil (midpoint subdivision,
    then two Laplacian steps: 4.7 mm inside the cage on average, as a subdivision surface lies),
    posed by the same stencil on the posed body, the squat and the sit (held-out poses): read by
    the frames of the nearest source triangles ("frames") 1.82 / 1.63 mm were measured, by the
    binding's smooth field (the default) 2.75 / 2.51 mm."""
    v, f = anny_low["verts"].astype(np.float64), anny_low["faces"].astype(np.int64)
    render, fine_faces = render_mesh(v[1, 0], f)
    corr = correspond(v[1, 0], f, render(v[1, 0]), fine_faces)
    assert not corr.same_surface

    def error(sampling):
        t = CrossTopologyTransfer(v[1, 0], f, render(v[1, 0]), fine_faces, correspondence=corr,
                                  sampling=sampling)
        return np.mean([metrics.rigid_error(t(v[1, q]), render(v[1, q])) for q in (4, 8)])
    frames = error("frames")
    assert frames < 2.0e-3
    assert frames < 0.8 * error("binding")


def test_degenerate_and_nearly_degenerate_resampled_triangles_stay_exact(low_to_full):
    """Low-res subject 3 onto the full subject 4: hundreds of target triangles (eyes, mouth piece)
    land on degenerate or nearly degenerate re-sampled ones. They take the fallback (the binding's
    field gradient; the blend for "vertices"), so the rest, rigid motions, uniform scalings and
    geodesic strength stay exact (nearly degenerate ones read by the kernel moved the target by
    up to 0.5% of its size under a rigid motion)."""
    low, lf, full, ff, corr = low_to_full
    R = random_rotation(np.random.default_rng(1))
    c, s = np.cos(1.1), np.sin(1.1)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    c2, s2 = np.cos(0.55), np.sin(0.55)
    half = np.array([[c2, -s2, 0], [s2, c2, 0], [0, 0, 1]])
    for sampling in ("binding", "vertices"):
        t = CrossTopologyTransfer(low[3, 0], lf, full[4, 0], ff, correspondence=corr,
                                  sampling=sampling)
        assert len(t._pair.kernel.rows) > 100
        assert _rel(t(low[3, 0]), full[4, 0]) < 1e-9
        assert _rel(centred(t(low[3, 0] @ R.T + 1.0)), centred(full[4, 0] @ R.T)) < 1e-9
        assert _rel(centred(t(2.5 * low[3, 0])), 2.5 * centred(full[4, 0])) < 1e-9
        assert _rel(centred(t(low[3, 0] @ Rz.T, strength=0.5)), centred(full[4, 0] @ half.T)) < 1e-9
        assert _rel(t(low[3, 5], strength=0.0), full[4, 0]) < 1e-9
        assert np.isfinite(t(low[3, 5], strength=-1.0)).all()


def test_binding_with_a_degenerate_source_triangle(body, target):
    """A source vertex whose only triangle has no area (a duplicate point) takes the gradient of
    the nearest valid triangle: the identity and rigid motions stay exact, nothing is NaN."""
    rest, poses, faces = body
    extra = len(rest)
    two_rest = np.concatenate([rest, rest[:1]])
    two_faces = np.concatenate([faces, [[extra, 0, faces[0][1]]]])
    t = CrossTopologyTransfer(two_rest, two_faces, target[0], target[1], sampling="binding")
    assert _rel(t(two_rest), target[0]) < 1e-9
    R = random_rotation(np.random.default_rng(4))
    assert _rel(centred(t(two_rest @ R.T)), centred(target[0] @ R.T)) < 1e-9
    X = t(np.concatenate([poses[2], poses[2][:1]]))
    assert np.isfinite(X).all()


def test_multi_component_target_and_source(body):
    rest, poses, faces = body
    # A patch of the top of the head, copied 2 mm outwards as a separate piece (a cap).
    top = np.argmax(rest[:, 2])
    near = np.linalg.norm(rest - rest[top], axis=1) < 0.1
    extra = faces[near[faces].all(axis=1)]
    assert len(extra) >= 10
    used = np.unique(extra)
    renum = np.full(len(rest), -1)
    renum[used] = np.arange(len(used))
    piece = rest[used] + np.array([0.0, 0.0, 0.002])
    two_rest = np.concatenate([rest, piece])
    two_faces = np.concatenate([faces, renum[extra] + len(rest)])
    t = CrossTopologyTransfer(rest, faces, two_rest, two_faces)
    assert t.n_components == 2
    assert _rel(t(rest), two_rest) < 1e-9
    R = random_rotation(np.random.default_rng(9))
    assert _rel(centred(t(rest @ R.T)), centred(two_rest @ R.T)) < 1e-9
    back = CrossTopologyTransfer(two_rest, two_faces, rest, faces)
    assert _rel(back(two_rest), rest) < 1e-9
    X = back(np.concatenate([poses[2], poses[2][used]]))
    assert metrics.rigid_error(X, poses[2]) < 2e-3


def test_same_topology_still_works(body):
    rest, poses, faces = body
    t = CrossTopologyTransfer(rest, faces, rest, faces)
    assert _rel(t(rest), rest) < 1e-9
    # Onto its own rest the transfer reproduces the pose (up to the blend's smoothing).
    assert metrics.rigid_error(t(poses[3]), poses[3]) < 1e-3
    # Onto its own rest the source is one surface with the target, each vertex bound to itself
    # with no offset: the binding's field reads it where it is, as "vertices" does (to rounding:
    # the closest point of a vertex on its own mesh is its own corner to 1e-16).
    assert t.correspondence.same_surface
    plain = CrossTopologyTransfer(rest, faces, rest, faces, correspondence=t.correspondence,
                                  sampling="vertices")
    size = np.linalg.norm(rest.max(0) - rest.min(0))
    assert np.abs(t(poses[3]) - plain(poses[3])).max() < 1e-12 * size


def test_bad_calls_have_one_message(transfers, body, target, corr):
    t = transfers(method="lie")
    with pytest.raises(TopologyError, match="source_posed has 5 vertices but the source rest"):
        t(np.zeros((5, 3)))
    with pytest.raises(ParameterError, match="weights: expected"):
        t(body[0], weights=np.ones(3))
    with pytest.raises(ParameterError, match="strength"):
        t(body[0], strength=5.0)
    with pytest.raises(CorrespondenceError, match="built for other rest meshes"):
        CrossTopologyTransfer(target[0], target[1], body[0], body[2], correspondence=corr)
    with pytest.raises(CorrespondenceError, match="must be a Correspondence"):
        CrossTopologyTransfer(body[0], body[2], target[0], target[1], correspondence="x")


def test_inputs_are_not_modified(body, target, corr):
    copies = [a.copy() for a in (body[0], body[2], target[0], target[1], body[1][4])]
    t = CrossTopologyTransfer(copies[0], copies[1], copies[2], copies[3], correspondence=corr)
    t(copies[4], strength=0.7, weights=np.full(len(copies[2]), 0.5))
    for a, b in zip(copies, (body[0], body[2], target[0], target[1], body[1][4])):
        assert np.array_equal(a, b)


def test_progress_names_the_correspondence_then_the_solver_stages(body, target):
    stages = []
    CrossTopologyTransfer(body[0], body[2], target[0], target[1],
                          progress=lambda s, f: stages.append(s))
    names = list(dict.fromkeys(stages))
    assert names[:3] == ["alignment", "fit", "maps"]
    assert names.index("factorisation") > names.index("maps")
    assert stages.count("done") == 1 and stages[-1] == "done"


def test_a_pose_changed_in_place_is_read_anew(body, target, corr, transfers):
    # The binding and the fallback remember the last pose they read (by content, not identity).
    rest, poses, faces = body
    t = transfers()
    assert t._binding.active
    pose = poses[2].copy()
    first = t(pose)
    pose[:] = poses[4]
    fresh = CrossTopologyTransfer(rest, faces, target[0], target[1], correspondence=corr)
    assert np.array_equal(t(pose), fresh(poses[4]))
    assert not np.allclose(first, fresh(poses[4]))
