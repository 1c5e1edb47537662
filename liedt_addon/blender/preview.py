"""Live preview: the target follows the animated source while the user scrubs or plays, unbaked.

A preview is a shape key ``PREVIEW_KEY`` (value 1) on the target, rewritten after every frame change
by a ``frame_change_post`` handler from the source as Blender evaluated it, through the one cached
prepared transfer (``transfer_cache``). Its settings live in the data, as the ID property
``PREVIEW_PROPERTY`` of the target's Key datablock, so undo and redo bring a preview back or take it
away with the key itself; module state is only a cache of arrays.

Turning it off removes the key (and the basis and Key datablock, if the preview made them) and
restores the active shape key: the scene is as it was. Saving never writes a preview:
``save_pre`` takes the keys out and ``save_post`` puts them back. A render shows the preview as the
viewport does; during a UI render job the handler writes only with Render > Lock Interface on
(writing the data the render thread reads is unsafe otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np
from bpy.app.handlers import persistent

from . import checks, mesh_io, transfer_cache

PREVIEW_KEY = "liedt preview"
PREVIEW_PROPERTY = "liedt_preview"


@dataclass
class PreviewSettings:
    """What a preview transfers, stored on the target's Key datablock (names, not references)."""

    target: str
    source_rest: str
    animated: str
    method: str             # core method name
    strength: float
    mask: str               # vertex group of the target, "" for none
    made_key: bool = False  # the target had no shape keys: stop removes the whole Key
    active_index: int = 0   # the target's active shape key before the preview
    joint_aware: bool = True  # the core's adaptive joint weights, as Transfer Pose and Bake

    def as_property(self):
        return dict(vars(self))

    @classmethod
    def from_property(cls, prop):
        # A preview saved before a field existed takes its default (the property is the data's).
        fields = cls.__dataclass_fields__
        return cls(**{name: prop[name] for name in fields if name in prop})


@dataclass
class _Prepared:
    """Arrays of one preview's rest shapes, read once (the factorisation is transfer_cache's)."""

    topology: mesh_io.Topology
    source_rest_co: np.ndarray
    target_rest_co: np.ndarray
    weights: object

    def transfer(self, settings, posed):
        prepared = transfer_cache.prepared_transfer(self.topology, self.target_rest_co,
                                                    settings.method, bool(settings.joint_aware))
        return prepared(posed, strength=settings.strength, weights=self.weights,
                        source_rest=self.source_rest_co, target_rest=self.target_rest_co)


_prepared: dict[str, _Prepared] = {}      # by target name
_suspended: list[PreviewSettings] = []     # taken out for a save, put back after it
_warned_render = [False]
_paused = [0]  # bakes running: their frame changes are not previewed


def pause():
    """Stop updating previews until :func:`resume` (a bake steps through frames it evaluates
    itself; previewing each would only slow it down)."""
    _paused[0] += 1


def resume():
    _paused[0] = max(_paused[0] - 1, 0)


# -- state, as found in the data ---------------------------------------------------------------


def settings_of(target):
    """The preview settings of ``target`` (an Object), None when it has no preview."""
    keys = target.data.shape_keys if target is not None and target.type == "MESH" else None
    if keys is None or PREVIEW_PROPERTY not in keys or PREVIEW_KEY not in keys.key_blocks:
        return None
    return PreviewSettings.from_property(keys[PREVIEW_PROPERTY])


def active_previews():
    """(target object, settings) of every preview in the file."""
    found = []
    for keys in bpy.data.shape_keys:
        if PREVIEW_PROPERTY not in keys:
            continue
        settings = PreviewSettings.from_property(keys[PREVIEW_PROPERTY])
        target = bpy.data.objects.get(settings.target)
        if target is not None and target.type == "MESH" and target.data.shape_keys == keys:
            found.append((target, settings))
    return found


def is_active(target):
    return settings_of(target) is not None


# -- on and off --------------------------------------------------------------------------------


def start(context, settings, inputs):
    """Turn the preview on for checked ``inputs`` (a TransferInputs) and show the current frame.
    The factorisation is done (or found cached) before anything is added."""
    target = inputs.target
    inputs.prepared()
    _prepared[settings.target] = _Prepared(inputs.topology, inputs.source_rest_co,
                                           inputs.target_rest_co, inputs.weights)
    _add_key(target, settings)
    update(target, settings, context.evaluated_depsgraph_get())


def _add_key(target, settings):
    settings.made_key = target.data.shape_keys is None
    settings.active_index = target.active_shape_key_index
    if settings.made_key:
        target.shape_key_add(name="Basis", from_mix=False)
    key = target.shape_key_add(name=PREVIEW_KEY, from_mix=False)
    key.value = 1.0
    target.data.shape_keys[PREVIEW_PROPERTY] = settings.as_property()
    target.active_shape_key_index = settings.active_index


def stop(target):
    """Turn the preview of ``target`` off, leaving it as it was before; the settings it had."""
    settings = settings_of(target)
    if settings is None:
        return None
    keys = target.data.shape_keys
    if settings.made_key and len(keys.key_blocks) == 2:
        # Only the basis and preview made here: the target had no keys. batch_remove frees the
        # Key datablock (removing its blocks one by one leaves it orphaned).
        bpy.data.batch_remove([keys])
    else:  # keys added while previewing (a shape-key transfer or bake) stay, with the basis
        target.shape_key_remove(keys.key_blocks[PREVIEW_KEY])
        del keys[PREVIEW_PROPERTY]
        target.active_shape_key_index = min(settings.active_index, len(keys.key_blocks) - 1)
    target.data.update()
    _prepared.pop(settings.target, None)
    return settings


def stop_all():
    for target, _settings in active_previews():
        stop(target)


# -- per frame ---------------------------------------------------------------------------------


def _prepared_for(target, settings):
    prepared = _prepared.get(settings.target)
    if prepared is None:  # after undo, redo or loading a file: read the rest shapes again
        source_rest = bpy.data.objects[settings.source_rest]
        topology = mesh_io.mesh_topology(target.data)
        weights = checks.mask_weights(target, settings.mask)
        target_rest = target.data.shape_keys.reference_key
        prepared = _Prepared(topology,
                             mesh_io.rest_positions(source_rest).astype(np.float64),
                             mesh_io.read_shape_key(target_rest).astype(np.float64), weights)
        _prepared[settings.target] = prepared
    return prepared


def update(target, settings, depsgraph):
    """Write the transfer of the animated source as evaluated in ``depsgraph`` into the preview
    key of ``target``."""
    if target.mode == "EDIT":
        return  # the edit mesh would overwrite the key on leaving Edit Mode
    animated = bpy.data.objects[settings.animated]
    prepared = _prepared_for(target, settings)
    evaluated = animated.evaluated_get(depsgraph)
    if not evaluated.is_evaluated:
        # Not in this depsgraph: a render's, with the source hidden from renders (as sources
        # usually are). Its original mesh would be the unposed rest: use the view layer's.
        if bpy.app.is_job_running("RENDER"):
            return  # off the main thread: keep the preview already written for this frame
        evaluated = animated.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.data
    checks.evaluated_vertex_count(animated, len(mesh.vertices), prepared.topology.n_vertices)
    result = prepared.transfer(settings, mesh_io.read_positions(mesh))
    mesh_io.write_shape_key(target.data.shape_keys.key_blocks[PREVIEW_KEY], result)


def update_all(scene, depsgraph):
    """Every preview of ``scene`` at its current frame; a preview that fails is turned off with one
    line on the console (a handler must never raise)."""
    if _paused[0]:
        return
    if bpy.app.is_job_running("RENDER") and not scene.render.use_lock_interface:
        if not _warned_render[0]:
            print("liedt: live preview is not updated during a render unless Render > Lock "
                  "Interface is on; bake for final renders", flush=True)
            _warned_render[0] = True
        return
    for target, settings in active_previews():
        if scene.objects.get(target.name) is None:
            continue
        try:
            update(target, settings, depsgraph)
        except Exception as err:  # noqa: BLE001 (reported, then the preview stops)
            stop(target)
            print(f"liedt: live preview of '{settings.target}' stopped: {err}", flush=True)


# -- handlers ----------------------------------------------------------------------------------


@persistent
def _on_frame_change(scene, depsgraph=None):
    update_all(scene, depsgraph or bpy.context.evaluated_depsgraph_get())


@persistent
def _on_undo_redo(scene, *_args):
    # Undo and redo restore the data (preview key and settings included): the cached arrays may
    # belong to another state.
    _prepared.clear()
    update_all(scene, bpy.context.evaluated_depsgraph_get())


@persistent
def _on_save_pre(*_args):
    _suspended.clear()
    for target, _settings in active_previews():
        _suspended.append(stop(target))


@persistent
def _on_save_post(*_args):
    while _suspended:
        settings = _suspended.pop(0)
        target = bpy.data.objects.get(settings.target)
        if target is None:
            continue
        _add_key(target, settings)
    scene = bpy.context.scene
    if scene is not None:
        update_all(scene, bpy.context.evaluated_depsgraph_get())


@persistent
def _on_load_pre(*_args):
    _prepared.clear()
    _suspended.clear()
    _paused[0] = 0


HANDLERS = (
    (bpy.app.handlers.frame_change_post, _on_frame_change),
    (bpy.app.handlers.undo_post, _on_undo_redo),
    (bpy.app.handlers.redo_post, _on_undo_redo),
    (bpy.app.handlers.save_pre, _on_save_pre),
    (bpy.app.handlers.save_post, _on_save_post),
    (bpy.app.handlers.load_pre, _on_load_pre),
)


def register():
    for handlers, handler in HANDLERS:
        if handler not in handlers:
            handlers.append(handler)


def unregister():
    stop_all()
    for handlers, handler in HANDLERS:
        while handler in handlers:
            handlers.remove(handler)
    _prepared.clear()
    _suspended.clear()
    _paused[0] = 0
