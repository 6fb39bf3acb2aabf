"""volray.import_volume: any supported volume file becomes a Blender volume object."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, IntVectorProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from .common import report_error

#: What the file browser and drag and drop accept.
EXTENSIONS = ".vdb;.nii;.nii.gz;.nrrd;.nhdr;.npy;.npz;.tif;.tiff;.dcm;.raw;.bin;.mrc;.map;.ccp4;.mrc.gz;.map.gz;.ccp4.gz"
#: Voxel types of headerless raw files (the raw reader takes any numpy one; these are the usual).
RAW_TYPES = ("uint8", "uint16", "int16", "uint32", "int32", "float32", "float64")

#: The series of the DICOM folders the file browser has shown: folder -> (its mtime, the enum items).
#: Blender keeps no reference to the strings an items callback returns, so they must live here; the
#: headers are read once per folder (and again when it changes), not on every redraw.
_SERIES_ITEMS: dict[str, tuple[int, list]] = {}
_AUTO_SERIES = ("AUTO", "Automatic", "The folder's only series (a folder of several asks for one)")


def dicom_folder(path: str) -> str | None:
    """The DICOM folder a chosen path (a folder, a slice or a DICOMDIR) stands for; None when it is not one."""
    import os

    from ...core.volumes import detect_format

    if not path:
        return None
    path = bpy.path.abspath(path)
    try:
        if detect_format(path) != "dicom":
            return None
    except Exception:  # noqa: BLE001 - a path being typed, a folder that cannot be listed: not DICOM (yet)
        return None
    return path if os.path.isdir(path) else os.path.dirname(path)


def _series_label(entry: dict) -> str:
    """A series as the menu shows it: ``[index] description (modality, slices)``."""
    return f"[{entry['index']}] {entry['description'] or entry['uid']} ({entry['modality']}, {entry['slices']} slices)"


def series_items(self, context):
    """The series of the chosen DICOM folder, for the Series menu (its entries' UIDs as identifiers)."""
    import os

    folder = dicom_folder(self.filepath if self.filepath and os.path.isfile(bpy.path.abspath(self.filepath))
                          else self.directory)
    if folder is None:
        return [_AUTO_SERIES]
    try:
        stamp = os.stat(folder).st_mtime_ns
    except OSError:
        return [_AUTO_SERIES]
    cached = _SERIES_ITEMS.get(folder)
    if cached is None or cached[0] != stamp:
        from ...core.volumes import list_grids, series_line

        try:
            listing = list_grids(folder, format="dicom")
        except Exception:  # noqa: BLE001 - an unreadable folder offers nothing to choose; the import reports it
            listing = []
        items = [_AUTO_SERIES] + [(e["uid"], _series_label(e), series_line(e)) for e in listing]
        _SERIES_ITEMS[folder] = cached = (stamp, items)
    return cached[1]


class VOLRAY_OT_import_volume(bpy.types.Operator, ImportHelper):
    """Import a volume (VDB, NIfTI, NRRD, DICOM folder, TIFF stack, MRC map, NumPy, raw) as a volume object"""

    bl_idname = "volray.import_volume"
    bl_label = "Import Volume (Volray)"
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    filter_glob: StringProperty(default="*" + ";*".join(EXTENSIONS.split(";")), options={"HIDDEN"})
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    grid: StringProperty(name="Grid", default="", description="VDB grid name (empty: 'density', else the first "
                                                                 "fog volume)")
    grid_index: IntProperty(name="Grid Index", default=-1, min=-1,
                            description="Which of several grids with the same name (-1: the first)")
    levelset: EnumProperty(name="Level Sets", items=[("refuse", "Refuse", "Refuse level-set grids"),
                                                     ("inside", "Inside = Dense", "Convert: inside is 1")],
                           default="refuse")
    raw_shape: IntVectorProperty(name="Raw Shape (Z, Y, X)", size=3, default=(0, 0, 0), min=0,
                                 description="Voxels of a headerless .raw/.bin file as (z, y, x): slices, rows, "
                                             "columns (x varies fastest in the file)")
    raw_dtype: EnumProperty(name="Raw Type", items=[(t, t, f"{t} voxels") for t in RAW_TYPES], default="uint8")
    raw_endian: EnumProperty(name="Raw Byte Order", items=[("little", "Little Endian", ""),
                                                         ("big", "Big Endian", "")], default="little")
    raw_offset: IntProperty(name="Raw Header Bytes", default=0, min=0, description="Bytes to skip before the voxels")
    series_choice: EnumProperty(name="Series", items=series_items,
                                description="Which series of a DICOM folder that holds several")
    series: StringProperty(name="Series (Index, UID or Description)", default="",
                           description="A DICOM series by its index in the folder's listing, its UID or its "
                                       "description (scripts); empty: the Series menu's choice")
    resample: BoolProperty(name="Resample Uneven Slices", default=False,
                           description="Resample a DICOM series with uneven slice gaps (a missing slice) onto its "
                                       "usual gap, instead of refusing it")
    scale: FloatProperty(name="Scale", default=0.0, min=0.0, soft_max=10.0,
                         description="Blender units per data unit (0: automatic, 0.01 for data larger than 20 "
                                     "units such as CT in millimetres, else 1)")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(self, "scale")
        grids = layout.column(heading="VDB")
        grids.prop(self, "grid")
        grids.prop(self, "grid_index")
        grids.prop(self, "levelset")
        dicom = layout.column(heading="DICOM")
        dicom.prop(self, "series_choice")
        dicom.prop(self, "resample")
        raw = layout.column(heading="Raw (.raw, .bin)")
        raw.prop(self, "raw_shape")
        raw.prop(self, "raw_dtype")
        raw.prop(self, "raw_endian")
        raw.prop(self, "raw_offset")

    def execute(self, context):
        from ...core.volumes import prepare_imports
        from ..volume_objects import cache_dir, create_volume_object

        path = self.filepath
        if not path and self.directory:
            path = self.directory  # a DICOM folder
        options = {}
        if self.grid:
            options["grid"] = self.grid
        if self.grid_index >= 0:
            options["index"] = self.grid_index
        if self.levelset != "refuse":
            options["levelset"] = self.levelset
        if path.lower().endswith((".raw", ".bin")):
            if 0 in tuple(self.raw_shape):
                self.report({"ERROR"}, f"{path} is a headerless raw file: set Raw Shape (z, y, x) and Raw Type "
                                       "in the import options")
                return {"CANCELLED"}
            options.update(shape=tuple(self.raw_shape), dtype=self.raw_dtype, endian=self.raw_endian,
                           offset=self.raw_offset)
        try:
            if dicom_folder(path) is not None:
                choice = self.series.strip() or (self.series_choice if self.series_choice != "AUTO" else "")
                if choice:  # digits: the listing's index, as the command line's --series
                    options["series"] = int(choice) if choice.isdigit() else choice
                if self.resample:
                    options["resample"] = True
            plans = prepare_imports(bpy.path.abspath(path), cache_dir(context), progress=_progress(context),
                                    **options)
        except Exception as exc:  # noqa: BLE001 - every failure becomes one report, nothing left behind
            return report_error(self, exc)
        finally:
            context.window_manager.progress_end()
        objects = []
        try:
            scale = self.scale or (0.01 if max(plans[0].volume.extent) > 20.0 else 1.0)
            for plan in plans:  # one object per channel of a microscopy stack, else one
                objects.append(create_volume_object(context, plan, scale))
        except Exception as exc:  # noqa: BLE001 - all or nothing: the channels made so far go too
            for obj in objects:
                data = obj.data
                bpy.data.objects.remove(obj)
                bpy.data.volumes.remove(data)
            for plan in plans:
                plan.discard()
            return report_error(self, exc)
        for selected in context.selected_objects:
            selected.select_set(False)
        for obj in objects:
            obj.select_set(True)
        context.view_layer.objects.active = objects[0]
        self.report({"INFO"}, " | ".join(import_summary(plan) for plan in plans))
        return {"FINISHED"}


def _progress(context):
    """The import's progress in the window manager (its files written, of all)."""
    started = []

    def tell(done: int, total: int) -> None:
        if not started:
            context.window_manager.progress_begin(0, total)
            started.append(True)
        context.window_manager.progress_update(done)

    return tell


def import_summary(plan) -> str:
    """The one-line INFO report of an import: shape, type, bad voxels, and what the reader noted."""
    vol = plan.volume
    parts = [f"Imported {vol.name}: {'x'.join(map(str, vol.shape_xyz[::-1]))} (z, y, x) {vol.dtype}"]
    if vol.layout == "sparse":
        parts.append(f"sparse: {vol.stored_bricks} of {vol.box_bricks} bricks stored ({vol.occupancy:.1%}, "
                     f"{vol.nbytes / 2**20:.0f} MiB)")
    if vol.nonfinite_count:
        parts.append(f"{vol.nonfinite_count} NaN/Inf voxels made transparent")
    if vol.info.get("note"):
        parts.append(str(vol.info["note"]))
    parts.extend(plan.notes)
    return "; ".join(parts)


def menu_import(self, context):
    self.layout.operator(VOLRAY_OT_import_volume.bl_idname, text="Volume (Volray)")


class VOLRAY_FH_import_volume(bpy.types.FileHandler):
    """Drag and drop of volume files onto the 3D Viewport."""

    bl_idname = "VOLRAY_FH_import_volume"
    bl_label = "Volray volume"
    bl_import_operator = "volray.import_volume"
    bl_file_extensions = EXTENSIONS

    @classmethod
    def poll_drop(cls, context):
        return context.area is not None and context.area.type == "VIEW_3D"
