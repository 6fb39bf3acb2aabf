"""volray.benchmark: sequential and parallel timings for the chosen variants, with progress.

With a UI it runs modally, one variant per timer tick, and Esc cancels; the
rows gathered so far stay, marked incomplete.  Headless (no event loop) it
runs everything in ``execute``.
"""

from __future__ import annotations

import bpy

from .common import report_error
from .render import run_benchmark


class VOLRAY_OT_benchmark(bpy.types.Operator):
    """Time every chosen variant sequentially and in parallel and fill the speedup table (Esc cancels)"""

    bl_idname = "volray.benchmark"
    bl_label = "Benchmark"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        from ..volume_objects import is_volray_volume

        return is_volray_volume(context.active_object)

    def _run(self, context, variants, progress=None):
        props = context.scene.volray
        return run_benchmark(context, sequential=props.sequential, reference=props.reference,
                             repeats=props.repeats, warmup=1, variants=variants, progress=progress)

    def execute(self, context):
        from ..properties import chosen_variants

        wm = context.window_manager
        wm.progress_begin(0.0, 1.0)
        try:
            results = self._run(context, chosen_variants(context.scene.volray) or ["BVR"],
                                progress=lambda f, _msg: wm.progress_update(f) or True)
        except Exception as exc:  # noqa: BLE001
            return report_error(self, exc)
        finally:
            wm.progress_end()
        self.report({"INFO"}, f"Benchmarked {len(results['runs'])} runs on {results['devices']['parallel']['name']}")
        return {"FINISHED"}

    def invoke(self, context, event):
        from ..properties import chosen_variants

        if bpy.app.background or context.window is None:
            return self.execute(context)
        self._pending = chosen_variants(context.scene.volray) or ["BVR"]
        self._total = len(self._pending)
        self._done = 0
        context.scene.volray_results.complete = False
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.progress_begin(0.0, float(self._total))
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._finish(context)
            self.report({"WARNING"}, f"Benchmark cancelled after {self._done} of {self._total} variants; "
                                     "the table is marked incomplete")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        variant = self._pending.pop(0)
        try:
            self._run(context, [variant])
        except Exception as exc:  # noqa: BLE001
            self._finish(context)
            return report_error(self, exc)
        self._done += 1
        context.window_manager.progress_update(float(self._done))
        if self._pending:
            context.scene.volray_results.complete = False
            return {"RUNNING_MODAL"}
        self._finish(context)
        context.scene.volray_results.complete = True
        self.report({"INFO"}, f"Benchmarked {self._done} variants")
        return {"FINISHED"}

    def _finish(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
