"""``make match-cycles``: Volray's material model beside Cycles on the same Blender scenes.

Each scene is built in Blender (the ``bpy`` module, ``.venv``) the way an artist builds it: grids in a
``.vdb`` file imported with Blender's own *Import > OpenVDB*, a node-tree material, Blender lights and a
World with a Background node, a camera.  It is rendered by Cycles, set up fairly (``cycles-volume-notes``):
Volume Bounces 0 (single scattering, what the model computes), clamps 0, pixel filter 0.01 px,
denoising and adaptive sampling off, volume precision Full, clipping 0, linear EXR through the
Standard view transform; with seeds added (at least two) until the mean image's own noise is under 1%,
the reference the errors are taken against; and at fewer samples, to find
how many it needs to reach Volray's error.  Volray renders the same scene through its render engine
(F12, AUTO, ERT 0.999 so early termination costs nothing measurable, step 0.25 voxel).

Written to ``--out`` (default ``docs/results/``): ``cycles-match.json`` and ``cycles-match.md`` (per scene:
Volray's error and Cycles' own noise, relative RMSE over the mean of Cycles' image and the mean
luminance error, both times and their ratio, the samples Cycles needs to reach Volray's error and that
ratio) and three pictures per scene, ``match_<scene>_{cycles,volray,diff}.png`` (sRGB; the
difference x4).

Mantaflow does not run in the ``bpy`` wheel, so Cycles cannot read a domain's cache here: the Quick
Smoke scene's Cycles side is the same cache grids imported as a volume object at the domain's place,
with the temperature Cycles would give a domain (from the flame), and its Volray side the domain itself.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from .peers_cycles import EXTENSION, scratch, start_blender

#: Image size (small: Cycles needs a thousand samples per pixel for its noise to be under 1%).
SIZE = (96, 72)
#: Samples per seeded Cycles render; seeds are added until the mean image's own noise is under
#: NOISE_GOAL (relative RMSE) or MAX_SEEDS are rendered; the ladder finds the samples matching Volray's error.
SAMPLES = 1024
MAX_SEEDS = 64
NOISE_GOAL = 0.01
LADDER = (4, 16, 64, 256, 1024)
#: Rungs past the ladder, tried only while no rung has reached Volray's error and the bound they give
#: (Cycles' time at the last rung over Volray's) is under SPEEDUP_TARGET: a bound under the target says
#: only that 1024 samples were not enough, not how many are.
EXTRA_RUNGS = (4096,)
SPEEDUP_TARGET = 100.0
LUMA = np.array([0.2126, 0.7152, 0.0722])


def _module(name: str):
    import importlib

    return importlib.import_module(f"{EXTENSION}.addon.{name}")


# ---------------------------------------------------------------- scene building
def _blob(n: int, centre, radius: float, soft: float = 1.0) -> np.ndarray:
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32)
    r = np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2)
    return np.clip((radius - r) / soft, 0.0, 1.0).astype(np.float32)


def _grids_file(work: Path, name: str, grids: dict, voxel: float, vectors=None) -> Path:
    path = work / f"{name}.vdb"
    _module("core.volumes.vdb_io").write_grids(path, grids, vectors=vectors, voxel_size=voxel)
    return path


def _import(bpy, path: Path, location=(0.0, 0.0, 0.0)):
    bpy.ops.object.volume_import(filepath=str(path), directory=str(path.parent), files=[{"name": path.name}])
    obj = bpy.context.active_object
    obj.location = location
    obj.data.render.precision = "FULL"
    obj.data.render.clipping = 0.0
    return obj


def _material(bpy, obj, build):
    mat = bpy.data.materials.new(f"{obj.name} material")
    mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    shader = build(tree)
    tree.links.new(shader, out.inputs["Volume"])
    obj.data.materials.append(mat)
    return mat


def _principled(tree, **inputs):
    node = tree.nodes.new("ShaderNodeVolumePrincipled")
    for key, value in inputs.items():
        node.inputs[key].default_value = value
    return node


def _world(bpy, scene, colour, strength: float = 1.0):
    scene.world = bpy.data.worlds.new("World")
    scene.world.use_nodes = True
    background = scene.world.node_tree.nodes["Background"]
    background.inputs["Color"].default_value = (*colour, 1.0)
    background.inputs["Strength"].default_value = strength


def _sun(bpy, scene, energy: float, rotation, colour=(1.0, 1.0, 1.0)):
    data = bpy.data.lights.new("Sun", "SUN")
    data.energy, data.color, data.angle = energy, colour, 0.0
    obj = bpy.data.objects.new("Sun", data)
    obj.rotation_euler = rotation
    scene.collection.objects.link(obj)
    return obj


def _camera(bpy, scene, location, target, lens: float = 50.0):
    from mathutils import Vector

    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.data.lens = lens
    cam.data.clip_start, cam.data.clip_end = 0.01, 1000.0
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.location = location
    cam.rotation_euler = (Vector(target) - Vector(location)).to_track_quat("-Z", "Y").to_euler()
    return cam


def _density(tree, scale: float):
    """Attribute "density" times ``scale``: a material must read a grid, or Cycles draws the object empty."""
    attr = tree.nodes.new("ShaderNodeAttribute")
    attr.attribute_name = "density"
    times = tree.nodes.new("ShaderNodeMath")
    times.operation = "MULTIPLY"
    times.inputs[1].default_value = scale
    tree.links.new(attr.outputs["Fac"], times.inputs[0])
    return times.outputs[0]


def _density_shader(tree, kind: str, scale: float, colour):
    """A Volume Absorption or Scatter node of ``colour`` whose Density is the density grid times ``scale``."""
    node = tree.nodes.new(kind)
    tree.links.new(_density(tree, scale), node.inputs["Density"])
    node.inputs["Color"].default_value = (*colour, 1.0)
    return node.outputs[0]


def _cube(n: int = 24) -> np.ndarray:
    """A cube of density 1, varying by 0.1%: a grid of one constant is stored as tiles, whose topology
    Cycles' volume mesh does not dilate, so it would cut the cube at its first voxels' centres."""
    return (1.0 + 1e-3 * np.random.default_rng(0).random((n, n, n))).astype(np.float32)


def scene_emitting_cube(bpy, scene, work):
    path = _grids_file(work, "cube", {"density": _cube()}, 1.0 / 24)
    obj = _import(bpy, path, (-0.5, -0.5, -0.5))

    def build(tree):
        # the emission follows the density: a constant one would fill Cycles' volume bounds, the grid's
        # leaves dilated by a voxel (its VolumeMeshBuilder), beyond the cube itself
        emit = tree.nodes.new("ShaderNodeEmission")
        emit.inputs["Color"].default_value = (1.0, 0.6, 0.3, 1.0)
        tree.links.new(_density(tree, 1.5), emit.inputs["Strength"])
        absorb = tree.nodes.new("ShaderNodeVolumeAbsorption")
        tree.links.new(_density(tree, 1.5), absorb.inputs["Density"])
        absorb.inputs["Color"].default_value = (0.2, 0.2, 0.2, 1.0)
        add = tree.nodes.new("ShaderNodeAddShader")
        tree.links.new(emit.outputs[0], add.inputs[0])
        tree.links.new(absorb.outputs[0], add.inputs[1])
        return add.outputs[0]

    _material(bpy, obj, build)
    _world(bpy, scene, (0.0, 0.0, 0.0))
    _camera(bpy, scene, (2.2, -2.6, 1.6), (0.0, 0.0, 0.0))


def scene_absorbing_cube(bpy, scene, work):
    path = _grids_file(work, "glass", {"density": _cube()}, 1.0 / 24)
    obj = _import(bpy, path, (-0.5, -0.5, -0.5))

    _material(bpy, obj, lambda tree: _density_shader(tree, "ShaderNodeVolumeAbsorption", 2.0, (0.9, 0.4, 0.1)))
    _world(bpy, scene, (0.8, 0.85, 1.0), 1.2)
    _camera(bpy, scene, (2.2, -2.6, 1.6), (0.0, 0.0, 0.0))


def scene_smoke_and_shadow(bpy, scene, work):
    n = 48
    puff = _blob(n, (24, 24, 30), 12, 6)
    floor = np.zeros((n, n, n), np.float32)
    floor[2:5] = 1.0
    path = _grids_file(work, "puff", {"density": np.maximum(puff, floor * 0.6)}, 2.0 / n)
    obj = _import(bpy, path, (-1.0, -1.0, -0.5))
    _material(bpy, obj, lambda tree: _principled(tree, Density=4.0, Color=(0.85, 0.85, 0.85, 1.0)).outputs[0])
    _world(bpy, scene, (0.02, 0.025, 0.03))
    _sun(bpy, scene, 4.0, (math.radians(35), 0.0, math.radians(30)))
    _camera(bpy, scene, (3.4, -4.0, 2.6), (0.0, 0.0, 0.2))


def scene_fire(bpy, scene, work):
    n = 48
    density = _blob(n, (24, 24, 22), 16, 8)
    flame = _blob(n, (24, 24, 18), 9, 6)
    path = _grids_file(work, "fire", {"density": density, "flame": flame, "temperature": flame * 1.8}, 2.0 / n)
    obj = _import(bpy, path, (-1.0, -1.0, -1.0))

    def build(tree):
        pv = _principled(tree, Density=2.0, **{"Blackbody Intensity": 1.0, "Color": (0.6, 0.5, 0.45, 1.0)})
        attr = tree.nodes.new("ShaderNodeAttribute")
        attr.attribute_name = "flame"
        ramp = tree.nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].color = (0.0, 0.0, 0.0, 1.0)
        ramp.color_ramp.elements[1].position = 0.8
        ramp.color_ramp.elements[1].color = (4.0, 1.6, 0.3, 1.0)
        tree.links.new(attr.outputs["Fac"], ramp.inputs["Fac"])
        tree.links.new(ramp.outputs["Color"], pv.inputs["Emission Color"])
        pv.inputs["Emission Strength"].default_value = 1.0
        return pv.outputs[0]

    _material(bpy, obj, build)
    _world(bpy, scene, (0.01, 0.01, 0.015))
    _sun(bpy, scene, 1.5, (math.radians(50), 0.0, math.radians(-40)))
    _camera(bpy, scene, (3.8, -4.2, 2.0), (0.0, 0.0, 0.0))


def scene_forward_scattering(bpy, scene, work):
    n = 40
    path = _grids_file(work, "haze", {"density": _blob(n, (20, 20, 20), 16, 8)}, 2.0 / n)
    obj = _import(bpy, path, (-1.0, -1.0, -1.0))
    _material(bpy, obj, lambda tree: _principled(tree, Density=1.0, Anisotropy=0.7,
                                                 Color=(0.9, 0.9, 0.9, 1.0)).outputs[0])
    _world(bpy, scene, (0.0, 0.0, 0.0))
    # the sun shines towards the camera from behind the volume (the camera looks along -y, the sun along +y...)
    _sun(bpy, scene, 3.0, (math.radians(-75), 0.0, 0.0))
    _camera(bpy, scene, (0.0, 4.5, 0.6), (0.0, 0.0, 0.0))


def scene_two_volumes(bpy, scene, work):
    n = 32
    a = _grids_file(work, "left", {"density": _blob(n, (16, 16, 16), 14, 6)}, 1.5 / n)
    b = _grids_file(work, "right", {"density": _blob(n, (16, 16, 16), 14, 6)}, 1.5 / n)
    left = _import(bpy, a, (-1.2, -0.75, -0.75))
    right = _import(bpy, b, (-0.3, -0.5, -0.75))
    _material(bpy, left, lambda tree: _principled(tree, Density=3.0, Color=(0.9, 0.3, 0.2, 1.0)).outputs[0])

    _material(bpy, right, lambda tree: _density_shader(tree, "ShaderNodeVolumeScatter", 2.0, (0.3, 0.5, 0.9)))
    _world(bpy, scene, (0.05, 0.05, 0.06))
    _sun(bpy, scene, 3.0, (math.radians(40), 0.0, math.radians(20)))
    _camera(bpy, scene, (2.0, -4.5, 1.2), (0.0, 0.0, 0.0))


def scene_quick_smoke(bpy, scene, work, side: str):
    """A Quick Smoke domain (2 x 2 x 4, resolution 32) with a baked-like cache: Volray renders the domain,
    Cycles the same grids as a volume object (see the module docstring)."""
    import bmesh

    res = (16, 16, 32)
    n = res
    z, y, x = np.mgrid[:n[2], :n[1], :n[0]].astype(np.float32)
    r = np.sqrt((x - 8) ** 2 + (y - 8) ** 2 + ((z - 10) * 0.7) ** 2)
    density = np.clip((7 - r) / 3, 0, 1).astype(np.float32)
    flame = np.clip((3.5 - r) / 2, 0, 1).astype(np.float32)
    cell = 2.0 / 16
    if side == "volray":
        me = bpy.data.meshes.new("Smoke Domain")
        bm = bmesh.new()
        bmesh.ops.create_cube(bm, size=1.0)
        bmesh.ops.scale(bm, vec=(2.0, 2.0, 4.0), verts=bm.verts)
        bm.to_mesh(me)
        domain = bpy.data.objects.new("Smoke Domain", me)
        scene.collection.objects.link(domain)
        modifier = domain.modifiers.new("Fluid", "FLUID")
        modifier.fluid_type = "DOMAIN"
        settings = modifier.domain_settings
        settings.resolution_max = 32
        settings.cache_directory = str(work / "cache")
        (work / "cache" / "data").mkdir(parents=True, exist_ok=True)
        heat = (density > 0).astype(np.float32) * 2.0
        _module("core.volumes.vdb_io").write_grids(
            work / "cache" / "data" / "fluid_data_0001.vdb",
            {"density": density, "flame": flame, "temperature": heat}, voxel_size=cell, half=True)
        target = domain
    else:
        temperature = np.where(flame > 0.01, 1.5 + flame * 1.5, 0.0).astype(np.float32)  # as Cycles gives a domain
        path = _grids_file(work, "smoke_as_volume", {"density": density, "flame": flame,
                                                     "temperature": temperature}, cell)
        target = _import(bpy, path, (-1.0 + cell / 2, -1.0 + cell / 2, -2.0 + cell / 2))
        target.data.render.space = "WORLD"  # a domain's coefficients are per world unit
    _material(bpy, target, lambda tree: _principled(tree, Density=5.0, **{"Blackbody Intensity": 1.0}).outputs[0])
    _world(bpy, scene, (0.02, 0.02, 0.025))
    _sun(bpy, scene, 2.0, (math.radians(40), 0.0, math.radians(30)))
    _camera(bpy, scene, (5.0, -5.5, 1.0), (0.0, 0.0, -0.3))


def scene_blackbody_edges(bpy, scene, work):
    """Slices of 0 and 2000 K voxels in a thin density: a flame's edge in every voxel, where Cycles' stochastic
    lookup of the temperature averages the radiance per voxel (look/per_voxel.py)."""
    n = 16
    temperature = np.zeros((n, n, n), np.float32)
    temperature[:, :, ::2] = 2.0
    temperature += 0.001 * np.random.default_rng(7).random(temperature.shape, dtype=np.float32)  # no constant tiles
    path = _grids_file(work, "edges", {"density": np.full((n, n, n), 0.05, np.float32), "temperature": temperature},
                       2.0 / n)
    obj = _import(bpy, path, (-1.0, -1.0, -1.0))

    def build(tree):
        node = _principled(tree, Density=1.0, **{"Blackbody Intensity": 1.0})
        node.inputs["Temperature Attribute"].default_value = "temperature"
        return node.outputs[0]

    _material(bpy, obj, build)
    _world(bpy, scene, (0.0, 0.0, 0.0))
    _camera(bpy, scene, (0.6, -5.0, 0.4), (0.0, 0.0, 0.0))


SCENES = {"emitting_cube": scene_emitting_cube, "absorbing_cube": scene_absorbing_cube,
          "smoke_shadow": scene_smoke_and_shadow, "fire": scene_fire, "forward_scattering": scene_forward_scattering,
          "two_volumes": scene_two_volumes, "quick_smoke": scene_quick_smoke,
          "blackbody_edges": scene_blackbody_edges}


# ---------------------------------------------------------------- rendering
def _exr(bpy, scene, path: Path) -> np.ndarray:
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(path) + ".exr")
    pixels = np.array(img.pixels[:], np.float32).reshape(img.size[1], img.size[0], 4)[::-1]
    bpy.data.images.remove(img)
    return pixels


def _common(scene):
    scene.render.resolution_x, scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.render.film_transparent = False


def cycles(bpy, scene, path: Path, samples: int, seed: int) -> tuple[np.ndarray, float]:
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device, c.samples, c.seed = "CPU", samples, seed
    c.use_denoising = c.use_adaptive_sampling = False
    c.volume_bounces, c.max_bounces = 0, 8
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    c.filter_width = 0.01
    c.use_animated_seed = False
    t0 = time.perf_counter()
    image = _exr(bpy, scene, path)
    return image, time.perf_counter() - t0


def volray(bpy, scene, path: Path, repeats: int = 3) -> tuple[np.ndarray, float, float, float]:
    scene.render.engine = "VOLRAY"
    props = scene.volray
    props.engine_variant, props.ert_threshold, props.step = "AUTO", 0.999, 0.25
    engine = next(c for c in bpy.types.RenderEngine.__subclasses__() if getattr(c, "bl_idname", "") == "VOLRAY")
    inside: list[float] = []
    original = engine.render

    def timed(self, depsgraph):  # the engine's own share of the wall time (Blender's frame setup excluded)
        t0 = time.perf_counter()
        try:
            return original(self, depsgraph)
        finally:
            inside.append(time.perf_counter() - t0)

    engine.render = timed
    try:
        t0 = time.perf_counter()
        _exr(bpy, scene, path)  # the first render: voxels read, shadow volumes and kernels built
        first = time.perf_counter() - t0
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            image = _exr(bpy, scene, path)
            times.append(time.perf_counter() - t0)
    finally:
        engine.render = original
    return image, statistics.median(times), first, statistics.median(inside[1:])


def _metrics(image: np.ndarray, reference: np.ndarray) -> dict:
    rgb, ref = image[..., :3].astype(np.float64), reference[..., :3].astype(np.float64)
    mean = float(ref.mean())
    lum, lum_ref = float((rgb @ LUMA).mean()), float((ref @ LUMA).mean())
    return {"rmse": float(np.sqrt(((rgb - ref) ** 2).mean())), "relative_rmse": float(np.sqrt(((rgb - ref) ** 2).mean()))
            / mean if mean > 0 else None, "luminance_error": (lum - lum_ref) / lum_ref if lum_ref > 0 else None}


def _noise(seeds: list[np.ndarray]) -> tuple[float, float]:
    """Relative noise (RMS over the image's mean) of one seed's image and of the mean of them all, from the
    spread among the seeds per pixel."""
    stack = np.stack([im[..., :3].astype(np.float64) for im in seeds])
    mean = float(stack.mean())
    var = float(stack.var(axis=0, ddof=1).mean())
    return (np.sqrt(var) / mean, np.sqrt(var / len(seeds)) / mean) if mean > 0 else (0.0, 0.0)


def climb(rung, error: float | None, volray_s: float) -> tuple[list[dict], dict | None]:
    """Cycles' ladder: ``rung(samples)`` for each of :data:`LADDER`, then :data:`EXTRA_RUNGS` while no rung
    has an error (relative RMSE) no larger than Volray's ``error`` and the bound from the last rung's time is
    under :data:`SPEEDUP_TARGET`; returns the rungs and the first that reached Volray's error (or None)."""
    def reached(step: dict) -> bool:
        return step["relative_rmse"] is not None and error is not None and step["relative_rmse"] <= error

    ladder = []
    for samples in LADDER + EXTRA_RUNGS:
        if samples in EXTRA_RUNGS and (any(reached(step) for step in ladder)
                                       or ladder[-1]["seconds"] / volray_s >= SPEEDUP_TARGET):
            break
        ladder.append(rung(samples))
    return ladder, next((step for step in ladder if reached(step)), None)


def run_scene(name: str, out: Path, work: Path) -> dict:
    bpy = start_blender()
    scene = bpy.context.scene
    build = SCENES[name]
    # Volray first (its time does not depend on the order): its error decides how far Cycles' ladder goes
    if name == "quick_smoke":  # Volray's side is the domain itself, Cycles' the cache's grids as a volume
        build(bpy, scene, work, "volray")
        _common(scene)
        v, tv, first, engine_s = volray(bpy, scene, work / f"{name}_v")
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        build(bpy, scene, work, "cycles")
    else:
        build(bpy, scene, work)
    _common(scene)
    if name != "quick_smoke":
        v, tv, first, engine_s = volray(bpy, scene, work / f"{name}_v")
    seeds, times = [], []
    while len(seeds) < MAX_SEEDS:
        image, seconds = cycles(bpy, scene, work / f"{name}_c{len(seeds)}", SAMPLES, len(seeds) + 1)
        seeds.append(image)
        times.append(seconds)
        if len(seeds) >= 2 and _noise(seeds)[1] < NOISE_GOAL:
            break
    reference = np.mean(np.stack(seeds), axis=0)
    one, of_mean = _noise(seeds)
    error = _metrics(v, reference)

    def rung(samples: int) -> dict:
        image, seconds = cycles(bpy, scene, work / f"{name}_l{samples}", samples, 100 + samples)
        return {"samples": samples, "seconds": seconds, **_metrics(image, reference)}

    ladder, needed = climb(rung, error["relative_rmse"], tv)
    _pictures(out, name, reference, v)
    return {"scene": name, "size": list(SIZE), "cycles_samples": SAMPLES, "cycles_seeds": len(seeds),
            "cycles_s": times, "volray_s": tv, "volray_first_s": first, "volray_engine_s": engine_s, "speedup": statistics.mean(times) / tv,
            "volray_error": error, "cycles_noise": {"one_seed": one, "reference": of_mean},
            "cycles_ladder": ladder, "cycles_to_volray_error": needed,
            # Cycles' time to an error no larger than Volray's; a bound (its last rung's time) when no rung got there
            "speedup_at_volray_error": (needed["seconds"] if needed else ladder[-1]["seconds"]) / tv,
            "speedup_at_volray_error_is_bound": needed is None}


def _pictures(out: Path, name: str, cycles_image: np.ndarray, volray_image: np.ndarray) -> None:
    from addon.core.measure.images import write_png

    def rgba(im):
        return np.concatenate([im[..., :3], np.ones(im.shape[:2] + (1,), np.float32)], axis=2)

    write_png(out / f"match_{name}_cycles.png", rgba(cycles_image))
    write_png(out / f"match_{name}_volray.png", rgba(volray_image))
    write_png(out / f"match_{name}_diff.png", rgba(np.abs(volray_image - cycles_image) * 4.0))


def _engine(row: dict) -> str:
    """The engine's own seconds (its ``render`` call), when the row measured them."""
    return f"{row['volray_engine_s']:.3f}" if row.get("volray_engine_s") is not None else "not measured"


def _dates(rows: list[dict], host: dict) -> str:
    """When the rows were measured: one date, or the first and the last (a run with ``--only`` keeps the rest)."""
    dates = sorted({r.get("measured", host.get("date")) for r in rows})
    return dates[0] if len(dates) == 1 else f"{dates[0]} to {dates[-1]} (per scene in the JSON)"


def report(rows: list[dict], host: dict) -> str:
    lines = ["# Volray against Cycles: the material model on the same scenes", "",
             (f"- Machine: {host.get('cpu')}, {host.get('cores')} logical cores; measured {_dates(rows, host)}; no GPU: "
             "Volray on its CPU OpenCL device, Cycles on the CPU"),
             (f"- Images {SIZE[0]}x{SIZE[1]}; Cycles {SAMPLES} samples per pixel per seed, seeds added until the mean "
             f"image's noise is under {NOISE_GOAL:.0%} (at most {MAX_SEEDS}), Volume Bounces 0, clamps 0, filter "
             "0.01 px, no denoising or adaptive sampling, volume precision Full, clipping 0, linear EXR (Standard "
             "view transform); Volray F12, AUTO, step 0.25 voxel, ERT 0.999"),
             ("- Volray's error against the mean of Cycles' seeds: relative RMSE (RMSE over the mean of Cycles' image, "
             "linear RGB; it includes the reference's own noise, so the last column estimates the model's own error "
             "as the root of the difference of their squares) and the mean luminance error. Cycles' noise: of one "
             "seed's image, and of the mean the errors are taken against, from the spread among the seeds. Targets: "
             "luminance within 2% and relative RMSE at most 3%, judged where the reference's noise is under 1%"),
             ("- Times are wall seconds of `bpy.ops.render.render` (Volray: the median of 3 renders after the first, "
             "whose time is in brackets; *Volray's engine s* is the part spent in its engine's `render`, the rest is "
             "Blender's frame setup, large for the Quick Smoke domain, whose Fluid modifier Blender evaluates every "
             "frame); the same-error speedup is Cycles' time at the fewest samples (4 to 1024, and 4096 where 1024 "
             f"reach neither Volray's error nor a bound of x{SPEEDUP_TARGET:.0f}) whose error is no larger than "
             "Volray's, or a bound (>) from its last rung's time when none reaches it"),
             "", ("| scene | Volray rel. RMSE | Volray luminance | Cycles noise: one seed, reference (seeds) | Cycles s "
             "per seed | Volray s (first) | Volray's engine s | speedup | Cycles samples to Volray's error | speedup at that error | "
             "targets | Volray's error less the reference's noise |"), "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
    for r in rows:
        e, n = r["volray_error"], r["cycles_noise"]
        needed = r["cycles_to_volray_error"]
        last = r["cycles_ladder"][-1]["samples"] if r["cycles_ladder"] else LADDER[-1]
        judge = n["reference"] < NOISE_GOAL
        met = abs(e["luminance_error"]) <= 0.02 and e["relative_rmse"] <= 0.03
        verdict = ("met" if met else "missed") if judge else (
            f"luminance {'met' if abs(e['luminance_error']) <= 0.02 else 'missed'}; RMSE not judged (the reference's "
            f"noise is {n['reference']:.1%})")
        lines.append(
            f"| {r['scene']} | {e['relative_rmse']:.2%} | {e['luminance_error']:+.2%} | {n['one_seed']:.2%}, "
            f"{n['reference']:.2%} ({r['cycles_seeds']}) | {statistics.mean(r['cycles_s']):.1f} | "
            f"{r['volray_s']:.3f} ({r['volray_first_s']:.2f}) | {_engine(r)} | x{r['speedup']:.0f} | "
            f"{needed['samples'] if needed else '> ' + str(last)} | "
            f"{'>' if r['speedup_at_volray_error_is_bound'] else ''}x{r['speedup_at_volray_error']:.0f} | {verdict} | "
            f"{math.sqrt(max(0.0, e['relative_rmse'] ** 2 - n['reference'] ** 2)):.2%} |")
    lines += ["", "Pictures (Cycles' reference, Volray, |difference| x 4; sRGB):", ""]
    for r in rows:
        s = r["scene"]
        lines.append(f"{s}: ![Cycles](match_{s}_cycles.png) ![Volray](match_{s}_volray.png) "
                     f"![difference](match_{s}_diff.png)")
    lines += ["", ("What the model leaves out, and where it would show: multiple scattering (Cycles renders with "
              "Volume Bounces 0 here, as the model does; Blender's default for volumes is 0 too); the world's light is "
              "an ambient term occluded along 14 directions without the phase function (exact for isotropic "
              "scattering); the volumes' glow is gathered isotropically along the same directions; area lights are "
              "points; shadow volumes have 64 points along a box's longest edge, so a shadow's edge is a few voxels "
              "soft. The Quick Smoke scene's Cycles side is its cache's grids as a volume object (Mantaflow does not "
              "run in the bpy wheel), with the temperature Cycles gives a domain."), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="match-cycles", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/results")
    parser.add_argument("--only", default=None, help="comma-separated scene names")
    parser.add_argument("--report", action="store_true", help="only write cycles-match.md again from its JSON")
    args = parser.parse_args(argv)
    from .machine import machine

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.report:
        data = json.loads((out / "cycles-match.json").read_text(encoding="utf-8"))
        (out / "cycles-match.md").write_text(report(data["rows"], data["host"]), encoding="utf-8")
        return 0
    names = args.only.split(",") if args.only else list(SCENES)
    rows = []
    for name in names:
        t0 = time.perf_counter()
        row = run_scene(name, out, scratch(f"volray-match-{name}-"))
        rows.append(row)
        e = row["volray_error"]
        print(f"match-cycles: {name}: rel. RMSE {e['relative_rmse']:.2%}, luminance {e['luminance_error']:+.2%}, "
              f"reference noise {row['cycles_noise']['reference']:.2%} ({row['cycles_seeds']} seeds), "
              f"x{row['speedup']:.0f}, same error x{row['speedup_at_volray_error']:.0f} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    host = machine()
    for row in rows:
        row["measured"] = host["date"]
    earlier = out / "cycles-match.json"
    if args.only and earlier.exists():  # the other scenes' rows as measured before (each row has its date)
        before = json.loads(earlier.read_text(encoding="utf-8"))
        kept = {r["scene"]: {"measured": before["host"]["date"], **r} for r in before["rows"]}
        kept.update({r["scene"]: r for r in rows})
        rows = [kept[name] for name in SCENES if name in kept]
    (out / "cycles-match.json").write_text(json.dumps({"host": host, "rows": rows}, indent=2), encoding="utf-8")
    (out / "cycles-match.md").write_text(report(rows, host), encoding="utf-8")
    print(f"match-cycles: wrote {out / 'cycles-match.md'}")
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # No interpreter teardown: once the Quick Smoke scene has evaluated a Fluid modifier, Mantaflow's own
    # teardown aborts the bpy wheel's process ("can't clean grid cache"), after everything is written.
    os._exit(code)
