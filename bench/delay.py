"""Part "delay": iteration delaying (DELAY) against RBDV on every Table 1 volume, at each threshold.

The thesis's first future-work item.  DELAY is RBDV whose lanes hold a visible sample until
``delay_lanes`` lanes of the packet want the shading branch (or none can go on without it); the image
is RBDV's exactly (tests/test_fast_paths.py), so only the time moves.  Per volume, RBDV and each
threshold alternate in every round (one renderer each, all on the same device and lanes), medians
of ``repeats``; the ratio is RBDV's time over DELAY's (above 1: delaying pays).
"""

from __future__ import annotations

import statistics
from pathlib import Path

from addon.core.look.first_look import preset_for
from addon.core.render.camera import Camera
from addon.core.render.pool import parallel_renderer
from addon.core.render.renderer import Renderer
from addon.core.render.settings import RenderSettings

from .config import Plan
from .volumes import table_volumes

#: Lanes that must wait before a packet shades (8-lane packets: 1 is RBDV's own rule).
THRESHOLDS: tuple[int, ...] = (1, 2, 4, 8)
#: Work-items of an 8x8 group that must wait before it shades, for the work-group vote
#: (``kernels/delay_group.cl``, one ray per work-item: what a GPU runs); 1 is RBDV's rule.
GROUP_THRESHOLDS: tuple[int, ...] = (1, 32)
#: Ratios within this of 1 are no measured difference (repeated runs moved by about 5%).
NOISE = 1.05


def delay(plan: Plan, out: Path, device) -> dict:
    """Measure DELAY at each of :data:`THRESHOLDS` against RBDV; returns the part's JSON."""
    base, info = parallel_renderer(device)
    lanes = base.lanes
    thresholds = [t for t in THRESHOLDS if t <= lanes]
    renderers = {t: Renderer(base.device, lanes=lanes, delay_lanes=t) for t in thresholds}
    settings = RenderSettings(width=plan.size, height=plan.size, step=plan.step)
    repeats = 1 if plan.quick else plan.repeats_real
    volumes, missing = table_volumes(list(plan.table_volumes), plan.sample_n)
    rows = []
    for bv in volumes:
        volume = bv.volume
        tf, camera = preset_for(volume), Camera.orbit_volume(volume)
        runs = {"RBDV": (base, "RBDV"), **{f"DELAY {t}": (renderers[t], "DELAY") for t in thresholds}}
        times, last = _rounds(runs, volume, tf, camera, settings, repeats)
        counters = {name: {k: r.counters[k] for k in ("samples_taken", "samples_shaded")} for name, r in last.items()}
        rbdv = statistics.median(times["RBDV"])
        row = {"volume": bv.name, "rbdv_s": rbdv, "rbdv_all_s": times["RBDV"], "counters": counters["RBDV"],
               "delay": []}
        for t in thresholds:
            seconds = statistics.median(times[f"DELAY {t}"])
            row["delay"].append({"lanes_waiting": t, "kernel_s": seconds, "all_s": times[f"DELAY {t}"],
                                 "rbdv_over_delay": rbdv / seconds if seconds > 0 else None})
        rows.append(row)
        print(f"  delay: {bv.name} RBDV {rbdv:.4f} s; " + ", ".join(
            f"{d['lanes_waiting']}: {d['kernel_s']:.4f} s" for d in row["delay"]), flush=True)
    for renderer in renderers.values():
        renderer.release()
    group = _group_vote(base.device, [bv for bv in volumes if bv.kind == "real"] or volumes[:1], settings, repeats)
    return {"device": dict(info, lanes=lanes), "lanes": lanes, "thresholds": thresholds, "rows": rows,
            "missing": missing, "repeats": repeats, "group": group}


def _rounds(runs: dict, volume, tf, camera, settings: RenderSettings, repeats: int) -> tuple[dict, dict]:
    """Every ``name -> (renderer, variant)`` once untimed (builds, uploads), then ``repeats`` rounds in
    turn: the kernel seconds per name, and each name's last result."""
    for renderer, variant in runs.values():
        renderer.render(volume, tf, camera, settings, variant)
    times: dict[str, list[float]] = {name: [] for name in runs}
    last = {}
    for _ in range(repeats):
        for name, (renderer, variant) in runs.items():
            last[name] = renderer.render(volume, tf, camera, settings, variant)
            times[name].append(last[name].kernel_s)
    return times, last


def _group_vote(device, volumes, settings: RenderSettings, repeats: int) -> dict:
    """RBDV and the work-group vote at :data:`GROUP_THRESHOLDS`, one ray per work-item, alternating per round.

    The real CTs only: one ray per work-item is the GPU build, and on a CPU its renders take seconds.
    """
    renderers = {t: Renderer(device, lanes=1, delay_lanes=t) for t in GROUP_THRESHOLDS}
    first = renderers[GROUP_THRESHOLDS[0]]
    rows = []
    for bv in volumes:
        tf, camera = preset_for(bv.volume), Camera.orbit_volume(bv.volume)
        runs = {"RBDV": (first, "RBDV"), **{f"DELAY {t}": (renderers[t], "DELAY") for t in GROUP_THRESHOLDS}}
        times, _ = _rounds(runs, bv.volume, tf, camera, settings, repeats)
        rbdv = statistics.median(times["RBDV"])
        medians = {t: statistics.median(times[f"DELAY {t}"]) for t in GROUP_THRESHOLDS}
        rows.append({"volume": bv.name, "rbdv_s": rbdv, "delay": [
            {"items_waiting": t, "kernel_s": m, "rbdv_over_delay": rbdv / m if m > 0 else None}
            for t, m in medians.items()]})
        print(f"  delay: {bv.name} one ray per work-item: RBDV {rbdv:.4f} s; group vote " + ", ".join(
            f"{d['items_waiting']}: {d['kernel_s']:.4f} s" for d in rows[-1]["delay"]), flush=True)
    for renderer in renderers.values():
        renderer.release()
    return {"shape": list(first.delay_shape), "thresholds": list(GROUP_THRESHOLDS), "rows": rows,
            "device_type": first.info.get("type")}


def delay_md(d: dict) -> str:
    """The part's table: RBDV and DELAY at each threshold, with RBDV / DELAY."""
    dev = d["device"]
    head = [f"- Device: {dev.get('name')} ({dev.get('platform')}), {d['lanes']} rays per work-item",
            (f"- Settings: Table 1's size, step, transfer function and camera; median of {d['repeats']} kernel "
             "runs, RBDV and every threshold alternating in each round"),
            ("- DELAY's image is RBDV's exactly (same samples, same order per lane): only the time moves. "
             "RBDV / DELAY above 1 means delaying pays."), ""]
    cols = ["volume", "samples taken", "shaded", "RBDV s"] + [f"DELAY {t} s (RBDV / it)" for t in d["thresholds"]]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in d["rows"]:
        cells = [r["volume"], str(r["counters"]["samples_taken"]), str(r["counters"]["samples_shaded"]),
                 f"{r['rbdv_s']:.4f}"]
        cells += [f"{x['kernel_s']:.4f} (x{x['rbdv_over_delay']:.2f})" if x["rbdv_over_delay"] else
                  f"{x['kernel_s']:.4f}" for x in r["delay"]]
        lines.append("| " + " | ".join(cells) + " |")
    # One waiting lane is RBDV's own rule (shade as soon as any lane wants it): only larger thresholds
    # delay, and a ratio within NOISE of 1 is no measured difference.
    delayed = [[x for x in r["delay"] if x["lanes_waiting"] > 1] for r in d["rows"]]
    best = [max(xs, key=lambda x: x["rbdv_over_delay"] or 0) if xs else None for xs in delayed]
    paid = [f"{r['volume']} (x{b['rbdv_over_delay']:.2f} at {b['lanes_waiting']} lanes)"
            for r, b in zip(d["rows"], best) if b and (b["rbdv_over_delay"] or 0) > NOISE]
    verdict = ("delaying pays on " + ", ".join(paid)) if paid else (
        f"delaying (2 or more waiting lanes) pays on no volume by more than x{NOISE:.2f}")
    why = ("On CPU packets the shading branch costs the same whatever number of lanes take it, and a lane that "
           "holds its sample leaves its slot idle in the sampling that follows; the more lanes must wait, the "
           "more sampling runs under-filled. A GPU warp of 32 pays for divergence the same way, so the same "
           "vote (sub-group any/all) is the experiment to run there; no GPU was measured here.")
    parts = [*head, *lines, "", f"Verdict: {verdict}.", "", why]
    group = d.get("group")
    if group and group["rows"]:
        shape = "x".join(map(str, group["shape"]))
        cols = ["volume", "RBDV s"] + [f"DELAY, {t} of the group waiting, s (RBDV / it)" for t in group["thresholds"]]
        parts += ["", f"### One ray per work-item: the vote over a work-group of {shape} (kernels/delay_group.cl)", "",
                  ("What a GPU build runs. " + (
                      "On a CPU a work-group is a loop over its work-items between barriers, so each vote costs a "
                      "pass of the whole group and there is no warp whose divergence a vote could save: these times "
                      "measure the vote's cost, not what it buys on a GPU."
                      if "GPU" not in str(group.get("device_type") or "") else
                      "Measured on a GPU: the vote decides for whole warps of the group.")),
                  "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        parts += ["| " + " | ".join([r["volume"], f"{r['rbdv_s']:.4f}"] + [
            f"{x['kernel_s']:.4f} (x{x['rbdv_over_delay']:.2f})" if x["rbdv_over_delay"] else f"{x['kernel_s']:.4f}"
            for x in r["delay"]]) + " |" for r in group["rows"]]
    return "\n".join(parts)
