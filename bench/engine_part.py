"""Part "engine": the render engine's F12 at 1920x1080 and the viewport's coarse and refined frames.

F12: the engine CT imported with Volray, a camera on it, Volray as the render engine, then
``bpy.ops.render.render()`` timed (wall) the way a user meets it: the first render (voxels to
the device, tables, kernel build or PoCL's cache) and the later ones (median).

Viewport: the worker thread's own path (:func:`addon.blender.viewport.render_job`, no GPU drawing, which
the bpy module cannot do) at 800x600 from a viewport-like view (a window and a view matrix): the
coarse frame (a quarter of the resolution, twice the step) and the refined one, medians.
"""

from __future__ import annotations

import importlib
import math
import statistics
import time
from pathlib import Path

import numpy as np

from .peers_cycles import EXTENSION, import_volume, scratch, start_blender


def _module(name: str):
    return importlib.import_module(f"{EXTENSION}.addon.{name}")


def f12(volume_path: str, width: int, height: int, repeats: int) -> dict:
    """Wall seconds of ``bpy.ops.render.render`` with the Volray engine: first and later renders."""
    bpy = start_blender()
    from mathutils import Vector

    work = scratch("volray-bench-engine-")
    obj = import_volume(bpy, volume_path, str(work / "cache"), scale=0.01)
    scene = bpy.context.scene
    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    center = sum(corners, Vector()) / 8
    radius = max((c - center).length for c in corners)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))  # Blender's default 50 mm lens
    scene.collection.objects.link(cam)
    scene.camera = cam
    # framed like the benchmark's orbit camera (azimuth 30, elevation 20): the box's sphere fills the frame's height
    half = math.atan(cam.data.sensor_width / 2 / cam.data.lens * min(1.0, height / width))
    distance = radius * 1.05 / math.sin(half)
    az, el = math.radians(30.0), math.radians(20.0)
    cam.location = center + distance * Vector((math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)))
    cam.rotation_mode = "QUATERNION"
    cam.rotation_quaternion = (center - cam.location).to_track_quat("-Z", "Y")
    scene.render.engine = "VOLRAY"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = width, height, 100
    _module("blender.volume_objects").forget_voxels()  # the first render reads the file, as after opening a .blend
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        bpy.ops.render.render()
        times.append(time.perf_counter() - t0)
    return {"volume": volume_path, "size": [width, height], "first_s": times[0], "later_s": statistics.median(times[1:]),
            "later_all_s": times[1:], "variant": scene.volray.engine_variant, "camera_distance": distance,
            "framing": "orbit, azimuth 30, elevation 20, the box's bounding sphere filling the frame's height"}


def viewport_frames(volume_path: str, width: int, height: int, repeats: int) -> dict:
    """Median seconds of the viewport worker's coarse and refined frames at ``width`` x ``height``."""
    start_blender()
    frame = _module("blender.frame")
    viewport = _module("blender.viewport")
    core = importlib.import_module(f"{EXTENSION}.addon.core")
    devices = importlib.import_module(f"{EXTENSION}.addon.core.opencl.devices")
    renderer_mod = importlib.import_module(f"{EXTENSION}.addon.core.render.renderer")
    cache_mod = importlib.import_module(f"{EXTENSION}.addon.core.volumes.voxel_cache")
    settings_mod = importlib.import_module(f"{EXTENSION}.addon.core.render.settings")
    camera_mod = importlib.import_module(f"{EXTENSION}.addon.core.render.camera")
    readers = importlib.import_module(f"{EXTENSION}.addon.core.volumes.readers")
    vdb_io = importlib.import_module(f"{EXTENSION}.addon.core.volumes.vdb_io")
    # The viewport reads the object's file: write the CT as the VDB an import makes.
    work = scratch("volray-bench-viewport-")
    vdb = work / "engine.vdb"
    volume = readers.read_volume(volume_path)
    vdb_io.write_vdb(volume, vdb, {"volray_source": volume_path})
    world = np.eye(4)
    world[:3, :3] *= 0.01  # the import's scale for CT in millimetres
    source = frame.Source(str(vdb), "density", -1, world, "engine", "auto")
    # a viewport-like view: a 50 mm lens on the 72 mm viewport sensor, looking at the volume
    center = world[:3, :3] @ volume.center
    cam = camera_mod.Camera(position=tuple(center + np.array([3.2, -2.4, 1.8])), target=tuple(center), fov_deg=40.0)
    basis = cam.basis(width, height)
    view = np.eye(4)
    view[:3, 0] = basis.right / np.linalg.norm(basis.right)
    view[:3, 1] = basis.up / np.linalg.norm(basis.up)
    view[:3, 2] = -basis.forward
    view[:3, 3] = basis.eye
    t = np.tan(np.radians(20.0))
    near, far = 0.01, 100.0
    projection = np.array([[1 / (t * width / height), 0, 0, 0], [0, 1 / t, 0, 0],
                           [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)], [0, 0, -1, 0]])
    job = viewport.Job(1, [source], [], settings_mod.RenderSettings(width=width, height=height), "AUTO",
                       camera_mod.ViewCamera(view, projection, False), width, height, None)
    renderer = renderer_mod.Renderer(devices.choose_device(None).device)
    cache = cache_mod.VoxelCache(1 << 31)
    out = {"size": [width, height], "coarse_size": list(viewport.coarse_size(width, height)),
           "coarse_step_factor": viewport.COARSE_STEP, "variant": "AUTO", "core": core.__name__}
    for level in ("coarse", "refined"):
        viewport.render_job(renderer, cache, job, level)  # warm: file read, upload, kernel build
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            rendered, _frame = viewport.render_job(renderer, cache, job, level)
            times.append(time.perf_counter() - t0)
        result = rendered.results[0]
        out[f"{level}_s"] = statistics.median(times)
        out[f"{level}_all_s"] = times
        out[f"{level}_kernel_s"] = result.kernel_s
        out[f"{level}_variant"] = (result.auto or {}).get("variant", result.variant)
    return out


def run(plan, out: Path, device, log) -> dict:
    from .volumes import REAL, data_dir

    path = data_dir() / REAL["engine_ct"]
    if not path.exists():
        raise RuntimeError(f"part 'engine' needs the engine CT at {path}")
    still = f12(str(path), plan.engine_size[0], plan.engine_size[1], plan.engine_repeats)
    log(f"  engine: F12 {still['size'][0]}x{still['size'][1]} first {still['first_s']:.2f} s, later "
        f"{still['later_s']:.2f} s")
    view = viewport_frames(str(path), plan.viewport_size[0], plan.viewport_size[1], plan.engine_repeats)
    log(f"  engine: viewport coarse {view['coarse_s'] * 1e3:.0f} ms, refined {view['refined_s'] * 1e3:.0f} ms")
    from addon.core.render.pool import parallel_renderer

    return {"device": parallel_renderer(device)[1], "f12": still, "viewport": view}
