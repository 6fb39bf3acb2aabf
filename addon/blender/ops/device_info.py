"""volray.device_info: which OpenCL devices this Blender sees."""

from __future__ import annotations

import bpy

from .common import report_error


class VOLRAY_OT_device_info(bpy.types.Operator):
    """Report the OpenCL devices Volray can render on"""

    bl_idname = "volray.device_info"
    bl_label = "OpenCL Devices"
    bl_options = {"REGISTER"}

    def execute(self, context):
        from ...core.errors import DeviceError
        from ...core.opencl import NO_PLATFORM_HELP, list_devices

        try:
            devices = list_devices()
            if not devices:
                raise DeviceError(NO_PLATFORM_HELP)
        except Exception as exc:  # noqa: BLE001 - every failure becomes one report
            return report_error(self, exc)
        names = "; ".join(f"{d['id']} {d['name']} ({d['platform']}, {d['type']}, {d['compute_units']} CU)"
                          for d in devices)
        self.report({"INFO"}, f"OpenCL: {names}")
        return {"FINISHED"}
