"""Sidebar panels: settings and buttons in the 3D Viewport, the speedup table in the Image Editor.

Panels only draw properties and operator buttons; all work is in operators,
and what the table shows (row order, TVS/RBDV ratios) is computed in
:mod:`results_store`.  Every panel sits in a sidebar tab named "Volray".
"""

from __future__ import annotations

import bpy

from ..core.render import CHOICES
from .device_menu import draw_device
from .results_store import table_volumes, tvs_rbdv_ratios
from .volume_objects import is_volray_volume

CATEGORY = "Volray"


class VOLRAY_PT_viewport(bpy.types.Panel):
    """The active volume and the actions: import, EVIC, preview, render, benchmark."""

    bl_label = "Volray"
    bl_idname = "VOLRAY_PT_viewport"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY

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
        row = col.row(align=True)
        row.operator("volray.evic")
        row.operator("volray.preview", icon="HIDE_OFF")
        row = col.row(align=True)
        row.operator("volray.render", icon="RENDER_STILL")
        row.operator("volray.benchmark", icon="TIME")
        if props.evic >= 0 and props.evic_volume:
            layout.label(text=f"EVIC {props.evic_volume}: {props.evic:.3f}")
        layout.operator("volray.device_info", icon="INFO")


class VOLRAY_PT_transfer(bpy.types.Panel):
    """Transfer function: a preset, or a colour ramp edited with Blender's own ramp widget."""

    bl_label = "Transfer Function"
    bl_idname = "VOLRAY_PT_transfer"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY
    bl_parent_id = "VOLRAY_PT_viewport"

    def draw(self, context):
        layout = self.layout
        props = context.scene.volray
        layout.prop(props, "transfer", text="")
        draw_ramp(layout, props, "SCENE")


class VOLRAY_PT_evic_options(bpy.types.Panel):
    """How EVIC reads the volume: the three choices the thesis leaves open (docs/evic.md)."""

    bl_label = "EVIC Options"
    bl_idname = "VOLRAY_PT_evic_options"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY
    bl_parent_id = "VOLRAY_PT_viewport"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        props = context.scene.volray
        layout.prop(props, "evic_intensities")
        col = layout.column(align=True)
        col.prop(props, "evic_absolute")
        col.prop(props, "evic_wrap_rows")


class VOLRAY_PT_render_settings(bpy.types.Panel):
    """Image size, sampling, variants, camera, device and benchmark options."""

    bl_label = "Render Settings"
    bl_idname = "VOLRAY_PT_render_settings"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY
    bl_parent_id = "VOLRAY_PT_viewport"

    def draw(self, context):
        layout = self.layout
        props = context.scene.volray
        col = layout.column(align=True)
        col.prop(props, "step")
        col.prop(props, "ert_threshold")
        col.prop(props, "brick")
        col = layout.column(align=True)
        col.prop(props, "layout_choice")
        col.prop(props, "tvs_test")
        row = layout.row(align=True)
        row.prop(props, "width")
        height = row.row(align=True)
        # The scene camera's aspect decides the height then; show the field, but inactive.
        height.active = not (props.camera_source == "SCENE" and props.match_scene_aspect)
        height.prop(props, "height")

        layout.label(text="Variants")
        grid_flow = layout.grid_flow(columns=3, align=True)
        for variant in CHOICES:
            grid_flow.prop(props, f"use_{variant.lower()}", toggle=True)

        col = layout.column(align=True)
        col.prop(props, "camera_source")
        if props.camera_source == "ORBIT":
            col.prop(props, "azimuth")
            col.prop(props, "elevation")
            col.prop(props, "orbit_distance")
            col.prop(props, "projection", text="")
            if props.projection == "PERSPECTIVE":
                col.prop(props, "fov")
        elif props.camera_source == "SCENE":
            col.prop(props, "match_scene_aspect")
        draw_device(layout, props, "VOLRAY_MT_devices")
        col = layout.column(align=True)  # one per line: side by side, the sidebar cuts their names
        col.prop(props, "sequential")
        col.prop(props, "reference")
        layout.prop(props, "repeats")


def _cell(value: float, fmt: str) -> str:
    return "-" if value is None or value < 0 else fmt.format(value)


def _seconds(value: float) -> str:
    """A time that reads at a glance: milliseconds below a second."""
    if value is None or value < 0:
        return "-"
    return f"{value * 1e3:.1f} ms" if value < 1.0 else f"{value:.2f} s"


class VOLRAY_PT_results(bpy.types.Panel):
    """The speedup table: a box per volume (its EVIC, then a two-line row per variant), and export.

    Rows are two lines so the table reads at the sidebar's default width: the variant (a button
    that shows its image; the tooltip has the full numbers) with its speedup, then the parallel
    and sequential times, and the error against the float64 reference when it was measured.
    """

    bl_label = "Volray Results"
    bl_idname = "VOLRAY_PT_results"
    bl_space_type = "IMAGE_EDITOR"
    bl_region_type = "UI"
    bl_category = CATEGORY

    def draw(self, context):
        layout = self.layout
        table = context.scene.volray_results
        if not table.runs and not table.volumes:
            layout.label(text="No results: render or benchmark a volume")
            return
        col = layout.column(align=True)
        if table.parallel_device:
            col.label(text=table.parallel_device, icon="MEMORY")
            col.label(text=f"Sequential: {table.sequential_device}")
            col.label(text=table.settings_text)
        if not table.complete:
            layout.label(text="Incomplete: cancelled or stopped", icon="ERROR")
        ratios = {vol: ratio for vol, _tvs, _rbdv, ratio in tvs_rbdv_ratios(table)}
        for volume, name, runs in table_volumes(table):
            box = layout.box()
            head = box.column(align=True)
            head.label(text=name, icon="VOLUME_DATA")
            facts = []
            if volume is not None and volume.evic >= 0:
                facts.append(f"EVIC {volume.evic:.3f}")
            if volume is not None and volume.shape:
                facts.append(f"{volume.shape} {volume.layout}")
            if facts:
                head.label(text=", ".join(facts))
            if volume is not None and volume.transfer:
                head.label(text=f"Transfer: {volume.transfer}")
            for index, run in runs:
                row_col = box.column(align=True)
                top = row_col.row(align=True)
                top.operator("volray.show_image", text=run.variant, emboss=index == table.active,
                             icon="IMAGE_DATA").index = index
                top.label(text=_cell(run.speedup, "x{:.1f}"))
                times = _seconds(run.parallel_s)
                if run.sequential_s >= 0:
                    times += f", seq {_seconds(run.sequential_s)}"
                row_col.label(text=times)
                if run.psnr_db >= 0 or run.rmse >= 0:
                    psnr, worst = _cell(run.psnr_db, "{:.1f}"), _cell(run.max_abs_error, "{:.1e}")
                    row_col.label(text=f"PSNR {psnr} dB, max {worst}")
            if ratios.get(name) is not None:
                box.label(text=f"TVS / RBDV x{ratios[name]:.2f}")
        if 0 <= table.active < len(table.runs):
            run = table.runs[table.active]
            box = layout.box()
            col = box.column(align=True)
            col.label(text=f"{run.volume} {run.variant}")
            col.label(text=f"Samples {run.samples_taken:.3g}")
            col.label(text=f"Shaded {run.samples_shaded:.3g}")
            col.label(text=f"Bricks skipped {run.bricks_skipped:.3g}")
            col.label(text=f"Rays stopped {run.rays_terminated:.3g}")
            if run.psnr_db >= 0 or run.rmse >= 0:
                col.label(text=f"RMSE {run.rmse:.2e}")
        layout.operator("volray.export_table", icon="EXPORT")


def draw_ramp(layout, owner, target: str) -> None:
    """A transfer function's preset menu and colour ramp (scene's or a volume object's)."""
    row = layout.row(align=True)
    op = row.operator_menu_enum("volray.ramp_from_preset", "preset", text="Ramp from Preset", icon="COLOR")
    op.target = target
    tex = owner.ramp
    if tex is None or tex.color_ramp is None:
        if owner.transfer == "RAMP":
            layout.label(text="No ramp yet: pick Ramp from Preset", icon="ERROR")
        return
    col = layout.column()
    col.active = owner.transfer == "RAMP"
    col.template_color_ramp(tex, "color_ramp", expand=True)
    col.prop(owner, "ramp_space", expand=True)
    if owner.ramp_space == "DATA":
        row = col.row(align=True)
        row.prop(owner, "ramp_window_min", text="Min")
        row.prop(owner, "ramp_window_max", text="Max")
        col.operator("volray.ramp_fit_window", icon="FULLSCREEN_EXIT").target = target


class VolrayEnginePanel:
    """Shown in Render Properties when the render engine is Volray."""

    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    COMPAT_ENGINES = {"VOLRAY"}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES


class VOLRAY_PT_engine(VolrayEnginePanel, bpy.types.Panel):
    """The render engine's settings: variant, layout, sampling, early termination, device."""

    bl_label = "Volray"
    bl_idname = "VOLRAY_PT_engine"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        props = context.scene.volray
        col = layout.column()
        col.label(text="Volume objects only, no meshes", icon="INFO")
        col.prop(props, "engine_variant")
        col.prop(props, "layout_choice")
        col = layout.column(align=True)
        col.prop(props, "step")
        col.prop(props, "ert_threshold")
        col.prop(props, "brick")
        layout.prop(props, "tvs_test")
        draw_device(layout, props, "VOLRAY_MT_devices")


class VOLRAY_PT_engine_film(VolrayEnginePanel, bpy.types.Panel):
    """What is behind the volumes: nothing (transparent film) or the world's colour."""

    bl_label = "Film"
    bl_idname = "VOLRAY_PT_engine_film"
    bl_parent_id = "VOLRAY_PT_engine"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        scene = context.scene
        layout.prop(scene.render, "film_transparent", text="Transparent")
        if not scene.render.film_transparent:
            if scene.world is not None:
                layout.prop(scene.world, "color", text="World Colour")
            else:
                layout.label(text="No world: black behind the volumes")


class VOLRAY_PT_volume_transfer(bpy.types.Panel):
    """A volume object's shading in Volray: the model and why, then its material's translation or its
    own transfer function (Properties editor > Object Data)."""

    bl_label = "Volray"
    bl_idname = "VOLRAY_PT_volume_transfer"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "data"

    @classmethod
    def poll(cls, context):
        obj = context.object
        return obj is not None and obj.type == "VOLUME"

    def draw(self, context):
        from .shading import shading_model

        layout = self.layout
        obj = context.object
        own = obj.volray
        model, reason = shading_model(obj)
        layout.prop(own, "shading")
        box = layout.box()
        box.label(text=f"Renders with its {'material' if model == 'MATERIAL' else 'transfer function'}",
                  icon="MATERIAL" if model == "MATERIAL" else "COLOR")
        for line in _wrap(reason, 44):
            box.label(text=line)
        if model == "MATERIAL":
            draw_material_notes(layout, obj)
            return
        layout.prop(own, "transfer", text="")
        if own.transfer == "SCENE":
            layout.label(text=f"Scene default: {context.scene.volray.transfer}", icon="SCENE_DATA")
            return
        draw_ramp(layout, own, "OBJECT")


def _wrap(text: str, width: int) -> list[str]:
    """Words of ``text`` in lines of at most ``width`` characters (labels do not wrap)."""
    lines, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return lines + ([line] if line else [])


def draw_material_notes(layout, obj) -> None:
    """What the material's translation reads and what it could not follow."""
    from .material_nodes import translate
    from .shading import file_grids, object_material
    from .volume_objects import volume_file

    try:
        path, _grid, _index = volume_file(obj)
        names = set(file_grids(path))
        material = translate(object_material(obj), names)
    except Exception as exc:  # noqa: BLE001 - drawn, not raised: the render reports it again
        layout.label(text=str(exc).splitlines()[0][:60], icon="ERROR")
        return
    col = layout.column(align=True)
    col.label(text=f"Grids: {', '.join(sorted(material.grids)) or 'none'}", icon="VOLUME_DATA")
    if material.scatters:
        col.label(text=f"Scatters, anisotropy {material.anisotropy:.2f}")
    if material.emits:
        col.label(text="Emits light")
    for note in material.notes:
        for line in _wrap(note, 48):
            col.label(text=line, icon="INFO" if line == _wrap(note, 48)[0] else "BLANK1")


CLASSES = (VOLRAY_PT_viewport, VOLRAY_PT_transfer, VOLRAY_PT_render_settings, VOLRAY_PT_evic_options,
           VOLRAY_PT_results, VOLRAY_PT_engine, VOLRAY_PT_engine_film, VOLRAY_PT_volume_transfer)
