"""volray.benchmark: sequential and parallel timings for the chosen variants, with progress.

With a UI it runs modally, one variant per timer tick, and Esc cancels; the
rows gathered so far stay, marked incomplete.  Headless (no event loop:
timers never fire) it runs everything in ``execute``.  The modal state lives
in :class:`BenchmarkJob`, a plain object, so its logic is tested without an
event loop.
"""

from __future__ import annotations

from collections.abc import Callable

import bpy

from .common import NeedsVolume, report_error
from .render import run_benchmark


class BenchmarkJob:
    """The variants a modal benchmark still has to run, one per step.

    Parameters
    ----------
    variants : list of str
        What to run, in order.
    run : callable
        ``run([variant])``: measures one variant and stores its rows in the scene.
    """

    def __init__(self, variants: list[str], run: Callable[[list[str]], object]):
        self.pending = list(variants)
        self.total = len(self.pending)
        self.done = 0
        self._run = run

    @property
    def finished(self) -> bool:
        """True when every variant has run."""
        return not self.pending

    def step(self) -> None:
        """Run the next variant; an exception leaves it pending (nothing was stored for it)."""
        self._run([self.pending[0]])
        self.pending.pop(0)
        self.done += 1

    def cancel_note(self) -> str:
        """Why the table is incomplete, for the report and the results' notes."""
        missing = ", ".join(self.pending) or "none"
        return f"benchmark cancelled after {self.done} of {self.total} variants (not run: {missing})"


class VOLRAY_OT_benchmark(NeedsVolume, bpy.types.Operator):
    """Time every chosen variant sequentially and in parallel and fill the speedup table (Esc cancels)"""

    bl_idname = "volray.benchmark"
    bl_label = "Benchmark"
    bl_options = {"REGISTER", "UNDO"}

    # Plain class attributes, not annotations: Blender reads annotations as operator properties.
    _job = None
    _timer = None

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
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self.start(context)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def start(self, context) -> None:
        """Set up the job; until it finishes, the table counts as incomplete."""
        from ..properties import chosen_variants

        self._job = BenchmarkJob(chosen_variants(context.scene.volray) or ["BVR"],
                                 lambda variants: self._run(context, variants))
        context.scene.volray_results.complete = False
        context.window_manager.progress_begin(0.0, float(self._job.total))

    def modal(self, context, event):
        from ..results_store import mark_incomplete

        job = self._job
        if event.type == "ESC":
            note = job.cancel_note()
            self._finish(context)
            mark_incomplete(context, note)
            self.report({"WARNING"}, f"{note[0].upper()}{note[1:]}; the table is marked incomplete")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            job.step()
        except Exception as exc:  # noqa: BLE001
            note = job.cancel_note()
            self._finish(context)
            mark_incomplete(context, note.replace("cancelled", "stopped by an error"))
            return report_error(self, exc)
        context.window_manager.progress_update(float(job.done))
        if not job.finished:
            # Each one-variant run stores its rows as complete; the table as a whole is not yet.
            context.scene.volray_results.complete = False
            return {"RUNNING_MODAL"}
        self._finish(context)
        self.report({"INFO"}, f"Benchmarked {job.done} variants")
        return {"FINISHED"}

    def _finish(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
