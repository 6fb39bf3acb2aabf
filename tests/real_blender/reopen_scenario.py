"""Background scenario for a real Blender: the file ``workflow_scenario.py`` saved, opened in a new process.

Run as ``blender -b OUT/workflow.blend --python reopen_scenario.py -- OUT``.  The objects, the
results table and the settings must have come back with the file, and the active volume must
render again from its VDB (the same FAST image as before saving).  Writes ``OUT/reopen.json`` and
``OUT/fast_reopened.npy``.
"""

import importlib
import json
import sys
import traceback
from pathlib import Path

import bpy
import numpy as np

OUT = Path(sys.argv[sys.argv.index("--") + 1])
REPORT = {"errors": []}


def pixels_of(image_name: str) -> np.ndarray:
    img = bpy.data.images[image_name]
    pixels = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(pixels)
    return pixels.reshape(img.size[1], img.size[0], 4)


try:
    scene = bpy.context.scene
    saved = json.loads((OUT / "workflow.json").read_text())["saved"]
    REPORT["objects"] = sorted(o.name for o in bpy.data.objects)
    REPORT["runs"] = len(scene.volray_results.runs)
    REPORT["settings"] = {"width": scene.volray.width, "height": scene.volray.height}
    obj = bpy.data.objects[saved["active"]]
    for other in bpy.data.objects:
        other.select_set(other is obj)
    bpy.context.view_layer.objects.active = obj
    package = next(n for n in sys.modules if n.endswith(".addon.blender.engine")).rsplit(".addon.", 1)[0]
    voxels = importlib.import_module(f"{package}.addon.blender.volume_objects").voxels_of(obj)
    REPORT["voxels"] = {"shape": list(voxels.shape_xyz[::-1]), "layout": voxels.layout}
    for variant in ("bvr", "ert", "ess", "tvs", "rbdv", "fast"):
        setattr(scene.volray, f"use_{variant}", variant == "fast")
    assert bpy.ops.volray.render() == {"FINISHED"}
    run = next(r for r in scene.volray_results.runs if r.volume == obj.name and r.variant == "FAST")
    np.save(OUT / "fast_reopened.npy", pixels_of(run.image))
except Exception:  # noqa: BLE001 - the test reads the traceback
    REPORT["errors"].append(traceback.format_exc())
(OUT / "reopen.json").write_text(json.dumps(REPORT, indent=2), encoding="utf-8")
print("reopen scenario:", "failed" if REPORT["errors"] else "done")
