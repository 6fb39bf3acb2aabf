"""Core results into the scene: table rows, device names, and one image per run."""

from __future__ import annotations

import json

from ..core.measure import to_json
from .image_blocks import result_image_name, show_in_image_editor, store_image


def _num(value) -> float:
    return -1.0 if value is None else float(value)


def merge_results(old: dict | None, new: dict) -> dict:
    """``new`` with the rows and volumes of ``old`` that it does not replace, as the table shows them."""
    if not old:
        return new
    replaced = {(r["volume"], r["variant"]) for r in new["runs"]}
    names = {v["name"] for v in new["volumes"]}
    merged = dict(new)
    merged["runs"] = [r for r in old.get("runs", []) if (r["volume"], r["variant"]) not in replaced] + new["runs"]
    merged["volumes"] = [v for v in old.get("volumes", []) if v["name"] not in names] + new["volumes"]
    merged["complete"] = bool(new["complete"])
    return merged


def store_results(context, results: dict, *, show: bool = True) -> list:
    """Fill ``scene.volray_results`` from a ``benchmark()`` result and make the images.

    Rows for the same (volume, variant) replace the old ones; other rows stay,
    so rendering one variant does not wipe a benchmark table.
    """
    table = context.scene.volray_results
    images = []
    for row in results["runs"]:
        for i in reversed(range(len(table.runs))):
            if table.runs[i].volume == row["volume"] and table.runs[i].variant == row["variant"]:
                table.runs.remove(i)
        item = table.runs.add()
        item.volume, item.variant = row["volume"], row["variant"]
        item.sequential_s, item.parallel_s = _num(row["sequential_s"]), _num(row["parallel_s"])
        item.speedup = _num(row["speedup"])
        item.rmse, item.max_abs_error, item.psnr_db = (_num(row["rmse"]), _num(row["max_abs_error"]),
                                                        _num(row["psnr_db"]))
        for key in ("samples_taken", "samples_shaded", "bricks_skipped", "rays_terminated"):
            setattr(item, key, float(row[key]))
        if "_image" in row:
            img = store_image(result_image_name(row["volume"], row["variant"]), row["_image"])
            item.image = img.name
            images.append(img)
    for summary in results["volumes"]:
        note_volume(table, summary["name"], summary.get("evic"), summary["shape"][::-1], summary["layout"],
                    summary.get("transfer_function", ""))
    devices = results["devices"]
    from ..core.opencl import short_device_name

    parallel = devices["parallel"]
    table.parallel_device = short_device_name(parallel["name"])
    table.parallel_device_full = (f"{parallel['name']} ({parallel.get('platform', '?')}, "
                                  f"driver {parallel.get('driver', '?')}, {parallel.get('chosen_by', '')})")
    seq = devices.get("sequential")
    table.sequential_device = (short_device_name(seq.get("name", "not available")) + ", 1 core"
                               if seq and seq.get("available", True) else "not measured")
    s = results["settings"]
    table.settings_text = f"{s['width']}x{s['height']}, step {s['step']}, ERT {s['ert_threshold']}"
    table.complete = bool(results["complete"])
    table.json = json.dumps(merge_results(json.loads(table.json) if table.json else None, to_json(results)))
    if show and images:
        show_in_image_editor(context, images[-1])
    return images


def note_volume(table, name: str, evic: float | None, shape_xyz, layout: str, transfer: str = "") -> None:
    """Add or update the table's row for volume ``name`` (EVIC -1 keeps a value already there)."""
    row = next((v for v in table.volumes if v.name == name), None)
    if row is None:
        row = table.volumes.add()
        row.name = name
    if evic is not None and evic >= 0:
        row.evic = float(evic)
    row.shape = "x".join(str(int(n)) for n in shape_xyz)
    row.layout = layout
    if transfer:
        row.transfer = transfer


def table_volumes(table) -> list[tuple[object | None, str, list[tuple[int, object]]]]:
    """``(volume row or None, name, [(index, run)...])`` per volume, in the order of :func:`table_rows`,
    then volumes measured (EVIC) but not rendered."""
    groups: dict[str, list] = {}
    for index, run in table_rows(table):
        groups.setdefault(run.volume, []).append((index, run))
    for volume in table.volumes:
        groups.setdefault(volume.name, [])
    rows = {v.name: v for v in table.volumes}
    return [(rows.get(name), name, runs) for name, runs in groups.items()]


def mark_incomplete(context, note: str) -> None:
    """Mark the table (and its JSON, which exports read) as incomplete, with ``note`` saying why."""
    table = context.scene.volray_results
    table.complete = False
    if table.json:
        results = json.loads(table.json)
        results["complete"] = False
        results.setdefault("notes", []).append(note)
        table.json = json.dumps(results)


def table_rows(table) -> list[tuple[int, object]]:
    """``(index, row)`` pairs in the thesis's layout: grouped by volume, variants in table order."""
    from ..core.render import CHOICES

    order = {v: i for i, v in enumerate(CHOICES)}
    volumes: dict[str, int] = {}
    for run in table.runs:
        volumes.setdefault(run.volume, len(volumes))  # volumes in the order they were first measured
    return sorted(enumerate(table.runs), key=lambda ir: (volumes[ir[1].volume], order.get(ir[1].variant, 99)))


def tvs_rbdv_ratios(table) -> list[tuple[str, float, float, float | None]]:
    """``(volume, TVS s, RBDV s, TVS/RBDV)`` for every volume with both rows: what branch distribution buys.

    The ratio is None when either time is missing.
    """
    rows = {(r.volume, r.variant): r for r in table.runs}
    out = []
    for _, run in table_rows(table):
        if run.variant != "TVS" or (run.volume, "RBDV") not in rows:
            continue
        tvs, rbdv = run.parallel_s, rows[(run.volume, "RBDV")].parallel_s
        out.append((run.volume, tvs, rbdv, tvs / rbdv if tvs > 0 and rbdv > 0 else None))
    return out
