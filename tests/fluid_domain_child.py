# ruff: noqa: I001  (bpy must be imported before addon_utils)
"""Child process of ``tests/test_blender_material.py``'s domain test: a smoke domain rendered from cache files.

Blender's Mantaflow does not run in the ``bpy`` wheel: once the depsgraph has evaluated a Fluid modifier,
the solver's teardown at exit aborts the process ("can't clean grid cache").  So the domain is built and
rendered here, the results printed as one JSON line, and the process ends with ``os._exit`` before any
teardown.  Run as ``python fluid_domain_child.py OUT_FOLDER``.
"""

import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="volray-fluid-user-")

import bpy  # first: it puts Blender's own modules (addon_utils) on the path
import addon_utils
import bmesh
import numpy as np

if hasattr(bpy.utils, "expose_bundled_modules"):  # Blender 4.4+: `import openvdb`; before, pyopenvdb
    bpy.utils.expose_bundled_modules()
out = Path(sys.argv[1])
repo = Path(tempfile.mkdtemp(prefix="volray-fluid-repo-"))
(repo / "volray").symlink_to(ROOT, target_is_directory=True)
bpy.context.preferences.extensions.repos.new(name="dev", module="dev", custom_directory=str(repo), source="USER")
addon_utils.enable("bl_ext.dev.volray", default_set=True)
mod_of = {name: __import__(f"bl_ext.dev.volray.addon.{name}", fromlist=["x"])
          for name in ("core.volumes.vdb_io", "blender.frame", "blender.engine")}

bpy.ops.wm.read_homefile(use_empty=True)
scene = bpy.context.scene
me = bpy.data.meshes.new("Domain")
bm = bmesh.new()
bmesh.ops.create_cube(bm, size=2.0)
bm.to_mesh(me)
domain = bpy.data.objects.new("Smoke Domain", me)
scene.collection.objects.link(domain)
domain.location = (0.5, -0.2, 1.0)
modifier = domain.modifiers.new("Fluid", "FLUID")
modifier.fluid_type = "DOMAIN"
settings = modifier.domain_settings
settings.resolution_max = 16
cache = out / "cache"
settings.cache_directory = str(cache)
# Mantaflow's layout: data/fluid_data_0001.vdb, every low-resolution grid, index space, uniform voxels
n = 16
z, y, x = np.mgrid[:n, :n, :n].astype(np.float32)
r = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 3) ** 2)
density = np.clip(1 - r / 6, 0, 1).astype(np.float32)
flame = np.clip(1 - r / 3, 0, 1).astype(np.float32)
heat = np.full_like(density, 2.0) * (density > 0)  # Mantaflow's heat, which renderers do not call temperature
(cache / "data").mkdir(parents=True)
mod_of["core.volumes.vdb_io"].write_grids(cache / "data" / "fluid_data_0001.vdb",
                                          {"density": density, "flame": flame, "temperature": heat,
                                           "color_r": density * 0.7, "color_g": density * 0.7,
                                           "color_b": density * 0.7}, voxel_size=2.0 / n, half=True)
mat = bpy.data.materials.new("Smoke Domain Material")
mat.use_nodes = True
tree = mat.node_tree
tree.nodes.clear()
output = tree.nodes.new("ShaderNodeOutputMaterial")
pv = tree.nodes.new("ShaderNodeVolumePrincipled")
tree.links.new(pv.outputs["Volume"], output.inputs["Volume"])
pv.inputs["Density"].default_value = 5.0
pv.inputs["Blackbody Intensity"].default_value = 1.0
domain.data.materials.append(mat)
cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
scene.collection.objects.link(cam)
scene.camera = cam
from mathutils import Vector

cam.location = (4.5, -4.2, 3.0)
cam.rotation_euler = (Vector((0.5, -0.2, 1.0)) - cam.location).to_track_quat("-Z", "Y").to_euler()
scene.render.engine = "VOLRAY"
scene.render.resolution_x, scene.render.resolution_y = 48, 36
sources, left_out = mod_of["blender.frame"].scene_sources(bpy.context.evaluated_depsgraph_get())
result = {"left_out": left_out, "sources": [{"model": s.model, "path": s.path, "grids": sorted(s.material.grids),
                                             "read": sorted(g for g, _ in s.grids), "placement": s.domain["placement"]} for s in sources]}
rendered, frame = mod_of["blender.engine"].render_image(bpy.context.evaluated_depsgraph_get(), 48, 36)
result["image_max"] = float(rendered.image[..., :3].max())
grids = frame.material_items[0].grids.grids
made = grids["temperature (from flame)"]
made = made.to_dense() if made.layout == "sparse" else made
read = mod_of["core.volumes.vdb_io"]  # the flame as the cache holds it (half floats), per voxel
cached = read.read_vdb(str(cache / "data" / "fluid_data_0001.vdb"), grid="flame")
cached_flame = np.asarray((cached.to_dense() if cached.layout == "sparse" else cached).data, np.float32)
expected = np.where(cached_flame > 0.01, 1.5 + cached_flame * 1.5, 0.0)
result["temperature_max_error"] = float(np.abs(np.asarray(made.data, np.float32) - expected).max()) \
    if made.data.shape == expected.shape else f"shape {made.data.shape} != {expected.shape}"
result["stack_grids"] = sorted(grids)
alpha = rendered.image[..., 3] > 0.01
rows, cols = np.nonzero(alpha)
result["covered"] = [int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max())] if len(rows) else None
scene.frame_set(2)
rendered2, frame2 = mod_of["blender.engine"].render_image(bpy.context.evaluated_depsgraph_get(), 48, 36)
result["frame2"] = {"rendered": rendered2 is not None, "left_out": frame2.left_out}
print("RESULT " + json.dumps(result), flush=True)
os._exit(0)  # no teardown: Mantaflow's would abort the process
