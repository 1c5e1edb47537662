"""Relative orientation of two aligned meshes: which pieces to turn over so their normals agree.

The correspondence compares normals (a closest point whose surface faces the other way is passed
over, so that the front of a thin part is not matched to its back). That test presumes both meshes
wind their triangles the same way round; an imported mesh often does not (a whole character with
inverted normals, or one inverted piece such as an eye). Measured on the Anny bodies, a target
whose faces were all reversed raised the low-res -> low-res error of a pose from 16.2 to 28.1 mm.
So before fitting, each connected piece of either mesh is turned over when the surface it meets
mostly faces the other way: an area-weighted vote of the normal agreement of each triangle's
centroid with its closest triangle of the other mesh, among the pairs nearer than ``VOTE_TRIM``
times the median distance. A piece whose vote is undecided (less than ``VOTE_MARGIN`` either way:
pieces inside others, as eyes under the eyelids, meet surfaces facing both ways) follows its mesh's
largest decided piece.

Only the winding used for the correspondence changes: the maps name vertices and triangles, not
corners, so they serve the meshes as given.
"""

from __future__ import annotations

import numpy as np

from .closest_point import ClosestPoints
from .placement import mesh_components
from .seams import representatives

VOTE_TRIM = 4.0
VOTE_MARGIN = 0.2
# Triangles of a piece that vote at most (evenly spread over its triangles): a mean cosine of
# that many is within a few hundredths of the whole piece's, far inside the margin, and a 27k-
# triangle body votes in a tenth of the time.
VOTE_SAMPLES = 2000


def pieces(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(N,) connected-piece label of every triangle (pieces joined by shared vertices; 0 the
    largest), from :func:`.placement.mesh_components`."""
    components, _ = mesh_components(faces, np.ones(len(faces), dtype=bool), n_vertices)
    label = np.zeros(n_vertices, dtype=np.intp)
    for k, vertices in enumerate(components):
        label[vertices] = k
    return label[faces[:, 0]]


def _voters(labels: np.ndarray, n_pieces: int) -> np.ndarray:
    """Indices of the triangles that vote: every one of a piece of at most ``VOTE_SAMPLES``,
    every k-th of a larger one."""
    order = np.argsort(labels, kind="stable")
    counts = np.bincount(labels, minlength=n_pieces)
    rank = np.arange(len(labels)) - np.repeat(np.cumsum(counts) - counts, counts)
    stride = np.repeat(np.maximum(1, -(-counts // VOTE_SAMPLES)), counts)
    return np.sort(order[rank % stride == 0])


def _votes(surface: ClosestPoints, labels: np.ndarray, other: ClosestPoints) -> np.ndarray:
    """Per piece of ``surface``: the area-weighted mean agreement (cosine) of its voting
    triangles' normals with the closest triangles' of ``other``, over the near pairs (0 without
    any)."""
    n_pieces = int(labels.max()) + 1 if len(labels) else 0
    voters = _voters(labels, n_pieces)
    tri, _, _, distance, _ = other.query(surface.centroids[voters])
    cosine = np.einsum("ij,ij->i", surface.normals[voters], other.normals[tri])
    near = distance <= VOTE_TRIM * max(float(np.median(distance)), 1e-30)
    weight = surface.areas[voters] * near
    total = np.bincount(labels[voters], weights=weight, minlength=n_pieces)
    agreement = np.bincount(labels[voters], weights=weight * cosine, minlength=n_pieces)
    return np.divide(agreement, total, out=np.zeros(n_pieces), where=total > 0)


def _flips(surface: ClosestPoints, labels: np.ndarray, other: ClosestPoints) -> np.ndarray:
    """Per piece: turn it over. Decided by its vote; an undecided piece (pieces inside others,
    such as eyes under the eyelids, meet surfaces facing both ways) follows the largest decided
    piece of its mesh, since a mesh exported inside out is inside out throughout."""
    votes = _votes(surface, labels, other)
    flip = votes < -VOTE_MARGIN
    decided = np.abs(votes) >= VOTE_MARGIN
    if decided.any() and not decided.all():
        area = np.bincount(labels, weights=surface.areas, minlength=len(votes))
        largest = np.flatnonzero(decided)[np.argmax(area[decided])]
        flip[~decided] = flip[largest]
    return flip


def _turned(faces: np.ndarray, labels: np.ndarray, flip: np.ndarray) -> np.ndarray:
    out = faces.copy()
    rows = flip[labels]
    out[rows] = out[rows][:, [0, 2, 1]]
    return out


def outward_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``faces`` with every piece whose signed volume is negative (wound inside out) turned over,
    so that its normals point out (a copy; the input when nothing turns). The signed volume is
    that of a closed piece; for an open one (a garment) it is that of the surface closed through
    the origin, which is still the side its normals mostly face for a shell around its centre.
    A mesh split at seams (coincident vertices) is one piece across them: its small split pieces,
    open, could not tell their side alone (456 of the low-res body's 2,454 triangles split at its
    sharp edges turned inside out)."""
    representative = representatives(vertices)
    joined = faces if representative is None else representative[faces]
    labels = pieces(joined, len(vertices))
    a, b, c = (vertices[faces[:, i]] - vertices.mean(axis=0) for i in range(3))
    volume = np.bincount(labels, weights=np.einsum("ij,ij->i", a, np.cross(b, c)),
                         minlength=int(labels.max()) + 1 if len(labels) else 0)
    flip = volume < 0
    return _turned(faces, labels, flip) if flip.any() else faces


def agreeing_faces(source_vertices, source_faces, target_vertices, target_faces):
    """(source faces, target faces, source pieces turned, target pieces turned, the target's
    ClosestPoints with those faces): both meshes' faces with every piece that faces the other way
    turned over (copies; the inputs when nothing turns). The target first, against the source as
    given; then the source against that target, so that only the relative orientation matters.
    The vertices must already be aligned."""
    source = ClosestPoints(source_vertices, source_faces)
    target = ClosestPoints(target_vertices, target_faces)
    target_labels = pieces(target_faces, len(target_vertices))
    flip_target = _flips(target, target_labels, source)
    if flip_target.any():
        target_faces = _turned(target_faces, target_labels, flip_target)
        target = ClosestPoints(target_vertices, target_faces)
    source_labels = pieces(source_faces, len(source_vertices))
    flip_source = _flips(source, source_labels, target)
    if flip_source.any():
        source_faces = _turned(source_faces, source_labels, flip_source)
    return source_faces, target_faces, int(flip_source.sum()), int(flip_target.sum()), target
