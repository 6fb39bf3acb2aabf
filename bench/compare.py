"""Volray against VTK's fixed-point ray caster: equal work, timed side by side, images compared.

One function, :func:`compare_volumes`, serves both ``make bench`` (part ``vtk``)
and ``make compare`` (:mod:`.compare_cli`).  Per volume, in one process:

1. the scene is set up on both sides (the benchmark's matched settings: the
   same size, step, :func:`~addon.core.look.first_look.preset_for` transfer function
   and :meth:`~addon.core.render.camera.Camera.orbit_volume` view); VTK renders once
   untimed (it builds its gradient and min/max tables then) and every Volray
   variant renders once untimed (kernel builds, uploads, AUTO's measurements);
2. every other variant (BVR, ERT, ESS, TVS, RBDV, DELAY) renders ``rounds`` times in a block;
3. ``rounds`` rounds of (VTK, VTK, Volray FAST, Volray FAST, Volray AUTO): the
   two contenders of the target alternate, so drift on a shared machine falls on
   both alike, and each side's first render after the other's is a *switch*
   render, kept apart: FAST right after VTK once took 1.5x as long as AUTO right
   after FAST, and were that a switch cost, timing only one side's first render
   would charge it to that side alone (on the Xeon of 2026-12-20 neither side
   paid one on three CTs, 0.87 to 1.04, the gap being AUTO's 4^3 bricks, but
   FAST did on the quickest bench volumes, x1.80 on the metal plate).  The ratio divides the
   renders that follow a render of their own side (both warm); the switch
   renders' medians and their own ratio are reported beside it.

Times are medians.  Volray's time is the OpenCL kernel time
(``RenderResult.kernel_s``, profiling events: uploads and builds excluded);
its wall time is recorded too.  VTK's is the wall time of ``Render()``, inside
which its CPU mapper casts the rays.

The images are compared in one colour space, :data:`COLOUR_SPACE`: linear
premultiplied RGB over black, 0..1.  Volray's render is premultiplied linear
RGBA, so its RGB over black is the composite itself; VTK's framebuffer holds its
composited colours with no transfer curve applied, read back as bytes / 255.
Both PNGs written here use that encoding (8-bit, opaque, over black), so they
can be compared by eye; Volray's own PNGs elsewhere carry the sRGB curve.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from pathlib import Path

import numpy as np

from addon.core.look.first_look import preset_for
from addon.core.render.camera import Camera
from addon.core.render.settings import AUTO, VARIANTS, RenderSettings
from addon.core.volumes.volume import Volume

#: The colour space both images are compared in (and written to PNG in).
COLOUR_SPACE = "linear premultiplied RGB over black, 0..1 (no sRGB curve); RMSE over all pixels and 3 channels"
#: These two alternate with VTK; every other variant is timed in a block of its own.
ALTERNATED: tuple[str, ...] = ("FAST", AUTO)
BLOCK_VARIANTS: tuple[str, ...] = tuple(v for v in VARIANTS if v not in ALTERNATED)
ALL_VARIANTS: tuple[str, ...] = (*VARIANTS, AUTO)
#: The target: the best Volray variant at least this many times faster than VTK.
GOAL = 2.0


def linear_rgb(image: np.ndarray) -> np.ndarray:
    """A Volray render (premultiplied linear RGBA) as RGB over black in :data:`COLOUR_SPACE`.

    Over black, premultiplied colour is the composite, so alpha is dropped; NaN
    (which a render never holds, but a broken one might) counts as black.
    """
    rgb = np.nan_to_num(np.asarray(image, dtype=np.float64)[..., :3], nan=0.0, posinf=1.0, neginf=0.0)
    return np.clip(rgb, 0.0, 1.0)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Root-mean-square difference of two ``(H, W, 3)`` images in the same colour space.

    Raises
    ------
    ValueError
        When the shapes differ (a mismatched size would otherwise broadcast silently).
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} and {b.shape}")
    return float(np.sqrt(np.mean((a - b) ** 2)))


def to_png_rgba8(rgb: np.ndarray) -> np.ndarray:
    """An ``(H, W, 3)`` 0..1 image as opaque 8-bit RGBA, values kept as they are (no curve)."""
    out = np.empty((*rgb.shape[:2], 4), dtype=np.uint8)
    out[..., :3] = np.round(np.clip(rgb, 0.0, 1.0) * 255.0)
    out[..., 3] = 255
    return out


def _median(values: list[float]) -> float:
    return float(statistics.median(values))


def compare_volume(volume: Volume, renderer, settings: RenderSettings, peer: Callable, rounds: int = 3,
                   out: Path | None = None, label: str | None = None, log: Callable[[str], None] = print) -> dict:
    """Time VTK and every Volray variant on one volume, alternating VTK with FAST and AUTO.

    Parameters
    ----------
    volume : Volume
        A dense volume (VTK needs the box).
    renderer : Renderer
        Volray's parallel renderer.
    settings : RenderSettings
        Size and step, the same for both.
    peer : callable
        ``peer(volume, tf, camera, settings)`` returns an object with ``render() -> seconds``,
        ``image() -> (H, W, 3)`` in :data:`COLOUR_SPACE`, ``info() -> dict`` and ``close()``
        (:class:`.peers_vtk.VtkView`; tests pass a fake).
    rounds : int
        Timed renders per variant, and rounds of the alternation.
    out : Path, optional
        Where to write ``vtk_<name>.png``, ``volray_<name>_<best>.png`` and ``diff_<name>.png``.
    label : str, optional
        The row's name (default the volume's).

    Returns
    -------
    dict
        The row of ``compare.json`` (``docs/benchmarks.md`` lists its keys).
    """
    from addon.core.measure.images import write_png

    name = label or volume.name
    tf, camera = preset_for(volume), Camera.orbit_volume(volume)
    view = peer(volume, tf, camera, settings)
    try:
        vtk_first = view.render()  # untimed: VTK's gradient and min/max tables
        images, auto_choice = {}, None
        for variant in ALL_VARIANTS:  # untimed: builds, uploads, AUTO's measurements
            renderer.render(volume, tf, camera, settings, variant)
        kernel = {v: [] for v in ALL_VARIANTS}
        wall = {v: [] for v in ALL_VARIANTS}

        def run(variant: str) -> None:
            nonlocal auto_choice
            result = renderer.render(volume, tf, camera, settings, variant)
            kernel[variant].append(result.kernel_s)
            wall[variant].append(result.wall_s)
            images[variant] = result.image
            if variant == AUTO:
                auto_choice = result.auto

        for variant in BLOCK_VARIANTS:
            for _ in range(rounds):
                run(variant)
        vtk_times, vtk_switch, volray_switch = [], [], []
        for _ in range(rounds):  # the alternation: (VTK switch, VTK, FAST switch, FAST, AUTO) per round
            vtk_switch.append(view.render())
            vtk_times.append(view.render())
            volray_switch.append(renderer.render(volume, tf, camera, settings, ALTERNATED[0]).kernel_s)
            for variant in ALTERNATED:
                run(variant)
        vtk_rgb = view.image()
        info = view.info()
    finally:
        view.close()
    variants = {v: {"kernel_s": _median(kernel[v]), "wall_s": _median(wall[v]), "kernel_all_s": kernel[v],
                    "wall_all_s": wall[v], "alternated_with_vtk": v in ALTERNATED} for v in ALL_VARIANTS}
    rgb = {v: linear_rgb(images[v]) for v in ALL_VARIANTS}
    best = min(ALL_VARIANTS, key=lambda v: variants[v]["kernel_s"])
    vtk_s = _median(vtk_times)
    row = {"volume": name, "shape": [int(n) for n in volume.data.shape], "dtype": str(volume.data.dtype),
           "spacing": [float(s) for s in volume.spacing], "transfer_function": tf.name,
           "vtk_s": vtk_s, "vtk_all_s": vtk_times, "vtk_first_s": vtk_first, "vtk": info,
           "switch": {"vtk_s": _median(vtk_switch), "vtk_all_s": vtk_switch, "volray_variant": ALTERNATED[0],
                      "volray_s": _median(volray_switch), "volray_all_s": volray_switch,
                      "ratio": _median(vtk_switch) / _median(volray_switch)},
           "best_variant": best, "best_s": variants[best]["kernel_s"], "best_wall_s": variants[best]["wall_s"],
           "ratio": vtk_s / variants[best]["kernel_s"], "ratio_wall": vtk_s / variants[best]["wall_s"],
           "bvr_ratio": vtk_s / variants["BVR"]["kernel_s"],
           "image_rmse": rmse(rgb[best], vtk_rgb), "rmse_by_variant": {v: rmse(rgb[v], vtk_rgb) for v in ALL_VARIANTS},
           "image_mean_abs": float(np.mean(np.abs(rgb[best] - vtk_rgb))),
           "variants": variants, "auto": auto_choice, "rounds": rounds}
    if out is not None:
        pngs = {"vtk": out / f"vtk_{name}.png", "volray": out / f"volray_{name}_{best}.png",
                "diff": out / f"diff_{name}.png"}
        write_png(pngs["vtk"], to_png_rgba8(vtk_rgb))
        write_png(pngs["volray"], to_png_rgba8(rgb[best]))
        write_png(pngs["diff"], to_png_rgba8(np.abs(rgb[best] - vtk_rgb) * 4.0))  # x4: small differences show
        row["png"] = {k: p.name for k, p in pngs.items()}
    log(f"  compare: {name} VTK {vtk_s:.3f} s, best {best} {variants[best]['kernel_s']:.4f} s kernel: "
        f"x{row['ratio']:.2f}; image RMSE {row['image_rmse']:.4f}; after a switch VTK {row['switch']['vtk_s']:.3f} s, "
        f"FAST {row['switch']['volray_s']:.4f} s: x{row['switch']['ratio']:.2f}")
    return row


def compare_volumes(volumes: list[tuple[str, Volume]], settings: RenderSettings, rounds: int = 3,
                    out: Path | None = None, device: str | None = None, peer: Callable | None = None,
                    log: Callable[[str], None] = print) -> dict:
    """:func:`compare_volume` on each ``(name, volume)``: the object of ``compare.json`` and ``vtk.json``.

    ``peer`` defaults to :class:`.peers_vtk.VtkView`.
    """
    from addon.core.render.pool import parallel_renderer

    from .machine import machine

    if peer is None:
        from .peers_vtk import VtkView as peer
    renderer, device_info = parallel_renderer(device)
    rows = []
    for name, volume in volumes:
        if getattr(volume, "layout", "dense") != "dense":  # VTK needs the box; both then render the same data
            volume = volume.to_dense()
        rows.append(compare_volume(volume, renderer, settings, peer, rounds, out, name, log))
    host = machine()
    return {"rows": rows, "summary": summary(rows), "device": device_info, "machine": host, "date": host["date"],
            "settings": {**settings.to_dict(), "transfer_function": "preset_for(volume)",
                         "camera": "Camera.orbit_volume(volume)"},
            "rounds": rounds, "colour_space": COLOUR_SPACE, "timing": TIMING}


#: How each time was taken, for the JSON and the Markdown.
TIMING = ("Volray: median OpenCL kernel seconds (profiling events; uploads and builds excluded), wall beside it; "
          "VTK: median wall seconds of Render(); after one untimed render of each; BVR, ERT, ESS, TVS, RBDV and DELAY in "
          "blocks, then rounds of (VTK, VTK, FAST, FAST, AUTO) alternating in one process, where each side's first "
          "render after the other's (the switch render) is kept apart and the second is timed")


def geomean(values: list[float]) -> float | None:
    """Geometric mean of positive numbers (``None`` for none)."""
    values = [v for v in values if v and v > 0]
    if not values:
        return None
    return float(np.exp(np.mean(np.log(values))))


def verdict(ratio: float | None, goal: float = GOAL) -> str:
    """Met, or by how much the ratio misses the goal, in words."""
    if ratio is None:
        return "not measured"
    if ratio >= goal:
        return f"met (x{ratio:.2f}, {ratio / goal:.2f} times the goal)"
    return f"missed: x{ratio:.2f} is {ratio / goal * 100:.0f}% of x{goal:g} (Volray needs {goal / ratio:.2f}x more speed)"


def summary(rows: list[dict], goal: float = GOAL) -> dict:
    """The geometric mean of the ratios and the target, met or missed on each volume and overall."""
    mean = geomean([r["ratio"] for r in rows])
    met = [r["volume"] for r in rows if r["ratio"] >= goal]
    return {"geomean_ratio": mean, "goal": goal,
            "target": f"best variant at least {goal:g}x faster than VTK (kernel time against Render())",
            "met_on": met, "missed_on": [r["volume"] for r in rows if r["volume"] not in met],
            "all_met": bool(rows) and len(met) == len(rows), "geomean_verdict": verdict(mean, goal),
            "per_volume": {r["volume"]: verdict(r["ratio"], goal) for r in rows}}
