"""Part "scaling": cost against volume size, image size and occupancy.

* Volume size: the engine-like sample generated at ``n^3`` for each ``n`` (the
  phantom is defined on ``-1..1``, so every size is the same object sampled
  more finely), at a fixed image and a step of 0.5 voxel: samples per ray grow
  with ``n``, so time should grow like ``n`` while samples per second hold.
* Image size: the engine CT at ``128^2 .. 1024^2``: time should grow like the
  pixel count.
* Occupancy: the engine CT under the industrial ramp with its opacity onset
  moved from 5% to 80% of the value range; ESS's time against the fraction of
  visible bricks (``bricks_visible / bricks_total``).
"""

from __future__ import annotations

import statistics
import time

from addon.core.look.first_look import preset_for
from addon.core.look.transfer import TransferFunction
from addon.core.render.camera import Camera
from addon.core.render.settings import RenderSettings
from addon.core.volumes.phantoms import engine_like
from addon.core.volumes.volume import Volume


def _point(renderer, volume, tf, camera, settings, variant, repeats) -> dict:
    result = renderer.render(volume, tf, camera, settings, variant)  # first render: build and upload
    times = [renderer.render(volume, tf, camera, settings, variant).kernel_s for _ in range(repeats)]
    seconds = statistics.median(times)
    c = result.counters
    return {"variant": variant, "parallel_s": seconds, "samples_taken": c["samples_taken"],
            "samples_shaded": c["samples_shaded"], "rays_launched": c["rays_launched"],
            "samples_per_s": c["samples_taken"] / seconds if seconds > 0 else None,
            "bricks_visible": c["bricks_visible"], "bricks_total": c["bricks_total"]}


def volume_size(renderer, sizes=(64, 128, 256, 512), image: int = 128, variants=("BVR", "FAST"),
                repeats: int = 3, log=print) -> dict:
    """Time and samples per second against the edge of the engine-like sample."""
    points = []
    for n in sizes:
        t0 = time.perf_counter()
        vol = engine_like(n)
        made = time.perf_counter() - t0
        tf, cam = preset_for(vol), Camera.orbit_volume(vol)
        settings = RenderSettings(width=image, height=image, step=0.5)
        for variant in variants:
            row = _point(renderer, vol, tf, cam, settings, variant, repeats)
            points.append({"n": n, "voxels": vol.data.size, "generate_s": made, **row})
        log(f"  scaling: engine_like {n}^3 done")
        del vol
    renderer.release()  # a 512^3 volume should not stay on the device after this part
    return {"volume": "engine_like", "image": [image, image], "step": 0.5, "points": points}


def image_size(renderer, volume: Volume, sizes=(128, 256, 512, 1024), variants=("BVR", "FAST"),
               max_size: dict | None = None, repeats: int = 3, log=print) -> dict:
    """Time and samples per second against the image edge; ``max_size`` caps slow variants."""
    tf, cam = preset_for(volume), Camera.orbit_volume(volume)
    points = []
    for size in sizes:
        settings = RenderSettings(width=size, height=size, step=0.5)
        for variant in variants:
            if max_size and size > max_size.get(variant, size):
                continue
            points.append({"size": size, "pixels": size * size,
                           **_point(renderer, volume, tf, cam, settings, variant, repeats)})
        log(f"  scaling: {volume.name} at {size}^2 done")
    return {"volume": volume.name, "step": 0.5, "points": points, "capped": max_size or {}}


def onset_ramp(onset: float) -> TransferFunction:
    """The industrial-CT ramp with its first opaque value at ``onset`` (normalised)."""
    a = min(onset + 0.15, 0.97)
    b = min(onset + 0.4, 0.99)
    return TransferFunction(points=((0.0, 0, 0, 0, 0), (onset, 0.3, 0.45, 0.7, 0.0), (a, 0.55, 0.65, 0.8, 0.15),
                                    (b, 0.9, 0.8, 0.6, 0.6), (1.0, 1, 1, 1, 0.9)),
                            name=f"industrial-onset-{onset:g}")


def occupancy(renderer, volume: Volume, onsets=(0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8), image: int = 256,
              variants=("ESS", "BVR"), repeats: int = 3, log=print) -> dict:
    """ESS (and BVR for scale) against the fraction of visible bricks."""
    cam = Camera.orbit_volume(volume)
    settings = RenderSettings(width=image, height=image, step=0.5)
    points = []
    for onset in onsets:
        tf = onset_ramp(onset)
        for variant in variants:
            row = _point(renderer, volume, tf, cam, settings, variant, repeats)
            row["occupancy"] = row["bricks_visible"] / row["bricks_total"] if row["bricks_total"] else None
            points.append({"onset": onset, **row})
    log(f"  scaling: occupancy on {volume.name} done")
    return {"volume": volume.name, "image": [image, image], "step": 0.5, "brick": settings.brick, "points": points}


def growth(xs: list[float], ys: list[float]) -> list[float]:
    """Local exponent of ``y ~ x^k`` between consecutive points (1 = linear)."""
    import math

    return [math.log(ys[i + 1] / ys[i]) / math.log(xs[i + 1] / xs[i]) if ys[i] > 0 and ys[i + 1] > 0 else float("nan")
            for i in range(len(xs) - 1)]
