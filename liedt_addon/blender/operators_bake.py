"""Bake animation: an animated source transferred frame by frame onto a target.

The animated source (armature, shape keys or any modifier) is evaluated at every frame of the
range, all frames go through ONE prepared core Transfer (factorised once) in batches of
``batch_size`` frames, and the result is written either as a PC2 point cache played back by a
Mesh Cache modifier on the target, or as one shape key per frame keyed on and off.

Every check that can fail runs before the first frame is evaluated, and nothing is created in
``bpy.data`` or on disk until every frame has been transferred, so a cancelled bake leaves the
file exactly as it was (including the scene's current frame).
"""

from __future__ import annotations

import os
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..core import LiedtError, pc2, validation
from . import mesh_io
from .operators import (
    BAKE_MODIFIER_NAME,
    InputProblem,
    Progress,
    add_shape_key,
    check_has_faces,
    check_mesh_not_shared,
    check_same_topology,
    ensure_basis,
    mask_weights,
    option,
    run_transfer,
)
from .properties import METHOD_ITEMS, METHODS, STRENGTH_MAX, STRENGTH_MIN

# Modifiers cannot hold custom properties: the name marks the one liedt manages, so "overwrite"
# never touches a user's own Mesh Cache modifier.
MODIFIER_NAME = BAKE_MODIFIER_NAME

# Newer Blender warns about "//" in paths not declared blend-relative; older ones lack the flag.
_BLEND_RELATIVE = (
    {'PATH_SUPPORTS_BLEND_RELATIVE'}
    if "is_path_supports_blend_relative" in bpy.types.Property.bl_rna.properties
    else set()
)


# Batches transferred at the same time while Blender evaluates the next frames (numpy and SuperLU
# release the GIL, so two workers use both cores of a 2-core machine).
TRANSFER_WORKERS = max(1, min(2, os.cpu_count() or 1))

# Seconds spent in each phase of the last bake (read by bench/bench_bake.py); "transfer" is summed
# over the worker threads, so with several workers it overlaps the other phases.
last_timings: dict[str, float] = {}


def _panel_settings(scene):
    return getattr(scene, "liedt", None)


def _object(name: str, picked, label: str):
    """The object named by the operator property, else the panel's picker (may be None)."""
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:  # a linked object shadowed by a local one: "Name [library.blend]"
            obj = next((o for o in bpy.data.objects if o.name_full == name), None)
        if obj is None:
            raise InputProblem(f"{label}: there is no object named '{name}'")
        return obj
    return picked


def _check_input_object(obj, label: str):
    if obj.type != 'MESH':
        raise InputProblem(f"{label} '{obj.name}' is not a mesh (it is a {obj.type.lower()})")
    if obj.mode == 'EDIT':
        # Edit-mode changes live in the edit mesh, not in the mesh data read here.
        raise InputProblem(f"{label} '{obj.name}' is in Edit Mode: switch to Object Mode first")


class LIEDT_OT_bake_animation(bpy.types.Operator):
    """Bake the source's animation over a frame range onto the target (PC2 cache or shape keys)"""

    bl_idname = "liedt.bake_animation"
    bl_label = "Bake Animation"
    bl_options = {'REGISTER', 'UNDO'}  # noqa: RUF012 - Blender reads a plain set

    source_rest: StringProperty(
        name="Source Rest", options={'SKIP_SAVE'},
        description="Object whose mesh (without modifiers) is the source rest shape; empty: the "
        "panel's picker, or the animated source's own undeformed mesh",
    )
    source_pose: StringProperty(
        name="Animated Source", options={'SKIP_SAVE'},
        description="Animated object evaluated at every frame (armature, shape keys, modifiers); "
        "empty: the panel's source pose picker, or the source rest object itself",
    )
    target: StringProperty(
        name="Target", options={'SKIP_SAVE'},
        description="Object receiving the animation; empty: the panel's picker",
    )
    # Options left unset by the caller follow the panel (as in the other liedt operators).
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default='LIE', options={'SKIP_SAVE'})
    strength: FloatProperty(
        name="Strength", description="Geodesic fraction of the deformation: 0 rest, 1 full",
        # Soft limits, as in the other operators: a script's out-of-range value gets the core's
        # range error instead of a silent clamp.
        default=1.0, soft_min=STRENGTH_MIN, soft_max=STRENGTH_MAX, options={'SKIP_SAVE'},
    )
    mask_vertex_group: StringProperty(
        name="Mask", options={'SKIP_SAVE'},
        description="Optional target vertex group whose weights scale the deformation per vertex",
    )
    frame_start: IntProperty(
        name="Start Frame", default=1, options={'SKIP_SAVE'},
        description="First frame to bake (unset: the scene's start frame)",
    )
    frame_end: IntProperty(
        name="End Frame", default=250, options={'SKIP_SAVE'},
        description="Last frame to bake (unset: the scene's end frame)",
    )
    use_scene_range: BoolProperty(
        name="Scene Range", description="Bake the scene's frame range, whatever start/end say",
        default=False, options={'SKIP_SAVE'},
    )
    output: EnumProperty(
        name="Output",
        items=(
            ('PC2', "PC2 Cache", "PC2 point cache file played back by a Mesh Cache modifier"),
            ('SHAPE_KEYS', "Shape Keys", "One shape key per frame, keyed on and off"),
        ),
        default='PC2',
    )
    filepath: StringProperty(
        name="Cache File", description="PC2 file to write ('//' = next to the .blend file)",
        default="//liedt_bake.pc2", subtype='FILE_PATH', options=_BLEND_RELATIVE,
    )
    shape_key_prefix: StringProperty(
        name="Key Prefix", description="Shape keys are named <prefix><frame, 4 digits>",
        default="liedt_f",
    )
    overwrite: BoolProperty(
        name="Overwrite",
        description="Overwrite an existing cache file, liedt Mesh Cache modifier or baked shape "
        "keys of the same names (otherwise the bake is cancelled)",
        default=False, options={'SKIP_SAVE'},
    )
    use_modifiers: BoolProperty(
        name="Use Modifiers",
        description="Baking always evaluates the animated source with its armature, shape keys "
        "and modifiers; kept for scripts that pass the panel's options",
        default=True,
    )
    batch_size: IntProperty(
        name="Batch Size", description="Frames solved together by the prepared transfer",
        default=32, min=1, max=1024,
    )

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def invoke(self, context, event):
        # Only the UI gets here (headless Blender runs execute directly): fill, then ask.
        self.fill_unset_options(context)
        return context.window_manager.invoke_props_dialog(self)

    def fill_unset_options(self, context):
        """Options the caller did not set follow the panel's settings and the scene's range."""
        settings = _panel_settings(context.scene)
        if settings is not None:
            for name in ("method", "strength", "mask_vertex_group"):
                setattr(self, name, option(self, settings, name))
        for name in ("frame_start", "frame_end"):
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(context.scene, name))

    def draw(self, _context):
        layout = self.layout
        layout.use_property_split = True
        col = layout.column(align=True)
        col.prop(self, "frame_start")
        col.prop(self, "frame_end")
        layout.prop(self, "output")
        if self.output == 'PC2':
            layout.prop(self, "filepath")
        else:
            layout.prop(self, "shape_key_prefix")
        layout.prop(self, "overwrite")
        layout.prop(self, "batch_size")

    def execute(self, context):
        scene = context.scene
        last_timings.clear()
        started = time.perf_counter()
        try:
            job = self._prepare(context)
        except (InputProblem, LiedtError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        last_timings["prepare"] = time.perf_counter() - started

        frame, subframe = scene.frame_current, scene.frame_subframe
        writer = None
        try:
            if job["output"] == 'PC2':
                writer = pc2.PC2Writer(job["path"], job["topology"].n_vertices, job["frames"][0])
            baked = _bake_frames(context, job, writer)
            if writer is not None:
                tic = time.perf_counter()
                writer.close()
                last_timings["write"] += time.perf_counter() - tic
        except (InputProblem, LiedtError) as exc:
            if writer is not None:
                writer.abort()
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        finally:
            scene.frame_set(frame, subframe=subframe)

        tic = time.perf_counter()
        target = job["target"]
        n = len(job["frames"])
        if job["output"] == 'PC2':
            cache = _set_up_mesh_cache(target, job["filepath_setting"], job["frames"][0],
                                       job["existing_modifier"])
            self.report({'INFO'}, f"Baked {n} frames onto '{target.name}' into {job['path']}")
            later = [m.name for m in target.modifiers if m != cache and m.show_viewport]
            if later:
                self.report({'WARNING'}, f"'{target.name}' also has the modifiers "
                            f"{', '.join(later)}: playback is the bake passed through them")
        else:
            _write_frame_shape_keys(target, job["frames"], job["key_names"], baked, frame)
            self.report({'INFO'}, f"Baked {n} frames onto '{target.name}' as shape keys")
            cache = _liedt_mesh_cache(target)
            if cache is not None and cache.show_viewport:
                self.report({'WARNING'}, f"'{target.name}' still has the modifier '{cache.name}' "
                            "of an earlier PC2 bake, which overrides these shape keys")
        last_timings["output"] = time.perf_counter() - tic
        last_timings["total"] = time.perf_counter() - started
        return {'FINISHED'}

    # -- validation (nothing is created or changed here) -------------------------------------

    def _prepare(self, context) -> dict:
        scene = context.scene
        settings = _panel_settings(scene)
        if not self.use_modifiers:
            raise InputProblem(
                "Bake Animation evaluates the animated source with its modifiers; "
                "use_modifiers=False is not supported here"
            )
        self.fill_unset_options(context)  # unset options: the panel's and the scene's range
        validation.strength(self.strength)  # before any frame is evaluated
        if self.use_scene_range:
            first, last = scene.frame_start, scene.frame_end
        else:
            first, last = self.frame_start, self.frame_end
        if last < first:
            raise InputProblem(f"Frame end ({last}) is before frame start ({first})")

        rest_obj = _object(self.source_rest, getattr(settings, "source_rest", None),
                           "Source rest")
        # A panel pose given as a shape key of the rest object: the rest object is the animated one.
        pose_is_object = getattr(settings, "source_pose_type", 'OBJECT') == 'OBJECT'
        anim_obj = _object(self.source_pose,
                           getattr(settings, "source_pose", None) if pose_is_object else None,
                           "Animated source")
        if rest_obj is None and anim_obj is None:
            raise InputProblem(
                "Animated source is not set: pick it in the Liedt panel or pass "
                "source_pose='<name>'"
            )
        anim_obj = anim_obj or rest_obj
        rest_obj = rest_obj or anim_obj
        target = _object(self.target, getattr(settings, "target", None), "Target")
        if target is None:
            raise InputProblem(
                "Target is not set: pick an object in the Liedt panel or pass target='<name>'"
            )
        for obj, label in ((rest_obj, "Source rest"), (anim_obj, "Animated source"),
                           (target, "Target")):
            _check_input_object(obj, label)
        if target in (rest_obj, anim_obj):
            raise InputProblem(f"'{target.name}' is used both as source and as target")
        if target.library is not None or target.data.library is not None:
            raise InputProblem(
                f"Target '{target.name}' is linked from a library and cannot be changed"
            )
        if anim_obj.name not in context.view_layer.objects:
            raise InputProblem(
                f"Animated source '{anim_obj.name}' is not in the current view layer, so it "
                "cannot be evaluated"
            )

        topology = mesh_io.mesh_topology(target.data)
        check_has_faces(target, topology)
        check_same_topology(target, topology, rest_obj, mesh_io.mesh_topology(rest_obj.data),
                            "source rest")
        if anim_obj is not rest_obj:
            check_same_topology(target, topology, anim_obj,
                                mesh_io.mesh_topology(anim_obj.data), "animated source")
        evaluated = anim_obj.evaluated_get(context.evaluated_depsgraph_get()).data
        if len(evaluated.vertices) != topology.n_vertices:
            raise InputProblem(_changed_topology_message(anim_obj, evaluated, topology))
        weights = mask_weights(target, self.mask_vertex_group)

        job = {
            "anim_obj": anim_obj, "target": target, "topology": topology,
            "frames": list(range(first, last + 1)), "output": self.output,
            "batch_size": self.batch_size, "strength": self.strength, "weights": weights,
        }
        if self.output == 'PC2':
            job.update(self._check_pc2_output(target))
        else:
            check_mesh_not_shared(target, [(rest_obj, "Source rest"), (anim_obj, "Animated source")])
            job["key_names"] = self._check_shape_key_output(target, job["frames"])

        job["source_rest"] = mesh_io.rest_positions(rest_obj).astype(np.float64)
        job["target_rest"] = mesh_io.rest_positions(target).astype(np.float64)
        job["transfer"] = mesh_io.prepared_transfer(
            topology, job["target_rest"], METHODS[self.method], job["source_rest"]
        )
        # Echo what was used, so the redo panel shows it.
        self.source_rest, self.source_pose, self.target = rest_obj.name, anim_obj.name, target.name
        self.frame_start, self.frame_end = first, last
        return job

    def _check_pc2_output(self, target) -> dict:
        setting = self.filepath
        if not setting:
            raise InputProblem("Cache file path is empty")
        if setting.startswith("//") and not bpy.data.filepath:
            raise InputProblem(
                f"Cache file '{setting}' is relative to the .blend file, which is not saved yet: "
                "save it or give an absolute path"
            )
        path = os.path.normpath(bpy.path.abspath(setting))
        try:
            pc2.check_writable(path)
        except pc2.PC2Error as exc:
            raise InputProblem(f"Cannot write the cache: {exc}") from None
        existing = _liedt_mesh_cache(target)
        if not self.overwrite:
            if os.path.exists(path):
                raise InputProblem(
                    f"Cache file {path} already exists: enable Overwrite to replace it"
                )
            if existing is not None:
                raise InputProblem(
                    f"'{target.name}' already has the liedt Mesh Cache modifier "
                    f"'{existing.name}': enable Overwrite to re-bake"
                )
        return {"path": path, "filepath_setting": setting, "existing_modifier": existing}

    def _check_shape_key_output(self, target, frames) -> list[str]:
        if not self.shape_key_prefix:
            raise InputProblem("Shape key prefix is empty")
        names = [f"{self.shape_key_prefix}{f:04d}" for f in frames]
        keys = target.data.shape_keys
        if keys is not None and not self.overwrite:
            clashes = [n for n in names if n in keys.key_blocks]
            if clashes:
                raise InputProblem(
                    f"'{target.name}' already has shape key '{clashes[0]}' "
                    f"({len(clashes)} clash in total): enable Overwrite to replace them"
                )
        if keys is not None and names and keys.reference_key.name in names:
            raise InputProblem(
                f"Shape key '{keys.reference_key.name}' is the target's basis and cannot be baked"
            )
        return names


def _bake_frames(context, job, writer):
    """Evaluate, transfer and write every frame; return the shape-key results if any.

    Blender evaluates frames on this (the main) thread while up to TRANSFER_WORKERS batches are
    transferred on worker threads: the core is numpy/SuperLU, which release the GIL, and the
    prepared Transfer is only read. Results are written in frame order.
    """
    scene = context.scene
    frames, batch_size = job["frames"], job["batch_size"]
    anim_obj, transfer = job["anim_obj"], job["transfer"]
    n_vertices = job["topology"].n_vertices
    keep = job["output"] == 'SHAPE_KEYS'
    baked = np.empty((len(frames), n_vertices, 3), np.float32) if keep else None
    last_timings.update(evaluate=0.0, transfer=0.0, write=0.0)
    progress = Progress(context, len(frames), "bake")

    def solve(batch):
        tic = time.perf_counter()
        result = run_transfer(transfer, batch, job["source_rest"], job["target_rest"],
                              job["strength"], job["weights"])
        return result, time.perf_counter() - tic

    done = 0
    pending = deque()  # (first index, future) in frame order

    def finish_oldest():
        nonlocal done
        first, future = pending.popleft()
        result, seconds = future.result()
        tic = time.perf_counter()
        if writer is not None:
            writer.write(result)
        if keep:
            baked[first:first + len(result)] = result
        done = first + len(result)
        last_timings["transfer"] += seconds
        last_timings["write"] += time.perf_counter() - tic
        progress.update(done, "frames")

    try:
        with ThreadPoolExecutor(max_workers=TRANSFER_WORKERS) as pool:
            try:
                for first in range(0, len(frames), batch_size):
                    chunk = frames[first:first + batch_size]
                    tic = time.perf_counter()
                    batch = np.empty((len(chunk), n_vertices, 3), np.float32)
                    for k, frame in enumerate(chunk):
                        scene.frame_set(frame)
                        mesh = anim_obj.evaluated_get(context.evaluated_depsgraph_get()).data
                        if len(mesh.vertices) != n_vertices:
                            raise InputProblem(f"At frame {frame}: " + _changed_topology_message(
                                anim_obj, mesh, job["topology"]))
                        batch[k] = mesh_io.read_positions(mesh)
                    last_timings["evaluate"] += time.perf_counter() - tic
                    pending.append((first, pool.submit(solve, batch)))
                    # Bounded look-ahead: memory stays at a few batches.
                    while len(pending) > TRANSFER_WORKERS:
                        finish_oldest()
                while pending:
                    finish_oldest()
            finally:
                for _, future in pending:  # on failure: do not start batches still queued
                    future.cancel()
    finally:
        progress.end()  # on failure too: the UI progress bar must not stay
    return baked


def _changed_topology_message(obj, evaluated_mesh, topology):
    return (
        f"the evaluated '{obj.name}' has {len(evaluated_mesh.vertices)} vertices instead of "
        f"{topology.n_vertices}: one of its modifiers changes the topology (disable it or bake "
        "before it)"
    )


def _liedt_mesh_cache(obj):
    modifier = obj.modifiers.get(MODIFIER_NAME)
    return modifier if modifier is not None and modifier.type == 'MESH_CACHE' else None


def _set_up_mesh_cache(target, filepath, first_frame, modifier):
    if modifier is None:
        modifier = target.modifiers.new(MODIFIER_NAME, 'MESH_CACHE')
        # First in the stack: it replaces the rest positions, which later modifiers then see.
        target.modifiers.move(len(target.modifiers) - 1, 0)
    modifier.cache_format = 'PC2'
    modifier.filepath = filepath
    # The modifier plays sample (scene frame - frame_start); default 0 would be one frame off.
    modifier.frame_start = float(first_frame)
    modifier.frame_scale = 1.0
    modifier.time_mode = 'FRAME'
    modifier.play_mode = 'SCENE'
    modifier.deform_mode = 'OVERWRITE'
    modifier.factor = 1.0
    modifier.forward_axis = 'POS_Y'
    modifier.up_axis = 'POS_Z'
    # An enum set up to 4.x, three booleans in 5.0.
    modifier.flip_axis = set() if isinstance(modifier.flip_axis, set) else (False, False, False)
    return modifier


def _write_frame_shape_keys(target, frames, names, baked, current_frame):
    ensure_basis(target)
    key_blocks = target.data.shape_keys.key_blocks
    for frame, name, positions in zip(frames, names, baked):
        key = key_blocks.get(name) or add_shape_key(target, name)
        mesh_io.write_shape_key(key, positions)
        for at, value in ((frame - 1, 0.0), (frame + 1, 0.0), (frame, 1.0)):
            key.value = value
            key.keyframe_insert("value", frame=at)
        # What the keys evaluate to now (the next frame change would set it anyway).
        key.value = 1.0 if frame == current_frame else 0.0


CLASSES = (LIEDT_OT_bake_animation,)
