"""Operators: transfer a pose, transfer shape keys, fill the pickers from the selection, swap sources.

Every transfer operator takes the objects by name (empty: the panel's pickers) and every panel option
as its own property, so ``blender --background`` scripts need no UI state. An option that a caller
did not set falls back to the panel's value. Everything is validated and computed before anything is
created, so a bad input cancels with ``bpy.data`` untouched.
"""

import fnmatch
from dataclasses import dataclass

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from .. import core
from . import mesh_io
from .properties import (
    METHOD_ITEMS,
    METHODS,
    OUTPUT_ITEMS,
    STRENGTH_MAX,
    STRENGTH_MIN,
)

# Keys solved per core call: large enough to amortise the call, small enough for useful progress.
SHAPE_KEY_BATCH = 32


# The Mesh Cache modifier the bake adds (operators_bake.MODIFIER_NAME; defined here to keep the
# import one-way: operators_bake imports this module).
BAKE_MODIFIER_NAME = "liedt Mesh Cache"

class InputProblem(Exception):
    """Bad input found before any change; the message is reported to the user verbatim."""


# -- progress ----------------------------------------------------------------------------------


class Progress:
    """Window-manager progress in the UI; numbered lines on stdout in background mode."""

    def __init__(self, context, total, title, background=None):
        self.total = max(int(total), 1)
        self.title = title
        self.background = bpy.app.background if background is None else background
        self.wm = context.window_manager if context.window is not None else None
        if self.background:
            print(f"liedt: {title}: 0/{self.total}", flush=True)
        elif self.wm is not None:
            self.wm.progress_begin(0, self.total)

    def update(self, done, detail=""):
        if self.background:
            suffix = f" {detail}" if detail else ""
            print(f"liedt: {self.title}: {done}/{self.total}{suffix}", flush=True)
        elif self.wm is not None:
            self.wm.progress_update(done)

    def end(self):
        if not self.background and self.wm is not None:
            self.wm.progress_end()


# -- input resolution --------------------------------------------------------------------------


def _settings(context):
    return context.scene.liedt


def option(op, settings, name):
    """The operator's value when the caller set it, else the panel's."""
    if op.properties.is_property_set(name):
        return getattr(op, name)
    return getattr(settings, name)


def _object(op, settings, prop, label):
    name = getattr(op, prop)
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise InputProblem(f"{label}: there is no object named '{name}'")
    else:
        obj = getattr(settings, prop)
        if obj is None:
            raise InputProblem(f"{label} is not set: pick an object in the Liedt panel "
                               f"or pass {prop}='<name>'")
    if obj.type != "MESH":
        raise InputProblem(f"{label} '{obj.name}' is not a mesh (it is a {obj.type.lower()})")
    if obj.mode == "EDIT":
        # Edit-mode changes live in the edit mesh, not in the mesh data read and written here.
        raise InputProblem(f"{label} '{obj.name}' is in Edit Mode: switch to Object Mode first")
    return obj


def _check_editable(obj, label):
    if obj.library is not None or obj.data.library is not None:
        raise InputProblem(f"{label} '{obj.name}' is linked from a library and cannot be changed")


def _distinct(a, label_a, b, label_b):
    if a == b:
        raise InputProblem(f"{label_a} and {label_b} are the same object '{a.name}'")


def check_mesh_not_shared(target, sources):
    """Outputs written into the target's mesh (shape keys) would also change a source that shares
    that mesh (linked duplicates): refuse before anything is written."""
    for obj, label in sources:
        if obj is not None and obj != target and obj.data == target.data:
            raise InputProblem(
                f"{label} '{obj.name}' and target '{target.name}' share the mesh "
                f"'{target.data.name}': writing shape keys to the target would change the source; "
                "make the target single-user first (Object > Relations > Make Single User)")


def check_same_topology(reference_obj, reference_topo, other_obj, other_topo, other_label):
    """Raise InputProblem unless ``other`` has the vertices and polygons of the reference."""
    if other_topo.n_vertices != reference_topo.n_vertices:
        raise InputProblem(
            f"Vertex counts differ: {other_label} '{other_obj.name}' has {other_topo.n_vertices} "
            f"vertices, target '{reference_obj.name}' has {reference_topo.n_vertices}")
    polygon = mesh_io.first_differing_polygon(reference_topo, other_topo)
    if polygon is not None:
        raise InputProblem(
            f"Same vertex count but different polygons: polygon {polygon} of {other_label} "
            f"'{other_obj.name}' differs from polygon {polygon} of target '{reference_obj.name}'")


def mask_weights(target, group_name):
    if not group_name:
        return None
    if group_name not in target.vertex_groups:
        raise InputProblem(f"Target '{target.name}' has no vertex group '{group_name}' (mask)")
    return mesh_io.vertex_group_weights(target, group_name)


def check_has_faces(obj, topo):
    if topo.n_polygons == 0:
        raise InputProblem(f"'{obj.name}' has no faces: deformation transfer needs a surface")


@dataclass
class TransferInputs:
    """Everything a transfer needs, read from Blender and checked."""

    source_rest: object
    target: object
    topology: object
    source_rest_co: np.ndarray
    target_rest_co: np.ndarray
    method: str
    strength: float
    weights: object


class TransferOptions:
    """Operator properties shared by the transfer operators (names match the panel's settings)."""

    source_rest: StringProperty(
        name="Source Rest", options={"SKIP_SAVE"},
        description="Name of the source rest object (empty: the panel's picker)")
    target: StringProperty(
        name="Target", options={"SKIP_SAVE"},
        description="Name of the target object (empty: the panel's picker)")
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default="LIE", options={"SKIP_SAVE"})
    # Soft limits only: a script passing an out-of-range strength gets the core's error instead of
    # a silent clamp.
    strength: FloatProperty(
        name="Strength", default=1.0, soft_min=STRENGTH_MIN, soft_max=STRENGTH_MAX,
        options={"SKIP_SAVE"},
        description="Geodesic fraction of the deformation: 0 rest, 1 full, above 1 exaggerated")
    mask_vertex_group: StringProperty(
        name="Mask", options={"SKIP_SAVE"},
        description="Target vertex group whose weights scale the deformation (empty: none)")
    overwrite: BoolProperty(
        name="Overwrite", default=False, options={"SKIP_SAVE"},
        description="Replace an existing object or shape key of the same name")

    def resolve_common(self, context):
        """Read and check source rest, target and options; returns TransferInputs."""
        settings = _settings(context)
        source_rest = _object(self, settings, "source_rest", "Source rest")
        target = _object(self, settings, "target", "Target")
        _distinct(source_rest, "Source rest", target, "target")
        target_topo = mesh_io.mesh_topology(target.data)
        check_has_faces(target, target_topo)
        check_same_topology(target, target_topo, source_rest,
                            mesh_io.mesh_topology(source_rest.data), "source rest")
        method = option(self, settings, "method")
        strength = float(option(self, settings, "strength"))
        mask = option(self, settings, "mask_vertex_group")
        weights = mask_weights(target, mask)
        # Echo the resolved values so the redo panel shows what was actually used.
        self.source_rest, self.target = source_rest.name, target.name
        self.method, self.strength, self.mask_vertex_group = method, strength, mask
        return TransferInputs(
            source_rest=source_rest, target=target, topology=target_topo,
            source_rest_co=mesh_io.rest_positions(source_rest).astype(np.float64),
            target_rest_co=mesh_io.rest_positions(target).astype(np.float64),
            method=METHODS[method], strength=strength, weights=weights)


def prepared_transfer(inputs):
    return mesh_io.prepared_transfer(inputs.topology, inputs.target_rest_co, inputs.method,
                                     inputs.source_rest_co)


def run_transfer(transfer, posed, source_rest, target_rest, strength, weights):
    """Call a prepared core Transfer, naming a base only when it differs from the prepared one
    (a named base makes the core recompute its per-triangle rest frames)."""
    bases = {}
    if not np.array_equal(source_rest, transfer.source_rest):
        bases["source_rest"] = source_rest
    if not np.array_equal(target_rest, transfer.target_rest):
        bases["target_rest"] = target_rest
    return transfer(posed, strength=strength, weights=weights, **bases)


def _link_like(new_obj, template, context):
    # Linked (library) collections cannot take new objects: linking there would fail after the
    # object was made.
    collections = [c for c in template.users_collection
                   if c.library is None and getattr(c, "override_library", None) is None]
    for collection in collections or [context.scene.collection]:
        collection.objects.link(new_obj)


def _make_active(context, obj):
    """Select the new object and make it active, as Blender does for added objects."""
    view_layer = context.view_layer
    if view_layer is None:
        return
    for other in context.selected_objects:
        other.select_set(False, view_layer=view_layer)
    try:
        obj.select_set(True, view_layer=view_layer)
    except RuntimeError:
        return  # not in this view layer (e.g. its collection is excluded)
    view_layer.objects.active = obj


def ensure_basis(obj):
    """Give ``obj`` a reference shape key from its mesh positions if it has none."""
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    return obj.data.shape_keys.reference_key


def add_shape_key(obj, name):
    """New shape key at value 0 (Blender 5.0 creates keys at 1.0); Blender makes the name unique."""
    key_block = obj.shape_key_add(name=name, from_mix=False)
    key_block.value = 0.0
    return key_block


# -- transfer pose -----------------------------------------------------------------------------


class LIEDT_OT_transfer_pose(TransferOptions, bpy.types.Operator):
    """Transfer the source's pose onto the target, as a new object or a new shape key"""

    bl_idname = "liedt.transfer_pose"
    bl_label = "Transfer Pose"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

    source_pose: StringProperty(
        name="Source Pose", options={"SKIP_SAVE"},
        description="Name of the source pose object (empty: the panel's picker)")
    source_shape_key: StringProperty(
        name="Source Shape Key", options={"SKIP_SAVE"},
        description="Shape key of the source rest object to use as the pose instead of an object")
    use_modifiers: BoolProperty(
        name="Use Modifiers", default=False, options={"SKIP_SAVE"},
        description="Read the source pose object with modifiers, armature and shape keys applied")
    output: EnumProperty(name="Output", items=OUTPUT_ITEMS, default="NEW_OBJECT",
                         options={"SKIP_SAVE"})
    output_name: StringProperty(
        name="Output Name", options={"SKIP_SAVE"},
        description="Name of the new object or shape key (empty: derived from the source pose)")

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        try:
            plan = self._plan(context)
        except InputProblem as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        progress = Progress(context, 2, "transfer pose")
        try:
            try:
                transfer = prepared_transfer(plan.inputs)
                progress.update(1, "prepared")
                result = run_transfer(transfer, plan.pose_co, plan.inputs.source_rest_co,
                                      plan.inputs.target_rest_co, plan.inputs.strength,
                                      plan.inputs.weights)
            except core.LiedtError as err:
                self.report({"ERROR"}, str(err))
                return {"CANCELLED"}
            created = self._write(context, plan, result)
            progress.update(2, "written")
        finally:
            progress.end()
        self.report({"INFO"}, f"Transferred pose onto '{plan.inputs.target.name}': {created}")
        return {"FINISHED"}

    def _plan(self, context):
        settings = _settings(context)
        inputs = self.resolve_common(context)
        source_rest, target = inputs.source_rest, inputs.target

        key_name = self.source_shape_key
        if key_name and self.source_pose:
            raise InputProblem("Give either source_pose or source_shape_key, not both")
        if not key_name and not self.source_pose and settings.source_pose_type == "SHAPE_KEY":
            key_name = settings.source_shape_key
            if not key_name:
                raise InputProblem("Source shape key is not set: pick a shape key of the source "
                                   "rest object in the Liedt panel")
        use_modifiers = bool(option(self, settings, "use_modifiers"))

        if key_name:
            keys = source_rest.data.shape_keys
            key_block = None if keys is None else keys.key_blocks.get(key_name)
            if key_block is None:
                raise InputProblem(f"Source rest '{source_rest.name}' has no shape key "
                                   f"'{key_name}'")
            pose_co = mesh_io.read_shape_key(key_block)
            relative = key_block.relative_key
            if relative is not None and relative != keys.reference_key and relative != key_block:
                # What Blender shows with this key alone at 1: the reference plus the key's own
                # offset from its relative key.
                pose_co = (mesh_io.rest_positions(source_rest) + pose_co
                           - mesh_io.read_shape_key(relative))
            pose_label = key_block.name
            self.source_shape_key = key_block.name
        else:
            source_pose = _object(self, settings, "source_pose", "Source pose")
            _distinct(source_pose, "Source pose", target, "target")
            if source_pose == source_rest and not use_modifiers:
                raise InputProblem(
                    f"Source rest and source pose are the same object '{source_rest.name}': "
                    "use one of its shape keys as the pose, or enable Use Modifiers to use its "
                    "deformed state")
            if use_modifiers:
                depsgraph = context.evaluated_depsgraph_get()
                pose_co, pose_topo = mesh_io.evaluated_mesh_data(source_pose, depsgraph)
                label = "evaluated source pose"
            else:
                pose_co, pose_topo = (mesh_io.read_positions(source_pose.data),
                                      mesh_io.mesh_topology(source_pose.data))
                label = "source pose"
            check_same_topology(target, inputs.topology, source_pose, pose_topo, label)
            pose_label = source_pose.name
            self.source_pose = source_pose.name
        self.use_modifiers = use_modifiers

        output = option(self, settings, "output")
        explicit_name = option(self, settings, "output_name")
        overwrite = bool(option(self, settings, "overwrite"))
        self.output, self.output_name, self.overwrite = output, explicit_name, overwrite
        plan = PosePlan(inputs=inputs, pose_co=pose_co.astype(np.float64), output=output,
                        name=explicit_name, replace=None,
                        pose_object_name="" if key_name else self.source_pose)
        if output == "NEW_OBJECT":
            self._plan_new_object(plan, explicit_name, overwrite, pose_label, source_rest)
        else:
            pose_obj = None if key_name else bpy.data.objects.get(self.source_pose)
            check_mesh_not_shared(inputs.target, [(source_rest, "Source rest"),
                                                  (pose_obj, "Source pose")])
            self._plan_shape_key(plan, explicit_name, overwrite, pose_label)
        return plan

    @staticmethod
    def _plan_new_object(plan, explicit_name, overwrite, pose_label, source_rest):
        target = plan.inputs.target
        if not explicit_name:
            plan.name = f"{target.name}_{pose_label}"  # Blender appends .001 if taken
            return
        existing = bpy.data.objects.get(explicit_name)
        if existing is None:
            return
        if not overwrite:
            raise InputProblem(f"An object named '{explicit_name}' already exists: choose another "
                               "output name or enable Overwrite")
        if existing in (target, source_rest) or existing.name == plan.pose_object_name:
            raise InputProblem(f"Output name '{explicit_name}' is one of the input objects")
        if existing.type != "MESH":
            raise InputProblem(f"Output name '{explicit_name}' belongs to a {existing.type.lower()}"
                               " object, which Overwrite does not replace")
        _check_editable(existing, "Output object")
        plan.replace = existing

    @staticmethod
    def _plan_shape_key(plan, explicit_name, overwrite, pose_label):
        target = plan.inputs.target
        _check_editable(target, "Target")
        name = explicit_name or pose_label
        plan.name = name
        keys = target.data.shape_keys
        existing = None if keys is None else keys.key_blocks.get(name)
        if existing is None:
            return
        if not explicit_name and not overwrite:
            return  # derived name: Blender makes it unique
        if existing == keys.reference_key:
            raise InputProblem(f"Output name '{name}' is the reference shape key of "
                               f"'{target.name}'; it cannot be replaced")
        if not overwrite:
            raise InputProblem(f"Target '{target.name}' already has a shape key '{name}': choose "
                               "another output name or enable Overwrite")
        plan.replace = existing

    @staticmethod
    def _write(context, plan, result):
        target = plan.inputs.target
        if plan.output == "SHAPE_KEY":
            if plan.replace is not None:
                key_block = plan.replace
            else:
                ensure_basis(target)
                key_block = add_shape_key(target, plan.name)
            mesh_io.write_shape_key(key_block, result)
            return f"shape key '{key_block.name}'"

        mesh = target.data.copy()
        new_obj = target.copy()
        new_obj.data = mesh
        if mesh.shape_keys is not None:
            # The target's keys are rest-pose shapes; on the posed copy they would undo the pose.
            # batch_remove frees the copied Key datablock (shape_key_clear leaves it orphaned).
            bpy.data.batch_remove([mesh.shape_keys])
        mesh_io.write_positions(mesh, result)
        # A liedt Mesh Cache left by an earlier bake would replace these positions on playback.
        for modifier in [m for m in new_obj.modifiers if m.type == "MESH_CACHE"
                         and m.name == BAKE_MODIFIER_NAME]:
            new_obj.modifiers.remove(modifier)
        _link_like(new_obj, target, context)
        if plan.replace is not None:
            old_mesh = plan.replace.data if plan.replace.type == "MESH" else None
            bpy.data.objects.remove(plan.replace)
            if old_mesh is not None and old_mesh.users == 0:
                bpy.data.meshes.remove(old_mesh)
        new_obj.name = plan.name
        mesh.name = new_obj.name
        _make_active(context, new_obj)
        return f"new object '{new_obj.name}'"


@dataclass
class PosePlan:
    inputs: TransferInputs
    pose_co: np.ndarray
    output: str
    name: str
    replace: object
    pose_object_name: str = ""


# -- transfer shape keys -----------------------------------------------------------------------


@dataclass
class KeyJob:
    source_key: object          # source ShapeKey
    base_source: object         # source ShapeKey it is relative to
    base_target: object         # None: the target's rest; str: a job's source key name;
                                # ShapeKey: an existing target key
    depth: int
    replace: object = None      # existing target ShapeKey to overwrite


class LIEDT_OT_transfer_shape_keys(TransferOptions, bpy.types.Operator):
    """Transfer the source's shape keys onto the target, keeping names, ranges and relative keys"""

    bl_idname = "liedt.transfer_shape_keys"
    bl_label = "Transfer Shape Keys"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

    name_filter: StringProperty(
        name="Filter", default="*", options={"SKIP_SAVE"},
        description="Shape keys to transfer, by name: fnmatch patterns separated by commas, "
        "e.g. 'mouth_*, eye_?' (empty means all)")

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        try:
            inputs = self.resolve_common(context)
            jobs = self._plan(context, inputs)
        except InputProblem as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}

        n_chunks = sum(-(-len(group) // SHAPE_KEY_BATCH) for group in _groups(jobs))
        progress = Progress(context, n_chunks + 1, "transfer shape keys")
        try:
            try:
                results = self._solve(inputs, jobs, progress)
            except core.LiedtError as err:
                self.report({"ERROR"}, str(err))
                return {"CANCELLED"}
            written, warnings = self._write(inputs, jobs, results)
            progress.update(n_chunks + 1, "written")
        finally:
            progress.end()
        for warning in warnings:
            self.report({"WARNING"}, warning)
        renamed = [f"'{src}' as '{dst}'" for src, dst in written if src != dst]
        message = f"Transferred {len(written)} shape keys onto '{inputs.target.name}'"
        if renamed:
            message += " (renamed: " + ", ".join(renamed) + ")"
        self.report({"INFO"}, message)
        return {"FINISHED"}

    def _plan(self, context, inputs):
        settings = _settings(context)
        source, target = inputs.source_rest, inputs.target
        _check_editable(target, "Target")
        check_mesh_not_shared(target, [(source, "Source")])
        pattern = option(self, settings, "name_filter") or "*"
        overwrite = bool(option(self, settings, "overwrite"))
        self.name_filter, self.overwrite = pattern, overwrite

        keys = source.data.shape_keys
        if keys is None or len(keys.key_blocks) < 2:
            raise InputProblem(f"Source '{source.name}' has no shape keys to transfer")
        reference = keys.reference_key
        # fnmatchcase: Blender names are case-sensitive on every platform.
        patterns = [p.strip() for p in pattern.split(",") if p.strip()] or ["*"]
        selected = [kb for kb in keys.key_blocks if kb != reference
                    and any(fnmatch.fnmatchcase(kb.name, p) for p in patterns)]
        if not selected:
            raise InputProblem(f"No shape key of '{source.name}' matches the filter '{pattern}'")
        selected_names = {kb.name for kb in selected}
        target_keys = target.data.shape_keys
        target_blocks = {} if target_keys is None else dict(target_keys.key_blocks.items())
        target_reference = None if target_keys is None else target_keys.reference_key

        jobs = {}
        for kb in selected:
            relative = kb.relative_key
            if relative == reference or relative == kb:
                base_target = None
            elif relative.name in selected_names:
                base_target = relative.name
            elif relative.name in target_blocks:
                base_target = target_blocks[relative.name]
            else:
                raise InputProblem(
                    f"Shape key '{kb.name}' is relative to '{relative.name}', which the filter "
                    f"'{pattern}' leaves out and the target does not have: include it")
            existing = target_blocks.get(kb.name)
            replace = existing if overwrite and existing not in (None, target_reference) else None
            base_source = reference if base_target is None else relative
            jobs[kb.name] = KeyJob(kb, base_source, base_target, depth=-1, replace=replace)

        for name in jobs:
            _depth(jobs, name, set())
        return list(jobs.values())

    @staticmethod
    def _solve(inputs, jobs, progress):
        transfer = prepared_transfer(inputs)
        results = {}
        done = 0
        for group in _groups(jobs):
            first = group[0]
            source_base = mesh_io.read_shape_key(first.base_source).astype(np.float64)
            if first.base_target is None:
                target_base = inputs.target_rest_co
            elif isinstance(first.base_target, str):
                target_base = results[first.base_target]
            else:
                target_base = mesh_io.read_shape_key(first.base_target).astype(np.float64)
            for start in range(0, len(group), SHAPE_KEY_BATCH):
                chunk = group[start:start + SHAPE_KEY_BATCH]
                posed = np.stack([mesh_io.read_shape_key(job.source_key) for job in chunk])
                solved = run_transfer(transfer, posed.astype(np.float64), source_base,
                                      target_base, inputs.strength, inputs.weights)
                for job, x in zip(chunk, solved):
                    results[job.source_key.name] = x
                done += 1
                progress.update(done, f"{len(results)}/{len(jobs)} keys")
        return results

    @staticmethod
    def _write(inputs, jobs, results):
        target = inputs.target
        ensure_basis(target)
        target_keys = target.data.shape_keys
        created = {}
        warnings = []
        for job in jobs:  # source order, so the target keeps the source's key order
            src = job.source_key
            tk = job.replace if job.replace is not None else add_shape_key(target, src.name)
            mesh_io.write_shape_key(tk, results[src.name])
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
        return [(job.source_key.name, created[job.source_key.name].name) for job in jobs], warnings


def _depth(jobs, name, visiting):
    job = jobs[name]
    if job.depth >= 0:
        return job.depth
    if not isinstance(job.base_target, str):
        job.depth = 0
        return 0
    if name in visiting:
        raise InputProblem(f"The relative keys of shape key '{name}' form a cycle")
    visiting.add(name)
    job.depth = _depth(jobs, job.base_target, visiting) + 1
    return job.depth


def _groups(jobs):
    """Jobs grouped by base key, shallow bases first, so each group's base is solved before it."""
    groups = {}
    for job in sorted(jobs, key=lambda j: j.depth):
        base = job.base_target
        key = ("rest",) if base is None else (("job", base) if isinstance(base, str)
                                               else ("target", base.name))
        groups.setdefault((job.depth, key, job.base_source.name), []).append(job)
    return list(groups.values())


# -- picker helpers ----------------------------------------------------------------------------


class LIEDT_OT_from_selection(bpy.types.Operator):
    """Fill the pickers from the selected meshes: the active one becomes the target; of the other
    two, the current source rest (or the first by name) becomes the source rest"""

    bl_idname = "liedt.from_selection"
    bl_label = "From Selection"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

    @classmethod
    def poll(cls, context):
        return context.scene is not None and context.view_layer is not None

    def execute(self, context):
        settings = _settings(context)
        meshes = [obj for obj in context.selected_objects if obj.type == "MESH"]
        active = context.view_layer.objects.active
        if len(meshes) not in (2, 3):
            self.report({"ERROR"}, "Select three meshes (source rest, source pose and, active, "
                                   f"the target), or two for shape keys; {len(meshes)} selected")
            return {"CANCELLED"}
        if active is None or active not in meshes:
            self.report({"ERROR"}, "The active object must be one of the selected meshes: it "
                                   "becomes the target")
            return {"CANCELLED"}
        sources = sorted((obj for obj in meshes if obj != active), key=lambda o: o.name)
        if settings.source_rest in sources:
            sources.remove(settings.source_rest)
            sources.insert(0, settings.source_rest)
        settings.target = active
        settings.source_rest = sources[0]
        if len(sources) == 2:
            settings.source_pose = sources[1]
            settings.source_pose_type = "OBJECT"
            self.report({"INFO"}, f"Source rest '{sources[0].name}', source pose "
                                  f"'{sources[1].name}', target '{active.name}'")
        else:
            self.report({"INFO"}, f"Source rest '{sources[0].name}', target '{active.name}'")
        return {"FINISHED"}


class LIEDT_OT_swap_sources(bpy.types.Operator):
    """Swap the source rest and source pose pickers"""

    bl_idname = "liedt.swap_sources"
    bl_label = "Swap Sources"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (Blender reads a set)

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        settings = _settings(context)
        settings.source_rest, settings.source_pose = settings.source_pose, settings.source_rest
        return {"FINISHED"}


CLASSES = (
    LIEDT_OT_transfer_pose,
    LIEDT_OT_transfer_shape_keys,
    LIEDT_OT_from_selection,
    LIEDT_OT_swap_sources,
)
