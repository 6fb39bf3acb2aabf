"""Sidebar panels: settings and buttons in the 3D Viewport, the speedup table in the Image Editor.

Panels only draw properties and operator buttons; all work is in operators.
"""

from __future__ import annotations

import bpy

from ..core.settings import VARIANTS
from .volume_objects import is_volray_volume


class VOLRAY_PT_viewport(bpy.types.Panel):
    """Volume, transfer function, render settings and actions."""

    bl_label = "Volray"
    bl_idname = "VOLRAY_PT_viewport"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Volray"

    def draw(self, context):
        layout = self.layout
        props = context.scene.volray
        obj = context.active_object
        box = layout.box()
        if is_volray_volume(obj):
            box.label(text=obj.name, icon="VOLUME_DATA")
            grid = obj.get("volray_grid", "")
            if grid:
                box.label(text=f"Grid: {grid}")
        else:
            box.label(text="No volume selected", icon="INFO")
        box.operator("volray.import_volume", icon="IMPORT")

        col = layout.column(align=True)
        col.prop(props, "transfer")
        col.prop(props, "step")
        col.prop(props, "ert_threshold")
        col.prop(props, "brick")
        row = layout.row(align=True)
        row.prop(props, "width")
        row.prop(props, "height")

        layout.label(text="Variants")
        grid_flow = layout.grid_flow(columns=3, align=True)
        for variant in VARIANTS:
            grid_flow.prop(props, f"use_{variant.lower()}", toggle=True)

        col = layout.column(align=True)
        col.prop(props, "camera_source")
        if props.camera_source == "ORBIT":
            col.prop(props, "azimuth")
            col.prop(props, "elevation")
        layout.prop(props, "device")
        row = layout.row(align=True)
        row.prop(props, "sequential")
        row.prop(props, "reference")
        layout.prop(props, "repeats")

        col = layout.column(align=True)
        row = col.row(align=True)
        row.operator("volray.evic")
        row.operator("volray.preview", icon="HIDE_OFF")
        row = col.row(align=True)
        row.operator("volray.render", icon="RENDER_STILL")
        row.operator("volray.benchmark", icon="TIME")
        if props.evic >= 0 and props.evic_volume:
            layout.label(text=f"EVIC {props.evic_volume}: {props.evic:.3f}")
        layout.operator("volray.device_info", icon="INFO")


def _cell(value: float, fmt: str) -> str:
    return "-" if value < 0 else fmt.format(value)


class VOLRAY_PT_results(bpy.types.Panel):
    """The speedup table, the selected run's statistics and export."""

    bl_label = "Volray Results"
    bl_idname = "VOLRAY_PT_results"
    bl_space_type = "IMAGE_EDITOR"
    bl_region_type = "UI"
    bl_category = "Volray"

    def draw(self, context):
        layout = self.layout
        table = context.scene.volray_results
        if not table.runs:
            layout.label(text="No results: render or benchmark a volume")
            return
        layout.label(text=f"Parallel: {table.parallel_device}")
        layout.label(text=f"Sequential: {table.sequential_device}")
        layout.label(text=table.settings_text)
        if not table.complete:
            layout.label(text="Incomplete: the benchmark was cancelled", icon="ERROR")
        grid = layout.grid_flow(columns=5, row_major=True, even_columns=False, align=True)
        for head in ("Volume", "Variant", "Seq s", "Par s", "Speedup"):
            grid.label(text=head)
        for i, run in enumerate(table.runs):
            grid.operator("volray.show_image", text=run.volume, emboss=i == table.active).index = i
            grid.label(text=run.variant)
            grid.label(text=_cell(run.sequential_s, "{:.3f}"))
            grid.label(text=_cell(run.parallel_s, "{:.4f}"))
            grid.label(text=_cell(run.speedup, "x{:.1f}"))
        self._draw_tvs_rbdv(layout, table)
        if 0 <= table.active < len(table.runs):
            run = table.runs[table.active]
            box = layout.box()
            box.label(text=f"{run.volume} {run.variant}")
            box.label(text=f"Samples taken {run.samples_taken:.0f}, shaded {run.samples_shaded:.0f}")
            box.label(text=f"Bricks skipped {run.bricks_skipped:.0f}, rays stopped {run.rays_terminated:.0f}")
            if run.psnr_db >= 0 or run.rmse >= 0:
                box.label(text=f"RMSE {run.rmse:.2e}, max {run.max_abs_error:.2e}, PSNR {run.psnr_db:.1f} dB")
        layout.operator("volray.export_table", icon="EXPORT")

    @staticmethod
    def _draw_tvs_rbdv(layout, table):
        rows = {(r.volume, r.variant): r for r in table.runs}
        volumes = sorted({r.volume for r in table.runs})
        pairs = [(v, rows[(v, "TVS")], rows[(v, "RBDV")]) for v in volumes if (v, "TVS") in rows and (v, "RBDV") in rows]
        if not pairs:
            return
        box = layout.box()
        box.label(text="TVS vs RBDV (parallel s, ratio)")
        for vol, tvs, rbdv in pairs:
            ratio = tvs.parallel_s / rbdv.parallel_s if rbdv.parallel_s > 0 else -1.0
            box.label(text=f"{vol}: {tvs.parallel_s:.4f} / {rbdv.parallel_s:.4f}  {_cell(ratio, 'x{:.2f}')}")


CLASSES = (VOLRAY_PT_viewport, VOLRAY_PT_results)
