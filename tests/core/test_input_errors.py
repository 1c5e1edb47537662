# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Bad input raises a typed, specific error (naming counts and the first offending index)."""

import numpy as np
import pytest
from core_meshes import grid_mesh

from liedt_addon.core import (
    InputError,
    LiedtError,
    ParameterError,
    TopologyError,
    Transfer,
    transfer,
)

P, F = grid_mesh(5, 4)


def run(**over):
    args = {"source_rest": P, "source_posed": P + 0.1, "target_rest": P * 2, "faces": F}
    args.update(over)
    return transfer(**args)


def test_every_error_is_a_value_error():
    assert issubclass(LiedtError, ValueError)
    for cls in (InputError, TopologyError, ParameterError):
        assert issubclass(cls, LiedtError)


@pytest.mark.parametrize("name", ["source_posed", "target_rest"])
def test_vertex_count_mismatch_names_both_counts(name):
    with pytest.raises(TopologyError, match=rf"{name} has 19 vertices but the source rest has 20"):
        run(**{name: P[:-1]})


@pytest.mark.parametrize("name", ["source_rest", "source_posed", "target_rest"])
def test_nan_and_inf_name_the_vertex(name):
    bad = P.copy()
    bad[7, 1] = np.nan
    with pytest.raises(InputError, match=rf"{name}: non-finite coordinate .* vertex 7"):
        run(**{name: bad})
    bad[7, 1] = np.inf
    with pytest.raises(InputError, match="vertex 7"):
        run(**{name: bad})


def test_nan_in_a_batch_names_pose_and_vertex():
    batch = np.stack([P, P + 0.1, P])
    batch[1, 3, 0] = np.nan
    with pytest.raises(InputError, match="pose 1, vertex 3"):
        Transfer(P, P, F)(batch)


@pytest.mark.parametrize("shape", [(20,), (20, 2), (20, 3, 1)])
def test_wrong_vertex_array_shape(shape):
    with pytest.raises(InputError, match=r"expected shape \(V, 3\)"):
        run(source_rest=np.zeros(shape))


def test_faces_out_of_range_name_the_face():
    bad = F.copy()
    bad[5, 2] = 20
    with pytest.raises(TopologyError, match=r"face 5 .* outside 0\.\.19"):
        run(faces=bad)
    bad[5, 2] = -1
    with pytest.raises(TopologyError, match="face 5"):
        run(faces=bad)


@pytest.mark.parametrize("faces,msg", [
    (np.zeros((4, 4), dtype=int), r"\(N, 3\)"),
    (np.zeros(6, dtype=int), r"\(N, 3\)"),
    (np.zeros((0, 3), dtype=int), "no triangles"),
    (np.full((2, 3), 0.5), "integer"),
])
def test_malformed_faces(faces, msg):
    with pytest.raises(InputError, match=msg):
        run(faces=faces)


def test_unknown_method_and_weighting():
    with pytest.raises(ParameterError, match=r"unknown method 'euclid'.*lie, sumner, offset"):
        run(method="euclid")
    with pytest.raises(ParameterError, match="unknown weighting"):
        Transfer(P, P, F, weighting="cotan")


@pytest.mark.parametrize("s", [-1.01, 2.5, np.nan, "strong"])
def test_strength_outside_range(s):
    with pytest.raises(ParameterError, match="strength"):
        run(strength=s)


def test_weights_wrong_length_or_range():
    with pytest.raises(ParameterError, match="expected 20 per-vertex values"):
        run(weights=np.ones(19))
    w = np.ones(20)
    w[4] = 1.5
    with pytest.raises(ParameterError, match="vertex 4 is outside"):
        run(weights=w)
    w[4] = -0.1
    with pytest.raises(ParameterError, match="vertex 4"):
        run(weights=w)


def test_extremes_of_the_strength_range_are_accepted():
    for s in (-1.0, 2.0):
        assert np.isfinite(run(strength=s)).all()


def test_ragged_faces_and_absurd_coordinates():
    with pytest.raises(InputError, match="faces: cannot read"):
        run(faces=[[0, 1, 2], [1, 2]])
    huge = P.copy()
    huge[3] = 1e31
    with pytest.raises(InputError, match="beyond 1e\\+30 at vertex 3"):
        run(target_rest=huge)


def test_metrics_name_the_mesh_that_is_wrong():
    from liedt_addon.core import metrics

    with pytest.raises(TopologyError, match="reference has 19 vertices but the result has 20"):
        metrics.rigid_error(P, P[:-1])
    with pytest.raises(TopologyError, match="face 0"):
        metrics.face_normals(P, [[0, 1, 99]])


def test_a_stray_vertex_far_from_the_mesh_is_refused_by_name():
    size = np.median(np.abs(P - np.median(P, axis=0)).max(axis=1))
    for far in (1e6 * size, 1e20):
        stray = P + 0.1
        stray[7] = (far, 0.0, 0.0)
        with pytest.raises(InputError, match=r"source_posed: vertex 7 is .* times the mesh's size"):
            run(source_posed=stray)
        batch = np.stack([P + 0.1, stray])
        with pytest.raises(InputError, match="source_posed: pose 1, vertex 7"):
            Transfer(P, P * 2, F)(batch)
    # Far but plausible (a limb stretched 1000 x the body's size) is still transferred.
    stretched = P + 0.1
    stretched[7] = (1e3 * size, 0.0, 0.0)
    assert np.isfinite(run(source_posed=stretched)).all()
    # A target rest with a stray vertex is refused too (it would wreck the factorisation).
    rest = P * 2
    rest[0] = (0.0, 0.0, -1e7 * size)
    with pytest.raises(InputError, match="target_rest: vertex 0"):
        run(target_rest=rest)
