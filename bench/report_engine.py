"""Markdown and targets of part "engine" (``engine.json``): F12 and the viewport's frames."""

from __future__ import annotations

from .machine import header
from .report_tables import _table


def engine_md(d: dict) -> str:
    f, v = d["f12"], d["viewport"]
    settings = (f"engine CT imported with Volray (scale 0.01), Render Properties' defaults (AUTO, step 0.5, "
                f"ERT 0.98); F12: `bpy.ops.render.render()` wall time, {f['framing']}; viewport: the worker "
                "thread's render_job (no GPU drawing: the bpy module has no window)")
    parts = [header("The render engine: F12 and the Rendered viewport", d.get("host", {}), d.get("device"), settings),
             _table(["what", "size", "first s", "later s (median)", "kernel s"], [
                 ["F12", f"{f['size'][0]}x{f['size'][1]}", f"{f['first_s']:.2f}", f"{f['later_s']:.3f}", "-"],
                 ["viewport, coarse (1/4 size, 2x step)", f"{v['coarse_size'][0]}x{v['coarse_size'][1]}", "-",
                  f"{v['coarse_s']:.3f}", f"{v['coarse_kernel_s']:.3f}"],
                 ["viewport, refined", f"{v['size'][0]}x{v['size'][1]}", "-", f"{v['refined_s']:.3f}",
                  f"{v['refined_kernel_s']:.3f}"]]), "",
             (f"The first F12 reads the volume file, uploads it, builds the {f['variant']} tables and the kernel (or "
              "finds it in PoCL's cache); later frames of the same volume reuse all of that.  AUTO took "
              f"{v['refined_variant']} in the viewport.")]
    return "\n".join(parts)


def engine_targets(d: dict | None) -> list[dict]:
    if not d:
        return []
    f, v = d["f12"], d["viewport"]
    size = f"{f['size'][0]}x{f['size'][1]}"
    vsize = f"{v['size'][0]}x{v['size'][1]}"
    rows = [(f"engine: F12 at {size} of the engine CT under 1 s after the first render", f["later_s"], 1.0,
             f"median {f['later_s']:.3f} s of later renders (first {f['first_s']:.2f} s)"),
            (f"engine: viewport coarse frame under 50 ms ({vsize})", v["coarse_s"] * 1e3, 50.0,
             f"{v['coarse_size'][0]}x{v['coarse_size'][1]} at twice the step, {v['coarse_s'] * 1e3:.0f} ms median"),
            (f"engine: viewport refined frame under 300 ms ({vsize})", v["refined_s"] * 1e3, 300.0,
             f"{v['refined_s'] * 1e3:.0f} ms median (kernel {v['refined_kernel_s'] * 1e3:.0f} ms)")]
    return [{"target": name, "value": value, "goal": goal, "met": bool(value < goal), "detail": detail,
             "lower_is_better": True} for name, value, goal, detail in rows]
