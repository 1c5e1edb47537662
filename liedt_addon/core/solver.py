# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The object whose life matches the factorisation: one target rest, one topology, one method.

``TargetSolver`` factorises in ``__init__`` (the shape of cgtools' ``DefGradSolver``) and transfers
per call from any source rest. What depends on a (source rest, target rest) pair, the per-triangle
kernel and the placement's rest terms, hangs off it in a small cache keyed by content digests of the
two arrays, so calls that repeat the same bases (relative shape keys, bakes) cost what a prepared
call costs.

Progress and cancellation: ``progress(stage, fraction)`` (optional) is called as each setup stage
starts, in this order: ``"assembly"`` (weights, connected components, the sparse normal matrix),
``"factorisation"`` (its fill-reducing ordering runs inside the same call, so there is no separate
ordering stage; ``factorisations.FACTORISATIONS``), ``"placement"``, ``"frames"`` (per-triangle
canonical frames of the rest shapes; also when a call brings new bases), then ``("done", 1.0)``.
``fraction`` is the approximate share of the setup already done, in [0, 1]. Anything the callback
raises propagates unchanged and abandons the setup between stages: no object is built, nothing is
kept.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

from . import creases, memory, threads, validation
from .errors import LiedtError, ParameterError
from .factorisations import qdldl_ldl
from .joint_weights import JOINT_ITERATIONS, JointWeights
from .least_squares import WEIGHTINGS, LeastSquaresSystem, edge_weights
from .placement import ComponentPlacement, mesh_components, pin_masked, used_vertices
from .seams import Seams
from .triangle_transfer import (
    GlobalFrameLieTriangleTransfer,
    LieTriangleTransfer,
    SumnerTriangleTransfer,
    valid_triangles,
)

METHODS = ("lie", "sumner", "offset")
# The Lie method's frame: "global" carries the source's frame to the target by one rest-to-rest
# rotation (the default, measured best: docs/quality.md); "canonical" is the paper's eq. 9 (each
# target triangle's own first-edge frame). Sumner's method has no frame to choose.
FRAMES = ("global", "canonical")
_TRIANGLE_TRANSFERS = {("lie", "global"): GlobalFrameLieTriangleTransfer,
                       ("lie", "canonical"): LieTriangleTransfer,
                       ("sumner", "global"): SumnerTriangleTransfer,
                       ("sumner", "canonical"): SumnerTriangleTransfer}


def default_weighting(adaptive: bool) -> str:
    """The reconstruction weighting measured best with and without adaptive joint weights
    (docs/quality.md and docs/weighting.md): area for both (with them: chosen on the tuning split
    for the iterated solve, docs/joint-aware.md), so plain and Joint-Aware solves of a target
    share one matrix."""
    return "area"

# Poses are processed a few at a time: per-triangle temporaries of one pose (about 0.7 MB each for a
# 27k-triangle body) stay in cache, while a few poses give the solve several columns at once. Large
# meshes (whose solves take one pose per call anyway) go one pose at a time: several poses there
# only interleave memory-bound passes (measured: a 440k-triangle batch 1.4x slower per pose than
# single calls), so a batch costs exactly what single calls cost.
POSE_CHUNK = 4  # 12 right-hand-side columns per solve call (least_squares.SOLVE_COLUMNS)

# Prepared (source rest, target rest) pairs kept besides the one a Transfer pins: at most this many,
# and no more than PAIR_CACHE_BYTES of them (a pair's kernel is ~300 bytes per triangle).
PAIR_CACHE_SIZE = 8
PAIR_CACHE_BYTES = 256 << 20

# Approximate share of the setup each stage starts at (measured on the 110k-440k sweep).
_STAGE_START = {"assembly": 0.0, "factorisation": 0.15, "placement": 0.8, "frames": 0.85}


def digest(a) -> bytes | None:
    """Cache key of an array as the caller passed it: dtype, shape and a SHA-1 of its bytes
    (measured twice as fast as blake2b here, 0.7 ms for a 55k-vertex float64 shape; not a security
    boundary). None for anything that is not a numeric array (never cached). Keying the raw input
    lets a repeated base skip validation too: equal bytes validate to the same float64 array."""
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiu":
        return None
    a = np.ascontiguousarray(a)
    return a.dtype.str.encode() + repr(a.shape).encode() + hashlib.sha1(a.data).digest()


def _nbytes(obj) -> int:
    return sum(v.nbytes for v in vars(obj).values() if isinstance(v, np.ndarray))


class PreparedPair:
    """What a transfer needs from one (source rest, target rest) pair: kernel and rest terms, and
    the source rest's joint weights when the solver is adaptive."""

    def __init__(self, kernel, terms, source_rest, target_rest, joint=None, source_map=None):
        self.kernel, self.terms, self.joint = kernel, terms, joint
        self.source_rest, self.target_rest = source_rest, target_rest
        # Across topologies (cross_topology): the (target vertices, source vertices) sparse map
        # that puts the source's posed vertices on the target's; ``source_rest`` is then the
        # source rest read through it, and the kernel reads the source's own posed vertices.
        self.source_map = source_map
        # Whether the kernel of such a pair reads the posed vertices already on the target's.
        self.kernel_on_target = False
        self.nbytes = (_nbytes(kernel) if kernel is not None else 0) + source_rest.nbytes * 2


class TargetSolver:
    """Factorised deformation transfer onto one target rest shape, from any source rest.

    >>> solver = TargetSolver(target_rest, faces)                 # doctest: +SKIP
    >>> X = solver(source_rest, source_posed)   # (V, 3) -> (V, 3); (K, V, 3) -> (K, V, 3)

    See the module docstring for ``progress``. Raises ``OutOfMemoryError`` before allocating when
    the estimated need exceeds ``memory.budget()``.

    ``frame`` (Lie method, see ``FRAMES``). ``adaptive``: per pose, triangles the pose bends get
    less weight (:mod:`~.joint_weights`), solved on the target's one factorisation by
    ``joint_weights.JOINT_ITERATIONS`` preconditioned steps (docs/joint-aware.md). ``weighting``
    None: ``default_weighting``.
    ``repair_creases``: triangles that fold in the result are solved again as turned rest
    triangles (:mod:`~.creases`; poses that do not fold come out unchanged); None: with
    ``adaptive`` only (``creases.checked``). ``release_gil``: as in :class:`~.transfer.Transfer`.
    """

    def __init__(self, target_rest, faces, method: str = "lie", weighting: str | None = None,
                 progress=None, frame: str = "global", adaptive: bool = False,
                 repair_creases: bool | None = None, release_gil: bool = False):
        method, weighting, frame, adaptive = checked_options(method, weighting, frame, adaptive)
        repair_creases = creases.checked(repair_creases, adaptive)
        target_rest = validation.vertices("target_rest", target_rest, reference="the target rest")
        faces = validation.faces(faces, len(target_rest))
        self._build(target_rest, faces, method, weighting, progress, frame, adaptive,
                    bool(release_gil))
        self._build_creases(repair_creases)
        self._stage("done", 1.0)

    @classmethod
    def _validated(cls, target_rest, faces, method, weighting, progress, frame,
                   adaptive, repair_creases: bool | None = None,
                   release_gil: bool = False) -> TargetSolver:
        """A solver from inputs the caller has validated (``Transfer``), without a "done" stage."""
        solver = cls.__new__(cls)
        solver._build(target_rest, faces, method, weighting, progress, frame, adaptive,
                      bool(release_gil))
        solver._build_creases(creases.checked(repair_creases, adaptive))
        return solver

    def _build_creases(self, repair_creases: bool) -> None:
        self.repair_creases = repair_creases
        self._creases = None
        if repair_creases and self._system is not None:
            n_tris = len(self.faces)
            memory.check(memory.CREASE_BYTES_PER_TRIANGLE * n_tris,
                         f"the crease repair of a mesh of {n_tris:,} triangles")
            with memory.guard("the crease repair's setup"), memory.small_pages():
                self._creases = creases.CreaseRepair(self.faces, self.n_vertices,
                                                     self._placement.loose,
                                                     welded_faces=self._welded_faces())

    def _build(self, target_rest, faces, method, weighting, progress, frame, adaptive,
               release_gil) -> None:
        self.method, self.weighting = method, weighting
        self.frame, self.adaptive = frame, adaptive
        self.target_rest, self.faces = target_rest, faces
        self.n_vertices = len(target_rest)
        self._progress = progress
        self._pairs: OrderedDict[tuple[bytes, bytes], PreparedPair] = OrderedDict()
        self._system = self._placement = self._weighted = self._target_valid = None
        self._target_key = None
        # Coincident vertices of a split target (UV seams, hard edges) solved as one surface
        # (:mod:`.seams`); None without any (then nothing of the solve changes).
        self.seams = None
        if method == "offset":
            return
        # The target rest's content when its valid triangles were found (a base edited in place
        # since then is a new one).
        self._target_key = digest(target_rest)
        n_tris = len(faces)
        memory.check(memory.setup_estimate(self.n_vertices, n_tris, adaptive,
                                           ldl=qdldl_ldl.qdldl is not None),
                     f"a mesh of {n_tris:,} triangles")
        self._stage("assembly")
        with memory.guard("the solver's setup"), memory.small_pages(), threads.limited():
            # Also what the kernels of this target rest need of its canonical frames.
            mask = self._target_valid = valid_triangles(target_rest, faces)
            weights = edge_weights(target_rest, faces, weighting, mask)
            seams = Seams.find(target_rest, faces)
            if seams is not None:
                seams = seams.among(used_vertices(faces, weights[-1], self.n_vertices))
            self.seams = seams
            components, used = mesh_components(
                faces, weights[-1], self.n_vertices,
                None if seams is None else (seams.dups, seams.reps))
            # A component's lowest vertex: never a seam's duplicate (a group's representative is
            # its lowest index and in the same component).
            anchors = np.array([c[0] for c in components], dtype=np.int64)
            free = used.copy()
            free[anchors] = False
            if seams is not None:
                free[seams.dups] = False  # solved as their representatives
            # Adaptive solves iterate on this one factor per pose (``iterated``); the joint weights
            # average over the triangles that have a weight.
            self._system = LeastSquaresSystem(faces, self.n_vertices, weights[:3],
                                              np.flatnonzero(free), self._stage,
                                              release_gil=release_gil, iterative=adaptive,
                                              seams=seams)
            self._weighted = weights[-1] if adaptive else None
            del weights
            self._stage("placement")
            self._placement = ComponentPlacement(
                components, used, target_rest, None if seams is None else seams.distinct())

    def _welded_faces(self):
        """The faces with the seams' duplicates replaced by their representatives, for what reads
        the mesh's neighbourhoods (joint weights, crease repair); None without seams."""
        return None if self.seams is None else self.seams.welded_faces

    def distinct(self):
        """(V,) mask of the vertices that are not a seam's duplicate (:mod:`.seams`), for fits
        over the whole rest shapes; None without seams."""
        return None if self.seams is None else self.seams.distinct()

    def joint_weights(self, source_rest) -> JointWeights:
        """The joint weights of this target's triangles for ``source_rest`` (on its vertices)."""
        return JointWeights(source_rest, self.faces, self._weighted,
                            welded_faces=self._welded_faces())

    def _reweighted(self, factors: np.ndarray):
        """The system of this target with each triangle's weight times ``factors`` (K, N) > 0 (one
        row per pose), solved on the target's one factor (``LeastSquaresSystem.iterated``, with
        ``joint_weights.JOINT_ITERATIONS`` steps): same solved vertices and components, so the
        placement stays valid; the target's own system when every factor is 1 (rigidly moved or
        uniformly scaled poses)."""
        factors = np.atleast_2d(factors).T
        # Factors of triangles the pose does not measurably distort count as exactly 1: the
        # iteration's work is confined to the rest (the joints; the crease repair's candidates).
        return self._system.iterated(np.where(factors < creases.JOINT_CANDIDATE, factors, 1.0),
                                     JOINT_ITERATIONS)

    def _stage(self, stage: str, fraction: float | None = None) -> None:
        if self._progress is not None:
            self._progress(stage, _STAGE_START.get(stage, 1.0) if fraction is None else fraction)

    @property
    def n_components(self) -> int:
        """Connected components the solve found (0 for the offset method, which has no solve)."""
        return 0 if self._placement is None else len(self._placement.components)

    @property
    def factorisation(self) -> str | None:
        """The factorisation of the solve (``factorisations.FACTORISATIONS``, chosen by size and
        use), None without a solve (the offset method)."""
        return None if self._system is None else self._system.factorisation

    def prepare(self, source_rest, target_rest=None, validate=None,
                finish: bool = True) -> PreparedPair:
        """The prepared pair for these bases (``target_rest`` None: the solver's own), cached by
        content. ``validate(source_rest, target_rest)`` turns the raw bases into validated float64
        arrays and runs only on a cache miss (None: they are validated already). The factorisation
        always stays the one of the solver's target rest. ``finish`` False: no "done" stage."""
        if target_rest is None:
            target_rest = self.target_rest
        key = (digest(source_rest), digest(target_rest))
        pair = self._pairs.get(key) if None not in key else None
        if pair is not None:
            self._pairs.move_to_end(key)
            return pair
        src, tgt = (source_rest, target_rest) if validate is None else validate(source_rest,
                                                                                target_rest)
        self._stage("frames")
        with memory.guard("preparing the rest shapes"), memory.small_pages():
            if self.method == "offset":
                pair = PreparedPair(None, None, src, tgt)
            else:
                known = self._target_valid if key[1] == self._target_key else None
                kernel = _TRIANGLE_TRANSFERS[self.method, self.frame](
                    src, tgt, self.faces, known, self.distinct())
                joint = self.joint_weights(src) if self.adaptive else None
                pair = PreparedPair(kernel, self._placement.rest_terms(src, tgt), src, tgt, joint)
        if finish:
            self._stage("done", 1.0)
        if None not in key:
            self._pairs[key] = pair
        while len(self._pairs) > 1 and (len(self._pairs) > PAIR_CACHE_SIZE or sum(
                p.nbytes for p in self._pairs.values()) > PAIR_CACHE_BYTES):
            self._pairs.popitem(last=False)
        return pair

    def __call__(self, source_rest, source_posed, strength: float = 1.0, weights=None,
                 target_rest=None) -> np.ndarray:
        """Target posed for ``source_rest -> source_posed`` (V, 3) or a batch (K, V, 3); float64,
        same shape. ``strength`` in [-1, 2] scales the transfer along the geodesic (0: target rest,
        1: full); ``weights`` (V,) in [0, 1] scales it per vertex; ``target_rest`` replaces the
        target base for this call (relative shape keys) while reusing the factorisation."""
        def validate(src, tgt):
            return (validation.vertices("source_rest", src, self.n_vertices,
                                        reference="the target rest"),
                    tgt if tgt is self.target_rest else validation.vertices(
                        "target_rest", tgt, self.n_vertices, reference="the target rest"))
        return self.transfer(self.prepare(source_rest, target_rest, validate), source_posed,
                             strength, weights)

    def transfer(self, pair: PreparedPair, source_posed, strength: float = 1.0,
                 weights=None) -> np.ndarray:
        """``__call__`` for an already prepared pair (see :meth:`prepare`)."""
        return self._transfer(pair, *self._checked(source_posed, strength, weights))

    def _checked(self, source_posed, strength, weights):
        """(posed, strength, weights) of a call, validated; the poses are only read from here on,
        so they are validated in place, not copied."""
        posed = validation.vertices("source_posed", source_posed, self.n_vertices, batched=True,
                                    copy=False)
        s = validation.strength(strength)
        w = None if weights is None else validation.weights(weights, self.n_vertices)
        return posed, s, w

    def _transfer(self, pair: PreparedPair, posed, s, w) -> np.ndarray:
        """The transfer of validated inputs (``_checked``)."""
        # Without numpy's huge-page hint (memory.small_pages): a first batch of 16 poses at 440k
        # triangles cost 168 instead of 139 ms per pose with it.
        if w is not None and self.seams is not None:
            w = self.seams.averaged(w)  # one weight per point: the mask cannot open a seam
        with memory.small_pages():
            out = self._run(pair, posed, s, w)
        if w is None or self.method == "offset":  # offsets are scaled per vertex already
            return out
        return pin_masked(out, pair.target_rest, w, self.distinct())

    def _run(self, pair: PreparedPair, posed, s, w) -> np.ndarray:
        """:meth:`_transfer`'s work, inside its memory setting."""
        src, tgt = pair.source_rest, pair.target_rest
        single = posed.ndim == 2
        if single:
            posed = posed[None]
        source_posed = posed
        if pair.source_map is not None:
            posed = np.stack([pair.source_map @ p for p in source_posed])
        vertex_strength = np.full(self.n_vertices, s) if w is None else s * w
        with memory.guard(f"the transfer of {len(posed)} pose(s)"), threads.limited():
            if self.method == "offset":
                out = tgt + vertex_strength[:, None] * (posed - src)
            else:
                tri_strength = None
                if w is not None:
                    tri_strength = vertex_strength[self.faces].mean(axis=1)
                elif s != 1.0:
                    tri_strength = np.full(len(self.faces), s)
                out = np.empty_like(posed)
                chunk = POSE_CHUNK if self._system.wide else 1
                for k in range(0, len(posed), chunk):
                    Pv = np.ascontiguousarray(posed[k:k + chunk].transpose(2, 0, 1))
                    # The kernel reads the source's own posed vertices (another mesh) or the
                    # target's (a shared mesh, or a source re-sampled onto the target's vertices).
                    Kv = (Pv if source_posed is posed or pair.kernel_on_target else
                          np.ascontiguousarray(source_posed[k:k + chunk].transpose(2, 0, 1)))
                    offsets = None if self.seams is None else self.seams.offsets(
                        tgt, src, posed[k:k + chunk], vertex_strength, pair.terms["mesh_scale"])
                    if pair.joint is None:
                        T4 = pair.kernel.target_edges(Kv, tri_strength)
                        X = creases.solve(self._system, T4, self._creases, tgt, src,
                                          posed[k:k + chunk], offsets=offsets)
                    else:
                        T4, factors = self._joint_edges(pair, Kv, tri_strength, posed[k:k + chunk])
                        X = creases.solve(self._reweighted(factors), T4, self._creases, tgt, src,
                                          posed[k:k + chunk], factors, offsets)
                    out[k:k + chunk] = self._placement.place(
                        X, src, Pv, tgt, vertex_strength, pair.terms)
        if not np.isfinite(out).all():
            # Every path is built to stay finite; reaching this is a bug, never a silent NaN.
            raise LiedtError("internal error: the transfer produced non-finite coordinates")
        return out[0] if single else out


    def _joint_edges(self, pair: PreparedPair, Pv, tri_strength, posed):
        """(T4, factors (K, N)) of the chunk: the target edges and the joint factors, from the
        kernel's one pass where it measures the distortion (the Lie kernels on the target's
        triangles), else a pass of their own on the target's posed vertices ``posed`` (Sumner,
        and kernels that read another mesh's source)."""
        if not getattr(pair.kernel, "MEASURES_DISTORTION", False):
            return pair.kernel.target_edges(Pv, tri_strength), pair.joint(posed)
        d = np.empty((len(self.faces), Pv.shape[1]))
        T4 = pair.kernel.target_edges(Pv, tri_strength, d)
        return T4, pair.joint.from_distortion(d)


def checked_options(method, weighting, frame, adaptive):
    """(method, weighting, frame, adaptive) validated, the weighting defaulted for ``adaptive``."""
    method = validation.choice("method", method, METHODS)
    frame = validation.choice("frame", frame, FRAMES)
    if not isinstance(adaptive, (bool, np.bool_)):
        raise ParameterError(f"adaptive must be True or False, got {adaptive!r}")
    adaptive = bool(adaptive)
    if weighting is None:
        weighting = default_weighting(adaptive)
    return method, validation.choice("weighting", weighting, WEIGHTINGS), frame, adaptive
