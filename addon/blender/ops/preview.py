"""volray.preview: a quick low-resolution FAST render of the active volume for artists."""

from __future__ import annotations

import bpy
from bpy.props import IntProperty

from .common import NeedsVolume, image_size, render_settings, report_error
from .render import run_benchmark


class VOLRAY_OT_preview(NeedsVolume, bpy.types.Operator):
    """Quick FAST render of the active volume at low resolution from the chosen view"""

    bl_idname = "volray.preview"
    bl_label = "Preview"
    bl_options = {"REGISTER", "UNDO"}

    size: IntProperty(name="Size", default=192, min=16, max=1024, description="Longer image edge in pixels")

    def execute(self, context):
        props = context.scene.volray
        width, height = image_size(context, props)
        aspect = height / width
        w, h = (self.size, max(1, round(self.size * aspect))) if aspect <= 1 else (max(1, round(self.size / aspect)),
                                                                                  self.size)
        try:
            settings = render_settings(props).with_(width=w, height=h, step=max(props.step, 1.0))
            results = run_benchmark(context, sequential=False, reference=False, repeats=1, warmup=0,
                                    variants=["FAST"], settings=settings)
        except Exception as exc:  # noqa: BLE001
            return report_error(self, exc)
        run = results["runs"][0]
        self.report({"INFO"}, f"Preview {w}x{h} in {run['parallel_wall_s'] * 1e3:.0f} ms")
        return {"FINISHED"}
