"""Scenes of several volumes, marched jointly, against the float64 reference; and matrix cameras.

Tolerances as in ``test_raycast.py``: the scene kernel meets PSNR 100 dB and a largest error of
2e-4 against :func:`render_reference_scene` (measured on PoCL: about 125 dB and 2.5e-5); one volume
through the scene kernel equals the single-volume BVR render within 1e-5.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from addon.core.errors import CameraError, SettingsError
from addon.core.look.transfer import TransferFunction
from addon.core.measure.metrics import image_error
from addon.core.opencl.devices import choose_device
from addon.core.render.camera import Camera, ViewCamera, box_footprint
from addon.core.render.renderer import Renderer
from addon.core.render.scene import SceneItem, render_reference_scene
from addon.core.render.scene_renderer import MAX_VOLUMES, render_scene
from addon.core.render.settings import RenderSettings
from addon.core.volumes.sparse import from_dense
from addon.core.volumes.volume import Volume
from tests.volumes import TF, anisotropic, shell

SIZE = 40
SETTINGS = RenderSettings(width=SIZE, height=SIZE, step=0.5, ert_threshold=1.0)
MIN_PSNR_DB = 100.0
MAX_ABS = 2e-4
CAMERA = Camera(position=(-70.0, -50.0, 40.0), target=(20.0, 10.0, 10.0), fov_deg=40.0)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(choose_device().device)


def placed(volume, at=(0.0, 0.0, 0.0), scale=1.0, angle_deg=0.0, name=""):
    """A scene item whose object sits at ``at``, scaled uniformly and turned about z."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    world = np.eye(4)
    world[:3, :3] = scale * np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    world[:3, 3] = at
    return SceneItem(volume, TF, np.linalg.inv(world), name=name or volume.name)


def depth_order(renderer, items, camera, settings):
    """What compositing separately rendered images by box distance would give (the wrong answer)."""
    images = []
    for item in items:
        local = item.local_camera(camera)
        distance = np.linalg.norm(item.volume.center - local.basis(1, 1).eye) * item.world_per_local
        images.append((distance, renderer.render(item.volume, item.tf, local, settings, "BVR").image))
    out = np.zeros_like(images[0][1])
    for _, img in sorted(images, key=lambda e: e[0]):
        out = out + (1.0 - out[..., 3:4]) * img
    return out


SCENES = {
    # a turned, shrunk ball inside the shell's box: their samples interleave along every ray through both
    "overlapping": lambda: [placed(shell(32)), placed(anisotropic(24), (8.0, 6.0, 4.0), 0.8, 25.0)],
    # a ball wholly behind the shell for this camera
    "behind": lambda: [placed(shell(32)), placed(anisotropic(24), (60.0, 0.0, 0.0), 1.5)],
}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_scenes_meet_the_float64_reference(renderer, name):
    items = SCENES[name]()
    result = render_scene(renderer, items, CAMERA, SETTINGS)
    ref = render_reference_scene(items, CAMERA, SETTINGS)
    assert ref[..., 3].max() > 0.5
    err = image_error(result.image, ref)
    assert err["psnr_db"] > MIN_PSNR_DB and err["max_abs_error"] < MAX_ABS, err
    assert result.variant == "SCENE" and result.counters["volumes"] == 2
    assert result.counters["bricks_skipped"] > 0, "empty space is skipped in each volume"


def test_overlapping_volumes_are_not_just_stacked_in_depth_order(renderer):
    items = SCENES["overlapping"]()
    ref = render_reference_scene(items, CAMERA, SETTINGS)
    stacked = depth_order(renderer, items, CAMERA, SETTINGS)
    assert image_error(stacked, ref)["max_abs_error"] > 20 * MAX_ABS, "the scene must be one where order matters"
    behind = SCENES["behind"]()
    # one wholly behind the other: depth order is right there, and the joint march agrees with it
    assert image_error(depth_order(renderer, behind, CAMERA, SETTINGS),
                       render_reference_scene(behind, CAMERA, SETTINGS))["max_abs_error"] < MAX_ABS


def test_one_volume_scene_is_the_single_volume_render(renderer):
    item = placed(shell(32), (3.0, -2.0, 1.0), 1.25, 40.0)
    scene = render_scene(renderer, [item], CAMERA, SETTINGS).image
    single = renderer.render(item.volume, TF, item.local_camera(CAMERA), SETTINGS, "BVR").image
    assert np.abs(scene - single).max() <= 1e-5


def test_scene_early_termination_matches_the_reference(renderer):
    items = SCENES["overlapping"]()
    settings = SETTINGS.with_(ert_threshold=0.9)
    result = render_scene(renderer, items, CAMERA, settings)
    ref = render_reference_scene(items, CAMERA, settings, ert=True)
    assert result.counters["rays_terminated"] > 0
    assert image_error(result.image, ref)["max_abs_error"] < 1e-3


def test_scene_buffers_are_kept_until_the_scene_changes(renderer):
    items = SCENES["behind"]()
    render_scene(renderer, items, CAMERA, SETTINGS)
    uploads = renderer.uploads
    moved = Camera(position=(-60.0, -70.0, 30.0), target=(20.0, 10.0, 10.0), fov_deg=40.0)
    render_scene(renderer, items, moved, SETTINGS)
    assert renderer.uploads == uploads, "a camera move uploads nothing"
    items[1] = placed(from_dense(items[1].volume), (60.0, 0.0, 0.0), 1.5)
    render_scene(renderer, items, moved, SETTINGS)
    assert renderer.uploads == uploads + 1


def test_refusals(renderer):
    with pytest.raises(SettingsError, match="no volume"):
        render_scene(renderer, [], CAMERA, SETTINGS)
    many = [placed(shell(8), (10.0 * i, 0.0, 0.0)) for i in range(MAX_VOLUMES + 1)]
    with pytest.raises(SettingsError, match=f"at most {MAX_VOLUMES}"):
        render_scene(renderer, many, CAMERA, SETTINGS)
    squash = np.diag([1.0, 2.0, 1.0, 1.0])
    with pytest.raises(CameraError, match="non-uniform scale"):
        SceneItem(shell(8), TF, squash)
    with pytest.raises(CameraError, match="mirrored"):
        SceneItem(shell(8), TF, np.diag([-1.0, 1.0, 1.0, 1.0]))


# ------------------------------------------------------------------------ matrix cameras
def perspective(fov_deg: float, aspect: float, near: float = 0.1, far: float = 100.0, shift=(0.0, 0.0)):
    """An OpenGL projection; ``shift`` moves the frustum by that fraction of its width and height."""
    t = near * math.tan(math.radians(fov_deg) / 2.0)
    r = t * aspect
    sx, sy = 2 * shift[0] * r, 2 * shift[1] * t
    left, right, bottom, top = -r + sx, r + sx, -t + sy, t + sy
    return np.array([[2 * near / (right - left), 0, (right + left) / (right - left), 0],
                     [0, 2 * near / (top - bottom), (top + bottom) / (top - bottom), 0],
                     [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)],
                     [0, 0, -1, 0]])


def orthographic(height: float, aspect: float, near: float = -50.0, far: float = 50.0):
    h, w = height / 2.0, height * aspect / 2.0
    return np.array([[1 / w, 0, 0, 0], [0, 1 / h, 0, 0], [0, 0, -2 / (far - near), -(far + near) / (far - near)],
                     [0, 0, 0, 1]])


def look_at(camera: Camera) -> np.ndarray:
    """view_to_world of a Camera: columns right, up, -forward and the eye."""
    b = camera.basis(4, 4)
    m = np.eye(4)
    m[:3, 0] = b.right / np.linalg.norm(b.right)
    m[:3, 1] = b.up / np.linalg.norm(b.up)
    m[:3, 2] = -b.forward
    m[:3, 3] = b.eye
    return m


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_view_camera_casts_the_same_rays_as_the_camera(projection):
    cam = Camera(position=(5.0, -7.0, 3.0), target=(0.5, 1.0, 0.0), fov_deg=35.0, projection=projection,
                 ortho_height=6.0)
    w, h = 48, 30
    proj = perspective(35.0, w / h) if projection == "perspective" else orthographic(6.0, w / h)
    view = ViewCamera(look_at(cam), proj, projection == "orthographic")
    o1, d1 = cam.basis(w, h).rays()
    o2, d2 = view.basis(w, h).rays()
    np.testing.assert_allclose(d2, d1, atol=1e-12)
    if projection == "perspective":
        np.testing.assert_allclose(o2, o1, atol=1e-12)
    else:  # the orthographic origins sit on the near plane: the same lines, further back
        along = np.einsum("ijk,ijk->ij", o1 - o2, d1)
        np.testing.assert_allclose(o2 + along[..., None] * d1, o1, atol=1e-9)


def test_a_lens_shift_moves_the_frame_and_the_footprint():
    cam = Camera(position=(0.0, -10.0, 0.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov_deg=30.0)
    centred = ViewCamera(look_at(cam), perspective(30.0, 1.0), False).basis(64, 64)
    shifted = ViewCamera(look_at(cam), perspective(30.0, 1.0, shift=(0.25, 0.0)), False).basis(64, 64)
    # the centre pixel of the shifted frame looks a quarter of the frame to the right
    d = shifted.rays()[1][32, 32]
    assert d[0] > 0.1 and abs(d[2]) < 0.02
    box = (np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]))
    x0, _, w, _ = box_footprint(centred, *box)
    xs, _, ws, _ = box_footprint(shifted, *box)
    assert xs < x0 and ws == w, "the box moves left in a frame shifted right"


def test_view_camera_carried_into_a_volume_frame_keeps_its_rays():
    cam = ViewCamera(look_at(Camera(position=(3.0, 4.0, 5.0), target=(0.0, 0.0, 0.0))), perspective(40.0, 1.5),
                     False)
    world = np.eye(4)
    world[:3, :3] *= 2.0
    world[:3, 3] = (1.0, 2.0, 3.0)
    local = cam.transformed(np.linalg.inv(world)).basis(6, 4)
    o, d = cam.basis(6, 4).rays()
    ol, dl = local.rays()
    np.testing.assert_allclose(ol, (o - world[:3, 3]) / 2.0, atol=1e-12)
    np.testing.assert_allclose(dl, d, atol=1e-12)


def test_scene_rays_are_cut_to_each_volumes_visible_box(renderer):
    """Two volumes whose visible parts are small: the same image and samples, fewer rays and jumps."""
    n = 64
    data = np.zeros((n, n, n), np.float32)
    data[40:52, 8:20, 10:22] = 0.8
    data[44:48, 12:16, 14:18] = 1.0
    volume = Volume(data, name="corner puff")
    items = [placed(volume), placed(volume, (40.0, 10.0, 0.0), 0.8, 30.0, name="turned puff")]
    whole = Renderer(renderer.device, visible_box=False)
    a = render_scene(renderer, items, CAMERA, SETTINGS)
    b = render_scene(whole, items, CAMERA, SETTINGS)
    assert a.image[..., 3].max() > 0.05 and np.array_equal(a.image, b.image)
    for key in ("samples_taken", "samples_shaded", "rays_terminated"):
        assert a.counters[key] == b.counters[key], key
    assert a.counters["bricks_skipped"] < b.counters["bricks_skipped"]
    assert a.counters["rays_launched"] < b.counters["rays_launched"]
    # every pixel launched on both sides: the kernel's own cut is what saves the jumps
    every = {cut: render_scene(Renderer(renderer.device, footprint=False, visible_box=cut), items, CAMERA, SETTINGS)
             for cut in (True, False)}
    assert every[True].counters["rays_launched"] == every[False].counters["rays_launched"] == SIZE * SIZE
    assert np.array_equal(every[True].image, a.image)
    assert every[True].counters["bricks_skipped"] < every[False].counters["bricks_skipped"]
    hidden = TransferFunction(points=((0.0, 0, 0, 0, 0), (1.0, 0, 0, 0, 0)), name="nothing")
    nothing = render_scene(renderer, [SceneItem(volume, hidden, items[0].world_to_local, name="hidden")], CAMERA, SETTINGS)
    assert not nothing.image.any() and nothing.counters["rays_launched"] == 0
