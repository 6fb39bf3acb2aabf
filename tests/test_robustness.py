"""Stiff and extreme cases on PoCL: each against the float64 reference, or a clear error.

The bounds asserted here are listed, with what was measured, in docs/robustness.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.errors import CameraError, DeviceError, KernelBuildError, SettingsError, VolumeError
from addon.core.look.transfer import TransferFunction, preset
from addon.core.measure.metrics import image_error
from addon.core.opencl.devices import choose_device
from addon.core.opencl.programs import ProgramCache
from addon.core.render.camera import Camera
from addon.core.render.reference import render_reference
from addon.core.render.renderer import Renderer
from addon.core.render.settings import VARIANTS, RenderSettings
from addon.core.volumes.volume import Volume
from tests.volumes import TF, shell

S = RenderSettings(width=16, height=16)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(choose_device().device)


def constant_tf(alpha: float) -> TransferFunction:
    return TransferFunction(points=((0.0, 1.0, 0.5, 0.2, alpha), (1.0, 1.0, 0.5, 0.2, alpha)))


def against_reference(renderer, volume, tf, camera, settings, variants=("BVR",), visible=True) -> dict:
    """Largest error of each variant against the reference; every image must be finite.

    With ``visible`` the reference must show something, so a zero error cannot
    come from two empty images.
    """
    table = tf.step_table(volume.value_range, settings.step / tf.unit_step)
    basis = camera.basis(settings.width, settings.height)
    refs = {ert: render_reference(volume, table, basis, settings, ert=ert).image
            for ert in {v in ("ERT", "FAST") for v in variants}}
    if visible:
        assert max(ref[..., 3].max() for ref in refs.values()) > 1e-4, "the reference sees nothing"
    errors = {}
    for variant in variants:
        image = renderer.render(volume, tf, camera, settings, variant).image
        assert np.isfinite(image).all(), variant
        errors[variant] = image_error(image, refs[variant in ("ERT", "FAST")])["max_abs_error"]
    return errors


# ---------------------------------------------------------------- stiff opacity
@pytest.mark.parametrize("step", [1 / 64, 1 / 4])
def test_tiny_opacity_over_thousands_of_steps_keeps_float32_accurate(renderer, step):
    volume = Volume(np.full((4, 4, 1024), 0.5, np.float32), value_range=(0.0, 1.0), name="long")
    camera = Camera((-10.0, 1.5, 1.5), (0.0, 1.5, 1.5), projection="orthographic", ortho_height=3.0)
    image = renderer.render(volume, constant_tf(1e-6), camera, S.with_(width=4, height=4, step=step), "BVR").image
    exact = 1.0 - (1.0 - 1e-6) ** 1024  # 1024 voxels of opacity 1e-6 each, whatever the step
    assert abs(image[2, 2, 3] - exact) / exact < 2e-3  # measured 8e-4 relative at 65536 steps
    # Multiplying float32 transmittances instead would lose every step: 1 - 1.6e-8 rounds to 1.
    per_step = np.float32(1.0 - (1.0 - 1e-6) ** step)
    assert step > 0.1 or np.float32(1.0) - per_step == np.float32(1.0)


def test_tiny_opacity_against_the_reference(renderer):
    volume = Volume(np.full((4, 4, 1024), 0.5, np.float32), value_range=(0.0, 1.0), name="long")
    camera = Camera((-10.0, 1.5, 1.5), (0.0, 1.5, 1.5), projection="orthographic", ortho_height=3.0)
    errors = against_reference(renderer, volume, constant_tf(1e-6), camera, S.with_(width=4, height=4, step=0.25))
    assert errors["BVR"] < 2e-6, errors


def test_nearly_opaque_with_small_steps(renderer):
    volume = Volume(np.full((8, 8, 8), 0.5, np.float32), value_range=(0.0, 1.0))
    errors = against_reference(renderer, volume, constant_tf(0.999999), Camera.orbit_volume(volume),
                               S.with_(step=1 / 64), VARIANTS)
    assert max(errors.values()) < 1e-5, errors


@pytest.mark.parametrize("step", [1 / 64, 0.25, 1.0, 4.0, 8.0])
def test_steps_from_1_64_to_8_voxels(renderer, step):
    volume = shell(24)
    errors = against_reference(renderer, volume, TF, Camera.orbit_volume(volume), S.with_(step=step), ("BVR", "FAST"))
    assert errors["BVR"] < 2e-4, errors


def test_too_many_steps_per_ray_is_refused(renderer):
    volume = shell(24)
    with pytest.raises(SettingsError, match="samples per ray"):
        renderer.render(volume, TF, Camera.orbit_volume(volume), S.with_(step=1 / 64, max_steps=100), "BVR")


# ---------------------------------------------------------------- dynamic range
def ct_volume(dtype, lo, hi, n=16) -> Volume:
    rng = np.random.default_rng(7)
    data = np.full((n, n, n), lo, dtype=np.float64)
    data[4:12, 4:12, 4:12] = rng.uniform(lo, hi, (8, 8, 8))
    return Volume(data.astype(dtype), name=str(np.dtype(dtype)))


@pytest.mark.parametrize("volume, tf", [
    (ct_volume(np.int16, -3024, 3071), preset("ct-bone")),
    (ct_volume(np.uint16, 0, 4095), preset("industrial-ct")),
    (ct_volume(np.float32, -1000.0, 3000.0), preset("ct-soft-tissue")),
])
def test_ct_value_ranges(renderer, volume, tf):
    errors = against_reference(renderer, volume, tf, Camera.orbit_volume(volume), S, VARIANTS)
    assert max(errors.values()) < 1e-3, errors


def test_float_data_spanning_1e_minus30_to_1e30(renderer):
    data = np.geomspace(1e-30, 1e30, 16 ** 3).reshape(16, 16, 16).astype(np.float32)
    volume = Volume(data, name="huge")
    tf = TransferFunction(points=((0.0, 1, 1, 1, 0.3), (1.0, 1, 1, 1, 0.9)))
    errors = against_reference(renderer, volume, tf, Camera.orbit_volume(volume), S, VARIANTS)
    assert max(errors.values()) < 1e-4, errors


@pytest.mark.parametrize("value", [0.0, 5.0, -7.5])
def test_constant_and_all_zero_volumes(renderer, value):
    volume = Volume(np.full((8, 8, 8), value, np.float32), name="constant")
    assert volume.value_range == (value, value)
    tf = TransferFunction(points=((0.0, 1, 1, 1, 0.2), (1.0, 1, 1, 1, 0.2)))
    errors = against_reference(renderer, volume, tf, Camera.orbit_volume(volume), S, VARIANTS)
    assert max(errors.values()) < 1e-5, errors


# ---------------------------------------------------------------- NaN and Inf
def test_nan_and_inf_voxels_are_transparent_in_every_variant(renderer):
    base = shell(24)
    data = base.data.copy()
    data[12, 12, 3:21] = np.nan  # a line of NaN through the shell
    data[5, 5, 5] = np.inf
    data[18, 6, 6] = -np.inf
    volume = Volume(data, name="nan")
    assert volume.nonfinite_count == 18 + 2
    errors = against_reference(renderer, volume, TF, Camera.orbit_volume(volume), S.with_(width=24, height=24),
                               VARIANTS)
    assert max(errors.values()) < 2e-4, errors


def test_all_nan_volume_renders_transparent(renderer):
    volume = Volume(np.full((6, 6, 6), np.nan, np.float32), name="all-nan")
    for variant in VARIANTS:
        image = renderer.render(volume, TF, Camera.orbit_volume(volume), S, variant).image
        assert np.isfinite(image).all() and image.max() == 0.0


# ---------------------------------------------------------------- degenerate shapes
@pytest.mark.parametrize("shape, spacing, camera", [
    ((1, 1, 1), (1.0, 1.0, 1.0), "orbit"),
    ((1, 12, 12), (1.0, 1.0, 1.0), "orbit"),
    ((2, 2, 2), (1.0, 1.0, 1.0), "orbit"),
    ((1024, 4, 4), (1.0, 1.0, 1.0), "down-z"),
    ((6, 8, 10), (0.1, 1.0, 10.0), "orbit"),
])
def test_degenerate_shapes(renderer, shape, spacing, camera):
    rng = np.random.default_rng(3)
    volume = Volume(rng.uniform(0.3, 1.0, shape).astype(np.float32), spacing=spacing, value_range=(0.0, 1.0))
    if camera == "down-z":  # a 4x4 cross-section 1024 voxels deep fills the view
        c = volume.center
        cam = Camera(tuple(c + (0.0, 0.0, 2000.0)), tuple(c), up=(0.0, 1.0, 0.0), projection="orthographic",
                     ortho_height=6.0)
    else:
        cam = Camera.orbit_volume(volume)
    errors = against_reference(renderer, volume, TF, cam, S, VARIANTS)
    assert max(errors.values()) < 2e-4, errors


def test_empty_or_flat_arrays_are_refused():
    with pytest.raises(VolumeError, match="3-D"):
        Volume(np.zeros((4, 4), np.float32))
    with pytest.raises(VolumeError, match="empty"):
        Volume(np.zeros((0, 4, 4), np.float32))
    with pytest.raises(VolumeError, match="spacing"):
        Volume(np.zeros((2, 2, 2), np.float32), spacing=(1.0, 0.0, 1.0))


def test_volume_larger_than_the_device_allows_names_the_limit(renderer):
    small = Renderer(renderer.device, max_alloc_bytes=1 << 20)  # the real device with a small allocation limit
    volume = Volume(np.zeros((64, 64, 128), np.float32))  # 2 MiB
    with pytest.raises(DeviceError, match=r"box of 128x64x64 voxels\) needs 2.0 MiB .* allows 1.0 MiB.*"
                                          r"downsample on import, crop, or pick another device"):
        small.render(volume, TF, Camera.orbit_volume(volume), S, "BVR")


# ---------------------------------------------------------------- cameras
def box_cameras(volume: Volume) -> dict[str, Camera]:
    lo, hi, c = volume.box_min, volume.box_max, volume.center
    return {
        "inside": Camera(tuple(c), tuple(c + (1.0, 0.3, 0.2)), fov_deg=90.0),
        "on-face": Camera((lo[0], c[1], c[2]), tuple(c), fov_deg=60.0),
        "grazing-edge": Camera((lo[0] - 10.0, lo[1], lo[2]), (hi[0], lo[1], lo[2]), fov_deg=10.0),
        "corner": Camera(tuple(lo - 0.0), tuple(c), fov_deg=40.0),
        "looking-away": Camera(tuple(c + (40.0, 0, 0)), tuple(c + (80.0, 0, 0))),
        "ortho": Camera(tuple(c + (0, -40.0, 0)), tuple(c), projection="orthographic", ortho_height=30.0),
        "fov-179-inside": Camera(tuple(c), tuple(c + (1.0, 0, 0)), fov_deg=179.0),
        "fov-0.01": Camera(tuple(c + (30.0, 0, 0)), tuple(c), fov_deg=0.01),
    }


@pytest.mark.parametrize("name", list(box_cameras(shell(20))))
def test_cameras_inside_on_and_around_the_box(renderer, name):
    volume = shell(20)
    camera = box_cameras(volume)[name]
    visible = name not in ("looking-away", "grazing-edge")  # rays along the box's edge meet no shell
    errors = against_reference(renderer, volume, TF, camera, S.with_(width=32, height=32), VARIANTS, visible)
    assert max(errors.values()) < 2e-3, errors


def test_looking_away_sees_nothing(renderer):
    volume = shell(20)
    result = renderer.render(volume, TF, box_cameras(volume)["looking-away"], S, "FAST")
    assert result.image.max() == 0.0 and result.counters["samples_taken"] == 0


def test_bad_cameras_are_refused():
    with pytest.raises(CameraError, match="coincide"):
        Camera((1.0, 1.0, 1.0), (1.0, 1.0, 1.0)).basis(4, 4)
    with pytest.raises(CameraError, match="field of view"):
        Camera((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), fov_deg=180.0)


def test_one_pixel_image(renderer):
    volume = shell(20)
    errors = against_reference(renderer, volume, TF, Camera.orbit_volume(volume), S.with_(width=1, height=1),
                               VARIANTS)
    assert max(errors.values()) < 2e-4, errors


@pytest.mark.heavy
def test_4096_square_image(renderer):
    volume = shell(32)
    settings = RenderSettings(width=4096, height=4096)
    image = renderer.render(volume, TF, Camera.orbit_volume(volume), settings, "FAST").image
    assert image.shape == (4096, 4096, 4) and np.isfinite(image).all() and image[..., 3].max() > 0.5


# ---------------------------------------------------------------- ESS, ERT, bricks at their limits
def test_ess_when_opacity_starts_inside_a_brick_range(renderer):
    # Values ramp through 0.3 where the opacity begins: bricks straddle the edge of the transfer function.
    x = np.mgrid[:32, :32, :32][2].astype(np.float32)
    volume = Volume(x / 31.0, value_range=(0.0, 1.0), name="ramp")
    tf = TransferFunction(points=((0.0, 0, 0, 0, 0), (0.3, 0, 0, 0, 0), (0.3001, 1, 1, 1, 0.5), (1.0, 1, 1, 1, 0.5)))
    camera = Camera.orbit_volume(volume, 90.0, 10.0)
    base = renderer.render(volume, tf, camera, S, "BVR")
    walker = Renderer(renderer.device, visible_box=False)  # the invisible slab jumped brick by brick, not cut off
    for variant in ("ESS", "FAST"):
        result = renderer.render(volume, tf, camera, S, variant)
        assert result.counters["samples_taken"] < base.counters["samples_taken"]  # the cut skipped the slab
        walked = walker.render(volume, tf, camera, S, variant)
        assert walked.counters["bricks_skipped"] > 0 and np.array_equal(walked.image, result.image)
        if variant == "ESS":
            assert np.abs(result.image - base.image).max() <= 1e-5


@pytest.mark.parametrize("threshold", [0.0, 1.0])
def test_ert_thresholds_zero_and_one(renderer, threshold):
    volume = shell(24)
    camera = Camera.orbit_volume(volume)
    settings = S.with_(ert_threshold=threshold)
    base = renderer.render(volume, TF, camera, settings, "BVR").image
    result = renderer.render(volume, TF, camera, settings, "ERT")
    if threshold == 1.0:  # never stops: exactly BVR
        assert result.counters["rays_terminated"] == 0 and np.abs(result.image - base).max() <= 1e-6
    else:  # stops after the first visible sample; still finite and bounded
        assert result.counters["rays_terminated"] > 0
        assert np.abs(result.image - base).max() <= 1.0 + settings.shading.specular


@pytest.mark.parametrize("brick", [1, 2, 64, 1000])
def test_brick_sizes_one_and_larger_than_the_volume(renderer, brick):
    volume = shell(24)
    camera = Camera.orbit_volume(volume)
    settings = S.with_(brick=brick)
    base = renderer.render(volume, TF, camera, settings, "BVR").image
    for variant in ("ESS", "FAST"):
        result = renderer.render(volume, TF, camera, settings, variant)
        if variant == "ESS":
            assert np.abs(result.image - base).max() <= 1e-5
    assert renderer.render(volume, TF, camera, S.with_(brick=1), "ESS").counters["bricks_skipped"] > 0


# ---------------------------------------------------------------- bad settings and builds
@pytest.mark.parametrize("changes, message", [
    ({"width": -4}, "width"), ({"height": 0}, "height"), ({"step": 0.0}, "step"), ({"step": float("nan")}, "step"),
    ({"ert_threshold": 1.5}, "ERT"), ({"brick": 0}, "brick"), ({"tvs_test": "maybe"}, "tvs_test"),
])
def test_out_of_range_settings_are_refused(changes, message):
    with pytest.raises(SettingsError, match=message):
        RenderSettings(**changes)


def test_unknown_variant_and_preset_are_refused(renderer):
    from addon.core.errors import TransferFunctionError

    volume = shell(16)
    with pytest.raises(SettingsError, match="unknown variant"):
        renderer.render(volume, TF, Camera.orbit_volume(volume), S, "WARP")
    with pytest.raises(TransferFunctionError, match="unknown transfer function preset"):
        preset("ct-lung")


def test_kernel_build_failure_shows_the_build_log(renderer, tmp_path, monkeypatch):
    from addon.core.opencl import programs

    (tmp_path / "broken.cl").write_text("__kernel void render(__global float *x) { x[0] = undefined_name; }")
    monkeypatch.setattr(programs, "KERNEL_DIR", tmp_path)
    with pytest.raises(KernelBuildError, match="(?s)broken.cl.*undefined_name"):
        ProgramCache().get(renderer.context, "broken.cl", {})


# ---------------------------------------------------------------- staying up
def _rss_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


@pytest.mark.heavy
def test_200_renders_do_not_grow_memory(renderer):
    """Contexts, programs and buffers are reused: 200 renders in a row stay within 40 MiB."""
    volumes = [shell(24), shell(28)]
    camera = Camera.orbit_volume(volumes[0])
    for i in range(20):  # warm up every cache first
        renderer.render(volumes[i % 2], TF, camera, S, VARIANTS[i % len(VARIANTS)])
    before = _rss_mib()
    for i in range(200):
        renderer.render(volumes[i % 2], TF, camera, S.with_(step=0.5 + 0.01 * (i % 7)), VARIANTS[i % len(VARIANTS)])
    growth = _rss_mib() - before
    assert growth < 40.0, f"resident memory grew by {growth:.1f} MiB over 200 renders"


@pytest.mark.parametrize("window", [None, (60.0, 180.0)])
def test_integer_storage_with_and_without_a_window(renderer, window):
    """uint8 stays uint8 on the device; a window narrower than the data clamps each voxel first."""
    base = shell(24)
    volume = Volume((base.data * 250).round().astype(np.uint8), value_range=window, name="u8")
    result = renderer.render(volume, TF, Camera.orbit_volume(volume), S, "BVR")
    assert result.storage["type"] == "uchar" and result.storage["windowed"] == (window is not None)
    errors = against_reference(renderer, volume, TF, Camera.orbit_volume(volume), S, VARIANTS)
    assert max(errors.values()) < 2e-4, errors
