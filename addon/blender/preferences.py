"""Extension preferences: the default device and the cache folder."""

from __future__ import annotations

import bpy
from bpy.props import IntProperty, StringProperty

#: The extension's package (``bl_ext.<repo>.volray``): this module lives in ``<package>.addon.blender``.
PACKAGE = __package__.rsplit(".", 2)[0]


class VolrayPreferences(bpy.types.AddonPreferences):
    """Defaults that belong to the user, not to a .blend file."""

    bl_idname = PACKAGE

    device: StringProperty(name="Default Device", default="",
                           description="OpenCL device used when the scene names none: empty for automatic "
                                       "(first GPU, else the CPU), 'cpu', 'gpu', 'P:D' or part of a device name")
    cache_dir: StringProperty(name="Cache Folder", default="", subtype="DIR_PATH",
                              description="Where converted VDB files are written; empty: beside the saved .blend, "
                                          "else the extension's user folder")

    memory_mb: IntProperty(name="Voxel Memory (MB)", default=4096, min=64, max=1 << 20,
                           description="Voxels kept in memory between renders (the frames of a sequence already "
                                       "read, other volumes): beyond this the least recently used are dropped")

    def draw(self, context):
        from .device_menu import draw_device

        layout = self.layout
        draw_device(layout, self, "VOLRAY_MT_default_devices", "Default Device")
        layout.prop(self, "cache_dir")
        layout.prop(self, "memory_mb")
        layout.operator("volray.device_info", icon="INFO")


def preferences(context):
    """This extension's preferences, or None while it is not registered as an add-on."""
    addon = context.preferences.addons.get(PACKAGE)
    return addon.preferences if addon else None


CLASSES = (VolrayPreferences,)
