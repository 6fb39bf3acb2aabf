"""Part "sweep": error against run time, and where the error comes from.

For each volume, every variant is rendered at the steps :data:`STEPS` and ERT
and FAST also at the thresholds :data:`THRESHOLDS`; each point is (RMSE of the
premultiplied RGBA image against the float64 reference at the finest step,
median parallel kernel seconds).  The float64 reference is numpy and slow, so
the sweep uses small images (``size``, 96x96 by default).

On Marschner-Lobb the exact function is known, so the error splits in two:

* *reconstruction*: trilinear interpolation of the sampled grid against the
  exact function, sample-wise at random points, and image-wise as the
  trilinear reference against an exact-function render, both at the finest step;
* *integration*: the trilinear reference at each step against itself at the finest.

The exact-function render is the reference renderer with its trilinear
sampler swapped for the exact function (gradients then come from central
differences of the exact function, one voxel apart, as in the model).
"""

from __future__ import annotations

import statistics
from unittest import mock

import numpy as np

from addon.core.look.first_look import preset_for
from addon.core.look.transfer import TransferFunction
from addon.core.measure.metrics import image_error
from addon.core.render import reference as reference_module
from addon.core.render.camera import Camera
from addon.core.render.reference import render_reference
from addon.core.render.settings import VARIANTS, RenderSettings
from addon.core.volumes.phantoms import marschner_lobb_exact
from addon.core.volumes.volume import Volume

STEPS = (2.0, 1.0, 0.5, 0.25, 0.125)
THRESHOLDS = (0.9, 0.95, 0.98, 0.99, 0.995, 0.999)


class ExactSampler:
    """Stands in for the reference's trilinear sampler: the exact Marschner-Lobb function.

    Index coordinates are clamped to ``[0, n - 1]`` as the model clamps them, then
    mapped to world coordinates, which are the function's own (``phantoms.marschner_lobb``).
    """

    def __init__(self, volume: Volume) -> None:
        self.last = np.array(volume.shape_xyz, dtype=np.float64) - 1.0
        self.spacing = np.asarray(volume.spacing, dtype=np.float64)
        self.origin = np.asarray(volume.origin, dtype=np.float64)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        w = np.clip(p, 0.0, self.last) * self.spacing + self.origin
        return marschner_lobb_exact(w[:, 0], w[:, 1], w[:, 2])


def reference_image(volume: Volume, tf: TransferFunction, camera: Camera, settings: RenderSettings,
                    exact: bool = False) -> np.ndarray:
    """The float64 reference image (BVR, every sample shaded); ``exact`` samples the exact function."""
    table = tf.step_table(volume.value_range, settings.step / tf.unit_step)
    basis = camera.basis(settings.width, settings.height)
    if not exact:
        return render_reference(volume, table, basis, settings).image
    with mock.patch.object(reference_module, "_Trilinear", lambda _values: ExactSampler(volume)):
        return render_reference(volume, table, basis, settings).image


def reconstruction_samples(volume: Volume, count: int = 200_000, seed: int = 5) -> dict:
    """Trilinear interpolation of the grid against the exact function at random points inside it."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 1.0, (count, 3)) * (np.array(volume.shape_xyz) - 1.0)
    tri = reference_module._Trilinear(volume.normalized())(p)
    exact = ExactSampler(volume)(p)
    diff = tri - exact
    return {"points": count, "rmse": float(np.sqrt(np.mean(diff * diff))), "max_abs_error": float(np.abs(diff).max())}


def _timed(renderer, volume, tf, camera, settings, variant, repeats):
    result = renderer.render(volume, tf, camera, settings, variant)  # builds the kernel, fills the caches
    times = [renderer.render(volume, tf, camera, settings, variant).kernel_s for _ in range(repeats)]
    return statistics.median(times), result


def sweep_volume(renderer, volume: Volume, size: int = 96, repeats: int = 3, variants=VARIANTS,
                 steps=STEPS, thresholds=THRESHOLDS, log=print) -> dict:
    """All points of one volume, its reference's cost and (Marschner-Lobb) the error split."""
    import time

    tf, camera = preset_for(volume), Camera.orbit_volume(volume)
    base = RenderSettings(width=size, height=size)
    finest = min(steps)
    t0 = time.perf_counter()
    ref = reference_image(volume, tf, camera, base.with_(step=finest))
    out = {"volume": volume.name, "shape": list(volume.data.shape), "size": [size, size], "transfer_function": tf.name,
           "reference_step": finest, "reference_s": time.perf_counter() - t0, "points": []}
    log(f"  sweep: {volume.name} reference at step {finest} took {out['reference_s']:.1f} s")
    plan = [(v, s, base.ert_threshold) for v in variants for s in steps]
    plan += [(v, 0.5, th) for v in ("ERT", "FAST") if v in variants for th in thresholds if th != base.ert_threshold]
    for variant, step, threshold in plan:
        settings = base.with_(step=step, ert_threshold=threshold)
        seconds, result = _timed(renderer, volume, tf, camera, settings, variant, repeats)
        err = image_error(result.image, ref)
        out["points"].append({"variant": variant, "step": step, "ert_threshold": threshold, "parallel_s": seconds,
                              "rmse": err["rmse"], "max_abs_error": err["max_abs_error"],
                              "samples_taken": result.counters["samples_taken"]})
    out["pareto"] = pareto([(p["parallel_s"], p["rmse"]) for p in out["points"]])
    if volume.info.get("phantom") == "marschner_lobb":
        out["decomposition"] = decomposition(volume, tf, camera, base, steps, ref, log)
    return out


def decomposition(volume, tf, camera, base: RenderSettings, steps, ref: np.ndarray, log=print) -> dict:
    """Reconstruction against integration error on Marschner-Lobb (see the module docstring)."""
    finest = min(steps)
    exact = reference_image(volume, tf, camera, base.with_(step=finest), exact=True)
    recon = image_error(ref, exact)
    integration = []
    for step in steps:
        if step == finest:
            continue
        img = reference_image(volume, tf, camera, base.with_(step=step))
        integration.append({"step": step, "rmse_vs_finest": image_error(img, ref)["rmse"],
                            "rmse_vs_exact": image_error(img, exact)["rmse"]})
    log(f"  sweep: {volume.name} reconstruction RMSE {recon['rmse']:.2e} (image)")
    return {"samples": reconstruction_samples(volume),
            "image_reconstruction": {"rmse": recon["rmse"], "max_abs_error": recon["max_abs_error"],
                                     "step": finest},
            "integration": integration}


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both time and error (ties kept), fastest first."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], float("inf")
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front
