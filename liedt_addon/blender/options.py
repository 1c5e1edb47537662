# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Every option of the add-on, declared once. The panel's settings (``LIEDT_PG_settings``) and each
operator's properties are generated from this table:

- the panel gets hard limits and object pickers;
- operators get soft limits (a script's out-of-range value gets the core's range error instead of a
  silent clamp), object *names* instead of pickers, and SKIP_SAVE unless the option is remembered;
- :func:`resolve` is the one "operator value unless unset, else the panel's" step, and echoes the
  value back so the redo panel shows what was used.
"""

import inspect
from dataclasses import dataclass, field

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from .. import core

# Core method name -> (enum identifier, label, description). Every core method needs an entry.
_METHOD_TEXT = {
    "lie": ("LIE", "Lie Manifold",
            "Per-triangle transfer on the Lie-body manifold (Shabayek et al. 2018)"),
    "sumner": ("SUMNER", "Sumner", "Deformation gradients (Sumner & Popovic 2004)"),
    "offset": ("OFFSET", "Offset",
               "Copy vertex offsets, like Blender's Transfer Shape Key in Offset mode"),
}
METHOD_ITEMS = tuple(_METHOD_TEXT[m] for m in core.METHODS)
# Enum identifier -> core method name.
METHODS = {_METHOD_TEXT[m][0]: m for m in core.METHODS}

POSE_OUTPUT_ITEMS = (
    ("NEW_OBJECT", "New Object", "Copy of the target with the transferred positions"),
    ("SHAPE_KEY", "Shape Key", "New shape key on the target (value 0)"),
)
BAKE_OUTPUT_ITEMS = (
    ("PC2", "PC2 Cache", "PC2 point cache file played back by a Mesh Cache modifier"),
    ("SHAPE_KEYS", "Shape Keys", "One shape key per frame, keyed on and off"),
    ("ALEMBIC", "Alembic Cache", ("Alembic (.abc) cache of the target: its name, world "
                                  "transform, the frame range at the scene's frame rate")),
    ("USD", "USD Cache", ("USD (.usd, .usdc, .usda) stage of the target: its name, world "
                          "transform, the frame range at the scene's frame rate")),
)
KEY_ANIMATION_ITEMS = (
    ("COPY", "Drivers + Action Copy", ("Recreate each key's drivers on the target (reading the "
                                       "target where they read the source) and give the target "
                                       "a copy of the key action")),
    ("SHARE", "Drivers + Same Action", ("Recreate the drivers and assign the source's key "
                                        "action itself (edits to it animate both)")),
    ("NONE", "None", "Carry neither drivers nor the key action"),
)
SPACE_ITEMS = (
    ("AUTO", "Auto", "World space when the objects' rotations or scales differ, else local"),
    ("WORLD", "World", "Apply each object's rotation and scale before the transfer"),
    ("LOCAL", "Local", "Use the meshes' local coordinates as they are"),
)
OBJECT_MOTION_ITEMS = (
    ("REPORT", "Report", "Do not carry the source object's own motion; say so when it moves"),
    ("CARRY", "Carry", ("Add the source object's motion since the first frame, its travel "
                        "scaled by the characters' size ratio, to the baked positions")),
)
PREVIEW_ACTION_ITEMS = (
    ("TOGGLE", "Toggle", "Turn the target's live preview on if it is off, else off"),
    ("ON", "On", "Turn the live preview on (again, with the current settings)"),
    ("OFF", "Off", "Turn the live preview off, leaving the target as it was"),
)
CORRESPONDENCE_ITEMS = (
    ("AUTO", "Auto", ("Each target of another mesh as it is: bound in place where it is placed on "
                      "the source and covers only part of it (a garment, an accessory), else "
                      "fitted as another character")),
    ("FIT", "Fit", ("Another character: align the source with the target and fit it onto the "
                    "target's shape")),
    ("IN_PLACE", "Bind in Place", ("The target is already placed on the source (a garment, an "
                                   "accessory, a cage's render mesh): bind it where it is, with "
                                   "no alignment or fit")),
)
SOURCE_POSE_TYPE_ITEMS = (
    ("OBJECT", "Object", "The source pose is a separate mesh object"),
    ("SHAPE_KEY", "Shape Key", "The source pose is a shape key of the source rest object"),
)

# Vertex groups whose names start with this, present with the same name on the source rest and on a
# target of another mesh, pair the two meshes for the correspondence fit (markers.py).
MARKER_PREFIX = "liedt_marker_"

# Newer Blender warns about "//" in paths not declared blend-relative; older ones lack the flag.
_BLEND_RELATIVE = (
    {"PATH_SUPPORTS_BLEND_RELATIVE"}
    if "is_path_supports_blend_relative" in bpy.types.Property.bl_rna.properties
    else set()
)


def poll_mesh_object(_settings, obj):
    return obj.type == "MESH"


# The bpy 4.2 module crashes at the interpreter's exit (SIGSEGV, rc 139) once a PropertyGroup
# property with a Python poll callback was registered (tests/packaging/bpy_exit_repro.py), so a
# farm script's exit code would not be its own. There the pickers list every object, and
# checks.py refuses a non-mesh with its one message, as it does for scripts.
PICKER_POLL = None if tuple(bpy.app.version[:2]) == (4, 2) else poll_mesh_object


@dataclass(frozen=True)
class Option:
    kind: str                   # "object", "string", "enum", "float", "int", "bool", "path"
    label: str
    description: str
    default: object = None
    items: tuple = ()
    limits: tuple = ()          # (min, max): hard in the panel, soft in operators
    prop: str = ""              # operator keyword, when it differs from the table name
    remember: bool = False      # operators keep the last value (no SKIP_SAVE)
    unset: str = "the panel's picker"   # objects: what an operator uses when no name is given
    hidden: bool = False        # operators: not shown in the redo panel (set by the UI itself)
    extra: dict = field(default_factory=dict)


OPTIONS = {
    "source_rest": Option("object", "Source Rest", "Source character in its rest shape",
                          unset="the panel's picker; Bake Animation: else the animated source"),
    "source_pose_type": Option("enum", "Source Pose Type", "Where the source pose comes from",
                               "OBJECT", SOURCE_POSE_TYPE_ITEMS),
    "source_pose": Option(
        "object", "Source Pose", "Source character in the pose to transfer, same connectivity "
        "as the rest (Bake Animation: the animated object, evaluated at every frame)"),
    "source_shape_key": Option("string", "Source Shape Key",
                               "Shape key of the source rest object used as the source pose"),
    "target": Option("object", "Target", "Character that receives the deformation (any mesh: "
                     "one that differs from the source's goes through a fitted correspondence)"),
    "targets": Option("string", "Targets", "Several targets at once: object names separated by "
                      "commas (used instead of Target when set)"),
    "target_collection": Option("string", "Target Collection", "Every mesh of this collection "
                                "is a target (used instead of Target when set)"),
    "space": Option("enum", "Space", "Coordinates the deformation is transferred in", "AUTO",
                    SPACE_ITEMS),
    "method": Option("enum", "Method", "How each triangle's deformation is transferred", "LIE",
                     METHOD_ITEMS),
    "joint_aware": Option("bool", "Joint-Aware", "Give the triangles the pose bends (joints) "
                          "less say in the reconstruction: less drift of hands and feet "
                          "(docs/joint-aware.md), on the same factorisation, at 3-4x a plain "
                          "pose's time (Lie and Sumner methods)", True),
    "strength": Option("float", "Strength", "Geodesic fraction of the deformation: 0 rest, "
                       "1 full, above 1 exaggerated", 1.0, limits=core.STRENGTH_RANGE),
    "mask_vertex_group": Option("string", "Mask", "Optional target vertex group whose weights "
                                "scale the deformation per vertex"),
    "use_modifiers": Option("bool", "Use Modifiers", "Read the source pose object with its "
                            "modifiers, armature and shape keys evaluated (rest shapes are always "
                            "the undeformed meshes; Bake Animation always evaluates them)", False),
    "pose_output": Option("enum", "Output", "What Transfer Pose creates", "NEW_OBJECT",
                          POSE_OUTPUT_ITEMS, prop="output"),
    "output_name": Option("string", "Output Name", "Name of the new object or shape key "
                          "(empty: derived from the source pose)"),
    "overwrite": Option("bool", "Overwrite", "Replace an existing output of the same name "
                        "(object, shape key, cache file or liedt Mesh Cache modifier); otherwise "
                        "the operator cancels", False),
    "name_filter": Option("string", "Filter", "Shape keys to transfer, by name: fnmatch patterns "
                          "separated by commas, e.g. 'mouth_*, eye_?' (empty means all)", "*"),
    "key_animation": Option("enum", "Key Animation", "What Transfer Shape Keys carries besides "
                            "the shapes", "COPY", KEY_ANIMATION_ITEMS),
    "keep_target_shape_keys": Option("bool", "Keep Target Keys", "New objects keep the target's "
                                     "own shape keys, transferred onto the new pose", False),
    # Bake Animation.
    "frame_start": Option("int", "Start Frame", "First frame to bake (unset: the scene's start "
                          "frame)", 1),
    "frame_end": Option("int", "End Frame", "Last frame to bake (unset: the scene's end frame)",
                        250),
    "use_scene_range": Option("bool", "Scene Range", "Bake the scene's frame range, whatever "
                              "start/end say", False),
    "bake_output": Option("enum", "Bake Output", "Where Bake Animation writes the frames", "PC2",
                          BAKE_OUTPUT_ITEMS, prop="output", remember=True),
    "filepath": Option("path", "Cache File", "PC2, Alembic (.abc) or USD (.usd, .usdc, .usda) file "
                       "to write ('//' = next to the .blend file; {target} = the target's name, "
                       "so each target gets its own file)",
                       "//{target}_liedt.pc2", remember=True),
    "object_motion": Option("enum", "Object Motion", "The animated source object's own motion "
                            "(root travel)", "REPORT", OBJECT_MOTION_ITEMS),
    "shape_key_prefix": Option("string", "Key Prefix", "Shape keys are named <prefix><frame, "
                               "4 digits>", "liedt_f", remember=True),
    "bake_modal": Option("bool", "Interactive", "Bake in steps, the interface responsive and Esc "
                         "cancelling with nothing written (the Bake button sets it; scripts "
                         "bake synchronously)", False, prop="interactive", hidden=True),
    "batch_size": Option("int", "Batch Size", "Frames solved together by the prepared transfer",
                         32, remember=True, extra={"min": 1, "max": 1024}),
    # Live Preview.
    "preview_action": Option("enum", "Action", "What Live Preview does", "TOGGLE",
                             PREVIEW_ACTION_ITEMS, prop="action"),
    # Compare with Reference.
    "result": Option("object", "Result", "Mesh object to evaluate", unset="the active object"),
    "reference": Option("object", "Reference", "Ground-truth mesh object with the same topology",
                        unset="the one other selected object"),
    "color_range_mm": Option("float", "Colour Range (mm)", "Error shown as the top colour; 0: the "
                             "maximum error of this comparison", 0.0, remember=True,
                             extra={"min": 0.0, "soft_max": 200.0}),
    "correspondence": Option("enum", "Correspondence", "How a target of another mesh than the "
                             "source's is put in correspondence with it", "AUTO",
                             CORRESPONDENCE_ITEMS),
    "correspondence_file": Option(
        "path", "Correspondence File", "Targets of another mesh than the source's: a "
        "correspondence file (.npz) used when it exists and was made for these rest meshes, "
        "markers and Correspondence choice, else written (replacing it) once the operation "
        "succeeds ({target} = the target's name; empty: none, the fit is only kept in memory)",
        ""),
    "fit_range_mm": Option("float", "Colour Range (mm)", "Fit distance shown as the top colour; "
                           "0: the largest fit distance", 0.0, remember=True,
                           extra={"min": 0.0, "soft_max": 200.0}),
    "marker_name": Option("string", "Marker Name", "Name of the marker's vertex groups (the "
                          f"'{MARKER_PREFIX}' prefix is added); empty: the next free number",
                          ""),
    "show_in_viewport": Option("bool", "Show in Viewport", "Switch the 3D views of this screen to "
                               "Solid shading coloured by attribute", True, remember=True),
}

# What every operator that reads transfer_inputs.read_transfer_inputs takes (besides the sources).
TRANSFER_OPTIONS = ("target", "targets", "target_collection", "space", "method", "joint_aware",
                    "strength", "mask_vertex_group", "correspondence", "correspondence_file")

# Options shown in the panel (and kept in the scene).
PANEL_OPTIONS = ("source_rest", "source_pose_type", "source_pose", "source_shape_key", "target",
                 "targets", "target_collection", "space", "method", "joint_aware",
                 "strength", "mask_vertex_group", "use_modifiers", "correspondence", "pose_output",
                 "output_name",
                 "overwrite", "keep_target_shape_keys", "name_filter", "key_animation")


def _common(option, default=None):
    kwargs = {"name": option.label, "description": option.description, **option.extra}
    default = option.default if default is None else default
    if default is not None:
        kwargs["default"] = default
    if option.items:
        kwargs["items"] = option.items
    return kwargs


def _panel_property(option):
    kwargs = _common(option)
    if option.kind == "object":
        poll = {"poll": PICKER_POLL} if PICKER_POLL else {}
        return PointerProperty(type=bpy.types.Object, **poll, **kwargs)
    if option.limits:
        kwargs["min"], kwargs["max"] = option.limits
    return _PROPERTY[option.kind](**kwargs)


def _operator_property(option, default=None):
    kwargs = _common(option, default)
    flags = (set() if option.remember else {"SKIP_SAVE"}) | ({"HIDDEN"} if option.hidden else set())
    if option.kind == "object":
        # Operators take names: scripts need no UI state. Empty: the operator's fallback.
        kwargs["description"] = f"{option.description} (an object name; empty: {option.unset})"
        return StringProperty(options=flags, **kwargs)
    if option.limits:
        kwargs["soft_min"], kwargs["soft_max"] = option.limits
    if option.kind == "path":
        return StringProperty(subtype="FILE_PATH", options=flags | _BLEND_RELATIVE, **kwargs)
    return _PROPERTY[option.kind](options=flags, **kwargs)


_PROPERTY = {"string": StringProperty, "enum": EnumProperty, "float": FloatProperty,
             "int": IntProperty, "bool": BoolProperty}


def panel_annotations():
    return {OPTIONS[name].prop or name: _panel_property(OPTIONS[name]) for name in PANEL_OPTIONS}


def operator_options(*names, **defaults):
    """Class decorator: add the table's options ``names`` as operator properties (``defaults``
    overrides a default for this operator only)."""

    def decorate(cls):
        own = dict(inspect.get_annotations(cls))
        for name in names:
            option = OPTIONS[name]
            own[option.prop or name] = _operator_property(option, defaults.get(name))
        cls.__annotations__ = own
        return cls

    return decorate


def resolve(op, settings, *props):
    """Each operator property's value when the caller set it, else the panel's (``settings``;
    None: no panel), written back to the operator so the redo panel shows what was used."""
    values = []
    for prop in props:
        value = getattr(op, prop)
        if settings is not None and not op.properties.is_property_set(prop):
            value = getattr(settings, prop)
            setattr(op, prop, value)
        values.append(value)
    return values[0] if len(values) == 1 else values
