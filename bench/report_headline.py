"""The headline table: the few numbers a reader looks for first, from one run's JSON files.

It opens ``docs/results/README.md`` and, copied as it is, the project's README (a test checks that the
two agree), so the numbers a newcomer reads are the ones the last ``make bench`` measured.
"""

from __future__ import annotations

import math

#: How the headline names Table 1's volumes.
NAMES = {"engine_ct": "engine CT", "abdomen_ct": "abdomen CT", "metal_plate": "metal plate"}


def _seconds(s: float) -> str:
    return f"{s * 1e3:.0f} ms" if s < 1.0 else f"{s:.2f} s"


def _goal(goals: list[dict], start: str) -> dict | None:
    return next((g for g in goals if g["target"].startswith(start)), None)


def headline_rows(d: dict, goals: list[dict]) -> list[tuple[str, str, str]]:
    """``(what, measured, where)`` rows from the parts' JSON (``load()``'s dict) and the targets."""
    rows: list[tuple[str, str, str]] = []
    t1 = d.get("table1")
    if t1:
        device = (t1.get("devices") or {}).get("parallel") or {}
        where = f"{device.get('name', '?')} ({device.get('platform', '?')}), {t1['host'].get('cores')} cores"
        by = {}
        for r in t1["runs"]:
            if r.get("parallel_s"):
                by.setdefault(r["volume"], {})[r["variant"]] = r["parallel_s"]
        size = f"{t1['settings']['width']}x{t1['settings']['height']}"
        for volume, name in NAMES.items():
            times = by.get(volume)
            if not times or "BVR" not in times:
                continue
            best = min((v for v in times if v != "BVR"), key=times.get)
            rows.append((f"Table 1, {name}, {size}",
                         (f"{best} {_seconds(times[best])}, x{times['BVR'] / times[best]:.1f} faster than BVR "
                         f"({_seconds(times['BVR'])})"), where))
    vtk = d.get("vtk")
    if vtk and vtk.get("rows"):
        ratios = [r["ratio"] for r in vtk["rows"] if r.get("ratio")]
        geo = math.exp(sum(math.log(r) for r in ratios) / len(ratios))
        rows.append(("Against VTK's CPU ray caster (best variant, 5 volumes)",
                     f"x{geo:.2f} faster in geometric mean (x{min(ratios):.2f} to x{max(ratios):.2f})",
                     f"alternated in one process, Volray on {(vtk.get('device') or {}).get('platform', '?')}"))
    cycles = _goal(goals, "FAST >= 50x faster than Cycles")
    if cycles:
        rows.append(("Against a Cycles 16-sample CPU preview (engine CT)", (f"x{cycles['value']:.0f} faster "
                     f"({cycles['detail'].split(':')[0]})"), "Cycles on the same 2 cores"))
    first = _goal(goals, "sparse: read + upload + first FAST")
    peak = _goal(goals, "sparse: peak memory")
    sparse = d.get("sparse")
    if first and peak and sparse:
        grid = sparse.get("grid", {})
        rows.append(((f"Sparse smoke grid: {grid.get('active_voxels', 0) / 1e6:.0f} M voxels in a "
                     f"{grid.get('edge')}^3 box"), (f"first image {first['value']:.2f} s after the read begins, "
                     f"{peak['value']:.2f} GB at most ({peak['detail'].split('(')[-1].rstrip(')')})"),
                     "read, upload and a 512x512 FAST render"))
    f12 = _goal(goals, "engine: F12 at 1920x1080")
    coarse = _goal(goals, "engine: viewport coarse")
    refined = _goal(goals, "engine: viewport refined")
    if f12 and coarse and refined:
        rows.append(("Render engine, engine CT", (f"F12 1920x1080 {_seconds(f12['value'])}; viewport 800x600 "
                     f"{coarse['value']:.0f} ms coarse, {refined['value']:.0f} ms refined"), "after the first render"))
    return rows


def headline_md(d: dict, goals: list[dict], link: str | None = None) -> str:
    """The headline table as Markdown, with the machine and date it was measured on (and ``link``, the
    results' page, when given)."""
    rows = headline_rows(d, goals)
    if not rows:
        return ""
    host = next((v["host"] for v in d.values() if isinstance(v, dict) and "host" in v), {})
    lines = ["| | measured | how |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows]
    date = str(host.get("date", "?"))[:10]
    where = f": [{link.rsplit('/', 1)[0]}/]({link})" if link else ""
    lines += ["", (f"Measured by `make bench` on an {host.get('cpu', '?')} ({host.get('cores', '?')} logical cores, "
              f"no GPU), {date}{where}.")]
    return "\n".join(lines)
