"""GUI scenario for a real Blender under Xvfb: the Volray sidebar, the Rendered viewport, the results table.

Run as ``blender --python viewport_scenario.py -- OUT VOLUME``.  Steps are driven by
``bpy.app.timers`` (the window must exist first) and by files in OUT, so the shell that runs it
(``gui.sh``) clicks and grabs the X screen between them:

1. import VOLUME with Volray, make Volray the render engine, frame it, switch the 3D View to
   Rendered shading and open its sidebar; write ``OUT/region1.json`` (where the viewport and the
   sidebar are) and ``OUT/step1``.  The shell clicks the sidebar's tabs until the Volray one is
   open (``region.active_panel_category`` is read-only in 4.3: only a click opens a tab), grabs
   ``shot1`` and writes ``go1``;
2. orbit the view by 60 degrees and zoom out; ``step2``; the shell grabs ``shot2`` (``go2``);
3. render four variants and benchmark them (the panel's buttons, synchronously), turn the 3D View
   into an Image Editor showing the FAST image with its sidebar; ``region3.json`` and ``step3``;
   the shell opens the sidebar's Volray tab (the results table), grabs ``shot3`` (``go3``);
4. quit.

``OUT/log.txt`` records what happened; ``OUT/category`` is the open sidebar tab of the area
being clicked, kept current by a timer so the shell knows when a click found the tab.
"""

import json
import math
import sys
from pathlib import Path

import bpy

ARGS = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
OUT = Path(ARGS[0] if ARGS else "/tmp/volray-gui")
VOLUME = ARGS[1] if len(ARGS) > 1 else ""
OUT.mkdir(parents=True, exist_ok=True)
#: The area whose sidebar tab the watcher reports (the 3D View, then the same area as Image Editor).
WATCHED = {"type": "VIEW_3D"}


sys.path.insert(0, str(Path(__file__).resolve().parent))  # Blender runs this file as a script
from scenario_log import ScenarioLog, screen_box

SCENARIO = ScenarioLog(OUT)
log, fail = SCENARIO.log, SCENARIO.fail


def main_area(kind: str):
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == kind:
                return window, area, next(r for r in area.regions if r.type == "WINDOW")
    raise RuntimeError(f"no {kind} area")


def write_regions(name: str, kind: str) -> None:
    window, area, main = main_area(kind)
    sidebar = next(r for r in area.regions if r.type == "UI")
    (OUT / name).write_text(json.dumps({"main": screen_box(main, window), "sidebar": screen_box(sidebar, window),
                                        "window": [window.width, window.height]}))


def watch():
    """Keep ``OUT/category`` equal to the watched area's open sidebar tab."""
    try:
        _window, area, _main = main_area(WATCHED["type"])
        sidebar = next(r for r in area.regions if r.type == "UI")
        category = sidebar.active_panel_category
        path = OUT / "category"
        if not path.exists() or path.read_text() != category:
            path.write_text(category)
    except Exception:  # noqa: BLE001 - the area is being changed: try again on the next tick
        return 0.1
    return 0.1


def step1():
    try:
        window, area, region = main_area("VIEW_3D")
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
        write_regions("region1.json", "VIEW_3D")
        (OUT / "step1").write_text("1")
    except Exception as exc:  # noqa: BLE001 - the shell waits for step files: say what failed instead
        fail("step1", exc)
    bpy.app.timers.register(step2, first_interval=0.5)


def step2():
    if not (OUT / "go1").exists():
        return 0.25
    try:
        _window, area, _region = main_area("VIEW_3D")
        log(f"3D View sidebar tab: {next(r for r in area.regions if r.type == 'UI').active_panel_category}")
        r3d = area.spaces.active.region_3d
        from mathutils import Quaternion

        r3d.view_rotation = Quaternion((0.0, 0.0, 1.0), math.radians(60.0)) @ r3d.view_rotation
        r3d.view_distance *= 1.4
        area.tag_redraw()
        log("view orbited by 60 degrees and zoomed out")
        (OUT / "step2").write_text("1")
    except Exception as exc:  # noqa: BLE001 - said in the log, the shell stops waiting
        fail("step2", exc)
    bpy.app.timers.register(step3, first_interval=0.5)
    return None


def step3():
    if not (OUT / "go2").exists():
        return 0.25
    try:
        window, area, region = main_area("VIEW_3D")
        props = bpy.context.scene.volray
        props.width, props.height, props.repeats = 480, 360, 1
        props.use_tvs = props.use_rbdv = True  # with BVR and FAST, on by default
        with bpy.context.temp_override(window=window, area=area, region=region):
            assert bpy.ops.volray.evic() == {"FINISHED"}
            assert bpy.ops.volray.benchmark("EXEC_DEFAULT") == {"FINISHED"}
        table = bpy.context.scene.volray_results
        log(f"benchmark: {len(table.runs)} rows: " + ", ".join(f"{r.variant} x{r.speedup:.1f}" for r in table.runs))
        fast = next(r for r in table.runs if r.variant == "FAST")
        table.active = list(table.runs).index(fast)
        area.type = "IMAGE_EDITOR"
        space = area.spaces.active
        space.image = bpy.data.images[fast.image]
        space.show_region_ui = True
        WATCHED["type"] = "IMAGE_EDITOR"
        (OUT / "category").unlink(missing_ok=True)
        bpy.app.timers.register(step3_regions, first_interval=0.5)  # the new area's regions exist after a redraw
    except Exception as exc:  # noqa: BLE001
        fail("step3", exc)
    return None


def step3_regions():
    try:
        _window, area, _region = main_area("IMAGE_EDITOR")
        with bpy.context.temp_override(area=area, region=next(r for r in area.regions if r.type == "WINDOW")):
            bpy.ops.image.view_all(fit_view=True)
        write_regions("region3.json", "IMAGE_EDITOR")
        log(f"Image Editor showing {area.spaces.active.image.name}")
        (OUT / "step3").write_text("1")
    except Exception as exc:  # noqa: BLE001
        fail("step3", exc)
    bpy.app.timers.register(step4, first_interval=0.5)


def step4():
    if not (OUT / "go3").exists():
        return 0.25
    _window, area, _region = main_area("IMAGE_EDITOR")
    log(f"Image Editor sidebar tab: {next(r for r in area.regions if r.type == 'UI').active_panel_category}")
    log("quitting")
    bpy.ops.wm.quit_blender()
    return None


bpy.app.timers.register(step1, first_interval=2.0)
bpy.app.timers.register(watch, first_interval=1.0, persistent=True)
