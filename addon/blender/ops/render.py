"""volray.render: render the active volume with the chosen variants into image datablocks."""

from __future__ import annotations

import bpy

from .common import NeedsVolume, camera_for, device_spec, image_size, render_settings, report_error


def run_benchmark(context, *, sequential: bool, reference: bool, repeats: int, warmup: int, progress=None,
                  variants=None, settings=None):
    """The one core call behind Render, Benchmark and Preview, with the results stored in the scene."""
    from ...core.measure import BenchmarkConfig, benchmark
    from ..properties import chosen_variants
    from ..results_store import store_results
    from ..transfer_ramp import transfer_for
    from ..volume_objects import voxels_of

    props = context.scene.volray
    obj = context.active_object
    volume = voxels_of(obj)
    volume.name = obj.name
    settings = settings or render_settings(props, image_size(context, props))
    config = BenchmarkConfig(variants=variants or chosen_variants(props) or ["BVR"], settings=settings,
                             repeats=repeats, warmup=warmup, sequential=sequential, reference=reference,
                             device=device_spec(context, props))
    camera = camera_for(context, props, obj, settings.width, settings.height)
    results = benchmark([volume], config, transfer=transfer_for(props), camera=camera, progress=progress)
    store_results(context, results)
    return results


class VOLRAY_OT_render(NeedsVolume, bpy.types.Operator):
    """Render the active volume with the chosen variants into float images"""

    bl_idname = "volray.render"
    bl_label = "Render"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            results = run_benchmark(context, sequential=False, reference=False, repeats=1, warmup=0)
        except Exception as exc:  # noqa: BLE001
            return report_error(self, exc)
        times = ", ".join(f"{r['variant']} {r['parallel_s'] * 1e3:.0f} ms" for r in results["runs"])
        self.report({"INFO"}, f"Rendered {context.active_object.name}: {times}")
        return {"FINISHED"}
