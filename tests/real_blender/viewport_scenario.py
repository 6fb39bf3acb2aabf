"""GUI scenario for a real Blender under Xvfb: the Volray engine in the viewport's Rendered mode.

Run as ``blender --python viewport_scenario.py -- OUT VOLUME``.  Steps are driven by
``bpy.app.timers`` (the window must exist first) and by files in OUT, so the shell that runs
it grabs the X screen between them (``tests/real_blender/run.sh``):

1. import VOLUME with Volray, make Volray the render engine, frame it, switch the 3D View to
   Rendered shading, open the sidebar's Volray tab; write ``OUT/step1``;
2. once ``OUT/go1`` exists: orbit the view by 60 degrees and zoom out; write ``OUT/step2``;
3. once ``OUT/go2`` exists: quit.

``OUT/log.txt`` records what happened (the viewport engine's frames included).
"""

import math
import sys
import time
from pathlib import Path

import bpy

ARGS = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
OUT = Path(ARGS[0] if ARGS else "/tmp/volray-gui")
VOLUME = ARGS[1] if len(ARGS) > 1 else ""
OUT.mkdir(parents=True, exist_ok=True)
LOG = OUT / "log.txt"


def log(text: str) -> None:
    with LOG.open("a", encoding="utf-8") as fh:
        fh.write(f"{time.strftime('%H:%M:%S')} {text}\n")


def view3d():
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                region = next(r for r in area.regions if r.type == "WINDOW")
                return window, area, region
    raise RuntimeError("no 3D View")


def step1():
    try:
        window, area, region = view3d()
        for obj in list(bpy.data.objects):  # the default cube, camera and light: Volray renders volumes only
            bpy.data.objects.remove(obj)
        with bpy.context.temp_override(window=window, area=area, region=region):
            result = bpy.ops.volray.import_volume(filepath=VOLUME)
            log(f"import {VOLUME}: {result}")
            obj = bpy.context.active_object
            obj.select_set(True)
            bpy.ops.view3d.view_selected()
        scene = bpy.context.scene
        scene.render.engine = "VOLRAY"
        for other in window.screen.areas:  # the Properties editor on the Render tab: Volray's panels
            if other.type == "PROPERTIES":
                other.spaces.active.context = "RENDER"
        space = area.spaces.active
        space.shading.type = "RENDERED"
        space.show_region_ui = True
        space.overlay.show_floor = False
        space.overlay.show_axis_x = space.overlay.show_axis_y = False
        log(f"engine {scene.render.engine}, shading {space.shading.type}, region {region.width}x{region.height}")
        # where the viewport's pixels are on the X screen (window coordinates are y up)
        import json

        (OUT / "region.json").write_text(json.dumps({"x": region.x, "y": region.y, "width": region.width,
                                                     "height": region.height, "window_height": window.height}))
        (OUT / "step1").write_text("1")
    except Exception as exc:  # noqa: BLE001 - the shell waits for step files: say what failed instead
        log(f"step1 failed: {exc!r}")
        (OUT / "failed").write_text(repr(exc))
    bpy.app.timers.register(step2, first_interval=0.5)


def step2():
    if not (OUT / "go1").exists():
        return 0.25
    try:
        _window, area, _region = view3d()
        r3d = area.spaces.active.region_3d
        from mathutils import Quaternion

        r3d.view_rotation = Quaternion((0.0, 0.0, 1.0), math.radians(60.0)) @ r3d.view_rotation
        r3d.view_distance *= 1.4
        area.tag_redraw()
        log("view orbited by 60 degrees and zoomed out")
        (OUT / "step2").write_text("1")
    except Exception as exc:  # noqa: BLE001 - said in the log, the shell stops waiting
        log(f"step2 failed: {exc!r}")
        (OUT / "failed").write_text(repr(exc))
    bpy.app.timers.register(step3, first_interval=0.5)
    return None


def step3():
    if not (OUT / "go2").exists():
        return 0.25
    log("quitting")
    bpy.ops.wm.quit_blender()
    return None


bpy.app.timers.register(step1, first_interval=2.0)
