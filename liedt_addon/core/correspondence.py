# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Correspondence between two rest meshes of different topology (Sumner & Popovic 2004, sec. 5).

    corr = correspond(source_rest, source_faces, target_rest, target_faces)
    corr.triangle_map   # (Nt, Ns) CSR: each target triangle's weights of source triangles, sum 1
    corr.vertex_map     # (Vt, Vs) CSR: each target vertex on the fitted source surface, sum 1

Three stages. The alignment (:mod:`~.alignment`): one similarity, so characters side by side, at
other sizes or turned correspond. The non-rigid fit (:mod:`~.surface_fit`): the aligned source rest
moved onto the target rest, smoothly, so that limbs of other lengths and bodies of other girths
still meet. Closest points alone let the fit slide along smooth parts (a torso), so it is guided
(``_guides``, :mod:`~.landmarks`): the geodesic extremities of both meshes (ends of the limbs, the
head) are paired after the alignment, and source samples are held lightly at the target vertex
nearest in aligned position and geodesic distances to those extremities together. The maps, read
on the fitted source surface:

- ``vertex_map``: each target vertex's closest point on the fitted source surface, as barycentric
  weights of the source triangle's vertices (normal-compatible where possible);
- ``triangle_map``: the area-weighted union of forward samples (``FORWARD_SAMPLES`` quadrature
  points of each target triangle to the closest fitted source triangle) and reverse samples (each
  fitted source triangle's centroid to the closest target triangle). A coarse target triangle
  therefore averages the many fine source triangles it covers, and a fine target triangle still
  gets one source triangle at least: every row has weights.

Two rest meshes that are one surface at two resolutions (a level of detail, a retopology) skip
the fit: the alignment is refined onto that surface instead (:mod:`~.same_surface`), the maps read
the aligned source, and ``same_surface`` says so (markers, if given, are then not needed and not
used).

A target already placed on the source (a garment, an accessory, a cage's subdivided render mesh)
is bound in place instead (``correspond(..., in_place=True)``): no alignment and no fit, each
target vertex on its closest point of the source surface as given, ``in_place`` set. Its bound is
``IN_PLACE_LIMIT``.

The fit is checked: shapes that do not overlap after the alignment (``ALIGNMENT_LIMIT``) or whose
fit stays far from the target (``RESIDUAL_LIMIT``) raise :class:`~.errors.CorrespondenceError`;
nothing is returned then.
"""

from __future__ import annotations

import hashlib
import os
import tempfile

import numpy as np
import scipy.sparse as sp

from . import landmarks, same_surface, threads, validation
from .alignment import align, surface_samples
from .closest_point import ClosestPoints, triangle_normals, vertex_normals
from .errors import CorrespondenceError, LiedtError
from .lie_group import corner_indices
from .orientation import agreeing_faces
from .seams import representatives
from .surface_fit import barycentric_rows, fit

# The bounds of a usable correspondence, as shares of the target's bounding-box diagonal: the
# symmetric mean distance after the alignment, and the mean distance of the target vertices to the
# fitted source surface. Bodies of different subjects (the Anny pairs, both resolutions) measured
# about 0.01 after alignment and at most 0.0076 after the fit; a body against a cube 0.08-0.14
# after alignment (tests/core/test_correspondence.py).
ALIGNMENT_LIMIT = 0.06
RESIDUAL_LIMIT = 0.02
# Bound in place, the mean distance of the target vertices to the source surface as placed, as a
# share of the source's bounding-box diagonal: a garment or a cage's render mesh lies within a few
# per cent (a subdivided Anny cage 0.3%); a character beside the source is many times it.
IN_PLACE_LIMIT = 0.1
# Two whole characters overlap after the alignment: the share of either surface's area lying
# farther than COVERAGE_REACH of the target's diagonal from the other mesh stays at most 0.03 on
# the Anny pairs (both resolutions, the voxel remeshes) and 0.009 for Sumner's cat and lion; a
# shirt against the body 0.55, half a body against a whole one 0.34-0.38. Above COVERAGE_LIMIT
# the fit would drag the uncovered part onto whatever is nearest (a body onto a shirt: 97 mm
# off): refused, naming binding in place. Read on COVERAGE_SAMPLES area-weighted samples a side.
COVERAGE_REACH = 0.05
COVERAGE_LIMIT = 0.15
COVERAGE_SAMPLES = 2000
# A part placed on the source (``placed_on_source``) has at most this share of its area farther
# than COVERAGE_REACH from it (a garment: none; another body turned where the source stands: 19%
# and more).
PLACED_OFF = 0.05
# Quadrature points per target triangle in the forward samples (barycentric coordinates): the
# centroid and three points towards the corners for a target with fewer triangles than the source
# (each spans several source triangles), the centroid alone for a finer one (measured on three
# tuning pairs: the same errors low -> full, 0.6 s less per correspondence; full -> low with the
# centroid alone the blend lost 0.4 mm on two of three pairs).
FORWARD_SAMPLES = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6],
                            [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
# Weight of the forward samples against the reverse ones (each side sums to its surface area).
FORWARD_SHARE = 1.0
# Reverse samples farther than this many times their median distance are left out.
REVERSE_TRIM = 4.0
MAP_NORMAL_ANGLE = 90.0
# In the maps an incompatible normal counts as this share of the target's diagonal of extra
# distance: a point on the fitted surface keeps its own triangle at a fold (lips, eyelids).
MAP_NORMAL_PENALTY = 0.002

FORMAT_VERSION = 1
# Automatic guides of the fit (``_guides``): their total weight against the forward term (which
# weighs 1; user markers weigh 1 too, so they win), source samples, and the length (share of the
# diagonal) one unit of geodesic descriptor counts as when pairs are matched. Chosen on the tuning
# split (bench/correspondence_quality.py, docs/cross-topology.md); 0 turns the guides off.
GUIDE_WEIGHT = 0.3
GUIDE_SAMPLES = 1000
GUIDE_LENGTH = 0.1
# Guides only where the main pieces hold at least this share of each surface's area, and only
# with goals within this share of the diagonal of the aligned source point.
GUIDE_MAIN_SHARE = 0.5
GUIDE_REACH = 0.1


def mesh_digest(rest, faces) -> str:
    """Hex SHA-1 of a rest mesh as the engine reads it (float64 positions, int64 faces)."""
    h = hashlib.sha1()
    for a in (np.ascontiguousarray(rest, dtype=np.float64), np.ascontiguousarray(faces,
                                                                                 dtype=np.int64)):
        h.update(repr(a.shape).encode())
        h.update(a.data)
    return h.hexdigest()


class Correspondence:
    """The maps between one source rest mesh and one target rest mesh (see the module docstring).

    ``triangle_map`` (Nt, Ns) and ``vertex_map`` (Vt, Vs) are CSR with rows summing to 1;
    ``distance`` (Vt,) each target vertex's distance to the fitted source surface; ``residual``
    the mean of it over the target's bounding-box diagonal; ``alignment_residual`` the symmetric
    residual after the alignment (same unit); ``similarity`` (scale, R, t) source -> target;
    ``fitted_source`` (Vs, 3) the source rest after the fit (in the target's space);
    ``same_surface``: the two rest meshes were found to be one surface at two resolutions
    (:mod:`~.same_surface`), so the source was not fitted, only aligned more closely;
    ``in_place``: the target was bound to the source where it was placed (no alignment, no fit);
    ``markers`` (M, 2) the (source vertex, target vertex) pairs it was asked to fit with (M = 0 for
    none; None: not known, a file written before they were recorded), see :meth:`made_with`.

    ``triangle_map`` may be given as a function of no arguments that returns it, with
    ``n_triangles`` (Nt, Ns): it is then built on first use. Only the "triangles" sampling and a
    few fallback rows of "vertices" read it, and from a 27k-triangle source onto a 27k-triangle
    target it was a quarter of :func:`correspond`'s time."""

    def __init__(self, triangle_map, vertex_map, distance, residual, similarity, fitted_source,
                 alignment_residual, source_digest, target_digest, n_triangles=None,
                 same_surface=False, in_place=False, markers=()):
        if callable(triangle_map):
            if n_triangles is None:
                raise TypeError("a deferred triangle_map needs n_triangles (Nt, Ns)")
            self._triangle_map, self._build_triangle_map = None, triangle_map
            self.n_triangles = tuple(int(n) for n in n_triangles)
        else:
            self._triangle_map, self._build_triangle_map = sp.csr_matrix(triangle_map), None
            self.n_triangles = self._triangle_map.shape
        self.vertex_map = sp.csr_matrix(vertex_map)
        self.distance = np.asarray(distance, dtype=np.float64)
        self.residual = float(residual)
        scale, R, t = similarity
        self.similarity = (float(scale), np.asarray(R, np.float64), np.asarray(t, np.float64))
        self.fitted_source = np.asarray(fitted_source, dtype=np.float64)
        self.alignment_residual = float(alignment_residual)
        self.source_digest, self.target_digest = source_digest, target_digest
        self.same_surface = bool(same_surface)
        self.in_place = bool(in_place)
        self.markers = None if markers is None else \
            np.asarray(markers, dtype=np.int64).reshape(-1, 2)

    def made_with(self, markers) -> bool:
        """Whether this correspondence was asked for with these markers ((M, 2) pairs, in any
        order; None or empty: none). A file that did not record them (older than the record)
        counts as made without."""
        def pairs(m):
            m = np.zeros((0, 2), np.int64) if m is None else np.asarray(m, np.int64).reshape(-1, 2)
            return np.unique(m, axis=0)
        return np.array_equal(pairs(self.markers), pairs(markers))

    @property
    def triangle_map(self) -> sp.csr_matrix:
        """(Nt, Ns) CSR, rows summing to 1 (module docstring); built here on first use when
        :func:`correspond` deferred it."""
        if self._triangle_map is None:
            with threads.limited():
                self._triangle_map = self._build_triangle_map()
            self._build_triangle_map = None
        return self._triangle_map

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays held (a deferred triangle map counts once it is built)."""
        held = [self.distance, self.fitted_source]
        for M in (self._triangle_map, self.vertex_map):
            if M is not None:
                held += [M.data, M.indices, M.indptr]
        return int(sum(a.nbytes for a in held))

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """(source vertices, source triangles, target vertices, target triangles)."""
        return (self.vertex_map.shape[1], self.n_triangles[1], self.vertex_map.shape[0],
                self.n_triangles[0])

    def matches(self, source_rest, source_faces, target_rest, target_faces) -> bool:
        """Whether this correspondence was built for exactly these rest meshes."""
        try:
            src, sf, tgt, tf = _validated(source_rest, source_faces, target_rest, target_faces)
        except LiedtError:
            return False
        return (mesh_digest(src, sf) == self.source_digest
                and mesh_digest(tgt, tf) == self.target_digest)

    def check(self, source_rest, source_faces, target_rest, target_faces) -> None:
        """CorrespondenceError unless :meth:`matches`."""
        if not self.matches(source_rest, source_faces, target_rest, target_faces):
            vs, ns, vt, nt = self.shape
            raise CorrespondenceError(
                "the correspondence was built for other rest meshes (source "
                f"{vs} vertices / {ns} triangles, target {vt} / {nt}, or the same counts with "
                "other positions): build a new one for these meshes")

    def save(self, path) -> str:
        """Write to ``path`` (.npz; written to a temporary file and moved into place, so a failed
        write leaves no partial file). Returns the path written."""
        path = os.fspath(path)
        if not path.endswith(".npz"):
            path += ".npz"
        arrays = {"version": np.array(FORMAT_VERSION), "distance": self.distance,
                  "residual": np.array(self.residual),
                  "alignment_residual": np.array(self.alignment_residual),
                  "scale": np.array(self.similarity[0]), "rotation": self.similarity[1],
                  "translation": self.similarity[2], "fitted_source": self.fitted_source,
                  "source_digest": np.array(self.source_digest),
                  "target_digest": np.array(self.target_digest),
                  "same_surface": np.array(self.same_surface),
                  "in_place": np.array(self.in_place)}
        if self.markers is not None:
            arrays["markers"] = self.markers
        for name, M in (("triangle_map", self.triangle_map), ("vertex_map", self.vertex_map)):
            arrays.update({f"{name}_data": M.data, f"{name}_indices": M.indices,
                           f"{name}_indptr": M.indptr, f"{name}_shape": np.array(M.shape)})
        directory = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(suffix=".npz", dir=directory)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return path

    @classmethod
    def load(cls, path) -> Correspondence:
        """Read a file written by :meth:`save`; use :meth:`check` before using it with meshes."""
        try:
            with np.load(os.fspath(path), allow_pickle=False) as d:
                if int(d["version"]) != FORMAT_VERSION:
                    raise CorrespondenceError(
                        f"{path}: correspondence format {int(d['version'])}, this version reads "
                        f"{FORMAT_VERSION}")
                maps = [sp.csr_matrix((d[f"{n}_data"], d[f"{n}_indices"], d[f"{n}_indptr"]),
                                      shape=tuple(d[f"{n}_shape"]))
                        for n in ("triangle_map", "vertex_map")]
                return cls(maps[0], maps[1], d["distance"], float(d["residual"]),
                           (float(d["scale"]), d["rotation"], d["translation"]),
                           d["fitted_source"], float(d["alignment_residual"]),
                           str(d["source_digest"]), str(d["target_digest"]),
                           same_surface="same_surface" in d.files and bool(d["same_surface"]),
                           in_place="in_place" in d.files and bool(d["in_place"]),
                           markers=d["markers"] if "markers" in d.files else None)
        except CorrespondenceError:
            raise
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise CorrespondenceError(f"{path}: not a readable correspondence file ({exc})") \
                from None


def _validated(source_rest, source_faces, target_rest, target_faces):
    out = []
    for name, rest, faces in (("source", source_rest, source_faces),
                              ("target", target_rest, target_faces)):
        if np.size(rest) == 0:
            raise CorrespondenceError(f"the {name} mesh is empty: it has no vertices")
        if np.size(faces) == 0:
            raise CorrespondenceError(f"the {name} mesh has no triangles to correspond")
        v = validation.vertices(f"{name}_rest", rest)
        out += [v, validation.faces(faces, len(v))]
    return out


def _checked_markers(markers, n_source: int, n_target: int):
    if markers is None:
        return None
    try:
        m = np.asarray(markers)
    except (TypeError, ValueError) as exc:
        raise CorrespondenceError(f"markers: cannot read as an (M, 2) integer array ({exc})") \
            from None
    if m.size == 0:
        return None
    if m.ndim != 2 or m.shape[1] != 2 or m.dtype.kind not in "iu":
        raise CorrespondenceError(
            f"markers: expected an (M, 2) integer array of (source vertex, target vertex) pairs, "
            f"got shape {m.shape} and dtype {m.dtype}")
    m = m.astype(np.int64)
    for col, name, n in ((0, "source", n_source), (1, "target", n_target)):
        bad = (m[:, col] < 0) | (m[:, col] >= n)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise CorrespondenceError(
                f"markers: pair {i} names {name} vertex {int(m[i, col])}, but the {name} mesh has "
                f"vertices 0..{n - 1}")
    return m


def _check_area(name, rest, faces):
    _, area = triangle_normals(rest, faces)
    total = area.sum()
    diag = np.linalg.norm(rest.max(axis=0) - rest.min(axis=0))
    if not total > 1e-12 * diag * diag or not diag > 0:
        raise CorrespondenceError(
            f"the {name} mesh is degenerate: its triangles have no area to correspond")


def correspond(source_rest, source_faces, target_rest, target_faces, markers=None,
               progress=None, in_place: bool = False) -> Correspondence:
    """The correspondence from the source rest mesh to the target rest mesh (module docstring).

    ``markers``: optional (M, 2) integer (source vertex, target vertex) pairs, for hard cases:
    with three or more they give the alignment, and every step of the fit holds them heavily.
    ``progress(stage, fraction)``: called as "alignment", "fit" (several times), "maps" and
    ("done", 1.0) start; raising from it cancels (nothing is returned). ``in_place``: the target
    is already where it belongs on the source (a garment, an accessory, a cage's render mesh):
    bind it there, no alignment and no fit (markers are then refused: nothing would use them)."""
    # BLAS at one thread, as around every engine call: with two, the fit's round-off moved which
    # triangle some points project onto (a map entry by up to 0.75, a result by up to 4.5 mm).
    with threads.limited():
        welded = _Welded.of(source_rest, source_faces, target_rest, target_faces, markers)
        if welded is not None:
            return welded.expand(correspond(*welded.meshes, welded.markers, progress, in_place))
        if in_place:
            return _bound_in_place(source_rest, source_faces, target_rest, target_faces,
                                   markers, progress)
        return _correspond(source_rest, source_faces, target_rest, target_faces, markers,
                           progress)


class _Welded:
    """Two rest meshes with their coincident vertices welded (a mesh split at UV seams or hard
    edges, as glTF and FBX imports are): the correspondence is made between the welded meshes,
    whose pieces are whole again, and read back onto the meshes as given (:meth:`expand`). Split
    at its sharp edges, a decimated Anny body came apart into pieces that the alignment, the
    guides (no main piece) and the fit each took on their own: fit distance 3.1 -> 15.8 mm."""

    def __init__(self, meshes, welds, markers):
        self.original = meshes
        self.welds = welds  # per mesh: (kept original vertices, welded index of every vertex)
        self.meshes = []
        for (rest, faces), weld in zip(meshes, welds):
            if weld is None:
                self.meshes += [rest, faces]
            else:
                kept, index = weld
                self.meshes += [rest[kept], index[faces]]
        self.asked = markers  # checked, as asked on the meshes as given (None: none)
        self.markers = markers
        if markers is not None:
            m = np.array(markers, dtype=np.int64)
            for col, weld in enumerate(welds):
                if weld is not None:
                    m[:, col] = weld[1][m[:, col]]
            self.markers = m

    @classmethod
    def of(cls, source_rest, source_faces, target_rest, target_faces, markers):
        """The welded pair, or None when neither mesh has coincident vertices (the meshes are
        then used as they are, bit for bit)."""
        src, sf, tgt, tf = _validated(source_rest, source_faces, target_rest, target_faces)
        markers = _checked_markers(markers, len(src), len(tgt))  # on the meshes as given
        welds = []
        for rest in (src, tgt):
            representative = representatives(rest)
            if representative is None:
                welds.append(None)
                continue
            kept = representative == np.arange(len(rest))
            rank = np.cumsum(kept) - 1
            welds.append((np.flatnonzero(kept), rank[representative]))
        if welds == [None, None]:
            return None
        return cls(((src, sf), (tgt, tf)), welds, markers)

    def expand(self, corr: Correspondence) -> Correspondence:
        """``corr`` of the welded meshes, on the meshes as given: each duplicate target vertex
        reads as its representative, each welded source vertex is its representative's (the
        triangles are the same ones, in the same order)."""
        (src, sf), (tgt, tf) = self.original
        source_weld, target_weld = self.welds
        vertex_map, distance, fitted = corr.vertex_map, corr.distance, corr.fitted_source
        if target_weld is not None:
            vertex_map, distance = vertex_map[target_weld[1]], distance[target_weld[1]]
        if source_weld is not None:
            kept, index = source_weld
            columns = sp.csr_matrix((np.ones(len(kept)), (np.arange(len(kept)), kept)),
                                    shape=(len(kept), len(src)))
            vertex_map, fitted = vertex_map @ columns, fitted[index]
        triangle_map = corr._triangle_map
        if triangle_map is None:
            triangle_map = corr._build_triangle_map
        return Correspondence(
            triangle_map, sp.csr_matrix(vertex_map), distance, corr.residual, corr.similarity,
            fitted, corr.alignment_residual, mesh_digest(src, sf), mesh_digest(tgt, tf),
            n_triangles=corr.n_triangles, same_surface=corr.same_surface,
            in_place=corr.in_place, markers=() if self.asked is None else self.asked)


def placed_on_source(source_rest, source_faces, target_rest, target_faces) -> bool:
    """Whether a target of another mesh, given in the source rest's frame, is a part placed on
    the source, to bind in place (a garment, an accessory), rather than another character to fit:
    it lies on the source (on average within ``IN_PLACE_LIMIT`` of the source's size of its
    surface, and at most ``PLACED_OFF`` of its area farther than ``COVERAGE_REACH`` of that size)
    and covers only part of it (more than ``COVERAGE_LIMIT`` of the source's area farther
    than that from the target: the fit refuses such a pair). Another character covers the source
    where it stands on it, and its limbs leave it where it stands turned; a render mesh of the
    source is whole too: all three are for the fit (ask for a render mesh to be bound in place).
    Measured on the Anny bodies: a shirt 2 cm off the body leaves 55% of it uncovered and lies on
    it everywhere; another body at the same place leaves at most 4% of the source uncovered (and
    has up to 8% of its own area off it), turned there by 0.8 rad 25-27% but with 19-31% off."""
    src, sf, tgt, tf = _validated(source_rest, source_faces, target_rest, target_faces)
    diag = float(np.linalg.norm(src.max(axis=0) - src.min(axis=0)))
    if diag <= 0:
        return False
    reach = COVERAGE_REACH * diag
    distance, weights = _sample_distances(tgt, tf, ClosestPoints(src, sf))
    if float(weights @ distance) > IN_PLACE_LIMIT * diag \
            or float(weights[distance > reach].sum()) > PLACED_OFF:
        return False  # not on the source: the common case, a character beside it, ends here
    return _uncovered(src, sf, ClosestPoints(tgt, tf), reach) > COVERAGE_LIMIT


def _bound_in_place(source_rest, source_faces, target_rest, target_faces, markers, progress):
    src, sf, tgt, tf = _validated(source_rest, source_faces, target_rest, target_faces)
    digests = mesh_digest(src, sf), mesh_digest(tgt, tf)
    if markers is not None and len(markers):
        raise CorrespondenceError("markers pair a source fitted onto the target; a target bound "
                                  "in place is not fitted: leave the markers out")
    _check_area("source", src, sf)
    _check_area("target", tgt, tf)
    if progress is not None:
        progress("maps", 0.0)
    tri, bary, _, distance, _ = ClosestPoints(src, sf).query(tgt)
    diag = float(np.linalg.norm(src.max(axis=0) - src.min(axis=0)))
    residual = float(distance.mean()) / diag
    if residual > IN_PLACE_LIMIT:
        raise CorrespondenceError(
            f"the target is not placed on the source: its mean distance from the source's "
            f"surface is {100 * residual:.1f}% of the source's size (limit "
            f"{100 * IN_PLACE_LIMIT:.0f}%); move it onto the source to bind it in place, or fit "
            f"it (another character)")
    if progress is not None:
        progress("done", 1.0)
    penalty = MAP_NORMAL_PENALTY * diag
    return Correspondence(
        _deferred_triangle_map(src, sf, tgt, tf, penalty),
        barycentric_rows(tri, bary, sf, len(src)), distance, residual,
        (1.0, np.eye(3), np.zeros(3)), src, 0.0, *digests, n_triangles=(len(tf), len(sf)),
        in_place=True)


def _correspond(source_rest, source_faces, target_rest, target_faces, markers, progress):
    src, sf, tgt, tf = _validated(source_rest, source_faces, target_rest, target_faces)
    digests = mesh_digest(src, sf), mesh_digest(tgt, tf)  # of the meshes as given
    m = _checked_markers(markers, len(src), len(tgt))
    _check_area("source", src, sf)
    _check_area("target", tgt, tf)

    def stage(name, fraction):
        if progress is not None:
            progress(name, fraction)

    stage("alignment", 0.0)
    diag = float(np.linalg.norm(tgt.max(axis=0) - tgt.min(axis=0)))
    alignment = align(src, sf, tgt, tf, m)
    sim = alignment.similarity
    rt = float(np.sqrt(((tgt - tgt.mean(axis=0)) ** 2).sum(axis=1).mean()))
    # The alignment's residual is relative to the target's RMS radius: restate it on the diagonal.
    align_res = alignment.residual * rt / diag
    if align_res > ALIGNMENT_LIMIT:
        raise CorrespondenceError(
            f"the source and target rest shapes do not overlap after alignment: their mean "
            f"distance is {100 * align_res:.1f}% of the target's size (limit "
            f"{100 * ALIGNMENT_LIMIT:.0f}%); they are probably different kinds of shape")
    # One surface at two resolutions: no fit, which could only slide the source along it.
    same = same_surface.refined(src, sf, tgt, tf, sim)
    if same is not None:
        sim = same
    start = sim(src)
    # The normal tests below presume both meshes wind the same way round: pieces that face the
    # other way (a mesh exported inside out, an inverted eye) are turned over for the fit and the
    # maps only (the maps name vertices and triangles, not corners).
    sf, tf, _, _, target_surface = agreeing_faces(start, sf, tgt, tf)
    stage("fit", 0.1)
    if same is not None:
        fitted = start  # one surface: refined() has already found each covering the other
    else:
        _check_coverage(start, sf, target_surface, tgt, tf, diag)
        guides = _guides(start, sf, tgt, tf, diag) if GUIDE_WEIGHT > 0 else None
        fitted = fit(start, sf, target_surface, tgt, tf, m,
                     progress=lambda f: stage("fit", 0.1 + 0.7 * f), guides=guides).fitted
    stage("maps", 0.8)
    source_surface = ClosestPoints(fitted, sf)
    penalty = MAP_NORMAL_PENALTY * diag
    tri, bary, _, distance, _ = source_surface.query(tgt, vertex_normals(tgt, tf),
                                                     MAP_NORMAL_ANGLE, penalty)
    residual = float(distance.mean()) / diag
    if residual > RESIDUAL_LIMIT:
        raise CorrespondenceError(
            f"the fit of the source onto the target failed: the target is on average "
            f"{100 * residual:.2f}% of its size away from the fitted source (limit "
            f"{100 * RESIDUAL_LIMIT:.1f}%); the shapes differ too much (markers may help)")
    vertex_map = barycentric_rows(tri, bary, sf, len(src))
    stage("done", 1.0)
    return Correspondence(
        _deferred_triangle_map(fitted, sf, tgt, tf, penalty), vertex_map,
        distance, residual, sim.as_tuple(), fitted, align_res, *digests,
        n_triangles=(len(tf), len(sf)), same_surface=same is not None,
        markers=() if m is None else m)


def _deferred_triangle_map(source, sf, tgt, tf, penalty):
    """The triangle map of ``source`` (the fitted or placed source rest) onto the target, built
    when called. Deferred: the default sampling does not read it. It holds the engine's own
    copies of the meshes (a caller changing its arrays afterwards cannot change it), not their
    KD-trees."""
    return lambda: _triangle_map(ClosestPoints(source, sf), sf, ClosestPoints(tgt, tf), tgt, tf,
                                 penalty)


def _sample_distances(points, faces, other: ClosestPoints):
    """(Distances from ``other``, area weights summing to 1) of at most COVERAGE_SAMPLES of the
    surface's (``points``, ``faces``) area-weighted samples (evenly strided)."""
    samples, weights = surface_samples(points, faces)
    step = max(1, len(samples) // COVERAGE_SAMPLES)
    samples, weights = samples[::step], weights[::step]
    return other.query(samples)[3], weights / weights.sum()


def _uncovered(points, faces, other: ClosestPoints, reach) -> float:
    """Share of the surface (``points``, ``faces``) farther than ``reach`` from ``other``."""
    distance, weights = _sample_distances(points, faces, other)
    return float(weights[distance > reach].sum())


def _check_coverage(start, sf, target_surface, tgt, tf, diag):
    """CorrespondenceError unless the aligned source and the target cover each other (module
    constants COVERAGE_*): a garment, an accessory or part of a body is not another character."""
    reach = COVERAGE_REACH * diag
    source_far = _uncovered(start, sf, target_surface, reach)
    target_far = _uncovered(tgt, tf, ClosestPoints(start, sf), reach)
    if max(source_far, target_far) > COVERAGE_LIMIT:
        raise CorrespondenceError(
            f"after the alignment {100 * source_far:.0f}% of the source's surface and "
            f"{100 * target_far:.0f}% of the target's lie farther than "
            f"{100 * COVERAGE_REACH:.0f}% of the target's size from the other mesh (limit "
            f"{100 * COVERAGE_LIMIT:.0f}%): they are not two whole characters of one kind; a "
            f"garment, an accessory or a render mesh already placed on the source can be bound "
            f"in place instead of fitted")


def _guides(start, sf, tgt, tf, diag):
    """Automatic pairs for the fit (``landmarks``): source samples to the target vertices nearest
    in aligned position and geodesic descriptor (``landmarks.guide_pairs``); None without two
    paired extremities."""
    src_geo, tgt_geo = landmarks.Geodesics(start, sf), landmarks.Geodesics(tgt, tf)
    # A mesh of several similar pieces (an unwelded box) has no main piece to measure along:
    # the two meshes could pick different ones.
    if min(src_geo.piece_share, tgt_geo.piece_share) < GUIDE_MAIN_SHARE:
        return None
    tips = landmarks.paired_tips(src_geo, tgt_geo, start, diag)
    if len(tips) < 2:
        return None
    s_desc = landmarks.descriptors(src_geo, tips[:, 0])
    t_desc = landmarks.descriptors(tgt_geo, tips[:, 1])
    samples = np.arange(0, len(start), max(1, -(-len(start) // GUIDE_SAMPLES)))
    s_idx, goals = landmarks.guide_pairs(start, s_desc, tgt, t_desc, GUIDE_LENGTH * diag, samples)
    # A guide corrects a slide along the surface, it does not carry a point across the body.
    near = np.linalg.norm(goals - start[s_idx], axis=1) <= GUIDE_REACH * diag
    s_idx, goals = s_idx[near], goals[near]
    if not len(s_idx):
        return None
    return s_idx, goals, np.full(len(s_idx), GUIDE_WEIGHT / len(s_idx))


def _triangle_map(source_surface: ClosestPoints, sf, target_surface: ClosestPoints, tgt, tf,
                  penalty: float):
    """(Nt, Ns) CSR, rows summing to 1: forward and reverse samples (module docstring)."""
    nt, ns = len(tf), len(sf)
    corners = [tgt[c] for c in corner_indices(tf)]
    rows, cols, vals = [], [], []
    t_normals, t_area = target_surface.normals, target_surface.areas
    samples = FORWARD_SAMPLES if nt <= ns else FORWARD_SAMPLES[:1]
    q = len(samples)
    for b in samples:
        points = b[0] * corners[0] + b[1] * corners[1] + b[2] * corners[2]
        s_tri = source_surface.query(points, t_normals, MAP_NORMAL_ANGLE, penalty)[0]
        rows.append(np.arange(nt))
        cols.append(s_tri)
        # Degenerate target triangles (area 0) still get a row: a tiny weight.
        vals.append(FORWARD_SHARE * np.maximum(t_area, 1e-300) / q)
    t_tri, _, _, d, ok = target_surface.query(source_surface.centroids, source_surface.normals,
                                              MAP_NORMAL_ANGLE, penalty)
    keep = ok & (d <= REVERSE_TRIM * np.median(d)) if len(d) else ok
    rows.append(t_tri[keep])
    cols.append(np.flatnonzero(keep))
    vals.append(source_surface.areas[keep])
    M = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(nt, ns))
    M.sum_duplicates()
    total = np.asarray(M.sum(axis=1)).ravel()
    return (sp.diags(1.0 / total) @ M).tocsr()
