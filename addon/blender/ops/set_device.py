"""volray.set_device: what the device dropdown's entries run."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty


class VOLRAY_OT_set_device(bpy.types.Operator):
    """Render on this OpenCL device"""

    bl_idname = "volray.set_device"
    bl_label = "Set Device"
    bl_options = {"REGISTER", "UNDO", "INTERNAL"}

    # SKIP_SAVE: a button sets only some of these, and Blender fills the rest from the last call
    # (after one "Refresh", every device entry would refresh again instead of choosing).
    spec: StringProperty(name="Device", default="", options={"SKIP_SAVE"},
                         description="Empty for automatic (first GPU, else the CPU)")
    target: EnumProperty(name="Target", items=[("SCENE", "Scene", "This scene's device"),
                                               ("PREFERENCES", "Preferences", "The default device")],
                         default="SCENE", options={"SKIP_SAVE"})
    refresh: BoolProperty(name="Refresh", default=False, options={"SKIP_SAVE"},
                          description="List the devices again instead")

    @classmethod
    def description(cls, context, properties):
        from ..device_menu import detected

        if properties.refresh:
            return "List the OpenCL devices again (after installing a driver)"
        if not properties.spec:
            if properties.target == "SCENE":
                return "Automatic: the preferences' default device, else the first GPU, else the CPU"
            return "Automatic: the first GPU, else the CPU (or PYOPENCL_CTX when set)"
        entry = next((e for e in detected() if e["spec"] == properties.spec), None)
        return entry["description"] if entry else properties.spec

    def execute(self, context):
        from ..device_menu import detected
        from ..preferences import preferences

        if self.refresh:
            self.report({"INFO"}, f"OpenCL: {len(detected(refresh=True))} device(s)")
            return {"FINISHED"}
        owner = context.scene.volray if self.target == "SCENE" else preferences(context)
        if owner is None:
            self.report({"ERROR"}, "the Volray preferences are not available (the extension is not enabled)")
            return {"CANCELLED"}
        owner.device = self.spec
        if self.target == "PREFERENCES":
            context.preferences.is_dirty = True
        return {"FINISHED"}
