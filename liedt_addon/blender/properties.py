"""Scene settings behind the Liedt panel, and the option lists the operators share with it."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, PointerProperty, StringProperty

# Enum identifier -> core method name.
METHODS = {"LIE": "lie", "SUMNER": "sumner", "OFFSET": "offset"}

METHOD_ITEMS = (
    ("LIE", "Lie Manifold", "Per-triangle transfer on the Lie-body manifold (Shabayek et al. 2018)"),
    ("SUMNER", "Sumner", "Deformation gradients (Sumner & Popovic 2004)"),
    ("OFFSET", "Offset", "Copy vertex offsets, like Blender's Transfer Shape Key in Offset mode"),
)

OUTPUT_ITEMS = (
    ("NEW_OBJECT", "New Object", "Copy of the target with the transferred positions"),
    ("SHAPE_KEY", "Shape Key", "New shape key on the target (value 0)"),
)

SOURCE_POSE_TYPE_ITEMS = (
    ("OBJECT", "Object", "The source pose is a separate mesh object"),
    ("SHAPE_KEY", "Shape Key", "The source pose is a shape key of the source rest object"),
)

STRENGTH_MIN, STRENGTH_MAX = -1.0, 2.0


def poll_mesh_object(_settings, obj):
    return obj.type == "MESH"


class LIEDT_PG_settings(bpy.types.PropertyGroup):
    source_rest: PointerProperty(
        name="Source Rest",
        type=bpy.types.Object,
        poll=poll_mesh_object,
        description="Source character in its rest shape",
    )
    source_pose_type: EnumProperty(
        name="Source Pose Type",
        items=SOURCE_POSE_TYPE_ITEMS,
        default="OBJECT",
        description="Where the source pose comes from",
    )
    source_pose: PointerProperty(
        name="Source Pose",
        type=bpy.types.Object,
        poll=poll_mesh_object,
        description="Source character in the pose to transfer (same connectivity as the rest)",
    )
    source_shape_key: StringProperty(
        name="Source Shape Key",
        description="Shape key of the source rest object used as the source pose",
    )
    target: PointerProperty(
        name="Target",
        type=bpy.types.Object,
        poll=poll_mesh_object,
        description="Character that receives the deformation (same connectivity as the source)",
    )
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default="LIE")
    strength: FloatProperty(
        name="Strength",
        default=1.0,
        min=STRENGTH_MIN,
        max=STRENGTH_MAX,
        description="Geodesic fraction of the deformation: 0 rest, 1 full, above 1 exaggerated",
    )
    mask_vertex_group: StringProperty(
        name="Mask",
        description="Optional target vertex group whose weights scale the deformation per vertex",
    )
    use_modifiers: BoolProperty(
        name="Use Modifiers",
        default=False,
        description="Read the source pose object with its modifiers, armature and shape keys "
        "evaluated (rest shapes are always the undeformed meshes)",
    )
    output: EnumProperty(name="Output", items=OUTPUT_ITEMS, default="NEW_OBJECT")
    output_name: StringProperty(
        name="Name",
        description="Name of the new object or shape key (empty: derived from the source pose)",
    )
    overwrite: BoolProperty(
        name="Overwrite",
        default=False,
        description="Replace an existing object or shape key of the same name",
    )
    name_filter: StringProperty(
        name="Filter",
        default="*",
        description="Shape keys to transfer, by name: fnmatch patterns separated by commas, "
        "e.g. 'mouth_*, eye_?'",
    )


CLASSES = (LIEDT_PG_settings,)


def register_scene_settings():
    bpy.types.Scene.liedt = PointerProperty(type=LIEDT_PG_settings)


def unregister_scene_settings():
    if hasattr(bpy.types.Scene, "liedt"):
        del bpy.types.Scene.liedt
