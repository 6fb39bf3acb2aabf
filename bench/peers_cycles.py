"""Parts "cycles" and "import": Blender's own renderer on the same volume, and the import path's cost.

Runs with the bpy module (``.venv``), bpy imported inside the functions so the
package stays importable without it.  Volray is enabled from this source tree
as an installed extension would be (as ``samples/demo.py`` does), and volumes
come in through its operator ``volray.import_volume``, the artist's path.

Cycles: a CPU render of the imported VDB object with a Principled Volume
whose colour and density follow the same transfer function (its control
points in a colour ramp over the normalised value; density is the extinction
``-ln(1 - alpha) / (unit_step * min spacing)`` per world unit, so a slab of
one unit step absorbs what Volray's opacity says), 16 samples, the same image
size and camera, denoising off, lit by a sun along the view and a dim world.
It path-traces scattering, so it is the artist's preview, not the same image.
"""

from __future__ import annotations

import atexit
import importlib
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from addon.core.look.transfer import TransferFunction
from addon.core.render.camera import Camera
from addon.core.volumes.volume import Volume

from .volumes import ROOT

EXTENSION = "bl_ext.volray_bench.volray"


#: The extension repository (a folder with a symlink to the tree) this process enabled Volray from.
_REPO: Path | None = None


def scratch(prefix: str) -> Path:
    """A temporary folder removed when the process exits (the bench leaves /tmp as it found it)."""
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


def start_blender():
    """bpy with Volray enabled from this source tree; returns the bpy module."""
    global _REPO
    if "bpy" not in sys.modules:
        # Made before bpy is imported, so their removal (atexit, last-in first-out) comes after bpy's own
        # exit, which disables Volray and still imports from the repository folder.
        if "BLENDER_USER_RESOURCES" not in os.environ:  # keep the module's preferences out of the user's home
            os.environ["BLENDER_USER_RESOURCES"] = str(scratch("volray-bench-user-"))
        _REPO = scratch("volray-bench-repo-")
    import bpy

    addon_utils = importlib.import_module("addon_utils")  # Blender's own module: importable only after bpy

    if hasattr(bpy.utils, "expose_bundled_modules"):
        bpy.utils.expose_bundled_modules()
    if EXTENSION not in bpy.context.preferences.addons:
        repo_dir = _REPO or scratch("volray-bench-repo-")
        (repo_dir / "volray").symlink_to(ROOT, target_is_directory=True)
        bpy.context.preferences.extensions.repos.new(name="Volray bench", module="volray_bench",
                                                     custom_directory=str(repo_dir), source="USER")
        errors: list[BaseException] = []
        addon_utils.enable(EXTENSION, default_set=True, handle_error=errors.append)
        if errors:
            raise RuntimeError(f"enabling Volray failed: {errors[0]}")
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy


def import_volume(bpy, path: str, cache: str, scale: float = 1.0):
    """``volray.import_volume`` into a fresh cache folder (so the VDB is written, not reused); the object."""
    bpy.context.preferences.addons[EXTENSION].preferences.cache_dir = cache
    if bpy.ops.volray.import_volume(filepath=path, scale=scale) != {"FINISHED"}:
        raise RuntimeError(f"importing {path} failed")
    return bpy.context.active_object


def import_timing(volume: Volume, repeats: int = 3) -> dict:
    """Wall seconds of the operator on ``volume`` saved as ``.npy``: read, hash, write VDB, create the object."""
    import numpy as np

    bpy = start_blender()
    work = scratch("volray-bench-import-")
    path = work / f"{volume.name}.npy"
    np.save(path, volume.data)
    times = []
    for i in range(repeats):
        bpy.ops.wm.read_homefile(use_empty=True)
        t0 = time.perf_counter()
        obj = import_volume(bpy, str(path), str(work / f"cache{i}"))
        times.append(time.perf_counter() - t0)
        grids = len(obj.data.grids)
    return {"volume": volume.name, "shape": list(volume.data.shape), "dtype": str(volume.data.dtype),
            "import_s": statistics.median(times), "import_all_s": times, "grids": grids,
            "path": "bpy.ops.volray.import_volume (read .npy, content hash, write VDB, bpy.data.volumes.new, "
                    "grids.load, link object)", "blender": bpy.app.version_string}


def _material(bpy, volume: Volume, tf: TransferFunction):
    lo, hi = volume.value_range
    mat = bpy.data.materials.new("volray-bench-tf")
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    shader = nodes.new("ShaderNodeVolumePrincipled")
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_name = "density"
    norm = nodes.new("ShaderNodeMapRange")
    norm.inputs["From Min"].default_value, norm.inputs["From Max"].default_value = lo, hi
    ramp = nodes.new("ShaderNodeValToRGB")
    elements = ramp.color_ramp.elements
    points = [((v - lo) / (hi - lo) if tf.space == "data" and hi > lo else v, r, g, b, a) for v, r, g, b, a in tf.points]
    points = [(min(max(x, 0.0), 1.0), r, g, b, a) for x, r, g, b, a in points]
    while len(elements) < len(points):
        elements.new(0.5)
    for element, (x, r, g, b, a) in zip(elements, points, strict=False):
        element.position, element.color = x, (r, g, b, min(a, 0.999))
    one_minus = nodes.new("ShaderNodeMath")
    one_minus.operation, one_minus.inputs[0].default_value = "SUBTRACT", 1.0
    log = nodes.new("ShaderNodeMath")
    log.operation, log.inputs[1].default_value = "LOGARITHM", math.e
    density = nodes.new("ShaderNodeMath")
    density.operation, density.inputs[1].default_value = "MULTIPLY", -1.0 / (tf.unit_step * volume.min_spacing)
    links.new(attr.outputs["Fac"], norm.inputs["Value"])
    links.new(norm.outputs["Result"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], shader.inputs["Color"])
    links.new(ramp.outputs["Alpha"], one_minus.inputs[1])
    links.new(one_minus.outputs["Value"], log.inputs[0])
    links.new(log.outputs["Value"], density.inputs[0])
    links.new(density.outputs["Value"], shader.inputs["Density"])
    links.new(shader.outputs["Volume"], out.inputs["Volume"])
    return mat


def render_cycles(path: str, volume: Volume, tf: TransferFunction, camera: Camera, width: int, height: int,
                  samples: int = 16, repeats: int = 1, png: str | None = None, warmup: int = 0,
                  biased: bool = True) -> dict:
    """Median seconds of ``bpy.ops.render.render`` (Cycles, CPU) over ``repeats`` after ``warmup`` untimed.

    Each render includes Cycles' scene sync (loading the grid), as every F12 render
    without persistent data does.  ``biased`` picks Cycles' ray-marching volume
    integrator, the faster one (5.0's default, unbiased null scattering, took about
    7 times longer at 128x128 here), so the comparison favours Cycles.
    """
    bpy = start_blender()
    from mathutils import Vector

    cache = str(scratch("volray-bench-cycles-"))
    obj = import_volume(bpy, path, cache, scale=1.0)  # world units = the volume's own, like the camera's
    obj.data.materials.append(_material(bpy, volume, tf))
    scene = bpy.context.scene
    cam_data = bpy.data.cameras.new("bench-camera")
    cam_data.sensor_fit = "VERTICAL"
    cam_data.angle_y = math.radians(camera.fov_deg)
    cam_data.clip_start, cam_data.clip_end = 0.01, 1e6
    cam = bpy.data.objects.new("bench-camera", cam_data)
    cam.location = Vector(camera.position)
    view = Vector(camera.target) - Vector(camera.position)
    cam.rotation_euler = view.to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(cam)
    scene.camera = cam
    sun = bpy.data.objects.new("bench-sun", bpy.data.lights.new("bench-sun", "SUN"))
    sun.rotation_euler = cam.rotation_euler
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("bench-world")
    world.color = (0.05, 0.05, 0.05)
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    if hasattr(scene.cycles, "volume_biased"):
        scene.cycles.volume_biased = biased
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = width, height, 100
    scene.render.filepath = png or os.path.join(cache, "cycles.png")
    for _ in range(warmup):
        bpy.ops.render.render(write_still=False)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=bool(png))
        times.append(time.perf_counter() - t0)
    cycles = scene.cycles
    return {"volume": volume.name, "render_s": statistics.median(times), "render_all_s": times,
            "warmup": warmup, "samples": samples, "volume_biased": biased, "image": [width, height], "device": "CPU",
            "threads": scene.render.threads, "volume_step_rate": getattr(cycles, "volume_step_rate", None),
            "volume_max_steps": getattr(cycles, "volume_max_steps", None), "denoising": False,
            "adaptive_sampling": False, "blender": bpy.app.version_string, "png": png,
            "quality": f"{samples} path-traced samples per pixel without denoising: visibly noisy; scattering "
                       "and shadows from a sun, not Volray's emission-absorption with a headlight",
            "includes": "scene sync and grid load (every render without persistent data)"}
