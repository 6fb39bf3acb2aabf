"""Several volumes in one image on one OpenCL device: ``kernels/scene.cl`` (model in :mod:`.scene`).

Every volume is held as bricks (a dense one is bricked once, :func:`~..volumes.sparse.from_dense`) and
all of them share one atlas of normalised float32 slots, one index buffer (each volume's top
table and blocks, its slot numbers shifted by the slots before it) and one table buffer.  The
packed buffers are kept for the last scene rendered, so a camera move or a second render costs
no upload; a new frame of a sequence or a new transfer function packs again.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import DeviceError, SettingsError
from ..look.transfer import LUT_SIZE
from ..opencl.programs import launch
from ..volumes.bricks import device_value_error, slot_ranges, visible_bricks
from ..volumes.sparse import from_dense
from .renderer import MAX_SLOTS, PARAMS_DTYPE, RenderResult, clip_footprint, cut_box, enclose, intersect, make_params
from .scene import SceneItem
from .settings import RenderSettings

#: Volumes one scene kernel marches together (private arrays of this size in the kernel).
MAX_VOLUMES = 8


def _key(items: list[SceneItem], tables: list[np.ndarray]) -> tuple:
    return tuple((item.volume.content_key(), table.tobytes().__hash__()) for item, table in zip(items, tables))


def _pack(renderer, items: list[SceneItem], tables: list[np.ndarray]) -> dict:
    """The shared device buffers of a scene (uploaded once per scene)."""
    cached = getattr(renderer, "_scene", None)
    key = _key(items, tables)
    if cached is not None and cached["key"] == key:
        return cached
    renderer._scene = None  # release the previous scene's buffers first
    bricks = [item.volume if item.volume.layout == "sparse" else from_dense(item.volume) for item in items]
    slots, sections, visible, offsets = [], [], [], []
    slot_base = index_base = 0
    for volume, table in zip(bricks, tables):
        slots.append(volume.normalized_slots())
        top = volume.top.reshape(-1).astype(np.int64)
        top = np.where(top < 0, top - slot_base, top)  # -(slot + 1) -> -(slot + base + 1)
        blocks = volume.blocks.reshape(-1).astype(np.int64) + slot_base
        sections.append(np.concatenate([top, blocks]))
        offsets.append(index_base)
        visible.append(visible_bricks(slot_ranges(volume), table, exact=True,
                                      value_error=device_value_error("float", 1.0, 0.0, 1.0)))
        slot_base += len(slots[-1])
        index_base += len(sections[-1])
    if slot_base > MAX_SLOTS or index_base >= 2**31:
        raise DeviceError(f"the scene has {slot_base} bricks and {index_base} index entries; the kernels address "
                          f"at most {MAX_SLOTS} bricks: render fewer or smaller volumes")
    atlas = np.concatenate(slots)
    index = np.concatenate(sections).astype(np.int32)
    limit = renderer.max_alloc_bytes
    for label, nbytes in (("bricks", atlas.nbytes), ("index", index.nbytes)):
        if nbytes > limit:
            raise DeviceError(f"the scene's {label} need {nbytes / 2**20:.1f} MiB on the device but "
                              f"{renderer.info['name']} allows {limit / 2**20:.1f} MiB per buffer: render fewer "
                              "volumes or pick another device")
    cl = renderer.cl
    mf = cl.mem_flags
    try:
        buffers = {name: cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=array)
                   for name, array in (("atlas", atlas), ("index", index),
                                       ("lut", np.ascontiguousarray(np.concatenate(tables), dtype=np.float32)),
                                       ("visible", np.ascontiguousarray(np.concatenate(visible))))}
    except cl.Error as exc:
        raise DeviceError(f"out of device memory uploading the scene ({exc}): render fewer volumes") from None
    packed = {"key": key, "bricks": bricks, "offsets": offsets, "buffers": buffers,
              "boxes": [volume.visible_box(flags) for volume, flags in zip(bricks, visible)],
              "bytes": int(atlas.nbytes + index.nbytes), "stored": sum(b.stored_bricks for b in bricks),
              "visible": int(sum(v[:b.stored_bricks].sum() for v, b in zip(visible, bricks)))}
    renderer._scene = packed
    renderer.uploads += 1
    return packed


def render_scene(renderer, items: list[SceneItem], camera, settings: RenderSettings,
                 window: tuple[int, int, int, int] | None = None) -> RenderResult:
    """Render ``items`` jointly through ``camera`` (world frame) with ``renderer``'s device.

    ``window``: ``(x0, y0, w, h)``, row 0 at the top: only these pixels are rendered.

    Returns
    -------
    RenderResult
        Variant ``"SCENE"``; premultiplied RGBA float32 ``(H, W, 4)``, row 0 at the top.
    """
    cl = renderer.cl
    if not items:
        raise SettingsError("the scene has no volume to render")
    if len(items) > MAX_VOLUMES:
        raise SettingsError(f"the scene has {len(items)} volumes; Volray marches at most {MAX_VOLUMES} together: "
                            "hide some")
    t_start = time.perf_counter()
    tables = [item.table(settings) for item in items]
    packed = _pack(renderer, items, tables)
    bases = [item.local_camera(camera).basis(settings.width, settings.height) for item in items]
    clips = [cut_box(box, renderer.visible_box) for box in packed["boxes"]]  # each volume's visible bricks' box
    rects = [clip_footprint(b, v, clip) for b, v, clip in zip(bases, packed["bricks"], clips)]
    rect = enclose(rects)
    if not renderer.footprint:  # every pixel, as Renderer(footprint=False) asks (to measure what the rectangle saves)
        rect = (0, 0, settings.width, settings.height)
    if window is not None:
        rect = intersect(rect, window)
    params = np.zeros(len(items), dtype=PARAMS_DTYPE)
    for v, (item, basis, volume) in enumerate(zip(items, bases, packed["bricks"])):
        dt = settings.step * volume.min_spacing
        diagonal = float(np.linalg.norm(volume.extent))
        if diagonal / dt > settings.max_steps:
            raise SettingsError(f"step {settings.step} voxel needs up to {diagonal / dt:.0f} samples per ray in "
                                f"'{volume.name}', above the limit of {settings.max_steps}: use a larger step")
        params[v] = make_params(volume, basis, settings, 1.0, 0.0, rect, table=tables[v], clip=clips[v])
        params[v]["forward"][3] = item.world_per_local
        params[v]["bricks"][0] = packed["offsets"][v]
    defines = {"VOXEL_T": "float", "VOXEL_FLOAT": 1, "VOXEL_WINDOWED": 0, "LAYOUT_SPARSE": 1, "LUT_SIZE": LUT_SIZE,
               "TVS_TEST_VALUE": int(settings.tvs_test == "value"), "LANES": 1, "MAX_VOLUMES": MAX_VOLUMES,
               "LUT_SPAN": int(renderer.table_span)}
    built = renderer.programs.get(renderer.context, "scene.cl", defines, kernel_name="render_scene")
    _x0, _y0, rw, rh = rect
    out_buf, count_buf = renderer._output_buffers(settings.width, settings.height, rw, rh)
    image = np.empty((settings.height, settings.width, 4), dtype=np.float32)
    counts = np.zeros((max(1, rh), max(1, rw), 4), dtype=np.int32)
    b = packed["buffers"]
    mf = cl.mem_flags
    try:
        params_buf = cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=params)
        cl.enqueue_fill_buffer(renderer.queue, out_buf, np.float32(0), 0, image.nbytes)
        kernel_s = 0.0
        if rw and rh:
            built.kernel.set_args(b["atlas"], b["index"], b["lut"], params_buf, np.int32(len(items)), b["visible"],
                                  out_buf, count_buf, renderer._no_gradient)  # no shadow volumes: not the material model
            global_size = (rw, rh)
            if renderer.local_size is not None:
                lx, ly = renderer.local_size
                global_size = (-(-rw // lx) * lx, -(-rh // ly) * ly)
            kernel_s = launch(cl, renderer.queue, built.kernel, global_size, renderer.local_size)
            cl.enqueue_copy(renderer.queue, counts, count_buf)
        cl.enqueue_copy(renderer.queue, image, out_buf)
        renderer.queue.finish()
    except cl.Error as exc:
        raise DeviceError(f"the OpenCL device failed while rendering the scene ({exc}); pick another device") from None
    totals = counts.reshape(-1, 4).astype(np.int64).sum(axis=0) if rw and rh else np.zeros(4, np.int64)
    counters = {"samples_taken": int(totals[0]), "samples_shaded": int(totals[1]), "bricks_skipped": int(totals[2]),
                "rays_terminated": int(totals[3]), "rays_launched": int(rw * rh), "volumes": len(items),
                "bricks_stored": packed["stored"], "bricks_visible": packed["visible"]}
    storage = {"type": "float", "bytes": packed["bytes"], "layout": "sparse", "windowed": False}
    return RenderResult(image=image, variant="SCENE", counters=counters, kernel_s=kernel_s,
                        wall_s=time.perf_counter() - t_start, device=renderer.info["name"],
                        build_options=list(built.options), storage=storage, rect=rect, layout="sparse",
                        notes=[f"{len(items)} volumes marched jointly (kernels/scene.cl)"])
