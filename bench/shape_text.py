"""The comparison with the thesis, as sentences built from the measured numbers.

The thesis's absolute times (a GTX 680 against one i7-2600 thread) cannot be
compared with PoCL on two CPU cores; its *shape* can: which variant wins, how
the variants order, how the speedup moves with EVIC, and whether branch
distribution pays more on complex volumes.
"""

from __future__ import annotations

from .tables import THESIS_EVIC, THESIS_RBDV_RATIO, THESIS_TABLE1, _spearman
from .volumes import THESIS_ROLE

_THESIS_VARIANTS = ("BVR", "ERT", "ESS", "TVS")


def _thesis_order(volume: str) -> list[str]:
    return sorted(_THESIS_VARIANTS, key=lambda v: THESIS_TABLE1[v][volume][1])


def _thesis_trend(variant: str) -> float | None:
    names = sorted(THESIS_EVIC, key=THESIS_EVIC.get)
    return _spearman([THESIS_EVIC[n] for n in names], [THESIS_TABLE1[variant][n][2] for n in names])


def _word(rho: float | None) -> str:
    if rho is None:
        return "too few volumes to say"
    if rho <= -0.5:
        return f"falls as EVIC rises (rank correlation {rho:+.2f})"
    if rho >= 0.5:
        return f"rises with EVIC (rank correlation {rho:+.2f})"
    return f"shows no clear trend with EVIC (rank correlation {rho:+.2f})"


def shape_text(t1: dict, single: dict | None = None) -> list[str]:
    """Markdown bullet lines comparing this run's Table 1 and 2 with the thesis's."""
    sh = t1["shape"]
    per = sh["per_volume"]
    lines = []
    wins = [f"{name} ({THESIS_ROLE.get(name, name)}, EVIC {p['evic']:.2f}): **{p['fastest']}**" for name, p in per.items()]
    lines.append("- **Which variant wins.** Thesis: ESS on all three volumes (GPU 0.11, 0.11, 0.03 s). Here, the "
                 "fastest of the variants on each volume: " + "; ".join(wins) + ".")
    orders = []
    for name, p in per.items():
        role = THESIS_ROLE.get(name, "").replace(" (sample)", "")
        ours = [v for v in p["ranking"] if v in _THESIS_VARIANTS]
        theirs = _thesis_order(role) if role in THESIS_EVIC else None
        orders.append(f"{name}: {' < '.join(ours)}" + (f" (thesis {role}: {' < '.join(theirs)})" if theirs else ""))
    lines.append("- **Order of the thesis's four variants by parallel time**, fastest first: " + "; ".join(orders) + ".")
    runs = {(r["volume"], r["variant"]): r for r in t1["runs"]}
    speed = []
    for name in per:
        bvr, fast = runs.get((name, "BVR")), runs.get((name, "FAST"))
        if bvr and fast and fast["parallel_s"]:
            speed.append(f"{name} x{bvr['parallel_s'] / fast['parallel_s']:.1f}")
    if speed:
        lines.append("- **What the optimisations buy** (BVR time over FAST time, parallel): " + ", ".join(speed)
                     + ". The thesis's best optimisation (ESS) bought x1.7 (Engine), x1.6 (Metal Plate), x2.3 (Abdomen).")
    trend = sh["speedup_vs_evic"]
    sp = []
    for v in _THESIS_VARIANTS:
        t = trend.get(v, {})
        values = ", ".join(f"x{s:.2f}" for s in t.get("speedup", []))
        sp.append(f"{v}: {values} in EVIC order, {_word(t.get('rank_correlation'))}; thesis {_word(_thesis_trend(v))}")
    lines.append("- **Speedup (sequential over parallel) against EVIC** (" + " < ".join(sh["evic_order"]) + "): "
                 + "; ".join(sp) + ".")
    bvr_speed = [runs[(n, "BVR")]["speedup"] for n in per if (n, "BVR") in runs and runs[(n, "BVR")]["speedup"]]
    seq = t1["devices"].get("sequential", {})
    if bvr_speed:
        lines.append(f"- **Size of the speedup.** BVR's is x{min(bvr_speed):.2f} to x{max(bvr_speed):.2f} here "
                     "against x42 to x44 in the thesis: the parallel device is 2 CPU cores (PoCL), not 1536 GPU "
                     f"cores, and the sequential sub-device kept {seq.get('cpu_utilisation') or 0:.2f} CPUs busy "
                     "(PoCL does not confine a one-compute-unit sub-device to one thread), so the baseline is not "
                     "one thread either.")
    if single and single.get("rows"):
        st = {(r["volume"], r["variant"]): r["single_thread_s"] for r in single["rows"]}
        ratio = [f"{n} x{st[(n, 'BVR')] / runs[(n, 'BVR')]['parallel_s']:.2f}" for n in per
                 if (n, "BVR") in st and (n, "BVR") in runs and runs[(n, "BVR")]["parallel_s"]]
        if ratio:
            lines.append("- Against a truly single-threaded run (`POCL_MAX_PTHREAD_COUNT=1`, extra column in "
                         "table1.md) BVR's speedup is " + ", ".join(ratio) + ".")
    tvs = []
    for name, p in per.items():
        role = THESIS_ROLE.get(name, "").replace(" (sample)", "")
        if p["tvs_over_rbdv"]:
            thesis = THESIS_RBDV_RATIO.get(role)
            tvs.append(f"{name} (EVIC {p['evic']:.2f}) {p['tvs_over_rbdv']:.2f}"
                       + (f" (thesis {thesis:.2f})" if thesis else ""))
    if tvs:
        lines.append("- **Branch distribution** (TVS time over RBDV time, parallel; above 1 means RBDV is faster): "
                     + "; ".join(tvs) + ". The thesis saw a gain only on its most complex volume (1.14 on the "
                     "Engine Block).")
    evic = sorted(per, key=lambda n: per[n]["evic"])
    lines.append("- **EVIC order**: " + " < ".join(f"{n} {per[n]['evic']:.2f}" for n in evic)
                 + "; thesis: Metal Plate 8.2 < Abdomen 16.6 < Engine Block 21.3.")
    return lines


def _slopes(points: list[dict], x: str) -> dict[str, list[tuple[float, float, float]]]:
    """Per variant: (x0, x1, exponent of time) between consecutive points."""
    from .scaling import growth

    out = {}
    for variant in dict.fromkeys(p["variant"] for p in points):
        pts = [p for p in points if p["variant"] == variant]
        k = growth([p[x] for p in pts], [p["parallel_s"] for p in pts])
        out[variant] = [(pts[i][x], pts[i + 1][x], k[i]) for i in range(len(k))]
    return out


def other_text(d: dict) -> list[str]:
    """Sentences on the sweep, the scaling, the limit and "leave out", from their JSON."""
    lines = []
    for v in (d.get("sweep") or {}).get("volumes", []):
        front = [v["points"][i] for i in v["pareto"]]
        names = ", ".join(f"{p['variant']} step {p['step']:g}" + (f" ERT {p['ert_threshold']:g}"
                                                               if p["ert_threshold"] != 0.98 else "") for p in front)
        lines.append(f"- **Pareto front, {v['volume']}** (fastest first): {names}.")
        dec = v.get("decomposition")
        if dec:
            half = next((i for i in dec["integration"] if i["step"] == 0.5), None)
            lines.append(f"- **Marschner-Lobb error split**: reconstruction RMSE {dec['samples']['rmse']:.4f} "
                         f"sample-wise and {dec['image_reconstruction']['rmse']:.4f} in the image; integration "
                         "RMSE " + ", ".join(f"{i['rmse_vs_finest']:.4f} (step {i['step']:g})" for i in dec["integration"])
                         + (f". At step 0.5 the trilinear grid, not the step, dominates the error against the exact "
                            f"function ({half['rmse_vs_exact']:.4f} total)" if half else "") + ".")
    sc = d.get("scaling")
    if sc:
        for key, x, what in (("volume_size", "n", "volume edge n"), ("image_size", "pixels", "pixel count")):
            parts = []
            for variant, slopes in _slopes(sc[key]["points"], x).items():
                pts = [p for p in sc[key]["points"] if p["variant"] == variant]
                rate = f" (samples/s {pts[0]['samples_per_s'] / 1e6:.1f} -> {pts[-1]['samples_per_s'] / 1e6:.1f} M)"
                parts.append(f"{variant} " + ", ".join(f"{k:.2f}" for _, _, k in slopes) + rate)
            lines.append(f"- **Scaling with {what}**: exponent of time between consecutive sizes (1 = linear) "
                         + "; ".join(parts) + ". Below 1, fixed costs (launch, skipped space, rays that miss) still "
                         "weigh; above 1, each sample got dearer, as the falling samples/s show.")
    li = d.get("limit")
    if li:
        best = ", ".join(f"{v['volume']} {v['best']['samples_per_s'] / 1e6:.0f} M/s ({v['best']['lanes']} rays per "
                         f"work-item; x{v['speedup'] or 0:.1f} over the sequential launch)" for v in li["volumes"])
        dev = li["devices"]["parallel"]
        lines.append(f"- **Trilinear limit** of sample_only.cl: {best}; the ideal is {dev.get('compute_units')} "
                     f"compute units x {dev.get('native_vector_width_float')} lanes.")
    lo = d.get("leaveout")
    if lo:
        for s in lo["switches"]:
            fp = {r["on"]: r for r in s["footprint"] if r["variant"] == s["footprint"][0]["variant"]}
            cs = {r["on"]: r for r in s["compact_storage"] if r["variant"] == s["compact_storage"][0]["variant"]}
            lines.append(f"- **Leave out, {s['volume']}**: the screen rectangle launches {fp[True]['rays_launched']} of "
                         f"{fp[False]['rays_launched']} rays ({fp[True]['variant']} {fp[True]['parallel_s']:.3f} s on, "
                         f"{fp[False]['parallel_s']:.3f} s off); compact storage holds {cs[True]['device_bytes']} bytes "
                         f"instead of {cs[False]['device_bytes']} ({cs[True]['variant']} {cs[True]['parallel_s']:.3f} s "
                         f"compact, {cs[False]['parallel_s']:.3f} s float32).")
            for option, on_text, off_text in (("gradient_volume", "a gradient volume", "six reads"),
                                              ("macrocells", "macrocells", "bricks alone"),
                                              ("table_span", "the table's span tested", "every sample looked up"),
                                              ("visible_box", "rays cut to the visible bricks' box",
                                               "the whole box walked")):
                by = {(r["on"], r["variant"]): r for r in s.get(option, [])}
                pairs = [(v, by[(True, v)], by[(False, v)]) for v in dict.fromkeys(r["variant"] for r in s.get(option, []))
                         if (True, v) in by and (False, v) in by]
                if pairs:
                    text = "; ".join(f"{v} {on['parallel_s']:.3f} s with {on_text}, {off['parallel_s']:.3f} s with "
                                     f"{off_text} (x{off['parallel_s'] / on['parallel_s']:.2f})" for v, on, off in pairs)
                    lines.append(f"- **{option.replace('_', ' ').capitalize()}, {s['volume']}**: {text}.")
        for t in lo["tf_change"]:
            b = t["bricks"][0]
            lines.append(f"- **Transfer-function edit, {t['volume']}**: deriving visibility takes {b['visible_bricks_s'] * 1e3:.2f} ms "
                         f"against {b['brick_ranges_s'] * 1e3:.2f} ms to rebuild the brick min/max (brick {b['brick']}); "
                         f"the render after the edit rebuilt {t['render_after_edit']['range_builds']} min/max tables.")
        for r in lo["reuse"]:
            first, second = r["renders"]
            lines.append(f"- **Buffer reuse, {r['volume']}**: first render {first['wall_s']:.3f} s wall "
                         f"({first['uploads']} upload), second {second['wall_s']:.3f} s ({second['uploads']} uploads).")
    return lines
