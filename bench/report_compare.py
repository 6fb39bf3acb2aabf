"""Markdown of :func:`.compare.compare_volumes`: ``compare.md`` (``make compare``) and the VTK table of ``peers.md``.

Kept free of pyopencl and VTK so the report runs anywhere from the JSON alone.
"""

from __future__ import annotations

from .compare import ALL_VARIANTS, COLOUR_SPACE, TIMING
from .machine import header
from .report_tables import _f, _table

#: What still differs between the two images, and why (the RMSE is not zero for these reasons).
DIFFERENCES = [
    ("**Shading model.** Volray shades with a two-sided headlight, Blinn-Phong with the half vector equal to the "
     "light, and fades lighting in with the gradient magnitude, so flat regions keep their unlit colour "
     "(`docs/model.md`); VTK shades from its renderer's automatic headlight with precomputed shading tables and "
     "no such fade, so nearly flat regions are lit (and darkened) in VTK where Volray leaves them unlit."),
    ("**Gradient estimation.** Volray shades with the central differences of trilinear samples (on the dense "
     "layout one trilinear read of its gradient volume per shaded sample, the same gradient as six reads); VTK "
     "computes one normal per voxel on the grid, encodes its direction into a table, and interpolates the "
     "shading of the eight corners: coarser normals, blockier highlights."),
    ("**Opacity correction.** Both scale opacity to the step against the same unit distance (Volray: "
     "`1 - (1 - a)^(step / unit step)`, composited as optical depth in float32; VTK: its scalar opacity unit "
     "distance, in 15-bit fixed point), so faint, thin layers round differently."),
    ("**sRGB / gamma.** Neither side gets a transfer curve in this comparison: VTK writes its composite to the "
     "framebuffer as is, and Volray's premultiplied linear RGB is taken as is. Volray's own PNGs and Blender "
     "apply the sRGB curve for display, which is why its usual images look brighter than VTK's; that difference "
     "is left out of the RMSE on purpose."),
    ("**Space leaping and termination.** VTK skips blocks by its own min/max table and stops rays at its own "
     "opacity threshold; Volray's ESS bricks are 8^3 (or AUTO's choice) and ERT stops at 0.98, so the variants "
     "that skip or terminate (ERT, ESS, FAST, AUTO) differ from BVR by a little, and from VTK by a little more "
     "(each variant's RMSE is in the table above)."),
    ("**Sample positions.** Volray samples at the midpoints of steps from the box entry; VTK steps from its "
     "own ray start in fixed-point volume coordinates; both interpolate trilinearly, so edges shift by a fraction "
     "of a step."),
]


def compare_table(rows: list[dict]) -> str:
    """One line per volume: VTK, the best variant (kernel and wall), the ratio, the image RMSE."""
    return _table(["volume", "shape (z, y, x)", "VTK s", "VTK first s", "best variant", "best kernel s",
                   "best wall s", "VTK / best", "VTK / best wall", "VTK / BVR", "image RMSE"],
                  [[r["volume"], "x".join(map(str, r["shape"])), _f(r["vtk_s"], 4), _f(r["vtk_first_s"], 3),
                    r["best_variant"], _f(r["best_s"], 4), _f(r["best_wall_s"], 4), _f(r["ratio"], 2),
                    _f(r["ratio_wall"], 2), _f(r["bvr_ratio"], 2), _f(r["image_rmse"], 4)] for r in rows])


def switch_table(rows: list[dict]) -> str:
    """Each side's first render after the other's (the switch renders), beside the timed ones that follow them."""
    body = []
    for r in rows:
        if not r.get("switch"):
            continue
        sw = r["switch"]
        warm = r["variants"][sw["volray_variant"]]["kernel_s"]
        body.append([r["volume"], _f(sw["vtk_s"], 4), _f(r["vtk_s"], 4), _f(sw["vtk_s"] / r["vtk_s"], 2),
                     sw["volray_variant"], _f(sw["volray_s"], 4), _f(warm, 4), _f(sw["volray_s"] / warm, 2),
                     _f(sw["ratio"], 2)])
    return _table(["volume", "VTK after Volray s", "VTK after VTK s", "VTK switch / warm", "Volray variant",
                   "after VTK s", "after itself s", "Volray switch / warm", "VTK / Volray, both after a switch"],
                  body) if body else ""


def variants_table(rows: list[dict]) -> str:
    """Every variant's median kernel seconds per volume, and its image's RMSE against VTK."""
    header_row = ["variant"] + [f"{r['volume']} {k}" for r in rows for k in ("kernel s", "wall s", "RMSE")]
    body = []
    for v in ALL_VARIANTS:
        line = [v + (" (alternated)" if rows and rows[0]["variants"][v]["alternated_with_vtk"] else "")]
        for r in rows:
            line += [_f(r["variants"][v]["kernel_s"], 4), _f(r["variants"][v]["wall_s"], 4),
                     _f(r["rmse_by_variant"][v], 4)]
        body.append(line)
    return _table(header_row, body)


def settings_text(result: dict) -> str:
    s = result["settings"]
    vtk = result["rows"][0]["vtk"] if result["rows"] else {}
    return (f"{s['width']}x{s['height']}, step {s['step']} voxel, ERT {s.get('ert_threshold')}, brick {s.get('brick')}, "
            f"{s['transfer_function']}, {s['camera']}; VTK {vtk.get('vtk_version')} "
            f"vtkFixedPointVolumeRayCastMapper ({vtk.get('window')}, offscreen, {vtk.get('threads')} threads), "
            "sample distance = step x min spacing, opacity unit distance = unit step x min spacing, "
            "AutoAdjustSampleDistances off, ImageSampleDistance 1, Phong 0.3/0.7/0.2/32")


def compare_md(result: dict, title: str = "Volray against VTK vtkFixedPointVolumeRayCastMapper") -> str:
    """The whole ``compare.md``: heading, the table, the geometric mean, the target, the image comparison."""
    rows, summ = result["rows"], result["summary"]
    parts = [header(title, result.get("machine") or result["host"], result["device"], settings_text(result),
                    [f"Times: {TIMING}; rounds: {result['rounds']}",
                     f"Images compared in {COLOUR_SPACE}"]), "",
             compare_table(rows), ""]
    mean = summ["geomean_ratio"]
    parts += [(f"Geometric mean of VTK / best over {len(rows)} volume(s): "
              f"{'x' + format(mean, '.2f') if mean else '-'}."), "",
              (f"Target: {summ['target']}: {'**met on every volume**' if summ['all_met'] else '**not met**'}"
              f" (met on {len(summ['met_on'])} of {len(rows)}); geometric mean {summ['geomean_verdict']}."), ""]
    parts += [f"- {volume}: {text}" for volume, text in summ["per_volume"].items()] + [""]
    switches = switch_table(rows)
    if switches:
        parts += ["#### After a switch", "",
                  ("Each round renders VTK twice, then FAST twice, then AUTO: the first render of each side after "
                   "the other's is a switch render, the second is the one timed above (both sides warm). A switch "
                   "ratio above 1 is what the other side's work left behind (threads spinning down or waking up, "
                   "caches refilled), charged here to neither side."), "", switches, ""]
    parts += ["#### Every variant", "", variants_table(rows), ""]
    pngs = [r for r in rows if r.get("png")]
    if pngs:
        parts += ["#### The images", "", ("Both in the colour space above (8-bit, over black); the difference image "
                  "is |Volray - VTK| x 4."), ""]
        parts += [f"- {r['volume']}: VTK `{r['png']['vtk']}`, Volray {r['best_variant']} `{r['png']['volray']}`, "
                  f"difference `{r['png']['diff']}`" for r in pngs] + [""]
    parts += ["#### What still differs, and why", "",
              ("The settings above match what the two renderers share (view, size, step, transfer function, Phong "
              "constants). The image RMSE is what remains:"), ""]
    parts += [f"- {text}" for text in DIFFERENCES] + [""]
    return "\n".join(parts)
