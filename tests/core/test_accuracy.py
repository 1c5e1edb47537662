# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Accuracy on the shared Anny protocol (full mesh): p = rest, every ordered pair of distinct
subjects, every other pose; mean per-vertex error after rigid alignment against the exact answer."""

import itertools

import numpy as np
import pytest

from liedt_addon.core import Transfer, metrics


@pytest.fixture(scope="module")
def protocol_errors(anny_full):
    V = anny_full["verts"].astype(np.float64)
    F = anny_full["faces"]
    out = {}
    for method in ("lie", "sumner", "offset"):
        errs = []
        for a, b in itertools.permutations(range(V.shape[0]), 2):
            X = Transfer(V[a, 0], V[b, 0], F, method=method)(V[a, 1:])
            errs += [metrics.rigid_error(X[q], V[b, q + 1]) for q in range(V.shape[1] - 1)]
        out[method] = 1000.0 * np.mean(errs)  # mm
    return out


def test_lie_mean_error_at_most_10_5_mm(protocol_errors):
    assert protocol_errors["lie"] <= 10.5


def test_lie_within_1_1x_of_sumner(protocol_errors):
    assert protocol_errors["lie"] <= 1.1 * protocol_errors["sumner"]


def test_both_per_triangle_methods_beat_offsets_by_3x(protocol_errors):
    for m in ("lie", "sumner"):
        assert protocol_errors[m] <= 0.3 * protocol_errors["offset"]


def test_lie_never_produces_nonpositive_determinants(anny_full):
    V = anny_full["verts"].astype(np.float64)
    t = Transfer(V[0, 0], V[3, 0], anny_full["faces"])
    for q in range(1, V.shape[1]):
        D = t.deformation_matrices(V[0, q])
        assert metrics.nonpositive_determinants(D) == 0
