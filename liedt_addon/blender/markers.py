# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Correspondence markers: vertex groups of the same name on the source rest and on a target of
another mesh, each pairing one source vertex with one target vertex for the fit. A group is a
marker when its name starts with ``options.MARKER_PREFIX``; its vertex is the group's single
vertex, or the one of its vertices nearest to the weighted centroid of the group."""

import numpy as np

from . import mesh_io
from .checks import InputError
from .options import MARKER_PREFIX


def _marker_names(obj):
    return {group.name for group in obj.vertex_groups if group.name.startswith(MARKER_PREFIX)}


def marker_vertex(obj, group_name, label):
    """Index of the vertex that stands for the marker group ``group_name`` of ``obj``."""
    weights = mesh_io.vertex_group_weights(obj, group_name)
    members = np.flatnonzero(weights > 0.0)
    if members.size == 0:
        raise InputError(f"Marker vertex group '{group_name}' of {label} '{obj.name}' has no "
                         "vertex with a weight above 0")
    if members.size == 1:
        return int(members[0])
    positions = mesh_io.rest_positions(obj).astype(np.float64)[members]
    centroid = (weights[members, None] * positions).sum(axis=0) / weights[members].sum()
    return int(members[np.argmin(((positions - centroid) ** 2).sum(axis=1))])


def marker_pairs(source, target):
    """(M, 2) int64 (source vertex, target vertex) of every marker group, sorted by name; None
    without marker groups. A marker group on one side only is an InputError."""
    on_source, on_target = _marker_names(source), _marker_names(target)
    for name in sorted(on_source ^ on_target):
        have, lack = ((f"source rest '{source.name}'", f"target '{target.name}'")
                      if name in on_source else
                      (f"target '{target.name}'", f"source rest '{source.name}'"))
        raise InputError(f"Marker vertex group '{name}' is on {have} but not on {lack}: add it "
                         f"there or rename it (groups named '{MARKER_PREFIX}...' pair the two "
                         "meshes)")
    if not on_source:
        return None
    return np.array([(marker_vertex(source, name, "source rest"),
                      marker_vertex(target, name, "target")) for name in sorted(on_source)],
                    dtype=np.int64)
