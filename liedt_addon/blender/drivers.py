# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Shape-key drivers and key actions carried from a source Key to a target Key.

Driver variables that read the source object, its mesh or its Key are retargeted to the target's;
bones and other objects are kept. A driver that would read something the target lacks is not
created (it would only show as an error) but reported; a custom property of the source that the
target lacks is copied onto it first (value and UI settings), so the driver reads the target's.
Key-action curves are copied (a new action, renamed to the target's key names; a target that
already has a key action of its own gains the curves, keeping those of earlier transfers) or the
action itself is assigned.

Actions are slotted from Blender 4.4 (F-curves live in a channel bag per slot) and flat before;
:func:`action_fcurves` hides the difference.
"""

import re

import bpy

from .checks import InputError

_KEY_PATH = re.compile(r'key_blocks\["((?:[^"\\]|\\.)*)"\]')
_CUSTOM_PROPERTY = re.compile(r'\["((?:[^"\\]|\\.)*)"\]')


def action_fcurves(id_data):
    """The F-curves that animate ``id_data`` through its assigned action (empty without one)."""
    anim = id_data.animation_data
    action = None if anim is None else anim.action
    if action is None:
        return ()
    return _fcurves_of(action, getattr(anim, "action_slot", None))


def _fcurves_of(action, slot):
    if getattr(action, "slots", None) is not None and slot is not None:
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(action, slot)
        return () if bag is None else bag.fcurves
    return getattr(action, "fcurves", ())


def _unescape(name):
    return name.replace('\\"', '"').replace("\\\\", "\\")


def _rename_keys(path, names):
    """``path`` with each ``key_blocks["a"]`` renamed by ``names`` (source -> target name); None
    when it names a key that is not in ``names``."""
    missing = []

    def swap(match):
        source = _unescape(match.group(1))
        if source not in names:
            missing.append(source)
            return match.group(0)
        return f'key_blocks["{bpy.utils.escape_identifier(names[source])}"]'

    renamed = _KEY_PATH.sub(swap, path)
    return None if missing else renamed


def _copy_rna(source, dest, skip=()):
    """Copy the writable plain properties (not pointers or collections) of one struct to another."""
    for prop in source.bl_rna.properties:
        name = prop.identifier
        if name in skip or name == "rna_type" or prop.is_readonly:
            continue
        if prop.type in {"POINTER", "COLLECTION"}:
            continue
        try:
            setattr(dest, name, getattr(source, name))
        except (AttributeError, TypeError, ValueError):
            pass  # e.g. a property only valid for another modifier type


def _copy_curve(source, dest):
    """Keyframes, extrapolation and modifiers of F-curve ``source`` onto ``dest``."""
    dest.extrapolation = source.extrapolation
    for modifier in list(dest.modifiers):
        dest.modifiers.remove(modifier)
    if len(source.keyframe_points):
        dest.keyframe_points.add(len(source.keyframe_points))
        for src, dst in zip(source.keyframe_points, dest.keyframe_points):
            for name in ("co", "handle_left_type", "handle_right_type", "handle_left",
                         "handle_right", "interpolation", "easing"):
                setattr(dst, name, getattr(src, name))
    for modifier in source.modifiers:
        new = dest.modifiers.new(modifier.type)
        _copy_rna(modifier, new, skip={"type", "active"})
    dest.update()


def _copyable_property(source_id, path):
    """The name of the custom property ``path`` reads on ``source_id`` when it is one that can be
    copied (a top-level ``["name"]`` holding a number, string or array), else None."""
    match = _CUSTOM_PROPERTY.fullmatch(path)
    if match is None:
        return None
    name = _unescape(match.group(1))
    value = source_id.get(name) if source_id is not None else None
    if isinstance(value, bool | int | float | str):
        return name
    if hasattr(value, "to_list") and all(isinstance(v, bool | int | float) for v in value):
        return name
    return None


def copy_custom_property(source_id, target_id, name):
    """Custom property ``name`` of ``source_id`` onto ``target_id``: value, range, soft range,
    step, precision, default, subtype and description (what ``id_properties_ui`` holds)."""
    value = source_id[name]
    target_id[name] = value.to_list() if hasattr(value, "to_list") else value
    try:
        ui = source_id.id_properties_ui(name).as_dict()
    except TypeError:  # a string property of older Blender versions has no UI data
        return
    target_id.id_properties_ui(name).update(**ui)


class _Retarget:
    def __init__(self, source, target, names):
        self.source, self.target, self.names = source, target, names
        self.ids = {source: target, source.data: target.data,
                    source.data.shape_keys: target.data.shape_keys}
        self.to_copy = []  # (source ID, target ID, property name) the current driver needs

    def variable(self, var, new_var, key_name):
        """Copy driver variable ``var`` into ``new_var``; a reason string if it cannot be."""
        new_var.name, new_var.type = var.name, var.type
        for old, new in zip(var.targets, new_var.targets):
            if var.type == "SINGLE_PROP":
                new.id_type = old.id_type
            mapped = self.ids.get(old.id, old.id)
            if mapped is not None:
                new.id = mapped
            for name in ("bone_target", "transform_type", "transform_space", "rotation_mode",
                         "context_property", "use_fallback_value", "fallback_value"):
                if hasattr(old, name):
                    setattr(new, name, getattr(old, name))
            path = old.data_path
            if path and old.id in self.ids:
                path = _rename_keys(path, self.names) if "key_blocks[" in path else path
                if path is None:
                    return (f"driver of '{key_name}' reads a shape key of '{self.source.name}' "
                            f"that was not transferred ({old.data_path})")
            new.data_path = path
            if var.type == "SINGLE_PROP" and new.id is not None and path:
                try:
                    new.id.path_resolve(path)
                except ValueError:
                    name = (_copyable_property(old.id, path)
                            if old.id in self.ids and new.id == self.ids[old.id] else None)
                    if name is None:
                        return (f"driver of '{key_name}' reads '{path}', which '{new.id.name}' "
                                "does not have")
                    self.to_copy.append((old.id, new.id, name))
            if old.bone_target and getattr(new.id, "pose", None) is not None \
                    and old.bone_target not in new.id.pose.bones:
                return (f"driver of '{key_name}' reads bone '{old.bone_target}', which "
                        f"'{new.id.name}' does not have")
        return None


def carry_key_animation(source, target, names, mode):
    """Drivers and key action of ``source``'s Key onto ``target``'s, for the keys in ``names``
    (source key name -> target key name). ``mode``: "COPY", "SHARE" or "NONE". Returns
    ({"drivers": n, "curves": n, "properties": [custom properties copied], "action": the target's
    earlier key action the curves were added to or None, "kept": its curves of other keys},
    [reasons something was not carried])."""
    carried = {"drivers": 0, "curves": 0, "properties": [], "action": None, "kept": 0}
    not_carried = []
    source_key, target_key = source.data.shape_keys, target.data.shape_keys
    if mode == "NONE" or source_key is None or source_key.animation_data is None:
        return carried, not_carried
    retarget = _Retarget(source, target, names)
    for curve in source_key.animation_data.drivers:
        path = _rename_keys(curve.data_path, names) if "key_blocks[" in curve.data_path else None
        if path is None:
            continue  # a key left out by the filter (or not a key property)
        key_name = names[_unescape(_KEY_PATH.search(curve.data_path).group(1))]
        anim = target_key.animation_data_create()
        old = anim.drivers.find(path, index=curve.array_index)
        if old is not None:
            anim.drivers.remove(old)
        new = anim.drivers.new(path, index=curve.array_index)
        driver, new_driver = curve.driver, new.driver
        new_driver.type = driver.type
        new_driver.use_self = driver.use_self
        reason = None
        retarget.to_copy.clear()
        for var in driver.variables:
            reason = retarget.variable(var, new_driver.variables.new(), key_name)
            if reason:
                break
        if reason:
            anim.drivers.remove(new)
            not_carried.append(reason)
            continue
        for source_id, target_id, name in retarget.to_copy:  # only for a driver that is kept
            if name not in target_id:
                copy_custom_property(source_id, target_id, name)
                carried["properties"].append(f"'{name}' of '{source_id.name}'")
        new_driver.expression = driver.expression
        _copy_curve(curve, new)
        carried["drivers"] += 1
    _carry_action(source_key, target_key, names, mode, carried, not_carried)
    return carried, not_carried


def _carry_action(source_key, target_key, names, mode, carried, not_carried):
    anim = source_key.animation_data
    action = anim.action
    if action is None:
        return
    slot = getattr(anim, "action_slot", None)
    curves = [c for c in _fcurves_of(action, slot) if "key_blocks[" in c.data_path]
    wanted = [c for c in curves if _rename_keys(c.data_path, names) is not None]
    if not wanted:
        return
    if mode == "SHARE":
        renamed = [c.data_path for c in wanted if _rename_keys(c.data_path, names) != c.data_path]
        if renamed:
            not_carried.append(f"the shared action '{action.name}' animates {renamed[0]} "
                               "under the source's key name (renamed on the target): use Copy")
        new_action = action
    else:
        new_action = action.copy()
        new_action.name = f"{target_key.user.name}_{action.name}"
    target_anim = target_key.animation_data_create()
    earlier = target_anim.action
    earlier_slot = getattr(target_anim, "action_slot", None)
    target_anim.action = new_action
    if slot is not None and hasattr(target_anim, "action_slot"):
        target_anim.action_slot = new_action.slots[slot.identifier]
    if mode == "SHARE":
        carried["curves"] += len(wanted) - len(renamed)
        if earlier is not None and earlier != new_action and earlier.users == 0:
            bpy.data.actions.remove(earlier)  # curveless (check_share): not left orphaned
        return
    for curve in list(_fcurves_of(new_action, getattr(target_anim, "action_slot", None))):
        path = _rename_keys(curve.data_path, names) if "key_blocks[" in curve.data_path else None
        if path is None:
            _remove_curve(new_action, target_anim, curve)
            continue
        curve.data_path = path
        carried["curves"] += 1
    if earlier is not None and earlier != new_action:
        _merge_into_earlier(target_anim, new_action, earlier, earlier_slot, carried)


def _merge_into_earlier(target_anim, new_action, earlier, earlier_slot, carried):
    """The target already had a key action (an earlier transfer's): it gains the new curves, keeping
    its own curves of other keys, and the new copy is removed, so that neither earlier keys'
    animation nor an orphaned action is left behind. An action the target shares with another ID
    (the source's, through Same Action) is copied first: it is never edited."""
    new_slot = getattr(target_anim, "action_slot", None)
    new_curves = list(_fcurves_of(new_action, new_slot))
    if earlier.users > 0:  # still used elsewhere once the target's key let it go: keep it as is
        earlier = earlier.copy()
        earlier.name = new_action.name
    target_anim.action = earlier
    if earlier_slot is not None and hasattr(target_anim, "action_slot"):
        target_anim.action_slot = earlier.slots[earlier_slot.identifier]
    slot = getattr(target_anim, "action_slot", None)
    paths = {(c.data_path, c.array_index) for c in new_curves}
    for curve in list(_fcurves_of(earlier, slot)):
        if (curve.data_path, curve.array_index) in paths:
            _remove_curve(earlier, target_anim, curve)
    carried["kept"] = len(_fcurves_of(earlier, slot))
    for curve in new_curves:
        _copy_curve(curve, _new_curve(earlier, target_anim, curve.data_path, curve.array_index))
    carried["action"] = earlier.name
    bpy.data.actions.remove(new_action)


def _new_curve(action, anim, data_path, index):
    slot = getattr(anim, "action_slot", None)
    if getattr(action, "slots", None) is not None and slot is not None:
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(action, slot)
        if bag is None:
            bag = action.layers[0].strips[0].channelbag(slot, ensure=True)
        return bag.fcurves.new(data_path, index=index)
    return action.fcurves.new(data_path, index=index)


def new_action_curve(id_data, data_path, index=0):
    """A new F-curve for ``data_path`` in the action ``id_data`` animates through (its slot's
    channel bag from Blender 4.4); the action must be assigned."""
    anim = id_data.animation_data
    return _new_curve(anim.action, anim, data_path, index)


def check_share(source, target, mode):
    """Same Action assigns the source's key action to the target: refused before anything is
    written when the target's key already has another action animating something (it would be
    dropped)."""
    source_key, target_key = source.data.shape_keys, target.data.shape_keys
    if mode != "SHARE" or target_key is None or target_key.animation_data is None:
        return
    earlier = target_key.animation_data.action
    shared = None if source_key is None or source_key.animation_data is None \
        else source_key.animation_data.action
    if earlier is not None and earlier != shared and len(action_fcurves(target_key)):
        raise InputError(f"Target '{target.name}' already has the key action '{earlier.name}': "
                         "Same Action would replace it and drop its curves; use Drivers + "
                         "Action Copy")


def _remove_curve(action, anim, curve):
    slot = getattr(anim, "action_slot", None)
    if getattr(action, "slots", None) is not None and slot is not None:
        from bpy_extras import anim_utils

        anim_utils.action_get_channelbag_for_slot(action, slot).fcurves.remove(curve)
    else:
        action.fcurves.remove(curve)


def remove_key_curves(target, names):
    """Remove the action F-curves that animate the target's keys ``names`` (before those keys are
    removed by a re-bake)."""
    key = target.data.shape_keys
    if key is None or key.animation_data is None or key.animation_data.action is None:
        return
    paths = {f'key_blocks["{bpy.utils.escape_identifier(n)}"].value' for n in names}
    anim = key.animation_data
    for curve in [c for c in action_fcurves(key) if c.data_path in paths]:
        _remove_curve(anim.action, anim, curve)
