# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The one cache of prepared core transfers, keyed on what the factorisation depends on: the
topology, the target rest shape and the method. Every call of a cached ``Transfer`` passes its
bases (``source_rest=``, ``target_rest=``); the core keeps the per-source terms itself.

A target whose mesh differs from the source's goes through a correspondence between the two rest
meshes (``core.correspond``), cached here too, per pair of rest meshes by their content (topology
and positions of both, and the markers), so an edited rest shape fits again; the prepared
``core.CrossTopologyTransfer`` built on it is cached per method like a direct one. Both count in
the same memory budget."""

import contextlib
import hashlib
import os
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, replace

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
    _store(key, transfer, entry_bytes(len(target_rest), len(faces), adaptive))
    return transfer


def _store(key, value, nbytes):
    _cache[key] = (value, nbytes)
    limit = limit_bytes()
    while len(_cache) > 1 and sum(size for _, size in _cache.values()) > limit:
        _cache.popitem(last=False)


# -- meshes of different topology -----------------------------------------------------------------


@dataclass(frozen=True)
class Fit:
    """A correspondence between two rest meshes and where it came from (for the report)."""

    correspondence: object  # core.Correspondence
    seconds: float          # how long its fit took (0.0: loaded from a file)
    origin: str             # "fitted" now, "cached" (reused) or "file" (loaded from ``path``)
    path: str = ""          # the correspondence file read or written, "" for none
    saved: bool = False     # written to ``path`` now
    replaced: str = ""      # what the file written over had been made for ("" none there)
    # Metres per unit of the correspondence's distances (the space the rest meshes were given
    # in: an object scaled 0.01, as FBX imports are, measures in centimetres).
    metres: float = 1.0

    def in_metres(self, metres):
        """This Fit with its distances read as ``metres`` per unit."""
        return replace(self, metres=float(metres))

    @property
    def distance_m(self):
        """(Vt,) each target vertex's distance from the fitted (or placed) source, in metres."""
        return np.asarray(self.correspondence.distance, np.float64) * self.metres

    @property
    def mean_mm(self):
        return float(np.mean(self.distance_m)) * 1e3

    @property
    def max_mm(self):
        return float(np.max(self.distance_m)) * 1e3

    @property
    def fitted(self):
        """The source was fitted onto the target (not bound in place, not one surface)."""
        return not (self.correspondence.in_place or self.correspondence.same_surface)

    @property
    def distance_name(self):
        return "fit distance" if self.fitted else "distance"

    def how(self):
        """Where it came from: "fitted in 1.20 s" ("bound" in place), "fitted in 1.20 s
        (reused)", "loaded from PATH", with ", saved to PATH" when written now."""
        made = "fitted" if self.fitted else "bound"
        if self.origin == "file":
            how = f"loaded from {self.path}"
        elif self.origin == "cached":
            how = (f"{made} in {self.seconds:.2f} s (reused)" if self.seconds
                   else "loaded from a file earlier (reused)")
        else:
            how = f"{made} in {self.seconds:.2f} s"
        if not self.saved:
            return how
        return how + f", saved to {self.path}" + (
            f" (replacing a correspondence made for {self.replaced})" if self.replaced else "")

    def surface_note(self):
        """What the reports add for one surface at two resolutions or a target bound in place
        ("" otherwise)."""
        if self.correspondence.in_place:
            return "; bound in place on the source, not fitted"
        return ("; one surface at two resolutions: bound to it directly, not fitted"
                if self.correspondence.same_surface else "")

    def report(self):
        """The INFO line every operator gives for a transfer through this correspondence."""
        return (f"different mesh: transferred through a correspondence {self.how()}, mean "
                f"{self.distance_name} {self.mean_mm:.2f} mm" + self.surface_note())


def _markers_digest(markers):
    if markers is None or len(markers) == 0:
        return b""
    return hashlib.blake2b(np.ascontiguousarray(markers, np.int64).tobytes(),
                           digest_size=16).digest()


def _pair_key(source_topology, source_rest, target_topology, target_rest, markers, in_place):
    return (source_topology.digest(), _positions_digest(source_rest), target_topology.digest(),
            _positions_digest(target_rest), _markers_digest(markers), bool(in_place))


def _loaded(path, meshes, in_place=False, markers=None):
    """(correspondence, "") from ``path`` if that file exists and was made for ``meshes`` (source
    rest, source triangles, target rest, target triangles) the same way (fitted with these
    ``markers``, or bound ``in_place``); else (None, what it was made for instead: "" when there
    is no file). A file that is not a correspondence is refused rather than overwritten."""
    if not path or not os.path.exists(path):
        return None, ""
    try:
        loaded = core.Correspondence.load(path)
    except core.CorrespondenceError:
        raise
    except (OSError, ValueError, KeyError, EOFError) as err:
        raise core.CorrespondenceError(f"Correspondence file {path} cannot be read as a "
                                       f"correspondence ({err}): give another path") from None
    if not loaded.matches(*meshes):
        return None, "other rest meshes"
    if loaded.in_place != bool(in_place):
        return None, ("a target bound in place" if loaded.in_place else "a fitted target")
    if not loaded.made_with(markers):
        return None, "other markers"
    return loaded, ""


def correspondence(source_topology, source_rest, target_topology, target_rest, markers=None,
                   path="", progress=None, in_place=False):
    """The :class:`Fit` of the source rest (Vs, 3) onto the target rest (Vt, 3), meshes given by
    their topologies; ``markers`` (M, 2) source/target vertex pairs or None; ``in_place``: bound
    where the target is placed, not fitted (``core.correspond``). Cached per pair of rest meshes,
    markers and way; ``path``: a correspondence file, used when it exists and was made for these
    meshes, markers and way (it then replaces what is cached: the file is the user's word), else
    written with this one (inside :func:`files_on_success`, only once the operation succeeds). May
    raise ``core.CorrespondenceError`` (nothing cached or written)."""
    key = ("correspondence", *_pair_key(source_topology, source_rest, target_topology,
                                        target_rest, markers, in_place))
    entry = _cache.get(key)
    stamp = _stamp(path) if path else None
    if entry is not None and (not path or _queued(path, key) or (
            stamp is not None and _synced.get((key, path)) == stamp)):
        _cache.move_to_end(key)  # (the file, if any, unchanged since it was read or written)
        return Fit(entry[0].correspondence, entry[0].seconds, "cached", path)
    source_rest = validation.vertices("source_rest", source_rest)
    target_rest = validation.vertices("target_rest", target_rest)
    meshes = (source_rest, mesh_io.triangulate(source_topology, source_rest), target_rest,
              mesh_io.triangulate(target_topology, target_rest))
    loaded, other = _loaded(path, meshes, in_place, markers)
    if loaded is not None:
        fit = Fit(loaded, 0.0, "file", path)
        _synced[key, path] = stamp
    elif entry is not None:  # the file is missing or was made for something else
        _cache.move_to_end(key)
        fit = entry[0]
        _save(fit.correspondence, path, key)
        return Fit(fit.correspondence, fit.seconds, "cached", path, saved=True, replaced=other)
    else:
        if key in _failed:  # these very meshes did not fit before: the same answer, at once
            raise core.CorrespondenceError(_failed[key])
        started = time.perf_counter()
        try:
            corr = core.correspond(*meshes, markers=markers, progress=progress,
                                   in_place=in_place)
        except core.CorrespondenceError as err:
            _failed[key] = str(err)
            while len(_failed) > MAX_FAILED:
                del _failed[next(iter(_failed))]
            raise
        fit = Fit(corr, time.perf_counter() - started, "fitted", path, saved=bool(path),
                  replaced=other)
        if path:
            _save(corr, path, key)
    _store(key, fit, fit.correspondence.nbytes)
    return fit


# Correspondence key -> the engine's message, for pairs whose fit failed (a few dozen bytes each):
# another operator, key or click on the same meshes is refused without fitting again.
_failed = {}
MAX_FAILED = 64

# (correspondence key, path) -> the file's (mtime, size) when it was last read or written for that
# correspondence: a later lookup with the same unchanged file need not read it again.
_synced = {}


def _stamp(path):
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


def _save(corr, path, key):
    """Write ``corr`` to ``path`` now, or inside :func:`files_on_success` when the block ends
    (the path checked writable now, so a mistake still stops the operation before it writes)."""
    queued = getattr(_pending, "files", None)
    if queued is None:
        _write(corr, path, key)
        return
    try:
        fd, probe = tempfile.mkstemp(suffix=".npz", dir=os.path.dirname(os.path.abspath(path)))
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise _unwritable(path, err) from None
    queued[path] = (corr, key)


def _write(corr, path, key):
    try:
        corr.save(path)
    except OSError as err:
        raise _unwritable(path, err) from None
    _synced[key, path] = _stamp(path)


def _unwritable(path, err):
    return core.CorrespondenceError(f"Cannot write the correspondence file {path}: "
                                    f"{err.strerror or err}")


def _queued(path, key):
    queued = getattr(_pending, "files", None)
    return queued is not None and path in queued and queued[path][1] == key


# Correspondence files waiting for the end of the operation that made them (per thread).
_pending = threading.local()


@contextlib.contextmanager
def files_on_success():
    """Correspondence files written by the calls inside are written when the block ends without
    an exception, and none if it raises: an operation refused at its third target leaves no file
    of its first behind. Yields a list that receives the messages of writes that failed at the
    end (the operation has written its results by then: the caller reports them). The outermost
    block of a thread writes; a block inside it changes nothing."""
    if getattr(_pending, "files", None) is not None:
        yield []
        return
    _pending.files, failures = {}, []
    try:
        yield failures
    except BaseException:
        _pending.files = None
        raise
    queued, _pending.files = _pending.files, None
    for path, (corr, key) in queued.items():
        try:
            _write(corr, path, key)
        except core.CorrespondenceError as err:
            failures.append(str(err))


def prepared_cross_transfer(source_topology, source_rest, target_topology, target_rest, method,
                            adaptive=False, markers=None, path="", progress=None,
                            release_gil=False, in_place=False):
    """(core ``CrossTopologyTransfer``, :class:`Fit`) for a target whose mesh differs from the
    source's: the correspondence from :func:`correspondence`, the transfer prepared (factorised)
    once per pair of rest meshes, method and joint-aware choice. Calls pass their bases like a
    direct ``Transfer``'s. May raise ``core.LiedtError``."""
    adaptive = bool(adaptive) and method != "offset"
    fit = correspondence(source_topology, source_rest, target_topology, target_rest, markers,
                         path, progress, in_place)
    key = ("cross", *_pair_key(source_topology, source_rest, target_topology, target_rest,
                               markers, in_place), method, adaptive)
    entry = _cache.get(key)
    if entry is not None and entry[0].correspondence is fit.correspondence:
        _cache.move_to_end(key)
        return entry[0], fit
    source_rest = validation.vertices("source_rest", source_rest)
    target_rest = validation.vertices("target_rest", target_rest)
    target_faces = mesh_io.triangulate(target_topology, target_rest)
    transfer = core.CrossTopologyTransfer(
        source_rest, mesh_io.triangulate(source_topology, source_rest), target_rest,
        target_faces, method=method, adaptive=adaptive, correspondence=fit.correspondence,
        progress=progress, release_gil=release_gil)
    _store(key, transfer, entry_bytes(len(target_rest), len(target_faces), adaptive))
    return transfer, fit


def size():
    return len(_cache)


def clear():
    _cache.clear()
    _synced.clear()
    _failed.clear()
