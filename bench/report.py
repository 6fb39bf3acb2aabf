"""Part "report": the Markdown files, the plots and ``README.md``, all from the parts' JSON.

Reads the ``<part>.json`` files in the output folder (whichever exist), writes
one Markdown file per part, the PNG plots (matplotlib, Agg; skipped with a
note where matplotlib is missing), and ``README.md``, the report of the run:
the headline table first, then the machine, the wall time, what was reduced,
the shape of the results against the thesis and the targets.  Nothing in the
folder is edited by hand: the method is in ``docs/benchmarks.md``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from .delay import delay_md
from .drivers import drivers_md
from .machine import device_text
from .report_engine import engine_md, engine_targets
from .report_headline import headline_md
from .report_peers import leaveout_md, peers_md, targets, targets_md
from .report_sparse import sparse_md, sparse_targets
from .report_tables import limit_md, scaling_md, sweep_md, table1_md
from .shape_text import other_text, shape_text

#: The first lines of ``README.md``: what the folder is and where the method is explained.
INTRO = ("# Volray benchmark results\n\n"
         "Written by `make bench` (`samples/bench.py`, part `report`) from the JSON files in this folder, all measured "
         "in one run; do not edit it, run the report again. How each part measures, and what each optimisation is: "
         "[docs/benchmarks.md](../benchmarks.md).")
PARTS = ("table1", "single-worker", "sweep", "scaling", "limit", "leaveout", "delay", "sparse", "engine", "import",
         "cycles", "vtk", "drivers", "bench")


def load(out: Path) -> dict:
    """Every part's JSON found in ``out``, by part name."""
    data = {}
    for part in PARTS:
        path = out / f"{part}.json"
        if path.exists():
            data[part] = json.loads(path.read_text(encoding="utf-8"))
    return data


def write_report(out: Path, started: float | None = None) -> dict:
    """Write the Markdown, the plots and README.md; returns what was written."""
    out = Path(out)
    d = load(out)
    t1, single = d.get("table1"), d.get("single-worker")
    written = {}
    pages = {"table1.md": table1_md(t1, single) if t1 else None,
             "sweep.md": sweep_md(d["sweep"]) if "sweep" in d else None,
             "scaling.md": scaling_md(d["scaling"]) if "scaling" in d else None,
             "limit.md": limit_md(d["limit"], single) if "limit" in d else None,
             "leaveout.md": leaveout_md(d["leaveout"]) if "leaveout" in d else None,
             "sparse.md": sparse_md(d["sparse"]) if "sparse" in d else None,
             "engine.md": engine_md(d["engine"]) if "engine" in d else None,
             "delay.md": delay_md(d["delay"]) if "delay" in d else None,
             "drivers.md": drivers_md(d["drivers"]) if "drivers" in d else None}
    if any(k in d for k in ("vtk", "cycles", "import")):
        host = (t1 or d.get("vtk") or d.get("cycles") or d.get("import"))["host"]
        pages["peers.md"] = peers_md(t1, d.get("vtk"), d.get("cycles"), d.get("import"), host)
    for name, text in pages.items():
        if text:
            (out / name).write_text(f"# Volray benchmark: {name[:-3]}\n\n{text}\n", encoding="utf-8")
            written[name] = str(out / name)
    goals = targets(t1, d.get("limit"), d.get("vtk"), d.get("cycles"), d.get("import")) + sparse_targets(d.get("sparse"))
    goals += engine_targets(d.get("engine"))
    (out / "targets.json").write_text(json.dumps(goals, indent=2), encoding="utf-8")
    try:
        from .plots import write_plots

        plots = write_plots(out, d)
        note = None
    except ImportError as exc:  # the main .venv has no matplotlib: make bench draws them in .venv-bench
        plots, note = [], f"plots skipped: {exc}"
    bench = d.get("bench", {"parts": {}})
    total = time.time() - started if started else None
    if total is not None:
        bench["total_wall_s"] = total
        (out / "bench.json").write_text(json.dumps(bench, indent=2), encoding="utf-8")
    summary = summary_md(d, goals, plots, bench, note, sorted(written))
    readme = out / "README.md"
    headline = headline_md(d, goals)
    readme.write_text("\n\n".join(part for part in (INTRO, headline, summary) if part) + "\n", encoding="utf-8")
    written["README.md"] = str(readme)
    if total is not None:
        print(f"bench: total wall time {total:.0f} s ({total / 60:.1f} min)", flush=True)
    return {"pages": written, "plots": plots, "targets": goals}


def summary_md(d: dict, goals: list[dict], plots: list[str], bench: dict, note: str | None,
               pages: list[str] | None = None) -> str:
    """README.md below its headline table: the run, its pages, the shape against the thesis, the targets."""
    t1 = d.get("table1")
    host = (t1 or {}).get("host") or next((v["host"] for v in d.values() if isinstance(v, dict) and "host" in v), {})
    device = (t1 or {}).get("devices", {}).get("parallel")
    lines = ["## This run", "",
             (f"- Machine: {host.get('cpu')}, {host.get('cores')} logical cores; {host.get('os')}; "
             f"measured {host.get('date')}"),
             (f"- Parallel device: {device_text(device)}. **\"Parallel\" here is PoCL on the CPU's cores, not a "
             "GPU**; the thesis's parallel device was an NVIDIA GTX 680.")]
    if bench.get("total_wall_s"):
        lines.append(f"- `make bench` wall time: {bench['total_wall_s']:.0f} s ({bench['total_wall_s'] / 60:.1f} min), "
                     "environment setup included")
    parts = bench.get("parts", {})
    if parts:
        lines.append("- Parts: " + ", ".join(f"{k} {v['wall_s']:.0f} s" for k, v in parts.items()))
    plan = (t1 or {}).get("plan") or next((v["plan"] for v in d.values() if isinstance(v, dict) and "plan" in v), {})
    for r in plan.get("reductions", []):
        lines.append(f"- Reduced: {r}")
    for missing in (t1 or {}).get("missing", []):
        lines.append(f"- Missing: {missing} (data folder not found)")
    if note:
        lines.append(f"- Note: {note}")
    lines += ["", "Tables: " + ", ".join(f"[{p}]({p})" for p in pages or [])
              + "; the JSON behind each: `<part>.json`; targets: `targets.json`.", ""]
    if t1:
        lines += ["### Shape against the thesis", "", *shape_text(t1, d.get("single-worker")), ""]
    others = other_text(d)
    if others:
        lines += ["### Error, scaling, limit and what leaving out buys", "", *others, ""]
    if goals:
        met = sum(1 for g in goals if g["met"])
        lines += [f"### Targets ({met} of {len(goals)} met; reported, never asserted by a test)", "",
                  targets_md(goals), ""]
    if plots:
        lines += ["### Plots", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in plots] + [""]
    return "\n".join(lines)
