"""The one ``benchmark()``: sequential and parallel timings, error, counters, per volume and variant.

It feeds the headless render script, the panel's speedup table and
``make bench``, so every table in Volray comes from the same measurement.
The JSON it returns is documented in ``docs/results-format.md``.
"""

from __future__ import annotations

import logging
import os
import re
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import VolrayError
from ..look.transfer import TransferFunction, resolve
from ..render.camera import Camera
from ..render.settings import RenderSettings, parse_variants
from ..volumes.volume import Volume

log = logging.getLogger(__name__)

#: Called with (fraction done, message); returning False cancels the run.
Progress = Callable[[float, str], bool]


@dataclass
class BenchmarkConfig:
    """What to measure.

    Parameters
    ----------
    variants : list of str
        Variant names, or ``["all"]``.
    settings : RenderSettings
        Image size, step, ERT threshold, brick size, shading.
    repeats : int
        Timed runs per measurement after ``warmup`` untimed ones; medians are reported.
    sequential : bool
        Also time the sequential baseline (one compute unit, one work-item at a time).
    reference : bool
        Render the float64 reference and report each variant's error against it.
    device : str, optional
        Parallel device choice (see :func:`opencl.devices.choose_device`).
    """

    variants: list[str] = field(default_factory=lambda: ["all"])
    settings: RenderSettings = field(default_factory=RenderSettings)
    repeats: int = 3
    warmup: int = 1
    sequential: bool = True
    reference: bool = False
    device: str | None = None

    def __post_init__(self) -> None:
        self.variants = parse_variants(self.variants)
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise VolrayError(f"repeats must be a positive integer; got {self.repeats!r}")
        if not isinstance(self.warmup, int) or self.warmup < 0:
            raise VolrayError(f"warmup must be a non-negative integer; got {self.warmup!r}")


def image_name(volume: str, variant: str) -> str:
    """File-system-safe base name for a (volume, variant) image."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{volume}_{variant}")


def _timed(renderer, volume, tf, camera, settings, variant, config: BenchmarkConfig):
    """Median kernel and wall seconds over ``repeats`` runs, the last result, and CPU use."""
    for _ in range(config.warmup):
        renderer.render(volume, tf, camera, settings, variant)
    kernel, wall = [], []
    cpu0, wall0 = os.times(), time.perf_counter()
    result = None
    for _ in range(config.repeats):
        result = renderer.render(volume, tf, camera, settings, variant)
        kernel.append(result.kernel_s)
        wall.append(result.wall_s)
    cpu1, wall1 = os.times(), time.perf_counter()
    cpu = (cpu1.user - cpu0.user + cpu1.system - cpu0.system) / max(wall1 - wall0, 1e-9)
    return statistics.median(kernel), statistics.median(wall), result, cpu


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not np.isfinite(value) else float(value)


def benchmark(volumes: list[Volume], config: BenchmarkConfig, *,
              transfer: str | TransferFunction | Callable[[Volume], TransferFunction] = "auto",
              camera: Camera | Callable[[Volume], Camera] | None = None,
              out_dir: str | Path | None = None, progress: Progress | None = None,
              evic_options: dict | None = None) -> dict:
    """Measure every (volume, variant) and return the results object.

    Parameters
    ----------
    volumes : list of Volume or SparseVolume
        What to render.
    config : BenchmarkConfig
        What to measure.
    transfer : str, TransferFunction or callable
        A preset name, a JSON path, a function, or ``"auto"`` (a preset chosen per volume).
    camera : Camera or callable, optional
        The view; default an orbit framing each volume.
    out_dir : path, optional
        Where to write one PNG per (volume, variant); ``image`` is null without it.
    progress : callable, optional
        Progress callback; returning False stops the run, and the results are
        marked ``complete: false`` with what was measured so far.

    Returns
    -------
    dict
        ``settings``, ``devices``, ``volumes``, ``runs``, ``complete``, ``notes``.
    """
    from ..look.first_look import preset_for
    from ..render.pool import parallel_renderer, sequential_renderer
    from ..render.reference import render_reference
    from .evic_cl import evic_on_device
    from .images import write_png
    from .metrics import image_error

    settings = config.settings
    parallel, parallel_info = parallel_renderer(config.device)
    devices = {"parallel": parallel_info}
    sequential = None
    if config.sequential:
        sequential, seq_info = sequential_renderer(config.device)
        devices["sequential"] = seq_info
    results = {"settings": {**settings.to_dict(), "variants": config.variants, "repeats": config.repeats,
                            "warmup": config.warmup, "timing": "median kernel time from OpenCL profiling events"},
               "devices": devices, "volumes": [], "runs": [], "complete": True, "notes": []}
    out_path = Path(out_dir) if out_dir is not None else None
    total = max(1, len(volumes) * len(config.variants))
    done = 0
    seq_cpu: list[float] = []
    for volume in volumes:
        tf = transfer(volume) if callable(transfer) else (preset_for(volume) if transfer == "auto" else resolve(transfer))
        cam = camera(volume) if callable(camera) else (camera or Camera.orbit_volume(volume))
        ev = evic_on_device(volume, config.device, **(evic_options or {}))
        results["volumes"].append({**volume.summary(), "evic": float(ev.value), "evic_options": ev.options,
                                   # the only model the benchmark measures: the thesis' (a material needs a scene)
                                   "shading_model": "transfer function", "transfer_function": tf.name, "first_look": tf.meta.get("first_look"),
                                   "camera": cam.to_dict()})
        reference = None
        if config.reference:
            if progress and progress(done / total, f"{volume.name}: float64 reference") is False:
                results["complete"] = False
                break
            basis = cam.basis(settings.width, settings.height)
            table = tf.step_table(volume.value_range, settings.step / tf.unit_step)
            t0 = time.perf_counter()
            reference = render_reference(volume, table, basis, settings).image
            results["volumes"][-1]["reference_s"] = time.perf_counter() - t0
        for variant in config.variants:
            if progress and progress(done / total, f"{volume.name}: {variant}") is False:
                results["complete"] = False
                break
            par_s, par_wall, result, _ = _timed(parallel, volume, tf, cam, settings, variant, config)
            seq_s = seq_wall = None
            if sequential is not None:
                seq_s, seq_wall, _, cpu = _timed(sequential, volume, tf, cam, settings, variant, config)
                seq_cpu.append(cpu)
            row = {"volume": volume.name, "variant": variant, "sequential_s": seq_s, "parallel_s": par_s,
                   "speedup": (seq_s / par_s) if seq_s and par_s else None,
                   "sequential_wall_s": seq_wall, "parallel_wall_s": par_wall,
                   "rmse": None, "max_abs_error": None, "psnr_db": None, "image": None,
                   **{k: result.counters[k] for k in ("samples_taken", "samples_shaded", "bricks_skipped",
                                                      "rays_terminated", "rays_launched")},
                   "lane_use": result.counters.get("lane_use"),
                   "storage": result.storage["type"], "storage_choice": result.storage.get("choice", ""),
                   "layout": result.layout,
                   "gradient": result.storage.get("gradient"),
                   "build_options": result.build_options,
                   "rect": list(result.rect)}
            for note in result.notes:  # a fallback (six gradient reads) qualifies the numbers
                if note not in results["notes"]:
                    results["notes"].append(note)
            if result.auto is not None:
                row["auto"] = result.auto
            if reference is not None:
                err = image_error(result.image, reference)
                row.update(rmse=err["rmse"], max_abs_error=err["max_abs_error"],
                           psnr_db=_finite_or_none(err["psnr_db"]))
            if out_path is not None:
                row["image"] = str(write_png(out_path / f"{image_name(volume.name, variant)}.png", result.image))
            row["_image"] = result.image  # dropped by to_json(); the Blender layer shows it
            results["runs"].append(row)
            done += 1
        if not results["complete"]:
            break
    if seq_cpu:
        used = statistics.median(seq_cpu)
        devices["sequential"]["cpu_utilisation"] = used
        if used > 1.25:
            note = (f"the sequential sub-device kept {used:.2f} CPUs busy: this OpenCL driver does not confine a "
                    "one-compute-unit sub-device to one thread, so speedups understate the true ones")
            devices["sequential"]["notes"].append(note)
            results["notes"].append(note)
    if progress:
        progress(1.0, "done")
    return results


def to_json(results: dict) -> dict:
    """The results without in-memory images, ready for ``json.dump``."""
    out = dict(results)
    out["runs"] = [{k: v for k, v in row.items() if not k.startswith("_")} for row in results["runs"]]
    return out
