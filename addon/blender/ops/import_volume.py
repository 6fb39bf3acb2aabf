"""volray.import_volume: any supported volume file becomes a Blender volume object."""

from __future__ import annotations

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, IntVectorProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from .common import report_error

#: What the file browser and drag and drop accept.
EXTENSIONS = ".vdb;.nii;.nii.gz;.nrrd;.nhdr;.npy;.npz;.tif;.tiff;.dcm;.raw;.bin"
#: Voxel types of headerless raw files (the raw reader takes any numpy one; these are the usual).
RAW_TYPES = ("uint8", "uint16", "int16", "uint32", "int32", "float32", "float64")


class VOLRAY_OT_import_volume(bpy.types.Operator, ImportHelper):
    """Import a volume (VDB, NIfTI, NRRD, DICOM folder, TIFF stack, NumPy, raw) as a volume object"""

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
        raw = layout.column(heading="Raw (.raw, .bin)")
        raw.prop(self, "raw_shape")
        raw.prop(self, "raw_dtype")
        raw.prop(self, "raw_endian")
        raw.prop(self, "raw_offset")

    def execute(self, context):
        from ...core.volumes import prepare_import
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
            plan = prepare_import(bpy.path.abspath(path), cache_dir(context), **options)
            scale = self.scale or (0.01 if max(plan.volume.extent) > 20.0 else 1.0)
            obj = create_volume_object(context, plan, scale)
        except Exception as exc:  # noqa: BLE001 - every failure becomes one report, nothing left behind
            return report_error(self, exc)
        for selected in context.selected_objects:
            selected.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        self.report({"INFO"}, import_summary(plan))
        return {"FINISHED"}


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
