# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Batched solves, reuse of a prepared Transfer, and per-call bases for relative shape keys."""

import numpy as np
import pytest

from liedt_addon.core import Transfer, transfer


@pytest.mark.parametrize("method", ["lie", "sumner", "offset"])
def test_batch_equals_single_calls_and_fresh_transfers(anny_low, method):
    V = anny_low["verts"]
    F = anny_low["faces"]
    t = Transfer(V[2, 0], V[3, 0], F, method=method)
    batch = t(V[2, 1:])
    assert batch.shape == (8, V.shape[2], 3) and batch.dtype == np.float64
    for k in range(8):
        single = t(V[2, k + 1])
        fresh = transfer(V[2, 0], V[2, k + 1], V[3, 0], F, method=method)
        np.testing.assert_allclose(batch[k], single, atol=1e-12, rtol=0)
        np.testing.assert_allclose(single, fresh, atol=1e-12, rtol=0)


def test_batch_larger_than_one_chunk_with_strength_and_mask(anny_low):
    V, F = anny_low["verts"], anny_low["faces"]
    t = Transfer(V[0, 0], V[1, 0], F)
    poses = np.concatenate([V[0, 1:]] * 5)  # 40 poses: more than one internal chunk
    w = np.linspace(0.0, 1.0, V.shape[2])
    batch = t(poses, strength=0.7, weights=w)
    for k in (0, 17, 39):
        np.testing.assert_allclose(batch[k], t(poses[k], strength=0.7, weights=w), atol=1e-12)


def test_float32_and_float64_inputs_agree(anny_low):
    V, F = anny_low["verts"], anny_low["faces"]
    a = transfer(V[0, 0], V[0, 3], V[4, 0], F)
    b = transfer(*(V[i, j].astype(np.float64) for i, j in [(0, 0), (0, 3), (4, 0)]), F)
    assert a.dtype == np.float64
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_per_call_bases_reuse_the_factorisation(anny_low):
    """Relative shape keys: other bases, same factorisation. With the target base equal to the
    source base the answer is exact whatever the weights of the factorisation were."""
    V, F = anny_low["verts"], anny_low["faces"]
    t = Transfer(V[0, 0], V[1, 0], F)
    base = V[2, 3]
    np.testing.assert_allclose(t(V[2, 5], source_rest=base, target_rest=base), V[2, 5], atol=1e-9)
    # The default bases are back on the next call.
    np.testing.assert_allclose(t(V[0, 5]), transfer(V[0, 0], V[0, 5], V[1, 0], F), atol=1e-12)


def test_inputs_are_never_modified(anny_full):
    V = anny_full["verts"]
    F = anny_full["faces"]
    arrays = [V[0, 0].copy(), V[0, 2].copy(), V[1, 0].copy(), F.copy(), np.full(V.shape[2], 0.5)]
    for a in arrays:
        a.setflags(write=False)  # any write raises
    for method in ("lie", "sumner", "offset"):
        t = Transfer(arrays[0], arrays[2], arrays[3], method=method)
        t(arrays[1], strength=0.5, weights=arrays[4])
    np.testing.assert_array_equal(arrays[0], V[0, 0])
    np.testing.assert_array_equal(arrays[3], F)


@pytest.mark.parametrize("method", ["lie", "sumner"])
def test_triangle_blocks_do_not_change_the_result(anny_low, monkeypatch, method):
    """The per-pose arithmetic runs in cache-sized blocks of triangles; block edges must not show,
    including for degenerate triangles and per-triangle strengths."""
    from liedt_addon.core import triangle_transfer

    V = anny_low["verts"].astype(np.float64)
    F = anny_low["faces"]
    posed = V[0, 3].copy()
    posed[F[1000]] = posed[F[1000]].mean(axis=0)  # a triangle collapsed by the pose
    w = np.linspace(0.2, 1.0, V.shape[2])
    whole = [transfer(V[0, 0], posed, V[1, 0], F, method=method, strength=s, weights=w)
             for s in (1.0, 0.6)]
    monkeypatch.setattr(triangle_transfer, "TRIANGLE_BLOCK", 97)
    for s, expected in zip((1.0, 0.6), whole):
        blocked = transfer(V[0, 0], posed, V[1, 0], F, method=method, strength=s, weights=w)
        np.testing.assert_allclose(blocked, expected, atol=1e-12, rtol=0)
