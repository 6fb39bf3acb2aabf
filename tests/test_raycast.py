"""The variants on PoCL: correct against the float64 reference, equal to BVR, and really skipping.

Tolerances (measured on PoCL 3.0 on the CPU, float32 kernels vs the float64
reference, 40x40 images): BVR's PSNR is above 115 dB and its largest
per-channel error below 6e-5 on every structured volume and camera; the tests
demand 100 dB and 2e-4.  Accelerated variants equal BVR to 1e-5.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.measure.metrics import image_error
from addon.core.opencl.devices import choose_device, sequential_device
from addon.core.render.camera import Camera
from addon.core.render.reference import render_reference
from addon.core.render.renderer import Renderer
from addon.core.render.settings import VARIANTS, RenderSettings
from tests.volumes import STRUCTURED, TF, shell, single_voxel, slab

SIZE = 40
SETTINGS = RenderSettings(width=SIZE, height=SIZE, step=0.5)
BVR_MIN_PSNR_DB = 100.0
BVR_MAX_ABS = 2e-4
PARITY = 1e-5

CAMERAS = {
    "orbit": lambda v: Camera.orbit_volume(v, 30.0, 20.0),
    "ortho-axis": lambda v: Camera.orbit_volume(v, 0.0, 0.0, projection="orthographic"),
}


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(choose_device().device)


def render(renderer, volume, variant, camera=None, settings=SETTINGS):
    camera = camera or Camera.orbit_volume(volume)
    return renderer.render(volume, TF, camera, settings, variant)


def reference(volume, camera, settings=SETTINGS, **kwargs):
    table = TF.step_table(volume.value_range, settings.step / TF.unit_step)
    return render_reference(volume, table, camera.basis(settings.width, settings.height), settings, **kwargs).image


@pytest.mark.parametrize("cam", sorted(CAMERAS))
@pytest.mark.parametrize("name", sorted(STRUCTURED))
def test_bvr_matches_float64_reference(renderer, name, cam):
    volume = STRUCTURED[name]()
    camera = CAMERAS[cam](volume)
    image = render(renderer, volume, "BVR", camera).image
    ref = reference(volume, camera)
    assert ref[..., 3].max() > 0.05, "the view must see something for the comparison to mean anything"
    err = image_error(image, ref)
    assert err["psnr_db"] > BVR_MIN_PSNR_DB, err
    assert err["max_abs_error"] < BVR_MAX_ABS, err


@pytest.mark.parametrize("variant", ["ESS", "TVS", "RBDV", "DELAY"])
@pytest.mark.parametrize("name", sorted(STRUCTURED))
def test_skipping_variants_reproduce_bvr(renderer, name, variant):
    volume = STRUCTURED[name]()
    base = render(renderer, volume, "BVR").image
    image = render(renderer, volume, variant).image
    assert np.abs(image - base).max() <= PARITY


@pytest.mark.parametrize("threshold", [0.5, 0.9, 0.98])
@pytest.mark.parametrize("variant", ["ERT", "FAST"])
def test_ert_differs_by_at_most_the_opacity_left(renderer, variant, threshold):
    volume = slab()
    camera = Camera.orbit_volume(volume, 0.0, 0.0)  # looks through the slab: rays saturate
    settings = SETTINGS.with_(ert_threshold=threshold)
    base = render(renderer, volume, "BVR", camera, settings).image
    result = render(renderer, volume, variant, camera, settings)
    assert result.counters["rays_terminated"] > 0
    # What a stopped ray leaves out is at most its transmittance (< 1 - threshold)
    # times the brightest shaded colour (rgb * (ka + kd) + ks <= 1 + ks).
    bound = (1.0 - threshold) * (1.0 + settings.shading.specular) + PARITY
    assert np.abs(result.image - base).max() <= bound


def test_counters_prove_the_skipping(renderer):
    volume = shell()
    counts = {v: render(renderer, volume, v).counters for v in VARIANTS}
    bvr = counts["BVR"]
    assert bvr["samples_shaded"] == bvr["samples_taken"] > 0
    assert bvr["bricks_skipped"] == 0 and bvr["rays_terminated"] == 0
    assert counts["TVS"]["samples_shaded"] < counts["TVS"]["samples_taken"] == bvr["samples_taken"]
    assert counts["RBDV"]["samples_shaded"] == counts["TVS"]["samples_shaded"] == counts["DELAY"]["samples_shaded"]
    assert counts["ESS"]["bricks_skipped"] > 0
    assert counts["ESS"]["samples_taken"] < bvr["samples_taken"]
    assert counts["FAST"]["samples_shaded"] < counts["ESS"]["samples_shaded"]


def test_opacity_correction_makes_a_constant_medium_step_independent(renderer):
    from addon.core.look.transfer import TransferFunction
    from addon.core.volumes.volume import Volume

    volume = Volume(np.full((32, 32, 32), 0.8, np.float32), value_range=(0.0, 1.0), name="fog")
    tf = TransferFunction(points=((0.0, 1, 1, 1, 0.02), (1.0, 1, 1, 1, 0.02)))
    camera = Camera.orbit_volume(volume, 0.0, 0.0, projection="orthographic")  # 32 voxels along every ray
    alphas = [renderer.render(volume, tf, camera, SETTINGS.with_(step=s), "BVR").image[SIZE // 2, SIZE // 2, 3]
              for s in (2.0, 1.0, 0.5, 0.125)]
    expected = 1.0 - 0.98 ** 32
    assert np.allclose(alphas, expected, atol=2e-6), (alphas, expected)


@pytest.mark.parametrize("name, bound", [("shell", 1e-2), ("aniso", 2e-3)])
def test_halving_the_step_keeps_the_image(renderer, name, bound):
    volume = STRUCTURED[name]()
    coarse = render(renderer, volume, "BVR", settings=SETTINGS.with_(step=0.5)).image
    fine = render(renderer, volume, "BVR", settings=SETTINGS.with_(step=0.25)).image
    # What is left is integration error: rmse 6.5e-3 on the 1.5-voxel shell, far less on the smooth ball.
    assert image_error(coarse, fine)["rmse"] < bound


def test_sequential_and_parallel_give_the_same_image(renderer):
    sub, note = sequential_device(renderer.device)
    if sub is None:
        pytest.skip(note)
    seq = Renderer(sub, sequential=True)
    volume = shell(32)
    for variant in ("BVR", "FAST"):
        a = render(renderer, volume, variant).image
        b = render(seq, volume, variant).image
        assert np.abs(a - b).max() <= 1e-6, variant


def test_single_voxel_is_seen_and_background_is_transparent(renderer):
    volume = single_voxel()
    result = render(renderer, volume, "FAST", Camera.orbit_volume(volume, 0.0, 0.0, projection="orthographic"))
    image = result.image
    assert image[..., 3].max() > 0.01
    assert image[0, 0].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert np.isfinite(image).all()


def test_pixels_outside_the_box_footprint_are_not_launched(renderer):
    volume = shell(24)
    camera = Camera.orbit_volume(volume, 30.0, 20.0, distance=8.0)  # far away: a small footprint
    result = render(renderer, volume, "BVR", camera)
    assert result.counters["rays_launched"] < SIZE * SIZE
    full = reference(volume, camera)
    assert image_error(result.image, full)["max_abs_error"] < BVR_MAX_ABS


def test_programs_and_buffers_are_reused(renderer):
    volume = shell(24)
    render(renderer, volume, "BVR")
    builds, uploads = renderer.programs.builds, renderer.uploads
    for _ in range(3):
        render(renderer, volume, "BVR")
    assert renderer.programs.builds == builds
    assert renderer.uploads == uploads


def test_integer_volumes_stay_integers_on_the_device(renderer):
    base = shell(32)
    as_u8 = type(base)((base.data * 255).round().astype(np.uint8), name="shell8")
    result = render(renderer, as_u8, "BVR")
    assert result.storage["type"] == "uchar" and result.storage["bytes"] == as_u8.data.size
    ref = reference(as_u8, Camera.orbit_volume(as_u8))
    assert image_error(result.image, ref)["psnr_db"] > BVR_MIN_PSNR_DB
