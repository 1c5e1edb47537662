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

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..core import LiedtError, pc2
from . import mesh_io
from .properties import METHOD_ITEMS, METHODS, STRENGTH_MAX, STRENGTH_MIN

# Modifiers cannot hold custom properties: the name marks the one liedt manages, so "replace"
# never touches a user's own Mesh Cache modifier.
MODIFIER_NAME = "liedt Mesh Cache"

# Newer Blender warns about "//" in paths not declared blend-relative; older ones lack the flag.
_BLEND_RELATIVE = (
    {'PATH_SUPPORTS_BLEND_RELATIVE'}
    if "is_path_supports_blend_relative" in bpy.types.Property.bl_rna.properties
    else set()
)


# Seconds spent in each phase of the last bake (read by bench/bench_bake.py).
last_timings: dict[str, float] = {}


class BakeInputError(Exception):
    """Bad user input found before any work; its message is reported as-is."""


def _panel_settings(scene):
    return getattr(scene, "liedt", None)


def _object_from(scene, name: str, panel_attr: str, label: str, required: bool = True):
    """Object named by the operator property, else the panel picker, else None/error."""
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise BakeInputError(f"{label}: no object named '{name}'")
        return obj
    settings = _panel_settings(scene)
    picked = getattr(settings, panel_attr, None) if settings is not None else None
    if isinstance(picked, str):
        picked = bpy.data.objects.get(picked) if picked else None
    if picked is None and required:
        raise BakeInputError(f"{label} is empty: name it or pick it in the liedt panel")
    return picked


def _require_mesh(obj, label: str):
    if obj.type != 'MESH':
        raise BakeInputError(f"{label} '{obj.name}' is not a mesh (it is {obj.type.lower()})")


def _check_same_connectivity(reference, other, reference_obj, other_obj):
    if other.n_vertices != reference.n_vertices:
        raise BakeInputError(
            f"'{other_obj.name}' has {other.n_vertices} vertices but '{reference_obj.name}' has "
            f"{reference.n_vertices}: the meshes need the same connectivity"
        )
    polygon = mesh_io.first_differing_polygon(reference, other)
    if polygon is not None:
        raise BakeInputError(
            f"'{other_obj.name}' and '{reference_obj.name}' have {other.n_vertices} vertices but "
            f"different polygons: polygon {polygon} is the first that differs"
        )


class LIEDT_OT_bake_animation(bpy.types.Operator):
    """Bake the source's animation over a frame range onto the target (PC2 cache or shape keys)"""

    bl_idname = "liedt.bake_animation"
    bl_label = "Bake Animation"
    bl_options = {'REGISTER', 'UNDO'}  # noqa: RUF012 - Blender reads a plain set

    source_rest: StringProperty(
        name="Source Rest",
        description="Object whose mesh (without modifiers) is the source rest shape; empty: the "
        "panel's picker, or the animated source's own undeformed mesh",
    )
    source_pose: StringProperty(
        name="Animated Source",
        description="Animated object evaluated at every frame (armature, shape keys, modifiers); "
        "empty: the panel's source pose picker, or the source rest object itself",
    )
    target: StringProperty(
        name="Target", description="Object receiving the animation; empty: the panel's picker"
    )
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default='LIE')
    strength: FloatProperty(
        name="Strength", description="Geodesic fraction of the deformation: 0 rest, 1 full",
        default=1.0, min=STRENGTH_MIN, max=STRENGTH_MAX,
    )
    mask_vertex_group: StringProperty(
        name="Mask",
        description="Optional target vertex group whose weights scale the deformation per vertex",
    )
    frame_start: IntProperty(name="Start Frame", default=1)
    frame_end: IntProperty(name="End Frame", default=250)
    use_scene_range: BoolProperty(
        name="Scene Range", description="Bake the scene's frame range instead of start/end",
        default=False,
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
    replace: BoolProperty(
        name="Replace Existing",
        description="Overwrite an existing cache file, liedt Mesh Cache modifier or baked shape "
        "keys of the same names (otherwise the bake is cancelled)",
        default=False,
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
        self.use_ui_defaults(context)
        return context.window_manager.invoke_props_dialog(self)

    def use_ui_defaults(self, context):
        """Options the caller did not set follow the panel's settings and the scene's range."""
        settings = _panel_settings(context.scene)
        if settings is not None:
            for name in ("method", "strength", "mask_vertex_group"):
                if not self.properties.is_property_set(name) and hasattr(settings, name):
                    setattr(self, name, getattr(settings, name))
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
        layout.prop(self, "replace")
        layout.prop(self, "batch_size")

    def execute(self, context):
        scene = context.scene
        last_timings.clear()
        started = time.perf_counter()
        try:
            job = self._prepare(context)
        except (BakeInputError, LiedtError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        last_timings["prepare"] = time.perf_counter() - started

        frame, subframe = scene.frame_current, scene.frame_subframe
        writer = None
        try:
            if job["output"] == 'PC2':
                writer = pc2.PC2Writer(job["path"], job["n_vertices"], job["frames"][0], 1.0)
            baked = _bake_frames(context, job, writer, self._progress(context, len(job["frames"])))
            if writer is not None:
                tic = time.perf_counter()
                writer.close()
                last_timings["write"] += time.perf_counter() - tic
        except (BakeInputError, LiedtError) as exc:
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
            _set_up_mesh_cache(target, job["filepath_setting"], job["frames"][0],
                               job["existing_modifier"])
            self.report({'INFO'}, f"Baked {n} frames onto '{target.name}' into {job['path']}")
        else:
            _write_frame_shape_keys(target, job["frames"], job["key_names"], baked)
            self.report({'INFO'}, f"Baked {n} frames onto '{target.name}' as shape keys")
        last_timings["output"] = time.perf_counter() - tic
        last_timings["total"] = time.perf_counter() - started
        return {'FINISHED'}

    # -- validation (nothing is created or changed here) -------------------------------------

    def _prepare(self, context) -> dict:
        scene = context.scene
        if not self.use_modifiers:
            raise BakeInputError(
                "Bake Animation evaluates the animated source with its modifiers; "
                "use_modifiers=False is not supported here"
            )
        if self.use_scene_range:
            first, last = scene.frame_start, scene.frame_end
        else:
            first, last = self.frame_start, self.frame_end
        if last < first:
            raise BakeInputError(f"frame end ({last}) is before frame start ({first})")

        rest_obj = _object_from(scene, self.source_rest, "source_rest", "Source rest",
                                required=False)
        settings = _panel_settings(scene)
        if self.source_pose or getattr(settings, "source_pose_type", 'OBJECT') == 'OBJECT':
            anim_obj = _object_from(scene, self.source_pose, "source_pose", "Animated source",
                                    required=False)
        else:  # the panel's pose is a shape key of the rest object, which is then the animated one
            anim_obj = None
        if rest_obj is None and anim_obj is None:
            raise BakeInputError(
                "Source is empty: name the animated source or pick it in the liedt panel"
            )
        anim_obj = anim_obj or rest_obj
        rest_obj = rest_obj or anim_obj
        target = _object_from(scene, self.target, "target", "Target")
        for obj, label in ((rest_obj, "Source rest"), (anim_obj, "Animated source"),
                           (target, "Target")):
            _require_mesh(obj, label)
        if target in (rest_obj, anim_obj):
            raise BakeInputError(f"'{target.name}' is used both as source and as target")
        if anim_obj.name not in context.view_layer.objects:
            raise BakeInputError(
                f"Animated source '{anim_obj.name}' is not in the current view layer, so it "
                "cannot be evaluated"
            )

        topology = mesh_io.mesh_topology(rest_obj.data)
        for obj in (anim_obj, target):
            _check_same_connectivity(topology, mesh_io.mesh_topology(obj.data), rest_obj, obj)
        evaluated = anim_obj.evaluated_get(context.evaluated_depsgraph_get()).data
        if len(evaluated.vertices) != topology.n_vertices:
            raise BakeInputError(_changed_topology_message(anim_obj, evaluated, topology))

        weights = None
        if self.mask_vertex_group:
            if self.mask_vertex_group not in target.vertex_groups:
                raise BakeInputError(
                    f"Target '{target.name}' has no vertex group '{self.mask_vertex_group}'"
                )
            weights = mesh_io.vertex_group_weights(target, self.mask_vertex_group)

        job = {
            "anim_obj": anim_obj, "target": target, "n_vertices": topology.n_vertices,
            "topology": topology,
            "frames": list(range(first, last + 1)), "output": self.output,
            "batch_size": self.batch_size, "strength": self.strength, "weights": weights,
        }
        if self.output == 'PC2':
            job.update(self._check_pc2_output(target))
        else:
            job["key_names"] = self._check_shape_key_output(target, job["frames"])

        source_rest = mesh_io.rest_positions(rest_obj)
        transfer = mesh_io.prepared_transfer(
            topology, mesh_io.rest_positions(target), METHODS[self.method], source_rest
        )
        job["transfer"] = transfer
        # The cache is keyed on the target only: a source rest other than the one it was prepared
        # for is passed on each call (which rebuilds the per-triangle source frames per batch).
        same_rest = np.array_equal(transfer.source_rest, source_rest.astype(np.float64))
        job["source_rest"] = None if same_rest else source_rest
        return job

    def _check_pc2_output(self, target) -> dict:
        setting = self.filepath
        if not setting:
            raise BakeInputError("Cache file path is empty")
        if setting.startswith("//") and not bpy.data.filepath:
            raise BakeInputError(
                f"Cache file '{setting}' is relative to the .blend file, which is not saved yet: "
                "save it or give an absolute path"
            )
        path = os.path.normpath(bpy.path.abspath(setting))
        try:
            pc2.check_writable(path)
        except pc2.PC2Error as exc:
            raise BakeInputError(f"Cannot write the cache: {exc}") from None
        existing = _liedt_mesh_cache(target)
        if not self.replace:
            if os.path.exists(path):
                raise BakeInputError(
                    f"Cache file {path} already exists: enable Replace Existing to overwrite it"
                )
            if existing is not None:
                raise BakeInputError(
                    f"'{target.name}' already has the liedt Mesh Cache modifier "
                    f"'{existing.name}': enable Replace Existing to re-bake"
                )
        return {"path": path, "filepath_setting": setting, "existing_modifier": existing}

    def _check_shape_key_output(self, target, frames) -> list[str]:
        if not self.shape_key_prefix:
            raise BakeInputError("Shape key prefix is empty")
        names = [f"{self.shape_key_prefix}{f:04d}" for f in frames]
        keys = target.data.shape_keys
        if keys is not None and not self.replace:
            clashes = [n for n in names if n in keys.key_blocks]
            if clashes:
                raise BakeInputError(
                    f"'{target.name}' already has shape key '{clashes[0]}' "
                    f"({len(clashes)} clash in total): enable Replace Existing to overwrite"
                )
        if keys is not None and names and keys.reference_key.name in names:
            raise BakeInputError(
                f"Shape key '{keys.reference_key.name}' is the target's basis and cannot be baked"
            )
        return names

    @staticmethod
    def _progress(context, total: int):
        """Callback(done) reporting progress: window manager in the UI, stdout in background."""
        if bpy.app.background:
            def report(done):
                print(f"liedt bake: {done}/{total} frames", flush=True)
            return report
        wm = context.window_manager
        if context.window is None or wm is None:
            return lambda done: None
        wm.progress_begin(0, total)

        def report(done):
            wm.progress_update(done)
            if done >= total:
                wm.progress_end()
        return report


def _bake_frames(context, job, writer, progress):
    """Evaluate, transfer and write every frame; return the shape-key results if any."""
    scene = context.scene
    frames, batch_size = job["frames"], job["batch_size"]
    n_vertices, anim_obj, transfer = job["n_vertices"], job["anim_obj"], job["transfer"]
    keep = job["output"] == 'SHAPE_KEYS'
    baked = np.empty((len(frames), n_vertices, 3), np.float32) if keep else None
    batch = np.empty((min(batch_size, len(frames)), n_vertices, 3), np.float32)
    done = 0
    last_timings.update(evaluate=0.0, transfer=0.0, write=0.0)
    try:
        while done < len(frames):
            chunk = frames[done:done + batch_size]
            tic = time.perf_counter()
            for k, frame in enumerate(chunk):
                scene.frame_set(frame)
                evaluated = anim_obj.evaluated_get(context.evaluated_depsgraph_get())
                mesh = evaluated.data
                if len(mesh.vertices) != n_vertices:
                    raise BakeInputError(f"At frame {frame}: " + _changed_topology_message(
                        anim_obj, mesh, job["topology"]))
                batch[k] = mesh_io.read_positions(mesh)
            toc = time.perf_counter()
            result = transfer(batch[:len(chunk)], strength=job["strength"],
                              weights=job["weights"], source_rest=job["source_rest"])
            tac = time.perf_counter()
            if writer is not None:
                writer.write(result)
            if keep:
                baked[done:done + len(chunk)] = result
            done += len(chunk)
            last_timings["evaluate"] += toc - tic
            last_timings["transfer"] += tac - toc
            last_timings["write"] += time.perf_counter() - tac
            progress(done)
    finally:
        if done < len(frames):
            progress(len(frames))  # closes the UI progress bar on failure too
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
    modifier.flip_axis = (False, False, False)
    return modifier


def _write_frame_shape_keys(target, frames, names, baked):
    if target.data.shape_keys is None:
        basis = target.shape_key_add(name="Basis", from_mix=False)
        basis.value = 0.0
    key_blocks = target.data.shape_keys.key_blocks
    for frame, name, positions in zip(frames, names, baked):
        key = key_blocks.get(name)
        if key is None:
            key = target.shape_key_add(name=name, from_mix=False)
        mesh_io.write_shape_key(key, positions)
        # Blender 5.0 creates keys at 1.0: the value is set, then keyed off/on/off.
        for at, value in ((frame - 1, 0.0), (frame + 1, 0.0), (frame, 1.0)):
            key.value = value
            key.keyframe_insert("value", frame=at)
        key.value = 0.0


CLASSES = (LIEDT_OT_bake_animation,)
