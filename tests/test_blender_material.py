"""The material model through Blender: the shading choice, the node tree's translation, lights and world,
F12 of a material-shaded volume, and Mantaflow domains rendered from cache files in Blender's layout.

Volumes come in through Blender's own *Import > OpenVDB* (``bpy.ops.object.volume_import``), as an
artist's fire VDB would; materials are built node by node as an artist builds them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.blender
W, H = 48, 36


def fire_file(modules, folder, n: int = 24, voxel: float = 0.1):
    """A fire VDB as other tools write one: density, flame and temperature grids (and a colour grid)."""
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32)
    r = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 2) ** 2)
    density = np.clip(1 - r / (0.4 * n), 0, 1).astype(np.float32)
    flame = np.clip(1 - r / (0.2 * n), 0, 1).astype(np.float32)
    colour = np.stack([np.full_like(density, 0.9), np.full_like(density, 0.5), np.full_like(density, 0.2)], -1)
    path = folder / "fire.vdb"
    modules("core.volumes.vdb_io").write_grids(path, {"density": density, "flame": flame,
                                                      "temperature": (flame * 1.6).astype(np.float32)},
                                               vectors={"color": colour * (density > 0)[..., None]},
                                               voxel_size=voxel)
    return path


def blender_import(bpy, path):
    bpy.ops.object.volume_import(filepath=str(path), directory=str(path.parent), files=[{"name": path.name}])
    return bpy.context.active_object


def principled(bpy, obj, **inputs):
    mat = bpy.data.materials.new("Fire")
    mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    node = tree.nodes.new("ShaderNodeVolumePrincipled")
    tree.links.new(node.outputs["Volume"], out.inputs["Volume"])
    for name, value in inputs.items():
        node.inputs[name].default_value = value
    obj.data.materials.append(mat)
    return mat, node


def camera_on(bpy, scene, target, distance: float = 6.0):
    from mathutils import Vector

    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.location = Vector(target) + Vector((distance, -distance, 0.6 * distance))
    cam.rotation_euler = (Vector(target) - cam.location).to_track_quat("-Z", "Y").to_euler()
    return cam


def f12(bpy, scene, tmp_path, name):
    scene.render.engine = "VOLRAY"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = W, H, 100
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.view_settings.view_transform = "Standard"
    scene.render.filepath = str(tmp_path / name)
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(tmp_path / f"{name}.exr"))
    pixels = np.array(img.pixels[:], np.float32).reshape(img.size[1], img.size[0], 4)[::-1]
    bpy.data.images.remove(img)
    return pixels


# ---------------------------------------------------------------- the shading choice
def test_the_model_follows_the_material_and_says_why(clean_scene, modules, tmp_path):
    import bpy

    shading = modules("blender.shading")
    obj = blender_import(bpy, fire_file(modules, tmp_path))
    model, reason = shading.shading_model(obj)
    assert model == "TRANSFER" and "no material" in reason
    mat, node = principled(bpy, obj, Density=5.0)
    model, reason = shading.shading_model(obj)
    assert model == "MATERIAL" and node.name in reason and reason.startswith("automatic")
    obj.volray.shading = "TRANSFER"
    assert shading.shading_model(obj) == ("TRANSFER", "chosen in the panel")
    obj.volray.shading = "AUTO"
    tree = mat.node_tree
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    tree.links.new(diffuse.outputs[0], tree.nodes["Material Output"].inputs["Volume"])
    model, reason = shading.shading_model(obj)
    assert model == "TRANSFER" and "not a volume shader" in reason


def test_the_object_data_panel_shows_the_model_and_the_translation(clean_scene, modules, tmp_path):
    import bpy
    from test_blender_panels import draw, labels

    obj = blender_import(bpy, fire_file(modules, tmp_path))
    bpy.context.view_layer.objects.active = obj
    mat, node = principled(bpy, obj, Density=5.0)
    noise = mat.node_tree.nodes.new("ShaderNodeTexNoise")
    mat.node_tree.links.new(noise.outputs["Fac"], node.inputs["Anisotropy"])
    log = draw("VOLRAY_PT_volume_transfer")
    texts = labels(log)
    assert ("prop", "shading") in log
    assert texts[0] == "Renders with its material"
    assert any("Grids: density" in t for t in texts)
    assert any(noise.name in t for t in texts), "the node it could not follow is named"
    obj.volray.shading = "TRANSFER"
    log = draw("VOLRAY_PT_volume_transfer")
    assert labels(log)[0] == "Renders with its transfer function" and ("prop", "transfer") in log


# ---------------------------------------------------------------- the node tree
def test_every_node_kind_translates_as_cycles_computes_it(clean_scene, modules, tmp_path):
    """Attribute -> Math -> Map Range -> ColorRamp into Principled Volume's Color, a Value into Density, an
    RGB into Absorption Color, Blackbody and Reroute, then Add and Mix with Scatter, Absorption, Emission:
    the translated coefficients, evaluated at sample values, are the formulas' numbers."""
    import bpy

    ex = modules("core.look.expressions")
    nodes_mod = modules("blender.material_nodes")
    obj = blender_import(bpy, fire_file(modules, tmp_path))
    mat, pv = principled(bpy, obj)
    tree = mat.node_tree
    attr = tree.nodes.new("ShaderNodeAttribute")
    attr.attribute_name = "flame"
    math_node = tree.nodes.new("ShaderNodeMath")
    math_node.operation = "POWER"
    math_node.inputs[1].default_value = 2.0
    tree.links.new(attr.outputs["Fac"], math_node.inputs[0])
    mr = tree.nodes.new("ShaderNodeMapRange")
    mr.inputs["From Min"].default_value, mr.inputs["From Max"].default_value = 0.0, 0.5
    tree.links.new(math_node.outputs[0], mr.inputs["Value"])
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.1, 0.2, 0.3, 1.0)
    ramp.color_ramp.elements[1].color = (1.0, 0.8, 0.6, 1.0)
    reroute = tree.nodes.new("NodeReroute")
    tree.links.new(mr.outputs[0], ramp.inputs["Fac"])
    tree.links.new(ramp.outputs["Color"], reroute.inputs[0])
    tree.links.new(reroute.outputs[0], pv.inputs["Color"])
    value = tree.nodes.new("ShaderNodeValue")
    value.outputs[0].default_value = 3.0
    tree.links.new(value.outputs[0], pv.inputs["Density"])
    rgb = tree.nodes.new("ShaderNodeRGB")
    rgb.outputs[0].default_value = (0.25, 0.5, 0.75, 1.0)
    tree.links.new(rgb.outputs[0], pv.inputs["Absorption Color"])
    bb = tree.nodes.new("ShaderNodeBlackbody")
    bb.inputs["Temperature"].default_value = 3000.0
    emit = tree.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 0.5
    tree.links.new(bb.outputs[0], emit.inputs["Color"])
    scatter = tree.nodes.new("ShaderNodeVolumeScatter")
    scatter.inputs["Density"].default_value = 0.4
    absorb = tree.nodes.new("ShaderNodeVolumeAbsorption")
    absorb.inputs["Density"].default_value = 0.2
    add = tree.nodes.new("ShaderNodeAddShader")
    mix = tree.nodes.new("ShaderNodeMixShader")
    mix.inputs["Fac"].default_value = 0.25
    tree.links.new(pv.outputs["Volume"], add.inputs[0])
    tree.links.new(emit.outputs[0], add.inputs[1])
    tree.links.new(scatter.outputs[0], mix.inputs[1])
    tree.links.new(absorb.outputs[0], mix.inputs[2])
    add2 = tree.nodes.new("ShaderNodeAddShader")
    tree.links.new(add.outputs[0], add2.inputs[0])
    tree.links.new(mix.outputs[0], add2.inputs[1])
    tree.links.new(add2.outputs[0], tree.nodes["Material Output"].inputs["Volume"])
    material = nodes_mod.translate(mat, {"density", "flame", "temperature", "color"})
    assert material.grids == {"density", "flame"} and material.notes == ()
    flame = np.array([0.0, 0.3, 0.6, 1.0])
    density = np.array([0.5, 1.0, 0.2, 0.0])
    grids = {"flame": flame, "density": density}
    got = {k: ex.evaluate(getattr(material, k), grids, flame.shape) for k in ("scatter", "absorb", "emission")}
    t = np.clip(np.clip(flame ** 2 / 0.5, 0, 1), 0, 1)
    colour = np.array([0.1, 0.2, 0.3]) + (np.array([1.0, 0.8, 0.6]) - np.array([0.1, 0.2, 0.3])) * t[:, None]
    rho = 3.0 * density
    scatter_pv = colour * rho[:, None]
    absorb_pv = np.maximum(1 - colour, 0) * np.maximum(1 - np.sqrt([0.25, 0.5, 0.75]), 0) * rho[:, None]
    from addon.core.look.blackbody import blackbody_rgb

    np.testing.assert_allclose(got["scatter"], scatter_pv + 0.75 * 0.4 * 0.8, rtol=1e-6)   # Scatter's grey 0.8
    np.testing.assert_allclose(got["absorb"], absorb_pv + 0.25 * (1 - 0.8) * 0.2, rtol=1e-6)
    np.testing.assert_allclose(got["emission"], np.broadcast_to(np.maximum(blackbody_rgb(3000.0), 0) * 0.5, (4, 3)),
                               rtol=1e-6)


def test_a_node_it_cannot_follow_is_named_with_what_was_used(clean_scene, modules, tmp_path):
    import bpy

    obj = blender_import(bpy, fire_file(modules, tmp_path))
    mat, pv = principled(bpy, obj, Density=2.0)
    noise = mat.node_tree.nodes.new("ShaderNodeTexNoise")
    mat.node_tree.links.new(noise.outputs["Fac"], pv.inputs["Density"])
    attr = mat.node_tree.nodes.new("ShaderNodeAttribute")
    attr.attribute_name = "smoke"
    mat.node_tree.links.new(attr.outputs["Fac"], pv.inputs["Emission Strength"])
    material = modules("blender.material_nodes").translate(mat, {"density", "flame"})
    notes = " | ".join(material.notes)
    assert noise.name in notes and "used the socket's own value" in notes
    assert "no grid 'smoke'" in notes and "read as 0" in notes
    assert not material.emits


# ---------------------------------------------------------------- lights and the world
def test_lights_and_world_in_cycles_units(clean_scene, modules):
    import bpy

    scene = clean_scene
    kinds = {}
    for kind, energy in (("SUN", 4.0), ("POINT", 500.0), ("SPOT", 800.0), ("AREA", 300.0)):
        data = bpy.data.lights.new(kind, kind)
        data.energy = energy
        data.color = (1.0, 0.5, 0.25)
        obj = bpy.data.objects.new(kind, data)
        obj.location = (1.0, 2.0, 3.0)
        obj.rotation_euler = (math.radians(90), 0.0, 0.0)  # -Z turns to +Y
        scene.collection.objects.link(obj)
        kinds[kind] = data
    kinds["SPOT"].spot_size, kinds["SPOT"].spot_blend = math.radians(50), 0.4
    scene.world = bpy.data.worlds.new("World")
    scene.world.use_nodes = True
    background = scene.world.node_tree.nodes["Background"]
    background.inputs["Color"].default_value = (0.1, 0.2, 0.4, 1.0)
    background.inputs["Strength"].default_value = 2.5
    lighting, _notes = modules("blender.lights").scene_lighting(bpy.context.evaluated_depsgraph_get())
    by = {light.kind: light for light in lighting.lights}
    assert set(by) == {"SUN", "POINT", "SPOT", "AREA"}
    for kind, light in by.items():
        energy = kinds[kind].energy
        np.testing.assert_allclose(light.strength, np.array([1.0, 0.5, 0.25]) * energy, rtol=1e-6)
        np.testing.assert_allclose(light.direction, (0.0, 1.0, 0.0), atol=1e-6)
    np.testing.assert_allclose(by["POINT"].position, (1.0, 2.0, 3.0), atol=1e-6)
    assert by["SPOT"].spot_size == pytest.approx(math.radians(50)) and by["SPOT"].spot_blend == pytest.approx(0.4)
    np.testing.assert_allclose(lighting.world.radiance, (0.25, 0.5, 1.0), rtol=1e-6)
    assert lighting.world.background and lighting.world.source.startswith("World node tree")
    point = by["POINT"].incoming(np.array([[1.0, 2.0 + 2.0, 3.0]]))[0][0]
    np.testing.assert_allclose(point, np.array([1.0, 0.5, 0.25]) * 500.0 / (4 * math.pi * 4.0), rtol=1e-9)
    scene.render.film_transparent = True
    lighting, _ = modules("blender.lights").scene_lighting(bpy.context.evaluated_depsgraph_get())
    assert not lighting.world.background and lighting.world.ambient


# ---------------------------------------------------------------- F12
def _fire_scene(bpy, modules, scene, tmp_path):
    obj = blender_import(bpy, fire_file(modules, tmp_path))
    principled(bpy, obj, Density=5.0, **{"Blackbody Intensity": 1.0, "Color": (0.8, 0.6, 0.5, 1.0)})
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = (0.6, 0.2, 0.8)
    scene.collection.objects.link(sun)
    camera_on(bpy, scene, (1.2, 1.2, 1.2))
    scene.world = bpy.data.worlds.new("World")
    scene.world.use_nodes = True
    scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.02, 0.02, 0.03, 1.0)
    return obj, sun


def test_f12_renders_the_material_lit_by_the_scene(clean_scene, modules, tmp_path):
    """F12 is the core's material render of what the Blender layer reads, over the world's Background:
    the same pixels; the sun's strength moves it; Film > Transparent leaves the world out."""
    import bpy

    scene = clean_scene
    obj, sun = _fire_scene(bpy, modules, scene, tmp_path)
    image = f12(bpy, scene, tmp_path, "fire")
    renderer = modules("core.render").parallel_renderer(None)[0]
    builds, uploads = renderer.shadow_builds, renderer.uploads
    camera = scene.camera
    camera.location.x += 0.5  # a new view: the voxels, the shadow volumes and the kernels are reused
    f12(bpy, scene, tmp_path, "moved")
    assert (renderer.shadow_builds, renderer.uploads) == (builds, uploads)
    camera.location.x -= 0.5
    frame_mod, engine = modules("blender.frame"), modules("blender.engine")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    rendered, frame = engine.render_image(depsgraph, W, H)
    assert [i.name for i in frame.material_items] == [obj.name] and not frame.items
    expected = frame_mod.to_result(rendered.image, None, np.array([0.02, 0.02, 0.03], np.float32),
                                   rendered.transmittance).reshape(H, W, 4)[::-1]
    np.testing.assert_allclose(image, expected, atol=1e-5)
    assert image[..., :3].max() > 0.05 and np.allclose(image[0, 0, :3], (0.02, 0.02, 0.03), atol=1e-4)
    sun.data.energy = 6.0
    brighter = f12(bpy, scene, tmp_path, "brighter")
    lit = (image[..., :3] - np.array([0.02, 0.02, 0.03])).sum()   # the volume's own light: scattered and emitted
    assert (brighter - image)[..., :3].sum() > 0.2 * lit > 0
    scene.render.film_transparent = True
    clear = f12(bpy, scene, tmp_path, "clear")
    assert clear[0, 0, 3] == 0.0 and clear[..., 3].max() > 0.5


def test_editing_the_materials_values_renders_without_compiling(clean_scene, modules, tmp_path):
    """Dragging Density or Color in the Properties editor edits values: F12 renders them with the kernels
    already built (a material's numbers are read from its table), the core's render of the edited material;
    a new link compiles."""
    import bpy

    scene = clean_scene
    obj, _sun = _fire_scene(bpy, modules, scene, tmp_path)
    first = f12(bpy, scene, tmp_path, "first")
    programs = modules("core.render").parallel_renderer(None)[0].programs
    builds = programs.builds
    tree = obj.data.materials[0].node_tree
    node = next(n for n in tree.nodes if n.type == "PRINCIPLED_VOLUME")
    node.inputs["Density"].default_value = 9.0
    node.inputs["Color"].default_value = (0.3, 0.6, 0.9, 1.0)
    edited = f12(bpy, scene, tmp_path, "edited")
    assert programs.builds == builds
    assert np.abs(edited - first)[..., :3].max() > 1e-2
    rendered, _frame = modules("blender.engine").render_image(bpy.context.evaluated_depsgraph_get(), W, H)
    expected = modules("blender.frame").to_result(rendered.image, None, np.array([0.02, 0.02, 0.03], np.float32),
                                                  rendered.transmittance).reshape(H, W, 4)[::-1]
    np.testing.assert_allclose(edited, expected, atol=1e-5)
    flame = tree.nodes.new("ShaderNodeAttribute")
    flame.attribute_name = "flame"
    tree.links.new(flame.outputs["Fac"], node.inputs["Emission Strength"])
    f12(bpy, scene, tmp_path, "linked")
    assert programs.builds > builds


def test_f12_renders_in_bands_with_progress_and_esc_keeps_what_was_rendered(clean_scene, modules, tmp_path,
                                                                            monkeypatch):
    """F12 renders in bands, progress rising to 1; Esc after the first band stops there: that band's
    rows are the full render's, the others stay the world's colour."""
    import bpy

    scene = clean_scene
    _fire_scene(bpy, modules, scene, tmp_path)
    engine, frame_mod = modules("blender.engine"), modules("blender.frame")
    monkeypatch.setattr(engine, "BAND_PIXELS", W * H // 4)  # four bands of this small image
    windows, progress = [], []
    real = frame_mod.render_frame

    def counted(*args, **kwargs):
        rendered = real(*args, **kwargs)
        windows.append(kwargs.get("window"))
        return rendered

    cls = engine.VolrayRenderEngine
    monkeypatch.setattr(frame_mod, "render_frame", counted)
    monkeypatch.setattr(cls, "_progress", lambda self, value: progress.append(value))
    whole = f12(bpy, scene, tmp_path, "whole")
    assert [w[3] for w in windows] == [9, 9, 9, 9]
    assert progress == sorted(progress) and progress[-1] == pytest.approx(1.0)
    windows.clear()
    monkeypatch.setattr(cls, "_stopped", lambda self: bool(windows))  # Esc once the first band is in
    stopped = f12(bpy, scene, tmp_path, "stopped")
    assert len(windows) == 1
    top = windows[0][1] + windows[0][3]  # the first band: the top rows
    np.testing.assert_allclose(stopped[:top], whole[:top], atol=1e-6)
    world = np.broadcast_to(np.array((0.02, 0.02, 0.03), np.float32), stopped[top:, :, :3].shape)
    np.testing.assert_allclose(stopped[top:, :, :3], world, atol=1e-6)
    assert not np.allclose(whole[top:, :, :3], world, atol=1e-3)  # the later bands had the volume in them


def test_f12_reports_what_the_translation_left_out(clean_scene, modules, tmp_path):
    import bpy

    scene = clean_scene
    obj, _sun = _fire_scene(bpy, modules, scene, tmp_path)
    mat = obj.active_material
    noise = mat.node_tree.nodes.new("ShaderNodeTexNoise")
    mat.node_tree.links.new(noise.outputs["Fac"], mat.node_tree.nodes["Principled Volume"].inputs["Anisotropy"])
    depsgraph = bpy.context.evaluated_depsgraph_get()
    rendered, frame = modules("blender.engine").render_image(depsgraph, W, H)
    text = modules("blender.engine").stats_text(rendered, frame)
    assert "material" in text and noise.name in text


def test_a_frame_with_both_models_renders_both(clean_scene, modules, tmp_path):
    import bpy

    scene = clean_scene
    _obj, _sun = _fire_scene(bpy, modules, scene, tmp_path)
    ct = blender_import(bpy, fire_file(modules, tmp_path / "..", n=16))
    ct.location = (3.0, 0.0, 0.0)
    rendered, frame = modules("blender.engine").render_image(bpy.context.evaluated_depsgraph_get(), W, H)
    assert len(frame.items) == 1 and len(frame.material_items) == 1
    assert len(rendered.results) == 2 and "composited by distance" in rendered.text


# ---------------------------------------------------------------- Mantaflow domains
def test_a_smoke_domain_renders_from_its_cache(tmp_path):
    """A domain (a mesh with a Fluid modifier of type Domain) with cache files in Blender's layout renders
    them placed in its box, with its material; its temperature comes from the flame, as Cycles gives it.
    In a child process: Mantaflow's teardown aborts the bpy wheel (tests/fluid_domain_child.py)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    pytest.importorskip("bpy")
    child = Path(__file__).with_name("fluid_domain_child.py")
    done = subprocess.run([sys.executable, str(child), str(tmp_path)], capture_output=True, text=True, timeout=600,
                          check=False)
    line = next((x for x in done.stdout.splitlines() if x.startswith("RESULT ")), None)
    assert line is not None, done.stdout[-2000:] + done.stderr[-2000:]
    result = json.loads(line[len("RESULT "):])
    assert result["left_out"] == [] and len(result["sources"]) == 1
    source = result["sources"][0]
    assert source["model"] == "MATERIAL" and source["path"].endswith("fluid_data_0001.vdb")
    # the temperature made from the flame per voxel (as Cycles does), not the cached heat grid
    assert source["grids"] == ["density", "temperature (from flame)"] and source["read"] == ["density", "flame"]
    np.testing.assert_allclose(source["placement"]["cell"], (2.0 / 16,) * 3, rtol=1e-6)
    np.testing.assert_allclose(source["placement"]["origin"], (-1.0 + 1.0 / 16,) * 3, rtol=1e-6)  # p0 + cell / 2
    assert result["image_max"] > 0.05
    assert result["temperature_max_error"] == 0.0
    # and the blackbody of that temperature per voxel, as Cycles' stochastic lookup averages it (per_voxel.py)
    assert result["stack_grids"] == ["density", "temperature (from flame)",
                                     *(f"temperature (from flame) per voxel.{c}" for c in "xyz")]
    top, bottom, left, right = result["covered"]
    assert 0 < top and bottom < 35 and 0 < left and right < 47  # the smoke sits inside the frame
    assert not result["frame2"]["rendered"] and "no cache for frame 2" in result["frame2"]["left_out"][0]
