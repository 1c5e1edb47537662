# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake Animation: an animated source transferred frame by frame onto one or several targets (the
source evaluated once per frame for all of them), as a PC2 point cache per target played by a Mesh
Cache modifier, as an Alembic or USD cache per target (cache_export.py), or as one shape key per
frame keyed on and off (the last frame held).

Every check that can fail runs before the first frame is evaluated, and nothing is created in
``bpy.data`` or on disk until every frame has been transferred, so a cancelled bake leaves the
file exactly as it was (including the scene's current frame).
"""

import os
import re
import textwrap

import bpy

from ... import core
from ...core import pc2
from .. import cache_export, checks, drivers, mesh_io
from ..checks import InputError
from ..options import METHODS, operator_options, resolve
from ..progress import Progress
from ..properties import settings as panel_settings
from . import bake_limits, output
from .bake_job import BakeJob
from .bake_run import BakeRun
from .transfer_inputs import (
    TransferInputs,
    correspondence_files_distinct,
    read_targets,
    set_source_mesh,
    use_world_space,
)


@operator_options("source_rest", "source_pose", "target", "targets", "target_collection",
                  "space", "method", "joint_aware", "strength", "mask_vertex_group", "frame_start",
                  "frame_end", "use_scene_range", "bake_output", "filepath", "shape_key_prefix",
                  "overwrite", "use_modifiers", "batch_size", "object_motion", "bake_modal",
                  "correspondence", "correspondence_file", use_modifiers=True)
class LIEDT_OT_bake_animation(checks.SceneOperator, bpy.types.Operator):
    """Bake the source's animation over a frame range onto the target (PC2, Alembic, USD, keys)"""

    bl_idname = "liedt.bake_animation"
    bl_label = "Bake Animation"

    def invoke(self, context, event):
        # Only the UI gets here (headless Blender runs execute directly): fill, then ask; the
        # dialog's OK then runs execute, which bakes modally (ESC cancels).
        self._fill_unset_options(context)
        self.interactive = True
        self._triangles = _target_triangles(self, context)
        return context.window_manager.invoke_props_dialog(self)

    def _fill_unset_options(self, context):
        """Options the caller did not set follow the panel's settings and the scene's range."""
        resolve(self, panel_settings(context), "method", "joint_aware", "strength",
                "mask_vertex_group", "space", "correspondence")
        for name in ("frame_start", "frame_end"):
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(context.scene, name))

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        col = layout.column(align=True)
        col.prop(self, "frame_start")
        col.prop(self, "frame_end")
        layout.prop(self, "output")
        layout.prop(self, "shape_key_prefix" if self.output == "SHAPE_KEYS" else "filepath")
        layout.prop(self, "overwrite")
        layout.prop(self, "batch_size")
        layout.prop(self, "space")
        layout.prop(self, "object_motion")
        layout.prop(self, "joint_aware")
        # The dialog is the question: a bake that will run for minutes, or whose shape keys will
        # play slowly, says so before OK.
        for warning in (dialog_time_warning(self, context.scene),
                        dialog_playback_warning(self, context.scene)):
            if warning:
                box = layout.box()
                for k, line in enumerate(textwrap.wrap(warning, 56)):
                    box.label(text=line, icon="ERROR" if k == 0 else "BLANK1")

    @checks.cancels_on_input_error
    def execute(self, context):
        modal = self.interactive and context.window is not None
        # Modal: the factorisation runs inside the bake's steps, on a thread, cancellable.
        run = BakeRun(context, self._prepare(context, factorise=not modal), setup_thread=modal)
        if modal:
            return self._start_modal(context, run)
        run.run_to_end()  # scripts and background mode: synchronous
        self._write_all(run)
        return {"FINISHED"}

    # -- modal bake (UI): one frame or batch per timer tick, ESC cancels ------------------------

    def _start_modal(self, context, run):
        self._run = run
        wm = context.window_manager
        self._timer = wm.event_timer_add(TICK_SECONDS, window=context.window)
        wm.modal_handler_add(self)
        self._status(context, run)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        run = self._run
        if event.type == "ESC":
            self._stop_modal(context)
            run.cancel()
            self.report({"WARNING"}, f"Bake cancelled after {run.done}/{run.total} frames: "
                        "nothing was written")
            return {"CANCELLED"}
        if event.type != "TIMER" or event.timer is not self._timer:
            # View navigation keeps working; anything that could edit the scene waits.
            return {"PASS_THROUGH"} if event.type in _NAVIGATION_EVENTS else {"RUNNING_MODAL"}
        try:
            finished = run.steps_for(STEP_SECONDS)
        except (InputError, core.LiedtError) as err:  # the one error path, as in execute
            self._stop_modal(context)
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        except BaseException:
            self._stop_modal(context)
            raise
        if not finished:
            self._status(context, run)
            return {"RUNNING_MODAL"}
        self._stop_modal(context)
        try:
            self._write_all(run)
        except InputError as err:  # an Alembic / USD export that failed: nothing was written
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        return {"FINISHED"}

    def cancel(self, context):
        # Blender ends a running modal operator this way (window closed, file loaded).
        self._stop_modal(context)
        self._run.cancel()

    def _status(self, context, run):
        if context.workspace is not None:
            doing = (f"preparing ({run.stage})" if run.stage
                     else f"baking {run.done}/{run.total} frames")
            context.workspace.status_text_set(
                f"liedt: {doing}, {run.elapsed():.1f} s (Esc to cancel)")

    def _stop_modal(self, context):
        if getattr(self, "_timer", None) is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def _write_all(self, run):
        try:
            cache_export.write_caches(run.context, run.cache_exports())
        finally:
            run.remove_scratch()
        for job, positions in zip(run.jobs, run.baked):
            self._write(job, positions, run.frame)
        first = run.jobs[0]
        left = [job.inputs.target for job in run.jobs if not job.motion_followed]
        if first.motion_distance > 0.0 and self.object_motion != "CARRY" and left:
            self.report({"WARNING"}, checks.object_motion_warning(first.animated,
                                                                  first.motion_distance, left))

    def _write(self, job, baked, current_frame):
        target = job.inputs.target
        n = len(job.frames)
        cost = checks.joint_aware_cost_warning(job.inputs, n)
        if cost:
            self.report({"WARNING"}, cost)
        cross = job.inputs.cross_report()
        if cross:
            self.report({"INFO"}, cross)
        if job.output in cache_export.SUFFIXES:
            self.report({"INFO"}, f"Baked {n} frames onto '{target.name}' into {job.path}")
            return
        if job.output == "PC2":
            cache = output.set_up_mesh_cache(target, job.filepath_setting, job.frames[0],
                                             job.existing_modifier)
            self.report({"INFO"}, f"Baked {n} frames onto '{target.name}' into {job.path}")
            later = [m.name for m in target.modifiers if m != cache and m.show_viewport]
            if later:
                self.report({"WARNING"}, f"'{target.name}' also has the modifiers "
                            f"{', '.join(later)}: playback is the bake passed through them")
            hidden = checks.hidden_keys_warning(target)
            if hidden:
                self.report({"WARNING"}, hidden)
            return
        if self.overwrite:
            _remove_previous_bake(target, self.shape_key_prefix)
        _write_frame_shape_keys(target, job.frames, job.key_names, baked, current_frame)
        self.report({"INFO"}, f"Baked {n} frames onto '{target.name}' as shape keys")
        cache = output.liedt_mesh_cache(target)
        if cache is not None and cache.show_viewport:
            self.report({"WARNING"}, f"'{target.name}' still has the modifier '{cache.name}' "
                        "of an earlier PC2 bake, which overrides these shape keys")

    # -- checks (nothing is created or changed here) -------------------------------------------

    def _objects(self, context):
        settings = panel_settings(context)
        picked = (lambda prop: getattr(settings, prop, None))
        rest = (checks.resolve_object(self.source_rest, None, "Source rest", "")
                if self.source_rest else picked("source_rest"))
        # A panel pose given as a shape key of the rest object: the rest object is the animated one.
        pose_is_object = getattr(settings, "source_pose_type", "OBJECT") == "OBJECT"
        animated = (checks.resolve_object(self.source_pose, None, "Animated source", "")
                    if self.source_pose else picked("source_pose") if pose_is_object else None)
        animated = checks.resolve_object("", animated or rest, "Animated source",
                                         checks.picker_hint("source_pose"))
        rest = rest or animated
        for obj, label in ((rest, "Source rest"), (animated, "Animated source")):
            checks.usable_mesh(obj, label)
        targets = read_targets(self, settings)
        for target in targets:
            checks.distinct(rest, "Source rest", target, "target")
            checks.distinct(animated, "Animated source", target, "target")
            checks.editable(target, "Target")
        checks.in_view_layer(animated, "Animated source", context.view_layer)
        return rest, animated, targets

    def _prepare(self, context, factorise=True):
        scene = context.scene
        if not self.use_modifiers:
            raise InputError("Bake Animation evaluates the animated source with its modifiers; "
                             "use_modifiers=False is not supported here")
        self._fill_unset_options(context)
        checks.strength(self.strength)  # before any frame is evaluated
        if self.use_scene_range:
            first, last = scene.frame_start, scene.frame_end
        else:
            first, last = self.frame_start, self.frame_end
        if last < first:
            raise InputError(f"Frame end ({last}) is before frame start ({first})")
        rest, animated, targets = self._objects(context)
        rest_topology = mesh_io.mesh_topology(rest.data)
        animated_topology = mesh_io.mesh_topology(animated.data) if animated is not rest else None
        if animated_topology is not None:
            checks.same_topology(rest, rest_topology, "source rest", animated, animated_topology,
                                 "animated source")
        rest_co = checks.checked_rest(rest, "Source rest")
        jobs = []
        for target in targets:
            jobs.append(self._target_job(context, rest, rest_topology, rest_co, animated,
                                         animated_topology, target, first, last))
        if self.output == "SHAPE_KEYS":
            checks.meshes_not_shared([job.inputs.target for job in jobs])
        else:
            checks.cache_paths_distinct([(job.inputs.target.name, job.path) for job in jobs])
            bake_limits.check_disk_together(jobs)
        correspondence_files_distinct([job.inputs for job in jobs])
        self._announce_time(jobs)
        if factorise:
            # Factorised (and any core error raised) before the first frame, its stages shown.
            with Progress(context, 1, "bake: prepare", counted=False) as progress:
                for job in jobs:
                    job.inputs.prepared(progress.stage)
        # Echo what was used, so the redo panel shows it.
        self.source_rest, self.source_pose = rest.name, animated.name
        self.frame_start, self.frame_end = first, last
        return jobs

    def _announce_time(self, jobs):
        """A bake estimated to run for minutes says so before its first frame (the panel asked
        already, in the dialog: see draw)."""
        n_frames = len(jobs[0].frames)
        for warning in (bake_limits.time_warning(n_frames, bake_limits.job_time_targets(jobs)),
                        bake_limits.playback_warning(n_frames, self.output)):
            if warning and not self.interactive:
                self.report({"WARNING"}, warning)
                if bpy.app.background:  # reports print when the operator ends: this is before
                    print(f"liedt: WARNING: {warning}", flush=True)

    def _target_job(self, context, rest, rest_topology, rest_co, animated, animated_topology,
                    target, first, last):
        """The checked BakeJob of one target (nothing is created)."""
        topology = mesh_io.mesh_topology(target.data)
        checks.has_faces(target, topology)
        evaluated = animated.evaluated_get(context.evaluated_depsgraph_get()).data
        checks.evaluated_vertex_count(animated, len(evaluated.vertices), rest_topology.n_vertices)
        target_co = checks.checked_rest(target, "Target")
        inputs = TransferInputs(
            source_rest=rest, target=target, topology=topology, source_rest_co=rest_co,
            target_rest_co=target_co, method=METHODS[self.method],
            strength=float(self.strength),
            weights=checks.mask_weights(target, self.mask_vertex_group),
            joint_aware=self.joint_aware,
            world=use_world_space(self.space, rest, rest_co, target, target_co))
        inputs.source_rest_co = inputs.source_space(rest_co)
        inputs.target_rest_co = inputs.target_space(target_co)
        set_source_mesh(inputs, rest_topology, self.correspondence_file, self.correspondence)
        job = BakeJob(inputs, animated, list(range(first, last + 1)), self.output,
                      self.batch_size, carry_motion=self.object_motion == "CARRY")
        # The size check comes before anything per frame: a huge range is refused at once.
        if self.output == "PC2":
            self._check_pc2_output(job)
            bake_limits.check(job)
        elif self.output in cache_export.SUFFIXES:
            self._check_cache_output(job, context.view_layer)
            bake_limits.check(job)
        else:
            checks.mesh_not_shared(target, [(rest, "Source rest"), (animated, "Animated source")])
            bake_limits.check(job)
            job.key_names = self._check_shape_key_output(target, job.frames)
        return job

    def _check_pc2_output(self, job):
        setting, path = self._cache_setting(job.inputs.target)
        try:
            # A missing folder is made by the bake (and removed again if the bake fails).
            job.new_folders = pc2.missing_folders(path)
            if not job.new_folders:
                pc2.check_writable(path)
        except pc2.PC2Error as exc:
            raise InputError(f"Cannot write the cache: {exc}") from None
        target = job.inputs.target
        checks.cache_not_played_elsewhere(
            path, target, lambda p: os.path.normpath(bpy.path.abspath(p)))
        existing = output.liedt_mesh_cache(target)
        if not self.overwrite:
            if os.path.exists(path):
                raise InputError(f"Cache file {path} already exists: enable Overwrite to "
                                 "replace it")
            if existing is not None:
                raise InputError(f"'{target.name}' already has the liedt Mesh Cache modifier "
                                 f"'{existing.name}': enable Overwrite to re-bake")
        job.path, job.filepath_setting, job.existing_modifier = path, setting, existing

    def _cache_setting(self, target):
        """(setting, absolute path) of ``target``'s cache file: the path setting with its
        ``{target}`` filled in, refused when empty or relative to an unsaved .blend."""
        setting = self.filepath.replace("{target}", bpy.path.clean_name(target.name))
        if not setting:
            raise InputError("Cache file path is empty")
        if setting.startswith("//") and not bpy.data.filepath:
            raise InputError(f"Cache file '{setting}' is relative to the .blend file, which is not "
                             "saved yet: save it or give an absolute path")
        return setting, os.path.normpath(bpy.path.abspath(setting))

    def _cache_path(self, target):
        """The absolute path of ``target``'s cache file, checked writable (nothing is created)."""
        setting, path = self._cache_setting(target)
        try:
            pc2.check_writable(path)
        except pc2.PC2Error as exc:
            raise InputError(f"Cannot write the cache: {exc}") from None
        return setting, path

    def _check_cache_output(self, job, view_layer):
        """Alembic / USD: the file name fits the format, the target can be selected for the
        export, and an existing file is replaced only with Overwrite."""
        target = job.inputs.target
        _setting, path = self._cache_path(target)
        cache_export.check_suffix(path, self.output)
        if target.name not in view_layer.objects:
            raise InputError(f"Target '{target.name}' is not in the current view layer, so it "
                             "cannot be exported")
        if not self.overwrite and os.path.exists(path):
            raise InputError(f"Cache file {path} already exists: enable Overwrite to replace it")
        job.path = path

    def _check_shape_key_output(self, target, frames):
        if not self.shape_key_prefix:
            raise InputError("Shape key prefix is empty")
        names = [f"{self.shape_key_prefix}{f:04d}" for f in frames]
        keys = target.data.shape_keys
        if keys is not None and not self.overwrite:
            clashes = [n for n in names if n in keys.key_blocks]
            if clashes:
                raise InputError(f"'{target.name}' already has shape key '{clashes[0]}' "
                                 f"({len(clashes)} clash in total): enable Overwrite to replace "
                                 "them")
        if keys is not None and names and keys.reference_key.name in names:
            raise InputError(f"Shape key '{keys.reference_key.name}' is the target's basis and "
                             "cannot be baked")
        return names


def _dialog_frames(op, scene):
    first, last = ((scene.frame_start, scene.frame_end) if op.use_scene_range
                   else (op.frame_start, op.frame_end))
    return max(last - first + 1, 0)


def dialog_time_warning(op, scene):
    """The dialog's time estimate for the options as they are now set in it (frames, Joint-Aware),
    for the targets read when it opened; None for a bake of less than a minute."""
    joint = op.joint_aware and op.method != "OFFSET"
    return bake_limits.time_warning(_dialog_frames(op, scene),
                                    [(n, joint) for n in getattr(op, "_triangles", ())])


def dialog_playback_warning(op, scene):
    """The dialog's playback warning for its current frames and output (None: it plays fine)."""
    return bake_limits.playback_warning(_dialog_frames(op, scene), op.output)


def _target_triangles(op, context):
    """The triangle counts of the bake's targets for the dialog's time estimate (none when they
    cannot be read yet: execute then reports what is wrong)."""
    try:
        targets = read_targets(op, panel_settings(context))
    except InputError:
        return []
    return [len(t.data.loops) - 2 * len(t.data.polygons) for t in targets]


def _remove_previous_bake(target, prefix):
    """Overwrite: every key named <prefix><4 digits> of an earlier bake and its curves go, so
    frames outside the new range do not stay animated."""
    keys = target.data.shape_keys
    if keys is None:
        return
    pattern = re.compile(re.escape(prefix) + r"\d{4}")
    old = [kb.name for kb in keys.key_blocks
           if kb != keys.reference_key and pattern.fullmatch(kb.name)]
    drivers.remove_key_curves(target, old)
    for name in old:
        target.shape_key_remove(keys.key_blocks[name])


def _write_frame_shape_keys(target, frames, names, baked, current_frame):
    output.ensure_basis(target)
    shape_keys = target.data.shape_keys
    key_blocks = shape_keys.key_blocks
    # One pass over the names: key_blocks.get is a linear search (quadratic over 10^4 keys).
    existing = {kb.name for kb in key_blocks}
    first, last = frames[0], frames[-1]
    template = None  # the keyframe style keyframe_insert chose for the first new key
    for frame, name, positions in zip(frames, names, baked):
        new = name not in existing
        key = output.add_shape_key(target, name) if new else key_blocks[name]
        mesh_io.write_shape_key(key, positions)
        # The first frame holds before the range and the last after it, as a PC2 cache does.
        offs = [at for at in (frame - 1, frame + 1)
                if not (frame == first and at < first) and not (frame == last and at > last)]
        points = sorted([*((at, 0.0) for at in offs), (frame, 1.0)])
        if template is None or not new or not _add_curve_like(shape_keys, key, points, template):
            # keyframe_insert makes the key action (and its slot) as Blender does, with the
            # user's interpolation and handle preferences; the other keys' curves are made
            # directly (keyframe_insert looks its curve up among all of the action's, three times
            # per key: minutes over 10^4 keys).
            for at, value in points:
                key.value = value
                key.keyframe_insert("value", frame=at)
            if new and template is None:
                template = _curve_style(shape_keys, key)
        # What the keys evaluate to now (the next frame change would set it anyway).
        held = (frame == first and current_frame < first) or (frame == last
                                                              and current_frame > last)
        key.value = 1.0 if frame == current_frame or held else 0.0


def _value_path(key):
    return f'key_blocks["{bpy.utils.escape_identifier(key.name)}"].value'


def _curve_style(shape_keys, key):
    """(interpolation, left and right handle types) of the first keyframe of the key's value
    curve, what keyframe_insert chose from the user's preferences (None without that curve)."""
    path = _value_path(key)
    for curve in drivers.action_fcurves(shape_keys):
        if curve.data_path == path and len(curve.keyframe_points):
            point = curve.keyframe_points[0]
            return point.interpolation, point.handle_left_type, point.handle_right_type
    return None


def _add_curve_like(shape_keys, key, points, style):
    """The key's new value curve through ``points`` (frame, value), each keyframe in ``style``;
    False (nothing made) when the action has a curve of that path already."""
    try:
        curve = drivers.new_action_curve(shape_keys, _value_path(key))
    except RuntimeError:  # a curve left by a key of the same name
        return False
    curve.keyframe_points.add(len(points))
    curve.keyframe_points.foreach_set("co", [c for point in points for c in point])
    interpolation, left, right = style
    for point in curve.keyframe_points:
        point.interpolation = interpolation
        point.handle_left_type, point.handle_right_type = left, right
    curve.update()
    return True


# The modal bake works about STEP_SECONDS per timer tick, every TICK_SECONDS: the interface redraws
# and answers Esc between ticks.
TICK_SECONDS = 0.01
STEP_SECONDS = 0.04

_NAVIGATION_EVENTS = {"MOUSEMOVE", "INBETWEEN_MOUSEMOVE", "MIDDLEMOUSE", "WHEELUPMOUSE",
                      "WHEELDOWNMOUSE", "TRACKPADPAN", "TRACKPADZOOM", "MOUSEROTATE",
                      "NDOF_MOTION"}
