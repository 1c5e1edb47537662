"""The one cache of prepared core transfers, keyed on what the factorisation depends on: the
topology, the target rest shape and the method. Every call of a cached ``Transfer`` passes its
bases (``source_rest=``, ``target_rest=``); the core keeps the per-source terms itself."""

import hashlib
from collections import OrderedDict

import numpy as np

from .. import core
from ..core import validation
from . import mesh_io

_SIZE = 4
_cache = OrderedDict()


def _positions_digest(positions):
    return hashlib.blake2b(np.ascontiguousarray(positions, np.float32).tobytes(),
                           digest_size=16).digest()


def prepared_transfer(topology, target_rest, method, progress=None):
    """A core ``Transfer`` for this topology, target rest (V, 3) and core method name, factorised
    once. Triangles come from the topology and the target rest. May raise ``core.LiedtError``.
    ``progress(stage, fraction)`` is the core's setup callback, called only when the transfer is
    not cached yet."""
    key = (topology.digest(), _positions_digest(target_rest), method)
    entry = _cache.get(key)
    if entry is not None:
        _cache.move_to_end(key)
        return entry
    target_rest = validation.vertices("target_rest", target_rest)  # its error names the target
    faces = mesh_io.triangulate(topology, target_rest)
    # The source rest given here is only a default: every call passes its own.
    entry = core.Transfer(target_rest, target_rest, faces, method=method, progress=progress)
    _cache[key] = entry
    while len(_cache) > _SIZE:
        _cache.popitem(last=False)
    return entry


def size():
    return len(_cache)


def clear():
    _cache.clear()
