"""The limit: trilinear samples per second of ``kernels/sample_only.cl`` along the variants' rays.

The kernel casts exactly the rays the variants cast (same ``Params``, same
screen rectangle, same sample positions) and only fetches each sample.  Its
samples per second is the best a ray caster that reads every sample can do on
the device; :func:`fractions` sets each variant's samples per second (per
sample actually taken, the ``samples_taken`` counter) against it.

A shaded sample makes more trilinear reads than the sample: one of the gradient
volume on the dense layout (``-DGRADIENT_VOLUME=1``), six neighbours otherwise,
so the report also gives the fraction per trilinear read,
``samples_taken + k * samples_shaded`` with that k.
"""

from __future__ import annotations

import statistics
from dataclasses import replace

import numpy as np

from addon.core.camera import Camera, box_footprint
from addon.core.errors import KernelBuildError
from addon.core.opencl.programs import PROGRAMS, launch
from addon.core.opencl.renderer import Renderer, choose_storage, make_params
from addon.core.settings import RenderSettings
from addon.core.transfer import LUT_SIZE
from addon.core.volume import Volume


def params_for(volume: Volume, camera: Camera, settings: RenderSettings, scale: float, offset: float,
               rect: tuple[int, int, int, int]) -> np.ndarray:
    """The kernels' ``Params`` for one render, as :meth:`Renderer.render` fills them (no early termination:
    ``sample_only.cl`` takes every sample; one brick, since it skips none)."""
    basis = camera.basis(settings.width, settings.height)
    return make_params(volume, basis, replace(settings, ert_threshold=1.0), scale, offset, rect, brick_dims=(1, 1, 1))


def sample_only(renderer: Renderer, volume: Volume, camera: Camera, settings: RenderSettings,
                repeats: int = 3, local_size: tuple[int, int] | None | str = "renderer",
                lanes: int | None = None) -> dict:
    """Run ``sample_only.cl`` on ``renderer``'s device and queue; median kernel seconds.

    Parameters
    ----------
    renderer : Renderer
        Supplies the context, the profiling queue and (by default) the work-group shape:
        the parallel renderer's driver choice, or the sequential one's ``(1, 1)``.
    local_size : tuple or None
        Override the work-group shape; ``None`` lets the driver pick.
    lanes : int, optional
        Rays per work-item; default the renderer's own (``Renderer.lanes`` where it
        packs rays into vector lanes, else 1).  A packet build that fails falls back
        to one ray per work-item, with a note.

    Returns
    -------
    dict
        ``samples`` (sum of ``n`` over rays), ``kernel_s`` (median), ``kernel_all_s``,
        ``samples_per_s``, ``local_size``, ``lanes``, ``storage``, ``build_options``, ``rect``, ``notes``.
    """
    cl = renderer.cl
    local = renderer.local_size if local_size == "renderer" else local_size
    array, cl_type, scale, offset, windowed = choose_storage(volume)
    mf = cl.mem_flags
    ctx, queue = renderer.context, renderer.queue
    basis = camera.basis(settings.width, settings.height)
    rect = box_footprint(basis, volume.box_min, volume.box_max)
    _x0, _y0, rw, rh = rect
    vol = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=array)
    lut = cl.Buffer(ctx, mf.READ_ONLY, size=LUT_SIZE * 16)
    visible = cl.Buffer(ctx, mf.READ_ONLY, size=16)
    index = cl.Buffer(ctx, mf.READ_ONLY, size=16)  # the dense layout: unused
    out = cl.Buffer(ctx, mf.WRITE_ONLY, size=settings.width * settings.height * 16)
    counters = cl.Buffer(ctx, mf.WRITE_ONLY, size=max(1, rw * rh) * 16)
    lanes = int(lanes or getattr(renderer, "lanes", 1) or 1)
    notes = []
    defines = {"VOXEL_T": cl_type, "VOXEL_FLOAT": int(cl_type == "float"), "VOXEL_WINDOWED": int(windowed),
               "LUT_SIZE": LUT_SIZE,
               "TVS_TEST_VALUE": 0, "LANES": lanes}
    try:
        built = PROGRAMS.get(ctx, "sample_only.cl", defines, kernel_name="sample_only")
    except KernelBuildError as exc:
        if lanes == 1:
            raise
        notes.append(f"the {lanes}-lane build failed, so one ray per work-item was measured: {str(exc)[:200]}")
        lanes = defines["LANES"] = 1
        built = PROGRAMS.get(ctx, "sample_only.cl", defines, kernel_name="sample_only")
    kernel = built.kernel
    no_gradient = cl.Buffer(ctx, cl.mem_flags.READ_ONLY, size=16)  # sampling alone reads no gradient volume
    kernel.set_args(vol, index, lut, params_for(volume, camera, settings, scale, offset, rect), visible, out, counters,
                    no_gradient)
    packets = -(-rw // lanes)  # one work-item per `lanes` adjacent pixels of a row
    if local is None:
        global_size = (packets, rh)
    else:
        global_size = (-(-packets // local[0]) * local[0], -(-rh // local[1]) * local[1])
    times = []
    for i in range(repeats + 1):  # the first launch warms caches and page mappings: not timed
        seconds = launch(cl, queue, kernel, global_size, local)
        if i:
            times.append(seconds)
    counts = np.empty((rh, rw, 4), dtype=np.int32)
    cl.enqueue_copy(queue, counts, counters)
    queue.finish()
    samples = int(counts[..., 0].astype(np.int64).sum())
    kernel_s = statistics.median(times)
    return {"samples": samples, "kernel_s": kernel_s, "kernel_all_s": times,
            "samples_per_s": samples / kernel_s if kernel_s > 0 else None,
            "local_size": list(local) if local else None, "lanes": lanes, "storage": cl_type,
            "build_options": list(built.options), "rect": list(rect), "notes": notes}


def fractions(runs: list[dict], limit_per_s: float) -> list[dict]:
    """Each run's samples per second (per sample taken and per trilinear read) against the limit."""
    out = []
    for row in runs:
        t = row.get("parallel_s")
        if not t:
            continue
        per_taken = row["samples_taken"] / t
        extra = 1 if "-DGRADIENT_VOLUME=1" in row.get("build_options", []) else 6  # reads per shading
        reads = row["samples_taken"] + extra * row["samples_shaded"]
        out.append({"volume": row["volume"], "variant": row["variant"], "parallel_s": t,
                    "samples_taken": row["samples_taken"], "samples_shaded": row["samples_shaded"],
                    "samples_per_s": per_taken, "fraction_per_sample": per_taken / limit_per_s,
                    "reads_per_s": reads / t, "fraction_per_read": reads / t / limit_per_s,
                    "lane_use": row.get("lane_use")})
    return out
