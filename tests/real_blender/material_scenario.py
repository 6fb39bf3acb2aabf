"""GUI scenario for a real Blender under Xvfb: a smoke VDB with its material, rendered by Cycles and by Volray.

Run as ``blender --python material_scenario.py -- OUT VDB``; driven by ``bpy.app.timers`` and by files
in OUT, like ``viewport_scenario.py``, so ``material_gui.sh`` grabs the X screen between the steps:

1. what an artist does without Volray: Blender's own *Import > OpenVDB* of VDB, a Principled Volume
   material reading its ``density``, a sun, a World with a Background colour, a camera; Volume
   Bounces 0 (single scattering, what Volray computes), the Standard view transform.  F12 with
   Cycles (``OUT/cycles.exr``, ``.png``), then with Volray (``OUT/volray.exr``, ``.png``); each
   render's time goes to ``OUT/log.txt``;
2. the screen as the artist sees it: the 3D View split in two, Cycles' F12 in an Image Editor (Blender
   puts the new area on the left) beside Volray's Rendered viewport through the camera, the Properties
   editor on the material (its Volume panel, which Volray shares with EEVEE); ``OUT/regions.json`` (where both are) and ``OUT/step1``.  The shell grabs ``shot`` and
   writes ``go1``;
3. quit.
"""

import json
import math
import sys
import time
from pathlib import Path

import bpy
from mathutils import Vector

ARGS = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
OUT = Path(ARGS[0] if ARGS else "/tmp/volray-material")
VDB = ARGS[1] if len(ARGS) > 1 else ""
OUT.mkdir(parents=True, exist_ok=True)
#: The F12 size (the camera's aspect is the screen halves'); Cycles' samples, enough for its noise
#: to be a few percent here.
SIZE = (320, 240)
CYCLES_SAMPLES = 128


sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender runs this file as a script
from scenario_log import ScenarioLog, screen_box

SCENARIO = ScenarioLog(OUT)
log, fail = SCENARIO.log, SCENARIO.fail


def areas(kind: str):
    window = bpy.context.window_manager.windows[0]
    return window, sorted((a for a in window.screen.areas if a.type == kind), key=lambda a: a.x)


def window_region(area):
    return next(r for r in area.regions if r.type == "WINDOW")


def box(area, window) -> dict:
    """An area's main region on the X screen."""
    return screen_box(window_region(area), window)


def build_scene():
    """The artist's scene, with Blender's own importer and a node-tree material."""
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    window, (area,) = areas("VIEW_3D")
    with bpy.context.temp_override(window=window, area=area, region=window_region(area)):
        bpy.ops.object.volume_import(filepath=VDB, files=[{"name": Path(VDB).name}], directory=str(Path(VDB).parent))
    smoke = bpy.context.active_object
    material = bpy.data.materials.new("Smoke")
    material.use_nodes = True
    nodes, links = material.node_tree.nodes, material.node_tree.links
    nodes.clear()
    principled = nodes.new("ShaderNodeVolumePrincipled")
    principled.inputs["Color"].default_value = (0.9, 0.85, 0.8, 1.0)
    principled.inputs["Density"].default_value = 2.0
    principled.inputs["Anisotropy"].default_value = 0.3
    output = nodes.new("ShaderNodeOutputMaterial")
    links.new(principled.outputs["Volume"], output.inputs["Volume"])
    smoke.data.materials.append(material)

    scene = bpy.context.scene
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 4.0
    sun.rotation_euler = (math.radians(50.0), 0.0, math.radians(30.0))
    scene.collection.objects.link(sun)
    scene.world = bpy.data.worlds.new("World")
    scene.world.use_nodes = True
    background = scene.world.node_tree.nodes["Background"]
    background.inputs["Color"].default_value = (0.12, 0.15, 0.2, 1.0)
    background.inputs["Strength"].default_value = 1.0

    bpy.context.view_layer.update()
    corners = [smoke.matrix_world @ Vector(c) for c in smoke.bound_box]
    centre = sum(corners, Vector()) / 8
    radius = max((c - centre).length for c in corners)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    direction = Vector((1.0, -1.4, 0.35)).normalized()
    camera.location = centre + direction * radius / math.tan(camera.data.angle / 2) * 1.05
    camera.rotation_euler = (centre - camera.location).to_track_quat("-Z", "Y").to_euler()
    scene.render.resolution_x, scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.cycles.samples = CYCLES_SAMPLES
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.volume_bounces = 0
    scene.cycles.device = "CPU"
    return smoke


def f12(engine: str, name: str) -> float:
    scene = bpy.context.scene
    scene.render.engine = engine
    start = time.perf_counter()
    bpy.ops.render.render()
    seconds = time.perf_counter() - start
    result = bpy.data.images["Render Result"]
    for fmt, ext in (("OPEN_EXR", "exr"), ("PNG", "png")):
        scene.render.image_settings.file_format = fmt
        result.save_render(filepath=str(OUT / f"{name}.{ext}"))
    log(f"F12 {engine}: {seconds:.2f} s")
    return seconds


def step1():
    try:
        smoke = build_scene()
        smoke.data.grids.load()  # Blender reads a volume's grid list lazily
        log(f"imported {VDB} with Blender's importer: {smoke.name}, grids "
            f"{[g.name for g in smoke.data.grids]}, material {smoke.active_material.name}")
        f12("CYCLES", "cycles")
        f12("VOLRAY", "volray")
        cycles = bpy.data.images.load(str(OUT / "cycles.png"))
        cycles.name = "Cycles F12"

        window, (view,) = areas("VIEW_3D")
        with bpy.context.temp_override(window=window, area=view, region=window_region(view)):
            bpy.ops.screen.area_split(direction="VERTICAL", factor=0.5)
        window, (left, right) = areas("VIEW_3D")
        right.type = "IMAGE_EDITOR"
        right.spaces.active.image = cycles
        right.spaces.active.show_region_ui = False
        space = left.spaces.active
        space.shading.type = "RENDERED"
        space.overlay.show_overlays = False
        space.show_region_toolbar = space.show_region_ui = False
        space.region_3d.view_perspective = "CAMERA"
        with bpy.context.temp_override(window=window, area=left, region=window_region(left)):
            bpy.ops.view3d.view_center_camera()
        bpy.context.view_layer.objects.active = smoke
        for other in window.screen.areas:
            if other.type == "PROPERTIES":
                other.spaces.active.context = "MATERIAL"
        log(f"engine {bpy.context.scene.render.engine}, viewport {space.shading.type}, image editor showing "
            f"{right.spaces.active.image.name}")
        bpy.app.timers.register(step1_regions, first_interval=0.5)
    except Exception as exc:  # noqa: BLE001 - the shell waits for step files: say what failed instead
        fail("step1", exc)


def step1_regions():
    try:
        window, (image_editor,) = areas("IMAGE_EDITOR")
        with bpy.context.temp_override(window=window, area=image_editor, region=window_region(image_editor)):
            bpy.ops.image.view_all(fit_view=True)
        window, (view,) = areas("VIEW_3D")
        (OUT / "regions.json").write_text(json.dumps({"viewport": box(view, window),
                                                      "image": box(image_editor, window)}))
        (OUT / "step1").write_text("1")
    except Exception as exc:  # noqa: BLE001
        fail("step1", exc)
    bpy.app.timers.register(step2, first_interval=0.5)


def step2():
    if not (OUT / "go1").exists():
        return 0.25
    log("quitting")
    bpy.ops.wm.quit_blender()
    return None


bpy.app.timers.register(step1, first_interval=2.0)
