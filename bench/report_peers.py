"""Markdown of the peers (VTK, Cycles), the import, "leave out" and the targets.

Every comparison is between numbers of the same run on the same machine; the
targets are reported, never asserted (``docs/benchmarks.md``).
"""

from __future__ import annotations

from addon.core.render.settings import VARIANTS

from .leaveout import SWITCHES
from .limit import cap
from .machine import header
from .report_compare import compare_md
from .report_tables import _f, _table


def _limit_why(f: dict, ladder: dict | None) -> str:
    """Why a variant misses half the limit per sample taken: the cap its mix of samples allows at the
    stage ladder's measured costs, and how much of the cap its own overhead leaves."""
    shaded = f["samples_shaded"] / f["samples_taken"] if f["samples_taken"] else 0.0
    busy = f", its lanes busy {f['lane_use']:.0%} of their trips" if f.get("lane_use") else ""
    costs = (ladder or {}).get("costs_ns")
    if not costs or not f.get("cap"):
        return f"; {shaded:.0%} of its samples are shaded (a gradient read, the lighting, an exp each){busy}"
    steps = (f"read {costs['read']:.1f} ns, classify {costs['classify']:.1f}, gradient {costs['gradient']:.1f}, "
             f"lighting and compositing {costs['lighting']:.1f} per sample")
    if costs.get("fastest_read") is not None and costs["fastest_read"] < costs["read"]:
        steps += f"; the limit reads a sample in {costs['fastest_read']:.1f} ns at another packet shape"
    verdict = ("so half is out of reach for its mix of samples" if f["cap"] < 0.5 else
               "so half is within its mix of samples; its own overhead (brick tests and jumps, waiting lanes, each "
               "ray's setup, the loop) loses the rest")
    cell = (ladder or {}).get("cell_gradient") or {}
    without = ""
    if f["cap"] < 0.5 and cell.get("gradient_ns") is not None and cell.get("error"):
        freed = cap({**costs, "gradient": cell["gradient_ns"]}, f["samples_taken"], f["samples_shaded"])
        without = (f"; without the gradient's reads (the trilinear interpolant's own gradient, not the model's: "
                   f"image RMSE {cell['error']['rmse']:.3f} against BVR's) the cap would be {freed:.2f}")
    return (f"; {shaded:.0%} of its samples are shaded, and at the stage ladder's costs ({steps}) that mix caps it "
            f"at {f['cap']:.2f}, {verdict}; it reaches {f['fraction_per_sample'] / f['cap']:.0%} of its cap{busy}"
            f"{without}")


def _runs(t1: dict | None) -> dict:
    return {(r["volume"], r["variant"]): r for r in (t1 or {}).get("runs", [])}


def peers_md(t1: dict | None, vtk: dict | None, cyc: dict | None, imp: dict | None, host: dict) -> str:
    parts = []
    runs = _runs(t1)
    device = (t1 or {}).get("devices", {}).get("parallel")
    if vtk:  # measured alternately with Volray in one process (compare.py), not taken from Table 1
        parts += [compare_md(vtk), ""]
    if cyc:
        rows = []
        for r in cyc["renders"]:
            fast = runs.get((r["volume"], "FAST"), {}).get("parallel_s")
            same = t1 and t1["settings"]["width"] == r["image"][0]
            rows.append([r["volume"], f"{r['image'][0]}^2", r["samples"], _f(r["render_s"], 2),
                         _f(fast, 4) if same else "- (other size)", _f(r["render_s"] / fast if fast and same else None, 0)])
        r0 = cyc["renders"][0] if cyc["renders"] else {}
        parts += [header("Cycles CPU against Volray FAST", cyc["host"], device,
                         f"Blender {r0.get('blender')}, Cycles CPU ({r0.get('threads') or 'auto'} threads), "
                         f"{r0.get('samples')} samples, ray-marching volumes ({'biased' if r0.get('volume_biased') else 'unbiased'}), "
                         f"step rate {r0.get('volume_step_rate')}, denoising off; Principled Volume from the same "
                         "transfer function; same camera",
                         [f"Quality: {r0.get('quality')}", f"Each render includes {r0.get('includes')}"]), "",
                  _table(["volume", "image", "samples", "Cycles s", "Volray FAST s", "Cycles / FAST"], rows), ""]
    if imp:
        parts += [header("Import into a VDB volume object", imp["host"], None,
                         f"{'x'.join(map(str, imp['shape']))} {imp['dtype']} .npy through {imp['path']}; Blender "
                         f"{imp['blender']}; median of {len(imp['import_all_s'])}"), "",
                  _table(["volume", "import s", "all runs s"],
                         [[imp["volume"], _f(imp["import_s"], 3), ", ".join(_f(t, 3) for t in imp["import_all_s"])]]),
                  ""]
    return "\n".join(parts)


def leaveout_md(lo: dict) -> str:
    parts = [header("Leave out what a scene does not need: before and after", lo["host"], lo["device"],
                    "the Table 1 size and step, transfer function and camera of Table 1"), ""]
    rows = []
    for vol in lo["switches"]:
        for option in SWITCHES:
            for r in vol.get(option, []):
                rows.append([vol["volume"], option.replace("_", " "), "on" if r["on"] else "off", r["variant"],
                             _f(r["parallel_s"], 4), r["rays_launched"], r.get("bricks_skipped", ""),
                             r["device_bytes"], r["storage"]])
    parts += [_table(["volume", "switch", "state", "variant", "parallel s", "rays launched", "jumps",
                      "device bytes (values + gradients)", "storage"], rows), "",
              "### Buffer reuse: first and second render of a fresh renderer", ""]
    rows = [[r["volume"], r["variant"], x["render"], _f(x["wall_s"], 4), _f(x["kernel_s"], 4), x["uploads"],
             x["range_builds"], x["visibility_builds"]] for r in lo["reuse"] for x in r["renders"]]
    parts += [_table(["volume", "variant", "render", "wall s", "kernel s", "volume uploads", "min/max builds",
                      "visibility builds"], rows), "", "### Transfer-function change", ""]
    rows = [[t["volume"], b["brick"], b["bricks"], _f(b["brick_ranges_s"], 4), _f(b["visible_bricks_s"], 5),
             _f(b["ratio"], 0)] for t in lo["tf_change"] for b in t["bricks"]]
    parts += [_table(["volume", "brick", "bricks", "rebuild min/max s", "derive visibility s", "ratio"], rows), ""]
    rows = [[t["volume"], t["variant"], _f(t["render_after_edit"]["wall_s"], 4),
             t["render_after_edit"]["range_builds"]] for t in lo["tf_change"]]
    parts += ["Render right after the edit (the min/max table is reused, only visibility is derived):", "",
              _table(["volume", "variant", "wall s", "min/max rebuilt"], rows), ""]
    return "\n".join(parts)


def targets(t1, limit, vtk, cyc, imp) -> list[dict]:
    """Each target of the issue with its measured value, met or not, and by how much."""
    out = []

    def add(name, value, goal, met, detail):
        out.append({"target": name, "value": value, "goal": goal, "met": met, "detail": detail})

    runs = _runs(t1)
    for r in (vtk or {}).get("rows", []):
        vol = next((v for v in (t1 or {}).get("volumes", []) if v["name"] == r["volume"]), None)
        if not vol or vol.get("kind") != "real":  # the targets name the CTs; the samples are in the table
            continue
        bvr = r["variants"]["BVR"]["kernel_s"]
        add(f"best variant >= 2x faster than VTK fixed-point ({r['volume']})", r["ratio"], 2.0, r["ratio"] >= 2.0,
            f"{r['best_variant']} {r['best_s']:.3f} s kernel against VTK {r['vtk_s']:.3f} s, alternated in one "
            f"process: x{r['ratio']:.2f}; image RMSE {r['image_rmse']:.4f}")
        add(f"BVR no slower than VTK fixed-point ({r['volume']})", r["bvr_ratio"], 1.0, r["bvr_ratio"] >= 1.0,
            f"BVR {bvr:.3f} s against VTK {r['vtk_s']:.3f} s: x{r['bvr_ratio']:.2f}")
    for r in (cyc or {}).get("renders", []):
        fast = runs.get((r["volume"], "FAST"), {}).get("parallel_s")
        if fast and t1["settings"]["width"] == r["image"][0]:
            ratio = r["render_s"] / fast
            add(f"FAST >= 50x faster than Cycles 16-sample CPU ({r['volume']})", ratio, 50.0, ratio >= 50.0,
                f"Cycles {r['render_s']:.1f} s against FAST {fast:.3f} s: x{ratio:.0f}")
    for v in (limit or {}).get("volumes", []):
        for f in v["fractions"]:
            if f["variant"] in VARIANTS:
                why = "" if f["fraction_per_sample"] >= 0.5 else _limit_why(f, v.get("ladder"))
                add(f"{f['variant']} >= 50% of the trilinear limit per sample taken ({f['volume']})",
                    f["fraction_per_sample"], 0.5, f["fraction_per_sample"] >= 0.5,
                    f"{f['samples_per_s'] / 1e6:.1f} M samples/s of {v.get('limit_per_s', v['best']['samples_per_s']) / 1e6:.1f}; "
                    f"per trilinear read {f['fraction_per_read']:.2f}{why}")
    for e in (limit or {}).get("evic", []):
        add(f"EVIC >= 2 GB/s ({e['volume']})", e["gb_per_s"], 2.0, e["gb_per_s"] >= 2.0,
            f"{e['bytes'] / 1e6:.0f} MB ({e['dtype']}) in {e['seconds']:.3f} s"
            + ("; a small volume: the fixed cost of the launches dominates" if e["bytes"] < 16e6 else ""))
    if imp:
        add(f"{'x'.join(map(str, imp['shape']))} import < 2 s", imp["import_s"], 2.0, imp["import_s"] < 2.0,
            f"{imp['import_s']:.2f} s median")
    brick = (t1 or {}).get("settings", {}).get("brick")
    for a in (t1 or {}).get("auto_vs_best", []):
        same = a["auto_variant"] == a["best_variant"] and a["auto_brick"] == brick
        paired = a.get("paired")
        if paired:  # alternating runs: drift on the shared machine falls on both alike
            add(f"AUTO within 10% of the best variant ({a['volume']})", paired["ratio"], 1.10, paired["ratio"] <= 1.10,
                f"AUTO ({a['auto_variant']}, brick {a['auto_brick']}) {paired['auto_s']:.3f} s, best "
                f"{a['best_variant']} {paired['best_s']:.3f} s, median of {paired['pairs']} alternating pairs "
                f"(Table 1's separate blocks: x{a['ratio']:.2f})")
            continue
        add(f"AUTO within 10% of the best variant ({a['volume']})", a["ratio"], 1.10, a["within_10_percent"],
            f"AUTO ({a['auto_variant']}, brick {a['auto_brick']}) {a['auto_s']:.3f} s, best {a['best_variant']} "
            f"{a['best_s']:.3f} s" + ("; the same kernel and brick as the best, so the gap is run-to-run noise on "
                                      "the shared machine" if same else ""))

    return out


def targets_md(rows: list[dict]) -> str:
    def by(r):
        if r["met"]:
            return "met"
        v, g = r["value"], r["goal"]
        if r.get("lower_is_better") or "within" in r["target"] or "import" in r["target"]:
            return f"**missed** by {(v / g - 1) * 100:.0f}%"
        return f"**missed**: {v / g * 100:.0f}% of the goal"

    return _table(["target", "measured", "goal", "result", "detail"],
                  [[r["target"], _f(float(r["value"]), 2), r["goal"], by(r), r["detail"]] for r in rows])
