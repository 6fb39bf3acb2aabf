"""Background scenario for a real Blender: a scene with the Volray engine, saved for ``blender -b -f / -a``.

Run as ``blender -b --python engine_scenario.py -- OUT VOLUME``: imports VOLUME with Volray, adds a
camera that circles it over frames 1..3, makes Volray the render engine (PNG output at 160x120,
film transparent off, a grey world), and saves ``OUT/scene.blend``.  The test then renders it
through the binary's own command line: ``blender -b OUT/scene.blend -f 1`` and ``-a``.
"""

import math
import sys
from pathlib import Path

import bpy
from mathutils import Vector

ARGS = sys.argv[sys.argv.index("--") + 1:]
OUT, VOLUME = Path(ARGS[0]), ARGS[1]
OUT.mkdir(parents=True, exist_ok=True)

bpy.ops.wm.read_homefile(use_empty=True)
assert bpy.ops.volray.import_volume(filepath=VOLUME) == {"FINISHED"}
obj = bpy.context.active_object
scene = bpy.context.scene
center = obj.matrix_world @ Vector(sum(c[a] for c in obj.bound_box) / 8 for a in range(3))
radius = max(obj.dimensions) * 1.6
cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
scene.collection.objects.link(cam)
scene.camera = cam
cam.rotation_mode = "QUATERNION"
for frame, angle in ((1, 20.0), (2, 60.0), (3, 100.0)):
    a = math.radians(angle)
    cam.location = center + Vector((radius * math.cos(a), radius * math.sin(a), 0.5 * radius))
    cam.rotation_quaternion = (center - cam.location).to_track_quat("-Z", "Y")
    cam.keyframe_insert("location", frame=frame)
    cam.keyframe_insert("rotation_quaternion", frame=frame)
scene.frame_start, scene.frame_end = 1, 3
scene.render.engine = "VOLRAY"
scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 160, 120, 100
scene.render.film_transparent = False
scene.world = bpy.data.worlds.new("World")
scene.world.color = (0.05, 0.05, 0.05)
scene.render.image_settings.file_format = "PNG"
scene.render.filepath = str(OUT / "frame_")
bpy.ops.wm.save_as_mainfile(filepath=str(OUT / "scene.blend"))
print("engine scenario: saved", OUT / "scene.blend")

# Volray's own render of frame 1 through the scene camera (the panel's path), over the world's colour:
# what F12 of the saved file, in a new process, must reproduce.
import importlib

import numpy as np

package = next(name for name in sys.modules if name.endswith(".addon.blender.engine"))
base = package.rsplit(".addon.", 1)[0]
bridge = importlib.import_module(f"{base}.addon.blender.camera_bridge")
objects = importlib.import_module(f"{base}.addon.blender.volume_objects")
ramp = importlib.import_module(f"{base}.addon.blender.transfer_ramp")
frames = importlib.import_module(f"{base}.addon.blender.frame")
pool = importlib.import_module(f"{base}.addon.core.render.pool")
scene.frame_set(1)
voxels = objects.voxels_of(obj)
tf = ramp.resolve_transfer(ramp.object_transfer(obj, scene.volray), voxels)
settings = frames.engine_settings(scene.volray, 160, 120)
camera = bridge.from_blender_camera(scene.camera, obj, 160, 120)
image = pool.parallel_renderer(None)[0].render(voxels, tf, camera, settings, scene.volray.engine_variant).image
image[..., :3] += (1.0 - image[..., 3:4]) * np.array(scene.world.color[:3], np.float32)
image[..., 3] = 1.0
np.save(OUT / "own_0001.npy", image)
print("engine scenario: own render", tf.name, float(image[..., 3].mean()))
