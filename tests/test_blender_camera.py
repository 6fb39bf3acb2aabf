"""The scene camera drives the kernels' camera: the box corners land where Blender's camera puts them.

Each corner of the volume's box is projected twice: with the core's ray basis
(the convention of ``docs/model.md``, as ``camera.box_footprint`` does) from
the camera that ``camera_bridge`` builds in the object's local frame, and with
Blender's own ``world_to_camera_view`` from the world-space corner.  Both give
frame coordinates in 0..1 (y up) and must agree.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.blender

W, H = 40, 24  # a non-square frame; the portrait cases swap it


@pytest.fixture
def volume_obj(clean_scene, tmp_path):
    """A 24 x 20 x 16 voxel box under a translated, rotated and uniformly scaled world matrix."""
    import bpy
    from mathutils import Euler, Matrix

    z, y, x = np.mgrid[:16, :20, :24]
    data = ((x + 2 * y + 3 * z) % 200 + 40).astype(np.uint8)
    path = tmp_path / "box.npy"
    np.save(path, data)
    assert bpy.ops.volray.import_volume(filepath=str(path), scale=1.0) == {"FINISHED"}
    obj = bpy.context.active_object
    obj.matrix_world = (Matrix.Translation((1.5, -2.0, 0.7)) @ Euler((0.3, -0.5, 1.1)).to_matrix().to_4x4()
                        @ Matrix.Scale(0.05, 4))
    bpy.context.view_layer.update()
    obj["test_center"] = [11.5, 9.5, 7.5]  # the box's centre in local coordinates (voxel centres at integers)
    return obj


def add_camera(scene, volume_obj, kind: str, fit: str, *, shift=(0.0, 0.0), lens: float = 35.0):
    """A camera about 5.4 units from the volume, looking slightly past its centre, rolled by 20 degrees."""
    import bpy
    from mathutils import Quaternion, Vector

    center = volume_obj.matrix_world @ Vector(volume_obj["test_center"])

    data = bpy.data.cameras.new("Cam")
    data.type = kind
    data.sensor_fit = fit
    data.lens = lens
    data.sensor_width, data.sensor_height = 36.0, 24.0
    data.ortho_scale = 3.0
    data.shift_x, data.shift_y = shift
    cam = bpy.data.objects.new("Cam", data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.location = center + Vector((3.6, 2.4, 3.2))
    look = center + Vector((0.05, -0.03, 0.02)) - cam.location
    cam.rotation_mode = "QUATERNION"
    cam.rotation_quaternion = look.to_track_quat("-Z", "Y") @ Quaternion((0.0, 0.0, 1.0), math.radians(20))
    bpy.context.view_layer.update()
    return cam


def box_corners(modules, obj) -> np.ndarray:
    """The 8 corners of the core volume's box, in the object's local frame."""
    vol = modules("blender.volume_objects").voxels_of(obj)
    lo, hi = vol.box_min, vol.box_max
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def core_projection(basis, points: np.ndarray) -> np.ndarray:
    """Frame coordinates (0..1, y up) of local points under the core ray convention (u, v in NDC).

    Solves ``p - eye = s (forward + u right + v up)`` (or ``s forward + u right + v up`` for an
    orthographic basis), which also holds for the skewed basis of an off-centre frustum.
    """
    frame = np.stack([basis.forward, basis.right, basis.up], axis=1)
    s, a, b = np.linalg.solve(frame, (points - basis.eye).T)
    if basis.orthographic:
        u, v = a, b
    else:
        assert (s > 0).all(), "the test camera must see the whole box"
        u, v = a / s, b / s
    return np.stack([(u + 1) / 2, (v + 1) / 2], axis=1)


def blender_projection(scene, cam, obj, local: np.ndarray) -> np.ndarray:
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    out = [world_to_camera_view(scene, cam, obj.matrix_world @ Vector(p)) for p in local]
    return np.array([[p.x, p.y] for p in out])


CASES = [
    ("PERSP", "AUTO", (W, H)),
    ("PERSP", "AUTO", (H, W)),
    ("PERSP", "HORIZONTAL", (W, H)),
    ("PERSP", "HORIZONTAL", (H, W)),
    ("PERSP", "VERTICAL", (W, H)),
    ("PERSP", "VERTICAL", (H, W)),
    ("ORTHO", "AUTO", (W, H)),
    ("ORTHO", "AUTO", (H, W)),
    ("ORTHO", "HORIZONTAL", (H, W)),
    ("ORTHO", "VERTICAL", (W, H)),
]


@pytest.mark.parametrize(("kind", "fit", "size"), CASES, ids=[f"{k}-{f}-{s[0]}x{s[1]}" for k, f, s in CASES])
def test_box_corners_match_world_to_camera_view(clean_scene, modules, volume_obj, kind, fit, size):
    width, height = size
    clean_scene.render.resolution_x, clean_scene.render.resolution_y = width, height
    cam = add_camera(clean_scene, volume_obj, kind, fit)
    camera = modules("blender.camera_bridge").from_blender_camera(cam, volume_obj, width, height)
    corners = box_corners(modules, volume_obj)
    ours = core_projection(camera.basis(width, height), corners)
    theirs = blender_projection(clean_scene, cam, volume_obj, corners)
    assert np.abs(ours - theirs).max() < 1e-6, (ours, theirs)
    assert ((theirs > 0) & (theirs < 1)).all(), "the box should be in frame, or the test proves little"


def test_orthographic_shift_is_supported(clean_scene, modules, volume_obj):
    clean_scene.render.resolution_x, clean_scene.render.resolution_y = W, H
    cam = add_camera(clean_scene, volume_obj, "ORTHO", "AUTO", shift=(0.08, -0.05))
    camera = modules("blender.camera_bridge").from_blender_camera(cam, volume_obj, W, H)
    corners = box_corners(modules, volume_obj)
    ours = core_projection(camera.basis(W, H), corners)
    assert np.abs(ours - blender_projection(clean_scene, cam, volume_obj, corners)).max() < 1e-6


def test_pixel_aspect_follows_the_scene_frame(clean_scene, modules, volume_obj):
    """Non-square output pixels: Scene Aspect picks the height that shows Blender's frame in square pixels."""
    render = clean_scene.render
    render.resolution_x, render.resolution_y = W, H
    render.pixel_aspect_x = 2.0
    cam = add_camera(clean_scene, volume_obj, "PERSP", "AUTO")
    props = clean_scene.volray
    props.camera_source, props.width = "SCENE", W
    import bpy

    width, height = modules("blender.ops.common").image_size(bpy.context, props)
    assert (width, height) == (W, H // 2)
    camera = modules("blender.camera_bridge").from_blender_camera(cam, volume_obj, width, height)
    corners = box_corners(modules, volume_obj)
    ours = core_projection(camera.basis(width, height), corners)
    assert np.abs(ours - blender_projection(clean_scene, cam, volume_obj, corners)).max() < 1e-6


@pytest.mark.parametrize("fit, size", [("AUTO", (W, H)), ("VERTICAL", (H, W))])
def test_a_perspective_lens_shift_frames_like_blender(clean_scene, modules, volume_obj, fit, size):
    width, height = size
    clean_scene.render.resolution_x, clean_scene.render.resolution_y = width, height
    cam = add_camera(clean_scene, volume_obj, "PERSP", fit, shift=(0.12, -0.07))
    camera = modules("blender.camera_bridge").from_blender_camera(cam, volume_obj, width, height)
    assert type(camera).__name__ == "ViewCamera", "an off-axis frustum comes from Blender's projection matrix"
    corners = box_corners(modules, volume_obj)
    ours = core_projection(camera.basis(width, height), corners)
    theirs = blender_projection(clean_scene, cam, volume_obj, corners)
    assert np.abs(ours - theirs).max() < 1e-6, (ours, theirs)


def test_refusals_are_clear(clean_scene, modules, volume_obj):
    bridge = modules("blender.camera_bridge")
    camera_error = modules("core.errors").CameraError
    cam = add_camera(clean_scene, volume_obj, "PERSP", "AUTO")
    cam.data.type = "PANO"
    with pytest.raises(camera_error, match="not supported"):
        bridge.from_blender_camera(cam, volume_obj, W, H)
    cam.data.type = "PERSP"
    volume_obj.scale = (0.05, 0.05, 0.1)
    import bpy

    bpy.context.view_layer.update()
    with pytest.raises(camera_error, match="non-uniform"):
        bridge.from_blender_camera(cam, volume_obj, W, H)
    volume_obj.scale = (0.05, -0.05, 0.05)
    bpy.context.view_layer.update()
    with pytest.raises(camera_error, match="mirrored"):
        bridge.from_blender_camera(cam, volume_obj, W, H)
    with pytest.raises(camera_error, match="no camera"):
        bridge.from_blender_camera(None, volume_obj, W, H)


def test_scene_camera_render_stays_inside_the_projected_box(clean_scene, modules, volume_obj):
    """End to end: the Render operator with the scene camera lights pixels only inside the box's footprint."""
    import bpy

    clean_scene.render.resolution_x, clean_scene.render.resolution_y = W, H
    cam = add_camera(clean_scene, volume_obj, "PERSP", "AUTO")
    props = clean_scene.volray
    props.camera_source, props.width, props.height = "SCENE", W, 7  # Scene Aspect overrides the height
    props.use_fast = False
    assert bpy.ops.volray.render() == {"FINISHED"}
    run = clean_scene.volray_results.runs[0]
    img = bpy.data.images[run.image]
    assert tuple(img.size) == (W, H)
    rgba = np.empty(W * H * 4, np.float32)
    img.pixels.foreach_get(rgba)
    alpha = rgba.reshape(H, W, 4)[..., 3]  # Blender's rows run bottom to top, like frame y
    frame = blender_projection(clean_scene, cam, volume_obj, box_corners(modules, volume_obj))
    x0, y0 = np.floor(frame.min(axis=0) * (W, H)).astype(int) - 1
    x1, y1 = np.ceil(frame.max(axis=0) * (W, H)).astype(int) + 1
    outside = np.ones_like(alpha, dtype=bool)
    outside[max(y0, 0):y1, max(x0, 0):x1] = False
    assert alpha.max() > 0.05 and np.isfinite(rgba).all()
    assert alpha[outside].max() == 0.0


class _FakeRegion3D:
    """The parts of ``RegionView3D`` that ``from_view`` reads, posed like a camera object."""

    def __init__(self, cam, perspective: bool, distance: float = 5.0):
        self.view_matrix = cam.matrix_world.inverted()
        self.is_perspective = perspective
        self.view_perspective = "PERSP" if perspective else "ORTHO"
        self.view_distance = distance


@pytest.mark.parametrize("perspective", [True, False], ids=["persp", "ortho"])
@pytest.mark.parametrize("size", [(W, H), (H, W)], ids=["landscape", "portrait"])
def test_viewport_view_frames_like_a_72mm_camera(clean_scene, modules, volume_obj, perspective, size):
    """The 3D Viewport frames its view as a 72 mm sensor (36 mm at zoom 2) over the wider edge."""
    width, height = size
    clean_scene.render.resolution_x, clean_scene.render.resolution_y = width, height
    cam = add_camera(clean_scene, volume_obj, "PERSP" if perspective else "ORTHO", "AUTO", lens=50.0)
    cam.data.sensor_width = 72.0
    cam.data.ortho_scale = 5.0 * 72.0 / 50.0  # view distance x 72 mm / lens
    bridge = modules("blender.camera_bridge")
    view = bridge.from_view(_FakeRegion3D(cam, perspective), volume_obj, width, height, lens=50.0)
    corners = box_corners(modules, volume_obj)
    ours = core_projection(view.basis(width, height), corners)
    assert np.abs(ours - blender_projection(clean_scene, cam, volume_obj, corners)).max() < 1e-6
    region = _FakeRegion3D(cam, perspective)
    region.view_perspective = "CAMERA"  # looking through the scene camera: that camera, as it is
    through = bridge.from_view(region, volume_obj, width, height, lens=10.0, scene=clean_scene)
    assert through == bridge.from_blender_camera(cam, volume_obj, width, height)
