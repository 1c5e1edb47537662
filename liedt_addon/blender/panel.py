# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The Liedt tab in the 3D Viewport sidebar."""

import bpy

from . import preview


class VIEW3D_PT_liedt(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Liedt"
    bl_label = "Deformation Transfer"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        settings = context.scene.liedt

        col = layout.column(align=True)
        col.prop(settings, "source_rest")
        col.row(align=True).prop(settings, "source_pose_type", expand=True)
        if settings.source_pose_type == "SHAPE_KEY":
            rest = settings.source_rest
            keys = rest.data.shape_keys if rest is not None else None
            if keys is not None:
                col.prop_search(settings, "source_shape_key", keys, "key_blocks",
                                text="Source Pose")
            else:
                col.label(text="Source rest has no shape keys", icon="INFO")
        else:
            col.prop(settings, "source_pose")
        col.prop(settings, "target")
        col.prop(settings, "targets")
        col.prop_search(settings, "target_collection", bpy.data, "collections")
        row = layout.row(align=True)
        row.operator("liedt.from_selection", icon="RESTRICT_SELECT_OFF")
        row.operator("liedt.swap_sources", icon="FILE_REFRESH", text="Swap Sources")

        layout.separator()
        col = layout.column()
        col.prop(settings, "method")
        row = col.row()
        row.active = settings.method != "OFFSET"  # offsets have no reconstruction to weight
        row.prop(settings, "joint_aware")
        col.prop(settings, "strength", slider=True)
        if settings.target is not None:
            col.prop_search(settings, "mask_vertex_group", settings.target, "vertex_groups",
                            text="Mask")
        else:
            col.prop(settings, "mask_vertex_group", text="Mask")
        col.prop(settings, "use_modifiers")
        col.prop(settings, "space")
        col.prop(settings, "correspondence")

        layout.separator()
        col = layout.column()
        col.prop(settings, "output")
        col.prop(settings, "output_name")
        col.prop(settings, "overwrite")
        col.prop(settings, "keep_target_shape_keys")
        layout.operator("liedt.transfer_pose", icon="ARMATURE_DATA")

        layout.separator()
        col = layout.column()
        col.prop(settings, "name_filter")
        col.prop(settings, "key_animation")
        col.operator("liedt.transfer_shape_keys", icon="SHAPEKEY_DATA")

        layout.separator()
        row = layout.row(align=True)
        row.operator("liedt.bake_animation", text="Bake Animation", icon="RENDER_ANIMATION")
        row.operator("liedt.live_preview", text="Live Preview", icon="PLAY",
                     depress=preview.is_active(settings.target))

        layout.separator()
        row = layout.row(align=True)
        row.operator("liedt.compare_reference", icon="MOD_DATA_TRANSFER")
        row.operator("liedt.show_correspondence", text="Correspondence", icon="MOD_MESHDEFORM")
        row.operator("liedt.add_marker", text="Add Marker", icon="PIVOT_CURSOR")


CLASSES = (VIEW3D_PT_liedt,)
