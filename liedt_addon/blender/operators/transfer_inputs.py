# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The inputs every transfer operator reads the same way: source rest, targets (one or several),
method, strength, mask and space, resolved (operator value, else the panel's), checked and read as
arrays. In world space every array here is multiplied by its object's rotation/scale; a target
bound in place is read in the source rest's own frame (its whole placement relative to the source,
translation too: binding where it is depends on it); results are brought back with
:meth:`TransferInputs.to_target_local`."""

import contextlib
import os
from dataclasses import dataclass

import bpy
import numpy as np

from ... import core
from .. import checks, markers, mesh_io, transfer_cache
from ..options import METHODS, resolve
from ..properties import settings as panel_settings


@dataclass
class TransferInputs:
    source_rest: object         # Object
    target: object              # Object
    topology: mesh_io.Topology  # the target's
    source_rest_co: np.ndarray  # (V, 3) float64
    target_rest_co: np.ndarray  # (V, 3) float64
    method: str                 # core method name
    strength: float
    weights: object             # (V,) float64 or None
    joint_aware: bool = True    # the core's adaptive joint weights
    world: bool = False         # arrays in world orientation (objects' rotation/scale applied)
    # The source rest's topology when its mesh differs from the target's (the transfer then goes
    # through a correspondence), None when they share a mesh (the direct path).
    source_topology: object = None
    markers: object = None      # (M, 2) marker vertex pairs (source, target) or None
    # Bound in place (not fitted): (4, 4) target local -> source rest local, else None.
    placement: object = None
    correspondence_file: str = ""  # absolute path, "" for none
    fit: object = None          # the transfer_cache.Fit used, once prepared (different meshes)

    @property
    def cross(self):
        """The target's mesh differs from the source's."""
        return self.source_topology is not None

    @property
    def in_place(self):
        """The target is bound where it is placed on the source, not fitted."""
        return self.placement is not None

    @property
    def source_vertex_count(self):
        return (self.source_topology or self.topology).n_vertices

    def source_space(self, positions, obj=None):
        """Positions of ``obj`` (default: the source rest) in the transfer's space."""
        return _linear(obj or self.source_rest, positions) if self.world else positions

    def target_space(self, positions):
        if self.placement is not None:
            return _affine(self.placement, positions)
        return _linear(self.target, positions) if self.world else positions

    def to_target_local(self, positions):
        if self.placement is not None:
            return _affine(np.linalg.inv(self.placement), positions)
        if not self.world:
            return positions
        inverse = np.linalg.inv(np.array(self.target.matrix_world, np.float64)[:3, :3])
        return positions @ inverse.T

    def prepared(self, progress=None, release_gil=False):
        """The cached core Transfer for this target, method and joint-aware choice (factorised on
        first use, with the core's setup stages reported to ``progress(stage, fraction)``;
        ``release_gil``: see ``transfer_cache.prepared_transfer``)."""
        if self.cross:
            with naming_the_pair(self):
                transfer, fit = transfer_cache.prepared_cross_transfer(
                    self.source_topology, self.source_rest_co, self.topology,
                    self.target_rest_co, self.method, self.joint_aware, self.markers,
                    self.correspondence_file, progress, release_gil, self.in_place)
            if self.fit is None:  # the report tells how this operation got it (fit or reuse)
                self.fit = fit.in_metres(self.metres_per_unit())
            return transfer
        return transfer_cache.prepared_transfer(self.topology, self.target_rest_co, self.method,
                                                self.joint_aware, progress, release_gil)

    def metres_per_unit(self):
        """Metres per unit of the space the rest shapes are given to the engine in (its
        distances' unit): the target's local space, the world's in world space, the source
        rest's local space bound in place; times the scene's Unit Scale."""
        if self.world and not self.in_place:
            scale = 1.0
        else:
            obj = self.source_rest if self.in_place else self.target
            scale = abs(float(np.linalg.det(np.array(obj.matrix_world, np.float64)[:3, :3])))
            scale = scale ** (1.0 / 3.0) if scale > 0 else 1.0
        return scale * bpy.context.scene.unit_settings.scale_length

    def cross_report(self):
        """The INFO line of a transfer through a correspondence (None on a shared mesh)."""
        if not self.cross:
            return None
        if self.fit is None:
            self.prepared()
        return f"'{self.target.name}': {self.fit.report()}"

    def transfer(self, posed, source_rest=None, target_rest=None):
        """Transfer ``posed`` (V, 3) or (P, V, 3) from the source base ``source_rest`` onto the
        target base ``target_rest`` (default: the rest shapes) with the one cached Transfer."""
        return self.prepared()(
            posed, strength=self.strength, weights=self.weights,
            source_rest=self.source_rest_co if source_rest is None else source_rest,
            target_rest=self.target_rest_co if target_rest is None else target_rest)


def _affine(matrix, positions):
    positions = np.asarray(positions, np.float64)
    if np.array_equal(matrix, np.eye(4)):
        return positions  # as read, bit for bit (-0.0 + 0.0 would be +0.0)
    return positions @ matrix[:3, :3].T + matrix[:3, 3]


def _linear(obj, positions):
    linear = np.array(obj.matrix_world, np.float64)[:3, :3]
    return np.asarray(positions, np.float64) @ linear.T


def _shape(positions):
    centred = positions - positions.mean(axis=0)
    return centred / max(float(np.sqrt((centred ** 2).sum(axis=1).mean())), 1e-30)


def use_world_space(space, source, source_co, target, target_co):
    """World space asked for, or ("AUTO") the objects' rotations/scales differ and the two rest
    shapes line up better in world space than in local space (a Y-up import whose object rotation
    undoes its mesh rotation: world; a character merely turned in the scene: local)."""
    if space != "AUTO":
        return _checked_world(space == "WORLD", source, target)
    if np.allclose(np.array(source.matrix_world)[:3, :3], np.array(target.matrix_world)[:3, :3],
                   atol=1e-6):
        return False
    local = _mismatch(_shape(source_co), _shape(target_co))
    world = _mismatch(_shape(_linear(source, source_co)), _shape(_linear(target, target_co)))
    return _checked_world(bool(world < 0.5 * local), source, target)


def _mismatch(a, b):
    """How far two normalised shapes are apart: per vertex on one mesh, else (meshes of other
    vertex counts) the mean distance to the nearest point of the other, both ways."""
    if a.shape == b.shape:
        return float(np.abs(a - b).mean())
    from scipy.spatial import cKDTree

    return float(cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


def _checked_world(world, source, target):
    """``world``, once both objects' matrices are known to be invertible there."""
    if world:
        checks.world_space_invertible(source, "Source")
        checks.world_space_invertible(target, "Target")
    return world


def read_targets(op, settings, several=True):
    """The target objects (``targets`` names, else ``target_collection``, else ``target``; only
    ``target`` when not ``several``), checked as meshes; echoed back to ``op``."""
    if not several:
        targets = [usable_object(op, settings, "target", "Target")]
        op.target = targets[0].name
        return targets
    explicit = op.properties.is_property_set
    if explicit("target") and not (explicit("targets") or explicit("target_collection")):
        names, collection = "", ""  # a script's one target wins over the panel's several
    else:
        names, collection = resolve(op, settings, "targets", "target_collection")
    if names.strip() or collection:
        targets = checks.resolve_targets(names, collection)
    else:
        targets = [usable_object(op, settings, "target", "Target")]
    for target in targets:
        checks.usable_mesh(target, "Target")
    if len(targets) > 1:
        op.targets = ", ".join(t.name for t in targets)
    op.target = targets[0].name
    return targets


def usable_object(op, settings, prop, label):
    """The mesh object named by ``op.<prop>``, else the panel's picker of the same name."""
    obj = checks.resolve_object(getattr(op, prop), getattr(settings, prop, None), label,
                                checks.picker_hint(prop))
    checks.usable_mesh(obj, label)
    return obj


def read_transfer_inputs(op, context, several_targets=True, joint_aware=None):
    """Resolve and check source rest, every target and the shared options: one TransferInputs per
    target (the source is read once), each in its own space. Echoes the values back to ``op``.
    ``joint_aware`` None: the operator's option (else the panel's), the live preview's too (it
    shows what Transfer Pose and Bake write)."""
    settings = panel_settings(context)
    source_rest = usable_object(op, settings, "source_rest", "Source rest")
    targets = read_targets(op, settings, several_targets)
    source_topo = mesh_io.mesh_topology(source_rest.data)
    method, strength, mask, space, mode = resolve(op, settings, "method", "strength",
                                                  "mask_vertex_group", "space", "correspondence")
    if joint_aware is None:
        joint_aware = resolve(op, settings, "joint_aware")
    source_rest_co = checks.checked_rest(source_rest, "Source rest")
    all_inputs = []
    for target in targets:
        checks.distinct(source_rest, "Source rest", target, "target")
        target_topo = mesh_io.mesh_topology(target.data)
        checks.has_faces(target, target_topo)
        target_rest_co = checks.checked_rest(target, "Target")
        world = use_world_space(space, source_rest, source_rest_co, target, target_rest_co)
        inputs = TransferInputs(
            source_rest=source_rest, target=target, topology=target_topo,
            source_rest_co=source_rest_co, target_rest_co=target_rest_co,
            method=METHODS[method], strength=checks.strength(strength),
            weights=checks.mask_weights(target, mask), joint_aware=bool(joint_aware), world=world)
        inputs.source_rest_co = inputs.source_space(source_rest_co)
        inputs.target_rest_co = inputs.target_space(target_rest_co)
        set_source_mesh(inputs, source_topo, getattr(op, "correspondence_file", ""), mode)
        all_inputs.append(inputs)
    correspondence_files_distinct(all_inputs)
    op.source_rest = source_rest.name
    return all_inputs


@contextlib.contextmanager
def naming_the_pair(inputs):
    """A correspondence the engine cannot fit is reported with the objects it was asked for (with
    several targets the engine's own message would not say which)."""
    try:
        yield
    except core.CorrespondenceError as err:
        raise checks.InputError(f"No correspondence from source rest '{inputs.source_rest.name}' "
                                f"onto target '{inputs.target.name}' (another mesh): "
                                f"{err}") from None


def set_source_mesh(inputs, source_topology, correspondence_file="", correspondence="FIT"):
    """Record the source rest's mesh on ``inputs``: nothing more when it is the target's (the
    direct path), else its topology, the marker pairs (none when bound in place: nothing is
    fitted) and the correspondence file (``{target}`` filled in, made absolute) for the transfer
    through a correspondence. ``correspondence``: "FIT", "IN_PLACE" or "AUTO" (bound in place
    when it is placed on the source, ``placed_on_source``). The source must have faces; marker
    groups must pair up."""
    checks.has_faces(inputs.source_rest, source_topology, "Source rest")
    if mesh_io.same_mesh(inputs.topology, source_topology):
        return
    inputs.source_topology = source_topology
    pairs = None if correspondence == "IN_PLACE" else \
        markers.marker_pairs(inputs.source_rest, inputs.target)
    if correspondence == "AUTO":
        # Marker groups ask for the fit (they pair a fitted source).
        correspondence = "FIT" if pairs is not None or not placed_on_source(inputs) \
            else "IN_PLACE"
    if correspondence == "IN_PLACE":
        # Where the target is placed on the source is the binding: the target rest in the
        # source rest's frame, whatever the two objects' origins, rotations and scales.
        for obj, label in ((inputs.source_rest, "Source"), (inputs.target, "Target")):
            checks.world_space_invertible(obj, label, "fix its scale to bind in place")
        inputs.world = False
        inputs.placement = placement(inputs.source_rest, inputs.target)
        inputs.source_rest_co = mesh_io.rest_positions(inputs.source_rest).astype(np.float64)
        inputs.target_rest_co = inputs.target_space(
            mesh_io.rest_positions(inputs.target).astype(np.float64))
    else:
        inputs.markers = pairs
    if correspondence_file:
        setting = correspondence_file.replace("{target}", bpy.path.clean_name(inputs.target.name))
        inputs.correspondence_file = correspondence_path(setting)


def placed_on_source(inputs):
    """Correspondence Auto: whether the target (of another mesh) is a part placed on the source
    (a garment, an accessory: ``core.placed_on_source``), to bind in place; else it is fitted as
    another character. A placement that cannot be undone (a zero scale, which binding in place
    refuses) asks for the fit too."""
    source, target = inputs.source_rest, inputs.target
    try:
        for obj in (source, target):
            checks.world_space_invertible(obj, "")
    except checks.InputError:
        return False
    source_co = mesh_io.rest_positions(source).astype(np.float64)
    target_co = _affine(placement(source, target),
                        mesh_io.rest_positions(target).astype(np.float64))
    return core.placed_on_source(source_co, mesh_io.triangulate(inputs.source_topology, source_co),
                                 target_co, mesh_io.triangulate(inputs.topology, target_co))


def placement(source, target):
    """(4, 4) the target's local coordinates -> the source's: where it is placed on it (exactly
    the identity for objects placed alike: inv(M) M rounds, and the positions then would too)."""
    source_matrix = np.array(source.matrix_world, np.float64)
    target_matrix = np.array(target.matrix_world, np.float64)
    if np.array_equal(source_matrix, target_matrix):
        return np.eye(4)
    return np.linalg.inv(source_matrix) @ target_matrix


def correspondence_path(setting):
    """The absolute path of a correspondence file setting ('//' = next to the .blend file)."""
    if setting.startswith("//") and not bpy.data.filepath:
        raise checks.InputError(f"Correspondence file '{setting}' is relative to the .blend "
                                "file, which is not saved yet: save it or give an absolute path")
    path = os.path.normpath(bpy.path.abspath(setting))
    if not path.endswith(".npz"):  # the engine writes .npz files
        path += ".npz"
    if os.path.isdir(path):
        raise checks.InputError(f"Correspondence file {path} is a folder: give a file name")
    if not os.path.isdir(os.path.dirname(path)):
        raise checks.InputError(f"Correspondence file {path}: folder "
                                f"{os.path.dirname(path)} does not exist")
    return path


def correspondence_files_distinct(all_inputs):
    """Two targets of other meshes cannot share one correspondence file."""
    checks.cache_paths_distinct([(i.target.name, i.correspondence_file) for i in all_inputs
                                 if i.correspondence_file], "correspondence file")
