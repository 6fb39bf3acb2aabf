"""volray.ramp_fit_window: the colour ramp's data window from the active volume's value range."""

from __future__ import annotations

import bpy
from bpy.props import EnumProperty

from .common import NeedsVolume, report_error
from .ramp_from_preset import TARGET_ITEMS, ramp_owner


class VOLRAY_OT_ramp_fit_window(NeedsVolume, bpy.types.Operator):
    """Set the ramp's data window to the active volume's value range"""

    bl_idname = "volray.ramp_fit_window"
    bl_label = "Fit Window to Volume"
    bl_options = {"REGISTER", "UNDO"}

    target: EnumProperty(name="Target", items=TARGET_ITEMS, default="SCENE", options={"SKIP_SAVE"},
                         description="Whose colour ramp to fit")

    def execute(self, context):
        from ..volume_objects import voxels_of

        try:
            lo, hi = voxels_of(context.active_object).value_range
            props, _name = ramp_owner(context, self.target)
        except Exception as exc:  # noqa: BLE001
            return report_error(self, exc)
        props.ramp_space = "DATA"
        props.ramp_window_min, props.ramp_window_max = lo, (hi if hi > lo else lo + 1.0)
        self.report({"INFO"}, f"Data window {props.ramp_window_min:g}..{props.ramp_window_max:g}")
        return {"FINISHED"}
