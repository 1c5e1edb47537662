# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Input checks with specific messages. Each returns a fresh float64/int64 array (inputs are never
written to) or raises a :class:`~liedt_addon.core.errors.LiedtError` subclass."""

from __future__ import annotations

import numpy as np

from .errors import InputError, ParameterError, TopologyError

STRENGTH_RANGE = (-1.0, 2.0)


# Larger coordinates overflow squared lengths and areas; nothing physical is this large.
MAX_COORDINATE = 1e30

# A vertex farther than this many times the mesh's typical size from the bulk of its vertices is a
# stray (a typo, a broken import): kept, it would wreck every other vertex of the least-squares
# solve. The typical size is the median distance from the median vertex, taken on a strided sample
# of at most OUTLIER_SAMPLE vertices so valid meshes pay a few microseconds.
OUTLIER_FACTOR = 1e5
OUTLIER_SAMPLE = 256


def vertices(name: str, a, n_vertices: int | None = None, batched: bool = False,
             reference: str = "the source rest", copy: bool = True) -> np.ndarray:
    """(V, 3) float positions, or (K, V, 3) when ``batched``; finite; V == n_vertices (the vertex
    count of ``reference``) if given. ``copy`` False: the caller's float64 array itself when it is
    one (for arrays the engine only reads: no copy of a large batch of poses per call)."""
    try:
        arr = np.array(a, dtype=np.float64, copy=True) if copy else np.asarray(a, np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: cannot read as a float array ({exc})") from None
    ok_ndim = (2, 3) if batched else (2,)
    if arr.ndim not in ok_ndim or arr.shape[-1] != 3:
        want = "(V, 3) or (K, V, 3)" if batched else "(V, 3)"
        raise InputError(f"{name}: expected shape {want}, got {arr.shape}")
    if n_vertices is not None and arr.shape[-2] != n_vertices:
        raise TopologyError(
            f"{name} has {arr.shape[-2]} vertices but {reference} has {n_vertices}")
    if arr.shape[-2] == 0:
        raise InputError(f"{name}: no vertices")
    # Two plain reductions (NaN propagates through min/max) keep the common, valid case to one
    # read of the array; only a failing array pays for locating the first bad vertex.
    lo, hi = arr.min(), arr.max()
    if not (-MAX_COORDINATE <= lo and hi <= MAX_COORDINATE):
        for test, what in ((~np.isfinite(arr), "non-finite coordinate (NaN or inf)"),
                           (np.abs(arr) > MAX_COORDINATE, f"coordinate beyond {MAX_COORDINATE:g}")):
            hits = test.any(axis=-1)
            if hits.any():
                bad = np.argwhere(hits)[0]
                where = f"pose {bad[0]}, vertex {bad[1]}" if arr.ndim == 3 else f"vertex {bad[0]}"
                raise InputError(f"{name}: {what} at {where}")
    _no_outlier(name, arr, lo, hi)
    return arr


def _no_outlier(name: str, arr: np.ndarray, lo: float, hi: float) -> None:
    """InputError naming the first vertex absurdly far (OUTLIER_FACTOR x the mesh's typical size)
    from the bulk of its mesh; ``lo``/``hi`` are the array's extreme coordinates, so a valid mesh
    costs one small median and no pass over the full array."""
    step = max(1, arr.shape[-2] // OUTLIER_SAMPLE)
    sample = arr[..., ::step, :]
    mid = sample.shape[-2] // 2  # an upper median is enough for a factor of 1e5
    center = np.partition(sample, mid, axis=-2)[..., mid:mid + 1, :]             # (..., 1, 3)
    size = np.partition(np.abs(sample - center).max(axis=-1), mid, axis=-1)[..., mid]  # (...,)
    reach = OUTLIER_FACTOR * size
    if lo >= (center.min(axis=(-2, -1)) - reach).min() and \
            hi <= (center.max(axis=(-2, -1)) + reach).max():
        return
    distance = np.abs(arr - center).max(axis=-1)  # (..., V)
    hits = (distance > reach[..., None]) & (reach[..., None] > 0)
    if hits.any():
        bad = np.argwhere(hits)[0]
        where = f"pose {bad[0]}, vertex {bad[1]}" if arr.ndim == 3 else f"vertex {bad[0]}"
        ratio = distance[tuple(bad)] / size.reshape(-1)[bad[0] if arr.ndim == 3 else 0]
        raise InputError(f"{name}: {where} is {ratio:.3g} times the mesh's size away from the "
                         "other vertices (a stray vertex?)")


def faces(a, n_vertices: int) -> np.ndarray:
    """(N, 3) int64 triangle indices in [0, n_vertices)."""
    try:
        arr = np.asarray(a)
    except (TypeError, ValueError) as exc:
        raise InputError(f"faces: cannot read as an integer (N, 3) array ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"faces: expected an (N, 3) triangle array, got shape {arr.shape}")
    if len(arr) == 0:
        raise InputError("faces: no triangles")
    if arr.dtype.kind not in "iu":
        if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            arr = arr.astype(np.int64)
        else:
            raise InputError(f"faces: expected integer indices, got dtype {arr.dtype}")
    arr = arr.astype(np.int64, copy=True)
    bad = (arr < 0) | (arr >= n_vertices)
    if bad.any():
        f = int(np.argwhere(bad.any(axis=1))[0, 0])
        raise TopologyError(
            f"faces: face {f} {arr[f].tolist()} references a vertex outside 0..{n_vertices - 1}")
    return arr


def strength(value) -> float:
    try:
        s = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"strength must be a number, got {value!r}") from None
    lo, hi = STRENGTH_RANGE
    if not np.isfinite(s) or not lo <= s <= hi:
        raise ParameterError(f"strength {value!r} is outside [{lo:g}, {hi:g}]")
    return s


def weights(a, n_vertices: int) -> np.ndarray:
    """(V,) per-vertex mask in [0, 1]."""
    try:
        w = np.array(a, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"weights: cannot read as a float array ({exc})") from None
    if w.ndim != 1 or len(w) != n_vertices:
        raise ParameterError(
            f"weights: expected {n_vertices} per-vertex values, got shape {w.shape}")
    bad = ~np.isfinite(w) | (w < 0.0) | (w > 1.0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ParameterError(f"weights: value {w[i]!r} at vertex {i} is outside [0, 1]")
    return w


def choice(name: str, value, options: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in options:
        raise ParameterError(f"unknown {name} {value!r}; expected one of {', '.join(options)}")
    return value
