"""The Volray render engine, headless: F12, render settings, several volumes, animations, VDB sequences.

Renders go through ``bpy.ops.render.render`` and are read back from the file Blender writes
(OpenEXR, 32-bit float: linear, premultiplied, no view transform), so what is compared is what
a user gets on disk.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.blender

W, H = 48, 32


def shell_file(tmp_path, name="shell", n=24, radius=8.0, value=200):
    z, y, x = np.mgrid[:n, :n, :n]
    r = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 2) ** 2)
    data = (np.clip(1 - np.abs(r - radius) / 2, 0, 1) * value).astype(np.uint8)
    path = tmp_path / f"{name}.npy"
    np.save(path, data)
    return path


def import_volume(bpy, path, **kwargs):
    assert bpy.ops.volray.import_volume(filepath=str(path), scale=1.0, **kwargs) == {"FINISHED"}
    return bpy.context.active_object


def add_camera(bpy, scene, target=(12.0, 12.0, 12.0), offset=(40.0, -30.0, 25.0)):
    from mathutils import Vector

    data = bpy.data.cameras.new("Cam")
    cam = bpy.data.objects.new("Cam", data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.location = Vector(target) + Vector(offset)
    cam.rotation_mode = "QUATERNION"
    cam.rotation_quaternion = (Vector(target) - cam.location).to_track_quat("-Z", "Y")
    bpy.context.view_layer.update()
    return cam


def setup(scene, *, transparent=True, variant="FAST"):
    scene.render.engine = "VOLRAY"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = W, H, 100
    scene.render.film_transparent = transparent
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.volray.engine_variant = variant
    scene.volray.ert_threshold = 1.0  # no early termination: comparisons against the reference are exact models


def f12(bpy, scene, tmp_path, name="f12") -> np.ndarray:
    """Render a still and read the written file back: (H, W, 4), row 0 at the top."""
    scene.render.filepath = str(tmp_path / f"{name}.exr")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    img = bpy.data.images.load(scene.render.filepath, check_existing=False)
    w, h = img.size
    pixels = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(pixels)
    bpy.data.images.remove(img)
    return pixels.reshape(h, w, 4)[::-1]


def own_render(modules, obj, scene, width, height, variant="FAST"):
    """Volray's own render (the panel's path): the scene camera carried into the object's frame."""
    from addon_utils import check  # noqa: F401 - the extension is enabled by the fixture

    bridge = modules("blender.camera_bridge")
    voxels = modules("blender.volume_objects").voxels_of(obj)
    tf = modules("blender.transfer_ramp").resolve_transfer("auto", voxels)
    settings = modules("blender.frame").engine_settings(scene.volray, width, height)
    renderer = modules("core.render.pool").parallel_renderer(None)[0]
    camera = bridge.from_blender_camera(scene.camera, obj, width, height)
    return renderer.render(voxels, tf, camera, settings, variant).image


def test_the_engine_is_listed_and_f12_equals_volrays_own_render(clean_scene, modules, tmp_path):
    import bpy

    for engine in ("CYCLES", "VOLRAY"):  # listed beside Cycles: setting an unknown engine raises TypeError
        clean_scene.render.engine = engine
        assert clean_scene.render.engine == engine
    obj = import_volume(bpy, shell_file(tmp_path))
    add_camera(bpy, clean_scene)
    setup(clean_scene)
    image = f12(bpy, clean_scene, tmp_path)
    own = own_render(modules, obj, clean_scene, W, H)
    assert image.shape == (H, W, 4) and own[..., 3].max() > 0.3
    assert np.abs(image - own).max() <= 1e-5


def test_percentage_crop_and_transparency(clean_scene, modules, tmp_path):
    import bpy

    obj = import_volume(bpy, shell_file(tmp_path))
    add_camera(bpy, clean_scene)
    setup(clean_scene)
    full = f12(bpy, clean_scene, tmp_path, "full")
    clean_scene.render.resolution_percentage = 50
    half = f12(bpy, clean_scene, tmp_path, "half")
    assert half.shape == (H // 2, W // 2, 4)
    assert np.abs(half - own_render(modules, obj, clean_scene, W // 2, H // 2)).max() <= 1e-5
    clean_scene.render.resolution_percentage = 100
    render = clean_scene.render
    render.use_border = True
    render.border_min_x, render.border_max_x, render.border_min_y, render.border_max_y = 0.25, 0.75, 0.5, 1.0
    render.use_crop_to_border = True
    cropped = f12(bpy, clean_scene, tmp_path, "crop")
    assert cropped.shape == (H // 2, W // 2, 4)
    np.testing.assert_allclose(cropped, full[:H // 2, W // 4:3 * W // 4], atol=1e-6)  # the top middle
    render.use_crop_to_border = False
    bordered = f12(bpy, clean_scene, tmp_path, "border")
    assert bordered.shape == (H, W, 4)
    inside = np.zeros((H, W), bool)
    inside[:H // 2, W // 4:3 * W // 4] = True
    np.testing.assert_allclose(bordered[inside], full[inside], atol=1e-6)
    assert bordered[~inside].max() == 0 and full[~inside][:, 3].max() > 0.1
    render.use_border = False
    clean_scene.render.film_transparent = False
    world = clean_scene.world or bpy.data.worlds.new("World")
    clean_scene.world = world
    world.color = (0.2, 0.4, 0.6)
    if world.node_tree is not None and "Background" in world.node_tree.nodes:  # what Cycles renders behind
        background = world.node_tree.nodes["Background"]
        background.inputs["Color"].default_value = (0.1, 0.2, 0.3, 1.0)
        background.inputs["Strength"].default_value = 2.0
    opaque = f12(bpy, clean_scene, tmp_path, "opaque")
    np.testing.assert_allclose(opaque[..., 3], 1.0)
    expected = full[..., :3] + (1.0 - full[..., 3:4]) * np.array([0.2, 0.4, 0.6], np.float32)
    np.testing.assert_allclose(opaque[..., :3], expected, atol=1e-5)


def test_two_volumes_overlapping_and_behind_meet_the_scene_reference(clean_scene, modules, tmp_path):
    import bpy
    from mathutils import Euler, Matrix

    import_volume(bpy, shell_file(tmp_path, "near"))
    inner = import_volume(bpy, shell_file(tmp_path, "inner", n=16, radius=5.0, value=255))
    inner.matrix_world = Matrix.Translation((6.0, 5.0, 4.0)) @ Euler((0.0, 0.0, 0.5)).to_matrix().to_4x4() @ \
        Matrix.Scale(0.9, 4)
    inner.volray.transfer = "grayscale"  # a transfer function of its own
    behind = import_volume(bpy, shell_file(tmp_path, "behind"))
    behind.location = (-45.0, 40.0, -20.0)  # further along the camera's view, behind the first shell
    bpy.context.view_layer.update()
    add_camera(bpy, clean_scene)
    setup(clean_scene)
    image = f12(bpy, clean_scene, tmp_path)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    frame = modules("blender.frame").scene_volumes(depsgraph)
    assert sorted(frame.names) == ["behind", "inner", "near"]
    assert next(i for i in frame.items if i.name == "inner").tf.name == "grayscale"
    settings = modules("blender.frame").engine_settings(clean_scene.volray, W, H)
    camera = modules("blender.camera_bridge").scene_camera(clean_scene.camera, W, H)
    ref = modules("core.render.scene").render_reference_scene(frame.items, camera, settings)
    err = modules("core.measure.metrics").image_error(image, ref)
    assert err["psnr_db"] > 100 and err["max_abs_error"] < 2e-4, err
    behind.hide_render = True
    two = f12(bpy, clean_scene, tmp_path, "two")
    assert not np.allclose(two, image), "a hidden volume is not rendered"


def test_a_moving_camera_animation_gives_three_different_correct_frames(clean_scene, modules, tmp_path):
    import bpy
    from mathutils import Vector

    obj = import_volume(bpy, shell_file(tmp_path))
    cam = add_camera(bpy, clean_scene)
    setup(clean_scene)
    target = Vector((12.0, 12.0, 12.0))
    for frame, angle in ((1, 0.0), (2, 40.0), (3, 80.0)):
        a = math.radians(angle)
        cam.location = target + Vector((50 * math.cos(a), 50 * math.sin(a), 20.0))
        cam.rotation_quaternion = (target - cam.location).to_track_quat("-Z", "Y")
        cam.keyframe_insert("location", frame=frame)
        cam.keyframe_insert("rotation_quaternion", frame=frame)
    clean_scene.frame_start, clean_scene.frame_end = 1, 3
    clean_scene.render.filepath = str(tmp_path / "anim_")
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    frames = []
    for frame in (1, 2, 3):
        img = bpy.data.images.load(str(tmp_path / f"anim_{frame:04d}.exr"), check_existing=False)
        pixels = np.empty(W * H * 4, np.float32)
        img.pixels.foreach_get(pixels)
        frames.append(pixels.reshape(H, W, 4)[::-1])
        clean_scene.frame_set(frame)
        assert np.abs(frames[-1] - own_render(modules, obj, clean_scene, W, H)).max() <= 1e-5, frame
    assert not np.allclose(frames[0], frames[1]) and not np.allclose(frames[1], frames[2])


def test_a_vdb_sequence_imported_by_blender_renders_each_frames_file(clean_scene, modules, tmp_path):
    import bpy

    vdb = modules("core.volumes.vdb_io")
    folder = tmp_path / "seq"
    folder.mkdir()
    n = 20
    for frame, radius in ((1, 3.0), (2, 6.0), (3, 8.5)):  # a growing ball, one file per frame
        z, y, x = np.mgrid[:n, :n, :n].astype(np.float32)
        ball = np.clip(radius - np.sqrt((x - 10) ** 2 + (y - 10) ** 2 + (z - 10) ** 2), 0, 1)
        ball[0, 0, 0] = ball[-1, -1, -1] = 1e-3  # the same active box in every file
        vdb.write_vdb(modules("core.volumes.volume").Volume(ball.astype(np.float32)), folder / f"ball_{frame:04d}.vdb")
    files = [{"name": f"ball_{f:04d}.vdb"} for f in (1, 2, 3)]
    assert bpy.ops.object.volume_import(filepath=str(folder / "ball_0001.vdb"), directory=str(folder),
                                        files=files) == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.data.is_sequence and "volray_vdb" not in obj
    add_camera(bpy, clean_scene, target=(10.0, 10.0, 10.0))
    setup(clean_scene)
    objects = modules("blender.volume_objects")
    alphas = []
    for frame in (1, 2, 3):
        clean_scene.frame_set(frame)
        path, _grid, _index = objects.volume_file(obj, bpy.context.evaluated_depsgraph_get())
        assert path.endswith(f"ball_{frame:04d}.vdb")
        alphas.append(f12(bpy, clean_scene, tmp_path, f"seq{frame}")[..., 3].sum())
    assert alphas[0] < alphas[1] < alphas[2], "each frame shows its own file: the ball grows"
    cached = objects.cached_bytes()
    clean_scene.frame_set(1)
    f12(bpy, clean_scene, tmp_path, "again")
    assert objects.cached_bytes() == cached, "scrubbing back reads nothing again"


def test_render_properties_panels_show_for_volray_only(clean_scene, modules):
    import bpy

    panel = bpy.types.VOLRAY_PT_engine
    clean_scene.render.engine = "VOLRAY"
    assert panel.poll(bpy.context)
    assert "VOLRAY" in bpy.types.RENDER_PT_format.COMPAT_ENGINES
    assert "VOLRAY" in bpy.types.RENDER_PT_color_management.COMPAT_ENGINES
    # what the material model reads is edited in the panels Cycles' and EEVEE's users know
    for name in ("EEVEE_MATERIAL_PT_volume", "DATA_PT_EEVEE_light", "DATA_PT_spot", "EEVEE_WORLD_PT_surface"):
        assert "VOLRAY" in getattr(bpy.types, name).COMPAT_ENGINES, name
    assert "VOLRAY" not in bpy.types.EEVEE_MATERIAL_PT_settings.COMPAT_ENGINES, "EEVEE's own settings stay EEVEE's"
    clean_scene.render.engine = "CYCLES"
    assert not panel.poll(bpy.context)


def test_a_parented_and_instanced_volume_renders_where_blender_puts_it(clean_scene, modules, tmp_path):
    import bpy
    from mathutils import Euler, Matrix

    obj = import_volume(bpy, shell_file(tmp_path))
    parent = bpy.data.objects.new("Rig", None)
    clean_scene.collection.objects.link(parent)
    obj.parent = parent
    parent.matrix_world = Matrix.Translation((3.0, -2.0, 1.0)) @ Euler((0.2, 0.0, 0.7)).to_matrix().to_4x4()
    bpy.context.view_layer.update()
    add_camera(bpy, clean_scene, target=(3.0, -2.0, 13.0))
    setup(clean_scene)
    image = f12(bpy, clean_scene, tmp_path, "parented")
    own = own_render(modules, obj, clean_scene, W, H)  # carried into the object's frame by its world matrix
    assert own[..., 3].max() > 0.3 and np.abs(image - own).max() <= 1e-5
    # a collection instance of the same volume: two of it in the image, marched jointly
    collection = bpy.data.collections.new("Shells")
    collection.objects.link(obj)
    instance = bpy.data.objects.new("Shells instance", None)
    instance.instance_type = "COLLECTION"
    instance.instance_collection = collection
    instance.location = (-30.0, 0.0, 0.0)
    clean_scene.collection.objects.link(instance)
    bpy.context.view_layer.update()
    names = modules("blender.frame").scene_volumes(bpy.context.evaluated_depsgraph_get()).names
    assert sorted(names) == ["shell", "shell (instance)"]
