"""The inputs every transfer operator reads the same way: source rest, target, method, strength and
mask, resolved (operator value, else the panel's), checked and read as arrays."""

from dataclasses import dataclass

import numpy as np

from .. import checks, mesh_io, transfer_cache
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

    def prepared(self, progress=None):
        """The cached core Transfer for this target and method (factorised on first use, with the
        core's setup stages reported to ``progress(stage, fraction)``)."""
        return transfer_cache.prepared_transfer(self.topology, self.target_rest_co, self.method,
                                                progress)

    def transfer(self, posed, source_rest=None, target_rest=None):
        """Transfer ``posed`` (V, 3) or (P, V, 3) from the source base ``source_rest`` onto the
        target base ``target_rest`` (default: the rest shapes) with the one cached Transfer."""
        return self.prepared()(
            posed, strength=self.strength, weights=self.weights,
            source_rest=self.source_rest_co if source_rest is None else source_rest,
            target_rest=self.target_rest_co if target_rest is None else target_rest)


def usable_object(op, settings, prop, label):
    """The mesh object named by ``op.<prop>``, else the panel's picker of the same name."""
    obj = checks.resolve_object(getattr(op, prop), getattr(settings, prop, None), label,
                                checks.picker_hint(prop))
    checks.usable_mesh(obj, label)
    return obj


def read_transfer_inputs(op, context):
    """Resolve and check source rest, target and the shared options; echoes them back to ``op``."""
    settings = panel_settings(context)
    source_rest = usable_object(op, settings, "source_rest", "Source rest")
    target = usable_object(op, settings, "target", "Target")
    checks.distinct(source_rest, "Source rest", target, "target")
    target_topo = mesh_io.mesh_topology(target.data)
    checks.has_faces(target, target_topo)
    checks.same_topology(target, target_topo, "target", source_rest,
                         mesh_io.mesh_topology(source_rest.data), "source rest")
    method, strength, mask = resolve(op, settings, "method", "strength", "mask_vertex_group")
    weights = checks.mask_weights(target, mask)
    op.source_rest, op.target = source_rest.name, target.name
    return TransferInputs(
        source_rest=source_rest, target=target, topology=target_topo,
        source_rest_co=mesh_io.rest_positions(source_rest).astype(np.float64),
        target_rest_co=mesh_io.rest_positions(target).astype(np.float64),
        method=METHODS[method], strength=float(strength), weights=weights)
