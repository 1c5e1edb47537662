# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Transfer Shape Keys: the source's shape keys onto one or several targets, keeping names, slider
ranges and relative keys (see ``shape_key_plan``), with their drivers and key action
(see ``drivers``)."""

import bpy
import numpy as np

from .. import checks, drivers, mesh_io
from ..checks import InputError
from ..options import TRANSFER_OPTIONS, operator_options, resolve
from ..progress import Progress
from ..properties import settings as panel_settings
from . import output
from .shape_key_plan import groups, plan_jobs
from .transfer_inputs import read_transfer_inputs

# Keys solved per core call: large enough to amortise the call, small enough for useful progress.
SHAPE_KEY_BATCH = 32


@operator_options("source_rest", *TRANSFER_OPTIONS, "overwrite", "name_filter", "key_animation")
class LIEDT_OT_transfer_shape_keys(checks.SceneOperator, bpy.types.Operator):
    """Transfer the source's shape keys onto the target, keeping names, ranges and relative keys"""

    bl_idname = "liedt.transfer_shape_keys"
    bl_label = "Transfer Shape Keys"

    @checks.cancels_on_input_error
    def execute(self, context):
        all_inputs = read_transfer_inputs(self, context)
        pattern, overwrite, key_animation = resolve(self, panel_settings(context), "name_filter",
                                                    "overwrite", "key_animation")
        plans = []
        for inputs in all_inputs:  # every target checked before any is solved
            source, target = inputs.source_rest, inputs.target
            checks.editable(target, "Target")
            checks.mesh_not_shared(target, [(source, "Source")])
            drivers.check_share(source, target, key_animation)
            plans.append((inputs, plan_jobs(source, target, pattern or "*", bool(overwrite))))
        checks.meshes_not_shared([inputs.target for inputs in all_inputs])
        self.name_filter = pattern or "*"
        if len(plans) > 1 and not overwrite:
            for inputs, jobs in plans:
                _no_clash(inputs.target, jobs)

        n_chunks = sum(-(-len(group) // SHAPE_KEY_BATCH) for _, jobs in plans
                       for group in groups(jobs))
        with Progress(context, n_chunks + 1, "transfer shape keys") as progress:
            solved = []
            done = 0
            for inputs, jobs in plans:
                inputs.prepared(progress.stage)
                results, done = _solve(inputs, jobs, progress, done)
                solved.append(results)
            reports = [_write(inputs, jobs, results, key_animation)
                       for (inputs, jobs), results in zip(plans, solved)]
            progress.update(n_chunks + 1, "written")
        for (inputs, jobs), (written, warnings, carried) in zip(plans, reports):
            cost = checks.joint_aware_cost_warning(inputs, len(jobs))
            for warning in warnings + ([cost] if cost else []):
                self.report({"WARNING"}, warning)
            renamed = [f"'{src}' as '{dst}'" for src, dst in written if src != dst]
            message = f"Transferred {len(written)} shape keys onto '{inputs.target.name}'"
            if renamed:
                message += " (renamed: " + ", ".join(renamed) + ")"
            self.report({"INFO"}, f"{message}; {carried}")
            cross = inputs.cross_report()
            if cross:
                self.report({"INFO"}, cross)
        return {"FINISHED"}


def _no_clash(target, jobs):
    """Several targets get the same key names, as Bake Animation's do: a key name one of them
    already has is refused (Overwrite replaces it), not renamed on that target alone. One target
    takes a clashing key renamed, as Blender names a new key (the report says so)."""
    keys = target.data.shape_keys
    clashes = [] if keys is None else [job.source_key.name for job in jobs
                                       if job.source_key.name in keys.key_blocks]
    if clashes:
        raise InputError(f"'{target.name}' already has shape key '{clashes[0]}' "
                         f"({len(clashes)} clash in total): enable Overwrite to replace them, or "
                         "transfer onto it alone to add them renamed")


def _solve(inputs, jobs, progress, done=0):
    results = {}
    for group in groups(jobs):
        first = group[0]
        source_base = inputs.source_space(
            mesh_io.read_shape_key(first.base_source).astype(np.float64))
        if first.base_target is None:
            target_base = inputs.target_rest_co
        elif isinstance(first.base_target, str):
            target_base = results[first.base_target]
        else:
            target_base = inputs.target_space(
                mesh_io.read_shape_key(first.base_target).astype(np.float64))
        for start in range(0, len(group), SHAPE_KEY_BATCH):
            chunk = group[start:start + SHAPE_KEY_BATCH]
            posed = np.stack([mesh_io.read_shape_key(job.source_key) for job in chunk])
            solved = inputs.transfer(inputs.source_space(posed.astype(np.float64)), source_base,
                                     target_base)
            for job, x in zip(chunk, solved):
                results[job.source_key.name] = x
            done += 1
            progress.update(done, f"{len(results)}/{len(jobs)} keys")
    return results, done


def _write(inputs, jobs, results, key_animation):
    """Write the solved keys (in the transfer's space) and carry their animation; returns
    (written name pairs, warnings, the carried-animation text)."""
    target = inputs.target
    output.ensure_basis(target)
    target_keys = target.data.shape_keys
    created = {}
    warnings = []
    for job in jobs:  # source order, so the target keeps the source's key order
        src = job.source_key
        tk = job.replace if job.replace is not None else output.add_shape_key(target, src.name)
        mesh_io.write_shape_key(tk, inputs.to_target_local(results[src.name]))
        # Slider limits clamp each other and the value: widen, then set max, min, value.
        tk.slider_min = -10.0
        tk.slider_max = src.slider_max
        tk.slider_min = src.slider_min
        tk.value = src.value
        tk.mute = src.mute
        tk.interpolation = src.interpolation
        tk.vertex_group = src.vertex_group
        if src.vertex_group and src.vertex_group not in target.vertex_groups:
            warnings.append(f"Shape key '{tk.name}' uses vertex group '{src.vertex_group}', "
                            f"which target '{target.name}' does not have")
        created[src.name] = tk
    for job in jobs:
        tk = created[job.source_key.name]
        if job.base_target is None:
            tk.relative_key = target_keys.reference_key
        elif isinstance(job.base_target, str):
            tk.relative_key = created[job.base_target]
        else:
            tk.relative_key = job.base_target
    names = {job.source_key.name: created[job.source_key.name].name for job in jobs}
    carried, not_carried = drivers.carry_key_animation(inputs.source_rest, target, names,
                                                       key_animation)
    info, warning = checks.key_animation_report(carried, not_carried)
    if warning:
        warnings.append(warning)
    return list(names.items()), warnings, info
