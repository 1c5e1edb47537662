# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Live preview: the target follows the animated source while the user scrubs or plays, unbaked.

A preview is a shape key ``PREVIEW_KEY`` (value 1) on the target, rewritten after every frame change
by a ``frame_change_post`` handler from the source as Blender evaluated it, through the one cached
prepared transfer (``transfer_cache``). Its settings live in the data, as the ID property
``PREVIEW_PROPERTY`` of the target's Key datablock, so undo and redo bring a preview back or take it
away with the key itself; module state is only a cache of arrays, which notices an edited rest.

The settings hold the objects themselves (ID pointers, which follow a rename) and the target's
``session_uid``: a Key copied with its mesh (Shift+D) points at the copy but with another object's
uid, so the copy's frozen preview key is found and removed instead of being kept or saved.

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

from . import checks, mesh_io
from .options import MARKER_PREFIX

PREVIEW_KEY = "liedt preview"
PREVIEW_PROPERTY = "liedt_preview"


@dataclass
class PreviewSettings:
    """What a preview transfers, stored on the target's Key datablock. The objects are identified by
    their ``session_uid`` (kept through renames, undo and redo; a copy gets a new one); the names
    are the ones they had when the preview started (for messages). Not ID pointers: those would
    pull the sources into a render's depsgraph."""

    target: str
    source_rest: str
    animated: str
    method: str             # core method name
    strength: float
    mask: str               # vertex group of the target, "" for none
    world: bool = False     # the transfer's space (see transfer_inputs.use_world_space)
    made_key: bool = False  # the target had no shape keys: stop removes the whole Key
    active_index: int = 0   # the target's active shape key before the preview
    joint_aware: bool = True  # the core's adaptive joint weights, as Transfer Pose and Bake
    in_place: bool = False  # a target of another mesh bound in place (not fitted), as they do
    target_uid: int = 0
    source_rest_uid: int = 0
    animated_uid: int = 0

    def identify(self, target, source_rest, animated):
        """Record the objects' names and session uids."""
        for role, obj in (("target", target), ("source_rest", source_rest),
                          ("animated", animated)):
            setattr(self, role, obj.name)
            setattr(self, f"{role}_uid", obj.session_uid)

    def as_property(self):
        return {name: getattr(self, name) for name in self.__dataclass_fields__}

    @classmethod
    def from_property(cls, prop):
        """The settings stored in ``prop``; None if it is not a whole one (then stale). A field
        added since the preview was saved takes its default."""
        try:
            return cls(**{name: prop[name] for name in cls.__dataclass_fields__ if name in prop})
        except (KeyError, TypeError):
            return None

    def object(self, role, objects=None):
        """The object of ``role`` ("target", "source_rest", "animated") now, by its session uid;
        None when it is gone. ``objects``: {session_uid: Object}, when already gathered."""
        uid = getattr(self, f"{role}_uid")
        if objects is not None:
            return objects.get(uid)
        return next((o for o in bpy.data.objects if o.session_uid == uid), None)

    def owns(self, keys, objects=None):
        """This Key is the preview's own (not a copy made with a duplicated mesh)."""
        target = self.object("target", objects)
        return (target is not None and target.type == "MESH"
                and target.data.shape_keys == keys)


def _objects_by_uid():
    return {o.session_uid: o for o in bpy.data.objects}


@dataclass
class _Prepared:
    """One preview's rest shapes as read (the factorisation is transfer_cache's); ``rest`` keeps
    the raw local arrays so that an edited rest is noticed, ``placed`` what else the read
    depended on (:func:`_placed`), so that a change of it is too (:meth:`current`)."""

    inputs: object  # TransferInputs
    rest: tuple  # (source rest, target rest) local positions, float32, as read
    placed: tuple = ()

    def __post_init__(self):
        self.placed = _placed(self.inputs)

    def current(self, settings, target):
        """True while the source and target rests are still the ones read, and what else the
        read depended on is as it was."""
        source_rest, target_rest = self.rest
        inputs = self.inputs
        return (inputs.source_rest == settings.object("source_rest")
                and _same(mesh_io.rest_positions(inputs.source_rest), source_rest)
                and _same(mesh_io.rest_positions(target), target_rest)
                and _placed(inputs) == self.placed)

    def transfer(self, posed, animated):
        inputs = self.inputs
        return inputs.to_target_local(inputs.transfer(inputs.source_space(posed, animated)))


def _matrix(m):
    return tuple(np.array(m, np.float64).ravel().tolist())


def _placed(inputs):
    """What the inputs were read with besides the rest shapes: in world space the two objects'
    rotations and scales; another mesh's marker groups (by name: Add Marker tells the preview
    itself when it adds one, :func:`forget`); bound in place, the target's own transform (its
    location, rotation and scale, its parent) and the source rest's, so that a garment moved on
    the body binds again, and one parented to the animated body does not bind again each frame
    (its world matrix moves with the animation; the bake binds once too)."""
    source, target = inputs.source_rest, inputs.target
    out = []
    if inputs.world:
        out += [_matrix(np.array(o.matrix_world)[:3, :3]) for o in (source, target)]
    if inputs.cross:
        out += [tuple(sorted(g.name for g in o.vertex_groups if g.name.startswith(MARKER_PREFIX)))
                for o in (source, target)]
    if inputs.in_place:
        out += [_matrix(target.matrix_basis), _matrix(target.matrix_parent_inverse),
                target.parent.session_uid if target.parent is not None else None,
                _matrix(source.matrix_world)]
    return tuple(out)


def forget(*objects):
    """Read again, at the next frame, every preview whose source rest or target is one of
    ``objects`` (an operator changed what the preview read from them)."""
    for uid, prepared in list(_prepared.items()):
        if prepared.inputs.source_rest in objects or prepared.inputs.target in objects:
            del _prepared[uid]


def _same(a, b):
    return a.shape == b.shape and np.array_equal(a, b)


_prepared: dict[int, _Prepared] = {}      # by target session_uid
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
    """The preview settings of ``target`` (an Object), None when it has no preview of its own."""
    keys = target.data.shape_keys if target is not None and target.type == "MESH" else None
    if keys is None or PREVIEW_PROPERTY not in keys or PREVIEW_KEY not in keys.key_blocks:
        return None
    settings = PreviewSettings.from_property(keys[PREVIEW_PROPERTY])
    if settings is None or settings.object("target") != target or not settings.owns(keys):
        return None
    return settings


def active_previews():
    """(target object, settings) of every preview in the file; a preview Key that is not its
    target's own (copied with a duplicated mesh, or left in a file) loses its preview first."""
    found = []
    objects = None
    for keys in list(bpy.data.shape_keys):
        if PREVIEW_PROPERTY not in keys:
            continue
        objects = _objects_by_uid() if objects is None else objects
        settings = PreviewSettings.from_property(keys[PREVIEW_PROPERTY])
        if settings is not None and settings.owns(keys, objects) \
                and PREVIEW_KEY in keys.key_blocks:  # (a preview key deleted by hand: stale)
            found.append((settings.object("target", objects), settings))
        else:
            _strip_copy(keys, settings)
    return found


def _strip_copy(keys, settings):
    """Take the frozen preview out of a Key that holds it without being previewed."""
    users = [o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys == keys]
    if not users:
        del keys[PREVIEW_PROPERTY]
        return
    blocks = keys.key_blocks
    if settings is not None and settings.made_key and len(blocks) == 2 and PREVIEW_KEY in blocks:
        bpy.data.batch_remove([keys])
    else:
        if PREVIEW_KEY in blocks:
            users[0].shape_key_remove(blocks[PREVIEW_KEY])
        del keys[PREVIEW_PROPERTY]
    users[0].data.update()


def is_active(target):
    return settings_of(target) is not None


# -- on and off --------------------------------------------------------------------------------


def start(context, settings, inputs, replace=False):
    """Turn the preview on for checked ``inputs`` (a TransferInputs) and show the current frame;
    ``replace``: the target's running preview is turned off first. The factorisation and the first
    frame's transfer are done before anything is changed, so a setting the core refuses leaves the
    target as it was (a running preview running)."""
    target = inputs.target
    inputs.prepared()
    settings.world = inputs.world
    prepared = _Prepared(inputs, (mesh_io.rest_positions(inputs.source_rest),
                                  mesh_io.rest_positions(target)))
    first = _transferred(target, settings, prepared, context.evaluated_depsgraph_get())
    if replace:
        stop(target)
    _prepared[target.session_uid] = prepared
    _add_key(target, settings)
    if first is not None:
        mesh_io.write_shape_key(target.data.shape_keys.key_blocks[PREVIEW_KEY], first)
        target.data.update()  # evaluated again with the key written (a render reads that)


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
    _prepared.pop(target.session_uid, None)
    return settings


def stop_all():
    for target, _settings in active_previews():
        stop(target)


# -- per frame ---------------------------------------------------------------------------------


def _read_inputs(target, settings):
    """The preview's TransferInputs read from the data as it is now (after undo, redo, loading a
    file, or an edited rest)."""
    from .operators.transfer_inputs import (  # the operators import this module
        TransferInputs,
        set_source_mesh,
    )

    source_rest = settings.object("source_rest")
    if source_rest is None or source_rest.type != "MESH":
        raise checks.InputError(f"its source rest '{settings.source_rest}' is gone")
    source_co = mesh_io.rest_positions(source_rest)
    target_co = mesh_io.rest_positions(target)
    inputs = TransferInputs(
        source_rest=source_rest, target=target, topology=mesh_io.mesh_topology(target.data),
        source_rest_co=source_co.astype(np.float64), target_rest_co=target_co.astype(np.float64),
        method=settings.method, strength=settings.strength,
        weights=checks.mask_weights(target, settings.mask), joint_aware=bool(settings.joint_aware),
        world=settings.world)
    inputs.source_rest_co = inputs.source_space(inputs.source_rest_co)
    inputs.target_rest_co = inputs.target_space(inputs.target_rest_co)
    # Another mesh: the markers too (read again), and bound in place as when it started.
    set_source_mesh(inputs, mesh_io.mesh_topology(source_rest.data),
                    correspondence="IN_PLACE" if settings.in_place else "FIT")
    return _Prepared(inputs, (source_co, target_co))


def _prepared_for(target, settings):
    prepared = _prepared.get(target.session_uid)
    if prepared is None or not prepared.current(settings, target):
        prepared = _prepared[target.session_uid] = _read_inputs(target, settings)
    return prepared


def _transferred(target, settings, prepared, depsgraph):
    """The transfer of the animated source as evaluated in ``depsgraph`` (target-local), None when
    this depsgraph cannot give it (a render's off the main thread)."""
    animated = settings.object("animated")
    if animated is None:
        raise checks.InputError(f"its animated source '{settings.animated}' is gone")
    evaluated = animated.evaluated_get(depsgraph)
    if not evaluated.is_evaluated:
        # Not in this depsgraph: a render's, with the source hidden from renders (as sources
        # usually are). Its original mesh would be the unposed rest: use the view layer's.
        if bpy.app.is_job_running("RENDER"):
            return None  # off the main thread: keep the preview already written for this frame
        evaluated = animated.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.data
    checks.evaluated_vertex_count(animated, len(mesh.vertices),
                                  prepared.inputs.source_vertex_count)
    return prepared.transfer(mesh_io.read_positions(mesh).astype(np.float64), animated)


def update(target, settings, depsgraph):
    """Write the transfer of the animated source as evaluated in ``depsgraph`` into the preview
    key of ``target``."""
    if target.mode == "EDIT":
        return  # the edit mesh would overwrite the key on leaving Edit Mode
    result = _transferred(target, settings, _prepared_for(target, settings), depsgraph)
    if result is not None:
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
            print(f"liedt: live preview of '{target.name}' stopped: {err}", flush=True)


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
        target = settings.object("target")
        if target is None or target.type != "MESH":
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


@persistent
def _on_load_post(*_args):
    # A file never holds a preview; one that does (an autosave) loses it on loading: its session
    # uids belong to the session that wrote it.
    for keys in [k for k in bpy.data.shape_keys if PREVIEW_PROPERTY in k]:
        _strip_copy(keys, PreviewSettings.from_property(keys[PREVIEW_PROPERTY]))


HANDLERS = (
    (bpy.app.handlers.frame_change_post, _on_frame_change),
    (bpy.app.handlers.undo_post, _on_undo_redo),
    (bpy.app.handlers.redo_post, _on_undo_redo),
    (bpy.app.handlers.save_pre, _on_save_pre),
    (bpy.app.handlers.save_post, _on_save_post),
    (bpy.app.handlers.load_pre, _on_load_pre),
    (bpy.app.handlers.load_post, _on_load_post),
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
