"""Markdown of each part's JSON: every table headed with machine, device, date and settings.

Pure Python (no numpy, no pyopencl), so the report step runs in ``.venv-bench``.
"""

from __future__ import annotations

from addon.core.measure import tables as core_tables

from .limit import cap
from .machine import header


def _f(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float) and (abs(value) >= 1e5 or (0 < abs(value) < 10 ** -digits)):
        return f"{value:.{max(1, digits - 1)}e}"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _table(head: list[str], rows: list[list], align: str | None = None) -> str:
    rule = align or "|" + "|".join("---" if i == 0 else "---:" for i in range(len(head))) + "|"
    return "\n".join(["| " + " | ".join(head) + " |", rule] + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows])


def table1_md(t1: dict, single: dict | None) -> str:
    s = t1["settings"]
    settings = (f"{s['width']}x{s['height']}, step {s['step']} voxel, ERT {s['ert_threshold']}, brick {s['brick']}, "
                f"repeats {s['repeats']}, kernel time from OpenCL profiling events")
    seq = t1["devices"].get("sequential", {})
    extra = [(f"Sequential: {seq.get('name')} sub-device of 1 compute unit, one work-item per work-group; "
             f"CPU utilisation while it ran: {_f(seq.get('cpu_utilisation'), 2)} CPUs (median over volumes)"),
             "\"Parallel\" is PoCL on the CPU's cores, not a GPU"] + [f"Note: {n}" for n in t1.get("notes", [])]
    parts = [header("Table 1: sequential and parallel seconds, speedup", t1["host"], t1["devices"]["parallel"],
                    settings, extra), core_tables.table1_markdown(t1), "",
             "### Table 2: TVS without and with branch distribution (RBDV)", "", core_tables.table2_markdown(t1), "",
             "Ratio: RBDV speedup over TVS speedup (the thesis's Table 2 measure).", ""]
    vols = {v["name"]: v for v in t1["volumes"]}
    parts += ["### Volumes", "", _table(["volume", "kind", "shape (z, y, x)", "dtype", "spacing", "EVIC",
                                          "transfer function", "repeats", "seq CPU use"],
                                         [[v["name"], v.get("kind"), "x".join(map(str, v["shape"])), v["dtype"],
                                           ", ".join(f"{x:g}" for x in v["spacing"]), _f(v["evic"], 2),
                                           v["transfer_function"], v.get("repeats"),
                                           _f(v.get("sequential_cpu_utilisation"), 2)] for v in vols.values()]), ""]
    if single and single.get("rows"):
        by = {(r["volume"], r["variant"]): r for r in t1["runs"]}
        rows = []
        for r in single["rows"]:
            run = by.get((r["volume"], r["variant"]), {})
            par = run.get("parallel_s")
            rows.append([r["volume"], r["variant"], _f(r["single_thread_s"]), _f(run.get("sequential_s")),
                         _f(par, 4), _f(r["single_thread_s"] / par if par else None, 1)])
        parts += ["### Extra: a truly single-threaded baseline (not the issue's definition)", "",
                  ("The sequential renderer again, in a child process started with `POCL_MAX_PTHREAD_COUNT=1`, "
                  "so PoCL has one worker thread; one run each. The issue's sequential column above is kept as "
                  "defined."), "",
                  _table(["volume", "variant", "1-thread s", "issue's sequential s", "parallel s",
                          "speedup vs 1 thread"], rows), ""]
    auto = t1.get("auto_vs_best", [])
    if auto:
        parts += ["### AUTO against the best variant", "",
                  _table(["volume", "best variant", "best s", "AUTO s", "AUTO / best", "within 10%", "AUTO chose",
                          "reasons"],
                         [[a["volume"], a["best_variant"], _f(a["best_s"], 4), _f(a["auto_s"], 4), _f(a["ratio"], 2),
                           "yes" if a["within_10_percent"] else "**no**", f"{a['auto_variant']}, brick {a['auto_brick']}",
                           "; ".join(a["reasons"])] for a in auto]), ""]
    return "\n".join(parts)


def sweep_md(sw: dict) -> str:
    parts = []
    for v in sw["volumes"]:
        front = set(v["pareto"])
        settings = (f"{v['size'][0]}x{v['size'][1]} (small: the float64 reference is numpy), transfer function "
                    f"{v['transfer_function']}, reference: float64 BVR at step {v['reference_step']} "
                    f"({v['reference_s']:.1f} s)")
        parts += [header(f"Error against run time: {v['volume']}", sw["host"], sw["device"], settings), ""]
        rows = [[p["variant"], p["step"], p["ert_threshold"], _f(p["parallel_s"], 4), _f(p["rmse"], 4),
                 _f(p["max_abs_error"], 4), p["samples_taken"], "**front**" if i in front else ""]
                for i, p in enumerate(v["points"])]
        parts += [_table(["variant", "step (voxel)", "ERT threshold", "parallel s", "RMSE", "max error",
                          "samples taken", "Pareto"], rows), ""]
        d = v.get("decomposition")
        if d:
            parts += ["Where the error comes from (Marschner-Lobb, exact function known):", "",
                      _table(["error", "RMSE", "max"],
                             [[("reconstruction, sample-wise (trilinear of the grid vs the function, "
                               f"{d['samples']['points']} random points)"), _f(d["samples"]["rmse"], 4),
                               _f(d["samples"]["max_abs_error"], 4)],
                              [(f"reconstruction, image (trilinear reference vs exact-function render, step "
                               f"{d['image_reconstruction']['step']})"), _f(d["image_reconstruction"]["rmse"], 4),
                               _f(d["image_reconstruction"]["max_abs_error"], 4)]]), "",
                      _table(["step", "integration RMSE (vs finest step, trilinear)", "total RMSE (vs exact)"],
                             [[i["step"], _f(i["rmse_vs_finest"], 4), _f(i["rmse_vs_exact"], 4)]
                              for i in d["integration"]]), ""]
    return "\n".join(parts)


def scaling_md(sc: dict) -> str:
    from .scaling import growth

    vs, im, oc = sc["volume_size"], sc["image_size"], sc["occupancy"]
    parts = [header("Scaling with volume size", sc["host"], sc["device"],
                    f"{vs['volume']} generated at n^3, image {vs['image'][0]}^2, step {vs['step']} voxel"), ""]
    rows = []
    for variant in sorted({p["variant"] for p in vs["points"]}):
        pts = [p for p in vs["points"] if p["variant"] == variant]
        k = growth([p["n"] for p in pts], [p["parallel_s"] for p in pts])
        rows += [[p["n"], variant, _f(p["parallel_s"], 4), p["samples_taken"], _f(p["samples_per_s"] / 1e6, 1),
                  _f(k[i - 1], 2) if i else "-"] for i, p in enumerate(pts)]
    parts += [_table(["n", "variant", "parallel s", "samples", "M samples/s", "exponent vs previous n"], rows), "",
              "Exponent: local slope of log time against log n (1 = linear in n, as the samples per ray are).", "",
              header("Scaling with image size", sc["host"], sc["device"],
                     f"{im['volume']}, step {im['step']} voxel, caps {im['capped']}"), ""]
    rows = []
    for variant in sorted({p["variant"] for p in im["points"]}):
        pts = [p for p in im["points"] if p["variant"] == variant]
        k = growth([p["pixels"] for p in pts], [p["parallel_s"] for p in pts])
        rows += [[f"{p['size']}^2", variant, _f(p["parallel_s"], 4), p["rays_launched"],
                  _f(p["samples_per_s"] / 1e6, 1), _f(k[i - 1], 2) if i else "-"] for i, p in enumerate(pts)]
    parts += [_table(["image", "variant", "parallel s", "rays launched", "M samples/s", "exponent vs pixels"], rows),
              "", header("ESS time against occupancy", sc["host"], sc["device"],
                         f"{oc['volume']}, {oc['image'][0]}^2, step {oc['step']}, brick {oc['brick']}; the "
                         "industrial ramp's opacity onset moved"), "",
              _table(["onset", "variant", "occupancy", "parallel s", "samples taken", "M samples/s"],
                     [[p["onset"], p["variant"], _f(p["occupancy"], 3), _f(p["parallel_s"], 4), p["samples_taken"],
                       _f(p["samples_per_s"] / 1e6 if p["samples_per_s"] else None, 1)] for p in oc["points"]]), ""]
    return "\n".join(parts)


def limit_md(li: dict, single: dict | None) -> str:
    dev = li["devices"]["parallel"]
    s = li["settings"]
    cu, width = dev.get("compute_units"), dev.get("native_vector_width_float")
    parts = [header("The limit: trilinear samples per second (kernels/sample_only.cl)", li["host"], dev,
                    f"{s['width']}x{s['height']}, step {s['step']} voxel, same rays as the variants",
                    [(f"Ideal parallel speedup on this device: {cu} compute units x {width} float lanes = "
                     f"{cu * width if cu and width else '?'}")]), ""]
    rows = []
    for v in li["volumes"]:
        for m in v["modes"]:
            rows.append([v["volume"], f"parallel, {m['lanes']} ray(s) per work-item", _f(m["kernel_s"], 4),
                         _f(m["samples_per_s"] / 1e6, 1), "best" if m is v["best"] or m == v["best"] else ""])
        if v.get("sequential"):
            q = v["sequential"]
            rows.append([v["volume"], "sequential sub-device, 1 work-item per group", _f(q["kernel_s"], 4),
                         _f(q["samples_per_s"] / 1e6, 1), f"speedup to best x{_f(v['speedup'], 1)}"])
    for m in (single or {}).get("limit", []):
        rows.append([m["volume"], f"{m['mode']} (POCL_MAX_PTHREAD_COUNT=1)", _f(m["kernel_s"], 4),
                     _f(m["samples_per_s"] / 1e6, 1), ""])
    parts += [_table(["volume", "mode", "kernel s", "M samples/s", ""], rows), ""]
    ladders = [v for v in li["volumes"] if v.get("ladder") and v["ladder"].get("costs_ns")]
    if ladders:
        lanes = sorted({v["ladder"]["lanes"] for v in ladders})
        parts += ["### What each step of a sample costs (the stage ladder)", "",
                  (f"`sample_only.cl -DSTAGE=0..3` at {'/'.join(map(str, lanes))} rays per work-item, the rungs in "
                   "alternating rounds: each adds one of the variants' steps to every sample (the variants' "
                   "storage, lookup table and gradient volume); rung 3 is BVR's work and BVR's image. A step's "
                   "cost is the difference of two rungs."), "",
                  _table(["volume", "gradient", "read ns", "classify ns", "gradient ns", "lighting + compositing ns",
                          "BVR's cap"],
                         [[v["volume"], v["ladder"]["gradient"]["type"] or "six reads",
                           *(_f(v["ladder"]["costs_ns"][k], 2) for k in ("read", "classify", "gradient", "lighting")),
                           _f(cap(v["ladder"]["costs_ns"], 1, 1), 3)] for v in ladders]), "",
                  *([("A cost of 0: that rung measured no slower than the one below it (at the variants' packet "
                      "shape the bare read, rung 0, can run slower than read + classify, rung 1, which does more "
                      "work; the cause was not found), so the step's cost is not resolved here."), ""]
                    if any(min(v["ladder"]["costs_ns"][k] for k in ("classify", "gradient", "lighting")) == 0
                           for v in ladders) else []),
                  ("A sample that is shaded costs its read, its classification, a gradient read and the lighting; "
                   "one that is not, the first two. A variant that shades a share f of its samples can therefore "
                   "reach at most limit read / (read + classify + f (gradient + lighting)) of the limit per sample "
                   "taken: its cap below. BVR, ERT and ESS shade every sample (f = 1). The classification is "
                   "the variants': a packet with no lane inside the table's visible span skips the lookup, so "
                   "its cost is measured on BVR's samples, and the caps of FAST and AUTO, whose samples lie in "
                   "visible bricks and more often inside the span, are a little high."), ""]
        celled = [v for v in ladders if v["ladder"].get("cell_gradient")]
        if celled:
            def cell_row(v: dict) -> list:
                ladder, c = v["ladder"], v["ladder"]["cell_gradient"]
                costs = ladder["costs_ns"]
                return [v["volume"], _f(ladder["stages"][-1]["ns_per_sample"], 2), _f(c["ns_per_sample"], 2),
                        f"x{c['speedup']:.2f}", _f(costs["gradient"], 2), _f(c.get("gradient_ns"), 2),
                        _f(cap(costs, 1, 1), 3), _f(c["cap"], 3), _f(c["error"]["rmse"], 4),
                        _f(c["error"]["max_abs_error"], 3)]

            parts += [("What the gradient's reads cost: rung 3 again with the trilinear interpolant's own gradient "
                       "(`-DGRADIENT_CELL=1`, from the eight corners the sample read, no gradient read at all). It "
                       "is not the model's gradient: one-sided within a cell where central differences span two "
                       "voxels, it follows the voxels' noise, so no variant uses it. Its time is what BVR's work "
                       "would cost without the gradient's reads, and its image's error against BVR's is what "
                       "leaving them out would do to the picture (same opacity; only the lighting moves)."), "",
                      _table(["volume", "BVR's work ns", "with its own gradient ns", "faster", "gradient read ns",
                              "own gradient ns", "BVR's cap", "cap with it", "image RMSE", "max error"],
                             [cell_row(v) for v in celled]), ""]
        shaped = [v for v in ladders if len(v["ladder"].get("reads") or []) > 1]
        if shaped:
            def read_cell(ladder: dict, r: dict) -> str:
                mark = " (variants')" if r["variants_shape"] else ""
                what = " records" if r.get("reads") == "records" else ""
                ns = r["kernel_s"] / ladder["samples"] * 1e9
                return f"{ladder['lanes'] // r['packet_rows']}x{r['packet_rows']}{what}{mark} {ns:.2f}"

            parts += [("The limit is the fastest bare read (rung 0) of any packet shape, timed in the same rounds: "
                       "the shape that speeds the variants' shading can read slower on its own. With fused gradient "
                       "records (\"records\": the variants' read of 8-byte records) the values alone are read at "
                       "every shape too, and the limit is the fastest of all. ns per sample:"), "",
                      _table(["volume", "rung 0 per packet shape", "limit"],
                             [[v["volume"], ", ".join(read_cell(v["ladder"], r) for r in v["ladder"]["reads"]),
                               f"{v['ladder']['lanes'] // v['ladder']['limit_packet_rows']}x"
                               + str(v["ladder"]["limit_packet_rows"])
                               + (" records" if v["ladder"].get("limit_reads") == "records" else "")]
                              for v in shaped]), ""]
    parts += ["### Each variant against the limit", "",
              ("Per sample taken (the issue's measure) and per trilinear read (`taken + k x shaded`: a shaded "
               "sample also reads the gradient volume once, k = 1, or six neighbours where there is none; with fused records it "
               "reuses the sample's, k = 0). The "
               "variants rendered in the ladder's rounds, after its rungs, and the limit here is the fastest bare "
               "read of those rounds, so a fraction divides two times of the same minutes (this machine's speed "
               "drifts between parts)."), ""]
    rows = [[f["volume"], f["variant"], _f(f["parallel_s"], 4), _f(f["samples_per_s"] / 1e6, 1),
             _f(f["fraction_per_sample"], 3), _f(f["reads_per_s"] / 1e6, 1), _f(f["fraction_per_read"], 3),
             _f(f.get("lane_use"), 3), f"x{1 / f['lane_use']:.2f}" if f.get("lane_use") else "-",
             _f(f.get("cap"), 3), _f(f["fraction_per_sample"] / f["cap"], 2) if f.get("cap") else "-"]
            for v in li["volumes"] for f in v["fractions"]]
    parts += [_table(["volume", "variant", "parallel s", "M samples/s", "fraction of limit", "M reads/s",
                      "fraction per read", "lane use", "refill bound", "cap", "of cap"], rows), "",
              ("Cap: the fraction of the limit the variant's own mix of shaded and unshaded samples allows at the "
               "ladder's costs; of cap: how much of it the variant reaches (the rest is its own overhead: brick "
               "tests and jumps, lanes waiting in packets, each ray's setup, the loop)."), "",
              ("Lane use: the share of the packets' lane-iterations that took a sample or jumped (a packet loops "
               "until its busiest lane is done); the refill bound, 1 / lane use, is the most that handing idle "
               "lanes new rays could win. DELAY: not known from the counters (held lanes wait without a sample)."),
              ""]
    parallel = (li.get("devices") or {}).get("parallel") or {}
    if parallel.get("packet"):
        columns, rows_ = parallel["packet"]
        parts += [f"Packets of {columns}x{rows_} pixels: {parallel.get('packet_reason', '')}.", ""]
    return "\n".join(parts)
