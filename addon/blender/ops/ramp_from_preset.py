"""volray.ramp_from_preset: fill the colour-ramp transfer function from a preset."""

from __future__ import annotations

import bpy
from bpy.props import EnumProperty

from ...core.errors import VolrayError
from ..properties import PRESET_ITEMS
from .common import report_error

#: Whose ramp an operator edits: the scene's (the Volray tab) or the active volume's (Object Data).
TARGET_ITEMS = [("SCENE", "Scene", "The scene's transfer function"),
                ("OBJECT", "Active Volume", "The active volume object's own transfer function")]


def ramp_owner(context, target: str):
    """The property group holding the ramp: the scene's settings or the active object's."""
    if target == "OBJECT":
        obj = context.active_object
        if obj is None or obj.type != "VOLUME":
            raise VolrayError("no active volume object: select the volume whose ramp to edit")
        return obj.volray, f"Volray Transfer {obj.name}"
    return context.scene.volray, None


class VOLRAY_OT_ramp_from_preset(bpy.types.Operator):
    """Fill the colour ramp from a transfer-function preset and render with the ramp"""

    bl_idname = "volray.ramp_from_preset"
    bl_label = "Ramp from Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Preset", items=PRESET_ITEMS, default="auto",
                         description="Preset copied into the ramp (Auto: the one the active volume would get)")
    target: EnumProperty(name="Target", items=TARGET_ITEMS, default="SCENE", options={"SKIP_SAVE"},
                         description="Whose colour ramp to fill")

    def execute(self, context):
        from ...core.look import preset, preset_for
        from ..transfer_ramp import fill_ramp, ramp_texture
        from ..volume_objects import is_volray_volume, voxels_of

        try:
            props, name = ramp_owner(context, self.target)
            if self.preset == "auto":
                if not is_volray_volume(context.active_object):
                    raise VolrayError("Auto needs an active volume: select one, or pick a preset")
                tf = preset_for(voxels_of(context.active_object))
            else:
                tf = preset(self.preset)
            tex = ramp_texture(props, create=True, name=name)
            space, window = fill_ramp(tex.color_ramp, tf)
        except Exception as exc:  # noqa: BLE001 - every failure becomes one report
            return report_error(self, exc)
        props.ramp_space = space
        if window is not None:
            props.ramp_window_min, props.ramp_window_max = window
        props.transfer = "RAMP"
        span = f"window {window[0]:g}..{window[1]:g}" if window else "the value range"
        self.report({"INFO"}, f"Colour ramp '{tex.name}' from {tf.name} ({len(tf.points)} stops over {span})")
        return {"FINISHED"}
