"""volray.show_image: show a result row's image in the Image Editor."""

from __future__ import annotations

import bpy
from bpy.props import IntProperty


class VOLRAY_OT_show_image(bpy.types.Operator):
    """Show the image of a results row in the Image Editor"""

    bl_idname = "volray.show_image"
    bl_label = "Show Image"
    bl_options = {"REGISTER", "UNDO"}

    index: IntProperty(name="Row", default=-1, description="Results row (-1: the active row)")

    @classmethod
    def description(cls, context, properties):
        """The row's full numbers, which the narrow table abbreviates."""
        table = context.scene.volray_results
        index = table.active if properties.index < 0 else properties.index
        if not 0 <= index < len(table.runs):
            return "Show the image of a results row in the Image Editor"
        run = table.runs[index]
        parts = [f"{run.volume}, {run.variant}: parallel {run.parallel_s:.4f} s on {table.parallel_device_full}"]
        if run.sequential_s >= 0:
            parts.append(f"sequential {run.sequential_s:.3f} s ({table.sequential_device}), "
                         f"speedup x{run.speedup:.2f}")
        if run.rmse >= 0:
            parts.append(f"against the float64 reference: RMSE {run.rmse:.3e}, max {run.max_abs_error:.3e}, "
                         f"PSNR {run.psnr_db:.2f} dB")
        parts.append("Click to show its image")
        return ".\n".join(parts)

    @classmethod
    def poll(cls, context):
        return len(context.scene.volray_results.runs) > 0

    def execute(self, context):
        from ..image_blocks import show_in_image_editor

        table = context.scene.volray_results
        index = table.active if self.index < 0 else self.index
        if not 0 <= index < len(table.runs):
            self.report({"ERROR"}, f"no results row {index}: the table has {len(table.runs)} rows")
            return {"CANCELLED"}
        row = table.runs[index]
        img = bpy.data.images.get(row.image)
        if img is None:
            self.report({"ERROR"}, f"the image of {row.volume} {row.variant} is gone: render again")
            return {"CANCELLED"}
        table.active = index
        shown = show_in_image_editor(context, img)
        self.report({"INFO"}, f"{img.name}" + ("" if shown else " (no Image Editor open)"))
        return {"FINISHED"}
