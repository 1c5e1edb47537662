"""Transfer Pose: the source's pose (an object or a shape key) onto the target, as a new object or
a new shape key. Everything is checked and computed before anything is created."""

from dataclasses import dataclass

import bpy
import numpy as np

from .. import checks, mesh_io
from ..checks import InputError
from ..options import operator_options, resolve
from ..progress import Progress
from ..properties import settings as panel_settings
from . import output
from .transfer_inputs import TransferInputs, read_transfer_inputs, usable_object


@dataclass
class PosePlan:
    inputs: TransferInputs
    pose_co: np.ndarray
    output: str
    name: str
    replace: object = None      # existing object or shape key to overwrite
    pose_object: object = None  # the source pose object (None for a shape key)


@operator_options("source_rest", "source_pose", "source_shape_key", "target", "method", "strength",
                  "mask_vertex_group", "use_modifiers", "pose_output", "output_name", "overwrite")
class LIEDT_OT_transfer_pose(checks.SceneOperator, bpy.types.Operator):
    """Transfer the source's pose onto the target, as a new object or a new shape key"""

    bl_idname = "liedt.transfer_pose"
    bl_label = "Transfer Pose"

    @checks.cancels_on_input_error
    def execute(self, context):
        plan = self._plan(context)
        with Progress(context, 2, "transfer pose") as progress:
            plan.inputs.prepared(progress.stage)
            progress.update(1, "prepared")
            result = plan.inputs.transfer(plan.pose_co)
            created = self._write(context, plan, result)
            progress.update(2, "written")
        self.report({"INFO"}, f"Transferred pose onto '{plan.inputs.target.name}': {created}")
        return {"FINISHED"}

    def _source_key_name(self, settings):
        key_name = self.source_shape_key
        if key_name and self.source_pose:
            raise InputError("Give either source_pose or source_shape_key, not both")
        if not key_name and not self.source_pose and settings.source_pose_type == "SHAPE_KEY":
            key_name = settings.source_shape_key
            if not key_name:
                raise InputError("Source shape key is not set: pick a shape key of the source "
                                 "rest object in the Liedt panel")
        return key_name

    def _plan(self, context):
        settings = panel_settings(context)
        inputs = read_transfer_inputs(self, context)
        source_rest, target = inputs.source_rest, inputs.target
        key_name = self._source_key_name(settings)
        use_modifiers = bool(resolve(self, settings, "use_modifiers"))
        pose_obj = None
        if key_name:
            pose_co, pose_label = _shape_key_pose(source_rest, key_name)
            self.source_shape_key = pose_label
        else:
            pose_obj = usable_object(self, settings, "source_pose", "Source pose")
            checks.distinct(pose_obj, "Source pose", target, "target")
            if pose_obj == source_rest and not use_modifiers:
                raise InputError(
                    f"Source rest and source pose are the same object '{source_rest.name}': "
                    "use one of its shape keys as the pose, or enable Use Modifiers to use its "
                    "deformed state")
            if use_modifiers:
                pose_co, pose_topo = mesh_io.evaluated_mesh_data(
                    pose_obj, context.evaluated_depsgraph_get())
                label = "evaluated source pose"
            else:
                pose_co = mesh_io.read_positions(pose_obj.data)
                pose_topo, label = mesh_io.mesh_topology(pose_obj.data), "source pose"
            checks.same_topology(target, inputs.topology, "target", pose_obj, pose_topo, label)
            pose_label = self.source_pose = pose_obj.name

        kind, name, overwrite = resolve(self, settings, "output", "output_name", "overwrite")
        plan = PosePlan(inputs, pose_co.astype(np.float64), kind, name, pose_object=pose_obj)
        if kind == "NEW_OBJECT":
            _plan_new_object(plan, name, bool(overwrite), pose_label)
        else:
            checks.mesh_not_shared(target, [(source_rest, "Source rest"),
                                            (pose_obj, "Source pose")])
            _plan_shape_key(plan, name, bool(overwrite), pose_label)
        return plan

    @staticmethod
    def _write(context, plan, result):
        target = plan.inputs.target
        if plan.output == "SHAPE_KEY":
            if plan.replace is not None:
                key_block = plan.replace
            else:
                output.ensure_basis(target)
                key_block = output.add_shape_key(target, plan.name)
            mesh_io.write_shape_key(key_block, result)
            return f"shape key '{key_block.name}'"
        new_obj = output.posed_copy(context, target, result, plan.name, plan.replace)
        return f"new object '{new_obj.name}'"


def _shape_key_pose(source_rest, key_name):
    """Positions of the source rest's shape key ``key_name`` alone at 1, and its name."""
    keys = source_rest.data.shape_keys
    key_block = None if keys is None else keys.key_blocks.get(key_name)
    if key_block is None:
        raise InputError(f"Source rest '{source_rest.name}' has no shape key '{key_name}'")
    pose_co = mesh_io.read_shape_key(key_block)
    relative = key_block.relative_key
    if relative is not None and relative != keys.reference_key and relative != key_block:
        # What Blender shows with this key alone at 1: the reference plus the key's own offset
        # from its relative key.
        pose_co = (mesh_io.rest_positions(source_rest) + pose_co
                   - mesh_io.read_shape_key(relative))
    return pose_co, key_block.name


def _plan_new_object(plan, explicit_name, overwrite, pose_label):
    target = plan.inputs.target
    if not explicit_name:
        plan.name = f"{target.name}_{pose_label}"  # Blender appends .001 if taken
        return
    existing = bpy.data.objects.get(explicit_name)
    if existing is None:
        return
    if not overwrite:
        raise InputError(f"An object named '{explicit_name}' already exists: choose another "
                         "output name or enable Overwrite")
    if existing in (target, plan.inputs.source_rest, plan.pose_object):
        raise InputError(f"Output name '{explicit_name}' is one of the input objects")
    if existing.type != "MESH":
        raise InputError(f"Output name '{explicit_name}' belongs to a {existing.type.lower()}"
                         " object, which Overwrite does not replace")
    checks.editable(existing, "Output object")
    plan.replace = existing


def _plan_shape_key(plan, explicit_name, overwrite, pose_label):
    target = plan.inputs.target
    checks.editable(target, "Target")
    name = plan.name = explicit_name or pose_label
    keys = target.data.shape_keys
    existing = None if keys is None else keys.key_blocks.get(name)
    if existing is None:
        return
    if not explicit_name and not overwrite:
        return  # derived name: Blender makes it unique
    if existing == keys.reference_key:
        raise InputError(f"Output name '{name}' is the reference shape key of "
                         f"'{target.name}'; it cannot be replaced")
    if not overwrite:
        raise InputError(f"Target '{target.name}' already has a shape key '{name}': choose "
                         "another output name or enable Overwrite")
    plan.replace = existing
