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

:func:`stage_ladder` says where the rest goes.  The same kernel adds the variants' steps one at a
time to every sample (``-DSTAGE=1..3``: classify, read the gradient, light and composite), in
alternating rounds, so each step's cost per sample is the difference of two rungs measured minutes
apart at most.  With those costs :func:`fractions` gives every variant the fraction of the limit
its own mix of samples allows (``cap``: ``taken`` samples read and classified, ``shaded`` of them
also given a gradient and lit); what the variant loses below its cap is its own overhead (brick
tests and jumps, lanes waiting in packets, each ray's setup, the loop).

The ladder also runs its last rung with the trilinear interpolant's own gradient (``-DGRADIENT_CELL``,
from the eight corners the sample read): no gradient read at all.  That is not the model's gradient
(it follows the voxels' noise), so no variant uses it; its time says what the gradient's reads cost,
and its image's error against BVR's what leaving them out would do.
"""

from __future__ import annotations

import statistics
from dataclasses import replace

import numpy as np

from addon.core.errors import KernelBuildError
from addon.core.look.transfer import LUT_SIZE, TransferFunction
from addon.core.measure.metrics import image_error
from addon.core.opencl.programs import PROGRAMS, launch
from addon.core.render.camera import Camera, box_footprint
from addon.core.render.renderer import Renderer, choose_storage, kernel_defines, make_params, packet_global_size
from addon.core.render.settings import RenderSettings
from addon.core.volumes.volume import Volume

#: The ladder's rungs: what each adds to every sample of the one before.
STAGES = ("trilinear read", "classification", "gradient read", "lighting and compositing")


def params_for(volume: Volume, camera: Camera, settings: RenderSettings, scale: float, offset: float,
               rect: tuple[int, int, int, int], table: np.ndarray, gradient_units: float = 1.0) -> np.ndarray:
    """The kernels' ``Params`` for one render, as :meth:`Renderer.render` fills them (no early termination:
    ``sample_only.cl`` takes every sample; one brick, since it skips none; ``table``: the step table
    whose visible span the ladder's classification tests, as the variants' does)."""
    basis = camera.basis(settings.width, settings.height)
    return make_params(volume, basis, replace(settings, ert_threshold=1.0), scale, offset, rect, brick_dims=(1, 1, 1),
                       gradient_units=gradient_units, table=table)


#: Packet shapes (rows of pixels) whose bare read the ladder also times: the limit is the fastest.
READ_SHAPES: tuple[int, ...] = (1, 2, 4)


def _packet_rows(renderer: Renderer, lanes: int) -> int:
    """The renderer's packet shape where the lanes are its own (the variants' shape), else one row."""
    rows = int(getattr(renderer, "packet_rows", 1) or 1)
    return rows if lanes == getattr(renderer, "lanes", None) and lanes % rows == 0 else 1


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
               "LUT_SIZE": LUT_SIZE, "TVS_TEST_VALUE": 0, "LANES": lanes,
               "PACKET_ROWS": _packet_rows(renderer, lanes)}
    try:
        built = PROGRAMS.get(ctx, "sample_only.cl", defines, kernel_name="sample_only")
    except KernelBuildError as exc:
        if lanes == 1:
            raise
        notes.append(f"the {lanes}-lane build failed, so one ray per work-item was measured: {str(exc)[:200]}")
        lanes = defines["LANES"] = 1
        defines["PACKET_ROWS"] = 1
        built = PROGRAMS.get(ctx, "sample_only.cl", defines, kernel_name="sample_only")
    kernel = built.kernel
    no_gradient = cl.Buffer(ctx, cl.mem_flags.READ_ONLY, size=16)  # sampling alone reads no gradient volume
    no_table = np.zeros((LUT_SIZE, 4), np.float32)  # the bare read classifies nothing
    kernel.set_args(vol, index, lut, params_for(volume, camera, settings, scale, offset, rect, no_table), visible, out,
                    counters, no_gradient)
    global_size = packet_global_size(rw, rh, lanes, defines["PACKET_ROWS"], local)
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


def stage_ladder(renderer: Renderer, volume: Volume, tf: TransferFunction, camera: Camera,
                 settings: RenderSettings, lanes: int, rounds: int = 3, variants: tuple[str, ...] = ()) -> dict:
    """What each step of a sample costs on ``renderer``'s device: ``sample_only.cl`` at ``-DSTAGE=0..3``.

    The rungs run in alternating rounds (after one untimed launch each) on the buffers ``renderer``'s
    variants read (:meth:`Renderer.dense_inputs`: its storage, step table and gradient volume, or six
    reads where there is none), at ``lanes`` rays per work-item.  Rung 3 lights and composites every sample,
    which is BVR's work: its image is BVR's.  The rungs use the variants' packet shape; rung 0 is also
    timed at the other shapes of :data:`READ_SHAPES`, and the limit is the fastest of these bare reads.
    With fused gradient records the variants' bare read loads the records; the values alone are
    read at every shape too, so the limit stays the fastest read of the volume's values.
    ``variants`` are rendered by ``renderer`` in the same rounds, after the rungs, so their times and the
    limit's share the machine's state: on a shared machine whose speed drifts, times taken minutes
    apart do not divide.

    Returns
    -------
    dict
        ``stages`` (one row per rung: ``stage``, ``adds``, ``kernel_s`` median, ``kernel_all_s``,
        ``ns_per_sample``), ``costs_ns`` (per sample: ``read``, ``classify``, ``gradient``, ``lighting``:
        the differences of consecutive rungs; ``fastest_read``: the limit's), ``reads`` (rung 0 per
        ``packet_rows``, and what it ``reads``: ``"values"``; with fused records rung 0 itself reads
        ``"records"``, as the variants do, and the values alone at every shape), ``limit_s``, ``limit_packet_rows``
        and ``limit_reads`` (the fastest of them), ``packet_rows``
        (the variants' shape), ``samples``, ``lanes``, ``gradient`` (its storage, or why
        none), ``build_options`` of the last rung, ``image`` (rung 3's, for the tests), ``renders`` (per
        variant: ``parallel_s`` median kernel seconds, ``kernel_all_s``, ``samples_taken``,
        ``samples_shaded``, ``lane_use``, ``build_options``), ``cell_gradient`` (rung 3 with the
        interpolant's own gradient: ``kernel_s``, ``kernel_all_s``, ``ns_per_sample``, ``speedup`` over
        rung 3, ``cap``: the limit over it, which is BVR's cap with it, ``error`` of its image against
        rung 3's, ``build_options``, ``image``, ``gradient_ns``: its gradient's cost per sample).
    """
    cl = renderer.cl
    ctx, queue, local = renderer.context, renderer.queue, renderer.local_size
    # the renderer's own upload, step table and gradient volume: what its variants read, built once
    table = tf.step_table(volume.value_range, settings.step / tf.unit_step)
    inputs = renderer.dense_inputs(volume, table)
    rect = box_footprint(camera.basis(settings.width, settings.height), volume.box_min, volume.box_max)
    _x0, _y0, rw, rh = rect
    units = inputs.gradient.unit_scale(inputs.scale) if inputs.gradient is not None else 1.0
    params = params_for(volume, camera, settings, inputs.scale, inputs.offset, rect, table, gradient_units=units)
    mf = cl.mem_flags
    visible = cl.Buffer(ctx, mf.READ_ONLY, size=16)  # nothing is skipped
    out = cl.Buffer(ctx, mf.WRITE_ONLY, size=settings.width * settings.height * 16)
    counters = cl.Buffer(ctx, mf.WRITE_ONLY, size=max(1, rw * rh) * 16)
    shape = _packet_rows(renderer, lanes)
    defines = kernel_defines(inputs.storage, inputs.gradient, settings, lanes, packet_rows=shape,
                             table_span=getattr(renderer, "table_span", True))

    def build(stage: int, rows: int, records: bool = True, base: dict = defines):
        options = {**base, "STAGE": stage, "PACKET_ROWS": rows}
        if not records:
            options["GRADIENT_FUSED"] = 0
        built = renderer.programs.get(ctx, "sample_only.cl", options, kernel_name="sample_only")
        built.kernel.set_args(inputs.vol, inputs.index, inputs.lut, params, visible, out, counters,
                              inputs.grad if inputs.grad is not None else inputs.index)
        return built

    kernels = [build(stage, shape) for stage in range(len(STAGES))]
    # rung 3 again with the trilinear interpolant's own gradient (dense.h's GRADIENT_CELL): no gradient read
    # at all, so the difference is what the gradient's reads cost, and the image says what leaving them out
    # would do (the values alone: the cell's corners come from the sample's read)
    no_gradient = kernel_defines(inputs.storage, None, settings, lanes, packet_rows=shape,
                                 table_span=getattr(renderer, "table_span", True))
    cell = build(len(STAGES) - 1, shape, base={**no_gradient, "GRADIENT_CELL": 1})
    cell_times: list[float] = []
    global_size = packet_global_size(rw, rh, int(lanes), shape, local)
    # rung 0 at the other packet shapes too: a shape that speeds the variants' shading can slow the bare
    # read (measured: 8x1 reads 20% faster than 4x2 on PoCL), and the limit is the fastest read
    others = [n for n in READ_SHAPES if n != shape and lanes > 1 and lanes % n == 0]
    # fused records make the variants' bare read load 8-byte records: the limit still reads the values alone
    fused = bool(defines.get("GRADIENT_FUSED"))
    own = "records" if fused else "values"
    keys = [(n, "values") for n in ([shape, *others] if fused else others)]
    reads = {(n, src): (build(0, n, records=False), packet_global_size(rw, rh, int(lanes), n, local))
             for n, src in keys}
    times: list[list[float]] = [[] for _ in STAGES]
    read_times: dict[tuple[int, str], list[float]] = {key: [] for key in keys}
    renders: dict[str, dict] = {}
    for r in range(rounds + 1):  # round 0 warms caches and page mappings: not timed
        for stage, built in enumerate(kernels):
            seconds = launch(cl, queue, built.kernel, global_size, local)
            if r:
                times[stage].append(seconds)
        for n, (built, size) in reads.items():
            seconds = launch(cl, queue, built.kernel, size, local)
            if r:
                read_times[n].append(seconds)
        seconds = launch(cl, queue, cell.kernel, global_size, local)
        if r:
            cell_times.append(seconds)
        for variant in variants:
            res = renderer.render(volume, tf, camera, settings, variant)
            row = renders.setdefault(variant, {"kernel_all_s": []})
            if r:
                row["kernel_all_s"].append(res.kernel_s)
            row.update(samples_taken=res.counters["samples_taken"], samples_shaded=res.counters["samples_shaded"],
                       lane_use=res.counters.get("lane_use"), build_options=list(res.build_options))
    for row in renders.values():
        row["parallel_s"] = statistics.median(row["kernel_all_s"])
    image = np.empty((settings.height, settings.width, 4), dtype=np.float32)
    counts = np.empty((rh, rw, 4), dtype=np.int32)
    cell_image = np.empty_like(image)
    cl.enqueue_fill_buffer(queue, out, np.float32(0), 0, image.nbytes)
    launch(cl, queue, cell.kernel, global_size, local)
    cl.enqueue_copy(queue, cell_image, out)
    cl.enqueue_fill_buffer(queue, out, np.float32(0), 0, image.nbytes)
    launch(cl, queue, kernels[-1].kernel, global_size, local)
    cl.enqueue_copy(queue, image, out)
    cl.enqueue_copy(queue, counts, counters)
    queue.finish()
    samples = int(counts[..., 0].astype(np.int64).sum())
    medians = [statistics.median(t) for t in times]
    ns = [m / samples * 1e9 if samples else None for m in medians]
    rows = [{"stage": i, "adds": STAGES[i], "kernel_s": medians[i], "kernel_all_s": times[i], "ns_per_sample": ns[i]}
            for i in range(len(STAGES))]
    read_s = {(shape, own): medians[0], **{key: statistics.median(t) for key, t in read_times.items()}}
    fastest = min(read_s, key=lambda n: read_s[n])
    costs = None
    if samples:  # a rung can measure below the one before it (noise): its step then costs nothing
        costs = {"read": ns[0], "classify": max(ns[1] - ns[0], 0.0), "gradient": max(ns[2] - ns[1], 0.0),
                 "lighting": max(ns[3] - ns[2], 0.0), "fastest_read": read_s[fastest] / samples * 1e9}
    cell_s = statistics.median(cell_times)
    cell_row = {"kernel_s": cell_s, "kernel_all_s": cell_times, "ns_per_sample": cell_s / samples * 1e9 if samples else None,
                "speedup": medians[-1] / cell_s if cell_s else None,
                # BVR's cap with it: every sample read, classified, lit and composited, none re-read
                "cap": read_s[fastest] / cell_s if cell_s else None,
                "error": image_error(cell_image, image), "build_options": list(cell.options), "image": cell_image,
                # its gradient's own cost: the rung less the read, the classification and the lighting
                "gradient_ns": (max(cell_s / samples * 1e9 - ns[1] - costs["lighting"], 0.0) if costs else None)}
    return {"stages": rows, "costs_ns": costs, "samples": samples, "lanes": int(lanes), "rounds": rounds,
            "cell_gradient": cell_row,
            "packet_rows": shape,
            "reads": [{"packet_rows": n, "reads": src, "kernel_s": t, "kernel_all_s": read_times.get((n, src), times[0]),
                       "variants_shape": (n, src) == (shape, own)} for (n, src), t in sorted(read_s.items())],
            "limit_s": read_s[fastest], "limit_packet_rows": fastest[0], "limit_reads": fastest[1],
            "gradient": {"type": inputs.gradient.cl_type if inputs.gradient is not None else None,
                         "reason": inputs.storage.get("gradient", {}).get("reason", "six reads: no gradient volume")},
            "build_options": list(kernels[-1].options), "image": image, "renders": renders}


def cap(costs_ns: dict, taken: int, shaded: int) -> float | None:
    """The fraction of the limit a variant's mix of samples allows at the ladder's costs per sample:
    every sample taken is read and classified, the ``shaded`` ones also get a gradient and the lighting."""
    if not costs_ns or not taken:
        return None
    read = costs_ns["read"]
    spent = taken * (read + costs_ns["classify"]) + shaded * (costs_ns["gradient"] + costs_ns["lighting"])
    # against the limit, the fastest read of any packet shape (the variants' own shape may read slower)
    return taken * costs_ns.get("fastest_read", read) / spent if spent > 0 else None


def fractions(runs: list[dict], limit_per_s: float, costs_ns: dict | None = None) -> list[dict]:
    """Each run's samples per second (per sample taken and per trilinear read) against the limit, and
    the cap its mix of samples allows at the ladder's ``costs_ns`` (:func:`cap`; ``None`` without one)."""
    out = []
    for row in runs:
        t = row.get("parallel_s")
        if not t:
            continue
        per_taken = row["samples_taken"] / t
        options = row.get("build_options", [])
        # reads per shading: fused records reuse the sample's, a gradient volume is one more, else six
        extra = 0 if "-DGRADIENT_FUSED=1" in options else 1 if "-DGRADIENT_VOLUME=1" in options else 6
        reads = row["samples_taken"] + extra * row["samples_shaded"]
        out.append({"volume": row["volume"], "variant": row["variant"], "parallel_s": t,
                    "samples_taken": row["samples_taken"], "samples_shaded": row["samples_shaded"],
                    "samples_per_s": per_taken, "fraction_per_sample": per_taken / limit_per_s,
                    "reads_per_s": reads / t, "fraction_per_read": reads / t / limit_per_s,
                    "lane_use": row.get("lane_use"),
                    "cap": cap(costs_ns, row["samples_taken"], row["samples_shaded"])})
    return out
