"""The speedup table in the thesis's layout, as Markdown and CSV, from ``benchmark()`` results.

Table 1: per variant (rows) and volume (column groups), sequential seconds,
parallel seconds and speedup.  Table 2: TVS against RBDV.  Every table names
the devices, image size and step it was measured with.
"""

from __future__ import annotations

import csv
import io


def _fmt(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _speed(value) -> str:
    return "-" if value is None else f"x{value:.1f}"


def caption(results: dict) -> str:
    """One line saying what was measured where."""
    s = results["settings"]
    par = results["devices"]["parallel"]
    seq = results["devices"].get("sequential") or {}
    seq_text = (f"{seq.get('name', '?')} sub-device of 1 compute unit, 1-lane kernels, one work-item per work-group"
                if seq.get("available") else "not measured")
    status = "" if results.get("complete", True) else " **Incomplete: cancelled before every run finished.**"
    return (f"Image {s['width']}x{s['height']}, step {s['step']} voxel, ERT threshold {s['ert_threshold']}, "
            f"brick {s['brick']}; parallel: {par['name']} ({par.get('platform', '')}, {par.get('compute_units')} "
            f"compute units, {par.get('lanes', 1)} rays per work-item); sequential: {seq_text}; times are medians of {s.get('repeats', 1)} kernel runs."
            + status)


def _rows_by(results: dict) -> tuple[list[str], list[str], dict]:
    volumes, variants, cells = [], [], {}
    for row in results["runs"]:
        if row["volume"] not in volumes:
            volumes.append(row["volume"])
        if row["variant"] not in variants:
            variants.append(row["variant"])
        cells[(row["volume"], row["variant"])] = row
    return volumes, variants, cells


def table1_markdown(results: dict) -> str:
    """Sequential / parallel / speedup per variant and volume, with EVIC per volume."""
    volumes, variants, cells = _rows_by(results)
    evic = {v["name"]: v.get("evic") for v in results.get("volumes", [])}
    head = "| variant | " + " | ".join(f"{v} seq s | {v} par s | {v} speedup" for v in volumes) + " |"
    rule = "|---|" + "---:|" * (3 * len(volumes))
    lines = [head, rule]
    for variant in variants:
        parts = []
        for vol in volumes:
            row = cells.get((vol, variant))
            parts += ([_fmt(row["sequential_s"]), _fmt(row["parallel_s"], 4), _speed(row["speedup"])]
                      if row else ["-", "-", "-"])
        lines.append(f"| {variant} | " + " | ".join(parts) + " |")
    lines.append("| EVIC | " + " | ".join(f"{_fmt(evic.get(v), 2)} | | " for v in volumes) + "|")
    return "\n".join(lines)


def table2_markdown(results: dict) -> str:
    """TVS without and with branch distribution (RBDV), and the speedup ratio."""
    volumes, _, cells = _rows_by(results)
    lines = ["| volume | sequential s (TVS) | TVS par s | TVS speedup | RBDV par s | RBDV speedup | ratio |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for vol in volumes:
        tvs, rbdv = cells.get((vol, "TVS")), cells.get((vol, "RBDV"))
        if not tvs or not rbdv:
            continue
        ratio = (rbdv["speedup"] / tvs["speedup"]) if tvs["speedup"] and rbdv["speedup"] else (
            tvs["parallel_s"] / rbdv["parallel_s"] if rbdv["parallel_s"] else None)
        lines.append(f"| {vol} | {_fmt(tvs['sequential_s'])} | {_fmt(tvs['parallel_s'], 4)} | "
                     f"{_speed(tvs['speedup'])} | {_fmt(rbdv['parallel_s'], 4)} | {_speed(rbdv['speedup'])} | "
                     f"{_fmt(ratio, 2)} |")
    return "\n".join(lines)


def error_markdown(results: dict) -> str:
    """Error against the float64 reference and counters per run."""
    head = "| volume | variant | par s | RMSE | max error | PSNR dB | taken | shaded | bricks skipped | rays stopped |"
    lines = [head, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results["runs"]:
        lines.append(f"| {r['volume']} | {r['variant']} | {_fmt(r['parallel_s'], 4)} | {_fmt(r['rmse'], 6)} | "
                     f"{_fmt(r['max_abs_error'], 6)} | {_fmt(r['psnr_db'], 1)} | {r['samples_taken']} | "
                     f"{r['samples_shaded']} | {r['bricks_skipped']} | {r['rays_terminated']} |")
    return "\n".join(lines)


def results_markdown(results: dict, title: str = "Volray results") -> str:
    """All tables with their caption, as one Markdown document."""
    parts = [f"# {title}", "", caption(results), "", "## Table 1: sequential and parallel time, speedup", "",
             table1_markdown(results), "", "## Table 2: TVS without and with branch distribution (RBDV)", "",
             table2_markdown(results), "", "## Error against the float64 reference and counters", "",
             error_markdown(results), ""]
    parts += [f"- {note}" for note in results.get("notes", [])]
    return "\n".join(parts) + "\n"


CSV_FIELDS = ("volume", "variant", "sequential_s", "parallel_s", "speedup", "rmse", "max_abs_error", "psnr_db",
              "samples_taken", "samples_shaded", "bricks_skipped", "rays_terminated", "image")


def results_csv(results: dict) -> str:
    """One CSV row per run (empty cells where not measured)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in results["runs"]:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in CSV_FIELDS})
    return buf.getvalue()
