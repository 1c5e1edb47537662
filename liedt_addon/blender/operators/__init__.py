# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's operators, one per module; ``CLASSES`` is their registration order."""

from .add_marker import LIEDT_OT_add_marker
from .bake_animation import LIEDT_OT_bake_animation
from .compare_reference import LIEDT_OT_compare_reference
from .from_selection import LIEDT_OT_from_selection
from .live_preview import LIEDT_OT_live_preview
from .show_correspondence import LIEDT_OT_show_correspondence
from .swap_sources import LIEDT_OT_swap_sources
from .transfer_pose import LIEDT_OT_transfer_pose
from .transfer_shape_keys import LIEDT_OT_transfer_shape_keys

CLASSES = (
    LIEDT_OT_transfer_pose,
    LIEDT_OT_transfer_shape_keys,
    LIEDT_OT_bake_animation,
    LIEDT_OT_live_preview,
    LIEDT_OT_compare_reference,
    LIEDT_OT_show_correspondence,
    LIEDT_OT_add_marker,
    LIEDT_OT_from_selection,
    LIEDT_OT_swap_sources,
)
