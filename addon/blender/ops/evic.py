"""volray.evic: the EVIC complexity of the active volume object."""

from __future__ import annotations

import bpy

from .common import NeedsVolume, report_error


class VOLRAY_OT_evic(NeedsVolume, bpy.types.Operator):
    """Compute EVIC, the thesis's volume image complexity, for the active volume"""

    bl_idname = "volray.evic"
    bl_label = "EVIC"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        from ...core.measure import evic_on_device
        from ..volume_objects import voxels_of
        from .common import device_spec

        try:
            voxels = voxels_of(context.active_object)
            props = context.scene.volray
            result = evic_on_device(voxels, device_spec(context, props), intensities=props.evic_intensities.lower(),
                                    absolute=props.evic_absolute, wrap_rows=props.evic_wrap_rows)
        except Exception as exc:  # noqa: BLE001
            return report_error(self, exc)
        from ..results_store import note_volume

        props = context.scene.volray
        props.evic = float(result.value)
        props.evic_volume = context.active_object.name
        note_volume(context.scene.volray_results, voxels.name, result.value, voxels.shape_xyz, voxels.layout)
        self.report({"INFO"}, f"EVIC of {context.active_object.name}: {result.value:.3f}")
        return {"FINISHED"}
