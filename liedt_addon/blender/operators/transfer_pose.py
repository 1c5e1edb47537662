# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Transfer Pose: the source's pose (an object or a shape key) onto one or several targets, as new
objects or new shape keys. Everything is checked and computed before anything is created."""

from dataclasses import dataclass

import bpy
import numpy as np

from .. import checks, mesh_io, transfer_cache
from ..checks import InputError
from ..options import TRANSFER_OPTIONS, operator_options, resolve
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
    keep_keys: bool = False     # new object: keep the target's own shape keys


@operator_options("source_rest", "source_pose", "source_shape_key", *TRANSFER_OPTIONS,
                  "use_modifiers", "pose_output", "output_name", "overwrite",
                  "keep_target_shape_keys")
class LIEDT_OT_transfer_pose(checks.SceneOperator, bpy.types.Operator):
    """Transfer the source's pose onto the target, as a new object or a new shape key"""

    bl_idname = "liedt.transfer_pose"
    bl_label = "Transfer Pose"

    @checks.cancels_on_input_error
    def execute(self, context):
        plans, warnings = self._plan(context)
        with Progress(context, 2 * len(plans), "transfer pose") as progress:
            results = []
            for i, plan in enumerate(plans):  # everything solved before anything is written
                plan.inputs.prepared(progress.stage)
                progress.update(2 * i + 1, "prepared")
                results.append(plan.inputs.to_target_local(plan.inputs.transfer(
                    plan.inputs.source_space(plan.pose_co, plan.pose_object))))
            created = []
            for i, (plan, result) in enumerate(zip(plans, results)):
                created.append(self._write(context, plan, result, warnings))
                progress.update(2 * i + 2, "written")
                cost = checks.joint_aware_cost_warning(plan.inputs, 1)
                if cost:
                    warnings.append(cost)
        for warning in warnings:
            self.report({"WARNING"}, warning)
        for plan in plans:
            cross = plan.inputs.cross_report()
            if cross:
                self.report({"INFO"}, cross)
        targets = ", ".join(f"'{plan.inputs.target.name}'" for plan in plans)
        self.report({"INFO"}, f"Transferred pose onto {targets}: {', '.join(created)}")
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
        """One PosePlan per target, and the warnings to report."""
        settings = panel_settings(context)
        key_name = self._source_key_name(settings)
        all_inputs = read_transfer_inputs(self, context)
        pose_obj = None if key_name else usable_object(self, settings, "source_pose",
                                                       "Source pose")
        source_rest = all_inputs[0].source_rest
        use_modifiers = bool(resolve(self, settings, "use_modifiers"))
        kind, name, overwrite, keep_keys = resolve(self, settings, "output", "output_name",
                                                   "overwrite", "keep_target_shape_keys")
        if key_name:
            pose_co, pose_label = _shape_key_pose(source_rest, key_name)
            self.source_shape_key = pose_label
        else:
            for inputs in all_inputs:
                checks.distinct(pose_obj, "Source pose", inputs.target, "target")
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
            checks.same_topology(source_rest, mesh_io.mesh_topology(source_rest.data),
                                 "source rest", pose_obj, pose_topo, label)
            pose_label = self.source_pose = pose_obj.name
        warnings = []
        rest_co = mesh_io.rest_positions(source_rest)
        if np.array_equal(np.asarray(pose_co, np.float32), rest_co):
            has_modifiers = pose_obj is not None and any(
                m.show_viewport for m in pose_obj.modifiers)
            warnings.append(checks.nothing_to_transfer_warning(
                pose_label, source_rest.name, use_modifiers, has_modifiers))

        plans = []
        several = len(all_inputs) > 1
        for inputs in all_inputs:
            plan = PosePlan(inputs, pose_co.astype(np.float64), kind, name,
                            pose_object=pose_obj, keep_keys=bool(keep_keys))
            if kind == "NEW_OBJECT":
                # Several targets: each new object is named after its target.
                explicit = plan.name = f"{inputs.target.name}_{name}" if several and name else name
                _plan_new_object(plan, explicit, bool(overwrite), pose_label)
            else:
                checks.mesh_not_shared(inputs.target, [(source_rest, "Source rest"),
                                                       (pose_obj, "Source pose")])
                _plan_shape_key(plan, name, bool(overwrite), pose_label)
            plans.append(plan)
        if kind != "NEW_OBJECT":
            checks.meshes_not_shared([plan.inputs.target for plan in plans])
        return plans, warnings

    @staticmethod
    def _write(context, plan, result, warnings):
        target = plan.inputs.target
        if plan.output == "SHAPE_KEY":
            if plan.replace is not None:
                key_block = plan.replace
            else:
                output.ensure_basis(target)
                key_block = output.add_shape_key(target, plan.name)
            mesh_io.write_shape_key(key_block, result)
            return f"shape key '{key_block.name}' on '{target.name}'"
        keys = _target_keys_on_pose(plan, result) if plan.keep_keys else None
        new_obj = output.posed_copy(context, target, result, plan.name, plan.replace,
                                    keep_shape_keys=keys)
        warning = checks.double_deform_warning(new_obj, target)
        if warning:
            warnings.append(warning)
        return f"new object '{new_obj.name}'"


def _target_keys_on_pose(plan, result):
    """The target's own shape keys transferred onto the posed result (each key's deformation of
    the target rest carried onto the new pose), as {name: (V, 3)} in target local space."""
    keys = plan.inputs.target.data.shape_keys
    if keys is None or len(keys.key_blocks) < 2:
        return None
    inputs = plan.inputs
    own = [kb for kb in keys.key_blocks if kb != keys.reference_key]
    rest = mesh_io.rest_positions(inputs.target).astype(np.float64)
    shapes = np.stack([mesh_io.read_shape_key(kb) for kb in own]).astype(np.float64)
    posed = np.asarray(result, np.float64)
    transfer = transfer_cache.prepared_transfer(inputs.topology, posed, inputs.method,
                                                inputs.joint_aware)
    moved = transfer(shapes, source_rest=rest, target_rest=posed)
    return {kb.name: x for kb, x in zip(own, moved)}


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
        raise InputError(f"Output name '{explicit_name}' belongs to "
                         f"{checks.with_article(existing.type.lower())}"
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
