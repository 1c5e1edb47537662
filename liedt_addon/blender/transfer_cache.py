"""The one cache of prepared core transfers, keyed on what the factorisation depends on: the
topology, the target rest shape and the method. Every call of a cached ``Transfer`` passes its
bases (``source_rest=``, ``target_rest=``); the core keeps the per-source terms itself."""

import hashlib
from collections import OrderedDict

import numpy as np

from .. import core
from ..core import memory, validation
from . import mesh_io

# Sized by memory, not by a count, so cycling through many characters stays warm: the prepared
# transfers together may hold this much (a quarter of the memory budget, at most 4 GiB), and the
# most recently used one is always kept.
MAX_BYTES = 4 << 30
_cache = OrderedDict()  # key -> (Transfer, estimated bytes)


def entry_bytes(n_vertices, n_triangles, adaptive=False):
    """Estimated memory of one prepared transfer: its factor plus per-triangle terms (with
    Joint-Aware also its re-weighting scatter matrix and crease repair operator)."""
    per_triangle = 400 + adaptive * (memory.REWEIGHT_BYTES_PER_TRIANGLE
                                     + memory.CREASE_BYTES_PER_TRIANGLE)
    return int(memory.factor_bytes(n_vertices) + n_triangles * per_triangle + n_vertices * 200)


def limit_bytes():
    budget = memory.budget()
    return MAX_BYTES if budget is None else min(MAX_BYTES, budget // 4)


def _positions_digest(positions):
    return hashlib.blake2b(np.ascontiguousarray(positions, np.float32).tobytes(),
                           digest_size=16).digest()


def prepared_transfer(topology, target_rest, method, adaptive=False, progress=None,
                      release_gil=False):
    """A core ``Transfer`` for this topology, target rest (V, 3), core method name and joint-aware
    (``adaptive``) choice, factorised once. Triangles come from the topology and the target rest.
    May raise ``core.LiedtError``. ``progress(stage, fraction)`` is the core's setup callback,
    called only when the transfer is not cached yet. ``release_gil``: a setup on a worker thread
    beside the UI factorises only with what releases the GIL (``core.Transfer``); not part of the
    key: a cached transfer gives the same answer, and needs no factorisation (a CHOLMOD one still
    holds the GIL during each solve)."""
    adaptive = bool(adaptive) and method != "offset"  # offset has no solve to weight
    key = (topology.digest(), _positions_digest(target_rest), method, adaptive)
    entry = _cache.get(key)
    if entry is not None:
        _cache.move_to_end(key)
        return entry[0]
    target_rest = validation.vertices("target_rest", target_rest)  # its error names the target
    faces = mesh_io.triangulate(topology, target_rest)
    # The source rest given here is only a default: every call passes its own.
    transfer = core.Transfer(target_rest, target_rest, faces, method=method, adaptive=adaptive,
                             progress=progress, release_gil=release_gil)
    _cache[key] = (transfer, entry_bytes(len(target_rest), len(faces), adaptive))
    limit = limit_bytes()
    while len(_cache) > 1 and sum(nbytes for _, nbytes in _cache.values()) > limit:
        _cache.popitem(last=False)
    return transfer


def size():
    return len(_cache)


def clear():
    _cache.clear()
