"""The cheaper paths of issue 15 change the cost, not the image.

* the gradient volume (kernels/gradient.cl, dense.h's gradient_packet) against six trilinear reads, in each
  of its storages (packed 10-bit, short4, float4 of raw or of 0..1 values), at the box's faces, with NaN;
* its fallback when it does not fit, and its reuse;
* macrocells over the bricks: the same image with fewer jumps;
* rays cut to the visible bricks' box: the same samples and image, fewer rays and jumps;
* the specular power by squaring against ``pow``, and both against the float64 reference;
* DELAY (iteration delaying) against RBDV at every threshold;
* fused gradient records (values in the short4 records) against separate ones, and their measured choice;
* the table's visible span: every visible sample inside it, and the lookup it saves skipped, the image kept.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from addon.core.errors import SettingsError
from addon.core.look.transfer import LUT_SIZE, TransferFunction, visible_span
from addon.core.measure.metrics import image_error
from addon.core.opencl.devices import choose_device
from addon.core.render.camera import Camera
from addon.core.render.gradients import plan_gradient
from addon.core.render.reference import render_reference
from addon.core.render.renderer import Renderer, shininess_define
from addon.core.render.settings import RenderSettings, ShadingSettings
from addon.core.volumes.bricks import macrocell_visible, visible_box
from addon.core.volumes.volume import Volume
from tests.volumes import TF, shell

S = RenderSettings(width=40, height=40, step=0.5)
#: Six reads and the gradient volume differ by float rounding only (measured below 3e-6).
SAME = 1e-5


@pytest.fixture(scope="module")
def device():
    return choose_device().device


@pytest.fixture(scope="module")
def renderers(device) -> dict[str, Renderer]:
    # compact storage and separate records as asked, whatever cpu_drivers.json chose: each case below
    # names the gradient storage it exercises (fused records have tests of their own)
    return {"volume": Renderer(device, compact_storage=True, fused_records=False),
            "six": Renderer(device, gradient_volume=False, compact_storage=True, fused_records=False)}


def noise(dtype, lo: float, hi: float, n: int = 20, value_range=None, nan: bool = False) -> Volume:
    """Smooth structure that fills the box up to its faces (where the gradient's clamp matters)."""
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float64) / (n - 1)
    field = 0.5 + 0.25 * np.sin(7 * x + 1) * np.cos(5 * y) + 0.25 * np.sin(4 * z + 3 * x)
    data = lo + (hi - lo) * field
    if nan:
        data[n // 2, n // 3, 0] = np.nan
    return Volume(data.astype(dtype), name=f"noise-{np.dtype(dtype).name}", value_range=value_range)


CASES = {
    "uint8 (packed 10-bit)": (noise(np.uint8, 0, 255), "uint"),
    "int16 CT (short4)": (noise(np.int16, -1000, 3000), "short4"),
    "uint16 wide (float4 of raw)": (noise(np.uint16, 0, 60000), "float4"),
    "float32 (float4 of 0..1)": (noise(np.float32, -2.0, 5.0), "float4"),
    "windowed uint8 (float4 of 0..1)": (noise(np.uint8, 0, 255, value_range=(60.0, 200.0)), "float4"),
    "float32 with NaN": (noise(np.float32, 0.0, 1.0, nan=True), "float4"),
}
CAMERAS = {
    "oblique": lambda v: Camera.orbit_volume(v, 30.0, 20.0),
    "along x": lambda v: Camera.orbit_volume(v, 0.0, 0.0, projection="orthographic"),
    "grazing": lambda v: Camera.orbit_volume(v, 89.0, 1.0),
}


@pytest.mark.parametrize("cam", sorted(CAMERAS))
@pytest.mark.parametrize("case", sorted(CASES))
def test_gradient_volume_equals_six_reads(renderers, case, cam):
    volume, storage = CASES[case]
    camera = CAMERAS[cam](volume)
    with_volume = renderers["volume"].render(volume, TF, camera, S, "BVR")
    six = renderers["six"].render(volume, TF, camera, S, "BVR")
    assert with_volume.storage["gradient"]["type"] == storage, with_volume.storage["gradient"]
    assert "-DGRADIENT_VOLUME=1" in with_volume.build_options and "-DGRADIENT_VOLUME=0" in six.build_options
    assert six.image[..., 3].max() > 0.05, "the view must see something"
    assert np.abs(with_volume.image - six.image).max() <= SAME


def test_gradient_volume_matches_the_float64_reference(renderers):
    volume = noise(np.uint8, 0, 255)
    camera = CAMERAS["oblique"](volume)
    image = renderers["volume"].render(volume, TF, camera, S, "BVR").image
    table = TF.step_table(volume.value_range, S.step / TF.unit_step)
    ref = render_reference(volume, table, camera.basis(S.width, S.height), S).image
    assert image_error(image, ref)["max_abs_error"] < 2e-4


def test_a_gradient_volume_too_large_falls_back_to_six_reads_and_says_so(device, renderers):
    volume = noise(np.uint8, 0, 255, n=32)  # values 32 KiB, gradient volume 128 KiB
    small = Renderer(device, max_alloc_bytes=64 * 1024)
    camera = CAMERAS["oblique"](volume)
    result = small.render(volume, TF, camera, S, "FAST")
    assert result.storage["gradient"]["type"] is None
    assert any("six reads" in note for note in result.notes), result.notes
    assert "-DGRADIENT_VOLUME=0" in result.build_options
    assert small.gradient_builds == 0
    base = renderers["volume"].render(volume, TF, camera, S, "FAST").image
    assert np.abs(result.image - base).max() <= SAME


def test_the_gradient_volume_is_built_once_per_volume(device):
    renderer = Renderer(device)
    volume = shell(24)
    for variant in ("BVR", "TVS", "FAST", "BVR"):
        renderer.render(volume, TF, Camera.orbit_volume(volume), S, variant)
    assert renderer.gradient_builds == 1
    renderer.render(shell(20), TF, Camera.orbit_volume(volume), S, "BVR")
    assert renderer.gradient_builds == 2


def test_gradient_storage_plan():
    small = 1 << 30
    assert plan_gradient({"type": "uchar", "windowed": False, "raw_span": 255}, 10, small, small).cl_type == "uint"
    assert plan_gradient({"type": "short", "windowed": False, "raw_span": 4095}, 10, small, small).cl_type == "short4"
    assert plan_gradient({"type": "ushort", "windowed": False, "raw_span": 40000}, 10, small, small).raw
    windowed = plan_gradient({"type": "uchar", "windowed": True, "raw_span": 255}, 10, small, small)
    assert (windowed.cl_type, windowed.raw) == ("float4", False)
    too_big = plan_gradient({"type": "float", "windowed": False}, 1 << 20, 1 << 30, 1 << 22)  # a quarter: 1 MiB
    assert too_big.cl_type is None and "six reads" in too_big.reason


def test_fused_records_widen_8_bit_values_only_where_they_fit():
    byte, small = {"type": "uchar", "windowed": False, "raw_span": 255}, 1 << 30
    widened = plan_gradient(byte, 10, small, small, fuse=True)
    assert (widened.cl_type, widened.fused, widened.nbytes) == ("short4", True, 80)
    # 1000 voxels: 4000 bytes as uint fit a 6000-byte budget (a quarter of 24000), 8000 as short4 do not
    tight = plan_gradient(byte, 1000, 6000, 24000, fuse=True)
    assert (tight.cl_type, tight.fused) == ("uint", False) and "not fused" in tight.reason
    ct = {"type": "short", "windowed": False, "raw_span": 4095}
    assert plan_gradient(ct, 10, small, small, fuse=True).fused
    assert not plan_gradient(ct, 1000, 6000, 24000, fuse=True).cl_type  # short4 either way: six reads
    assert not plan_gradient({**byte, "windowed": True}, 10, small, small, fuse=True).fused  # float4: never fused


# ---------------------------------------------------------------- macrocells
def test_macrocell_flags_are_any_of_their_bricks():
    visible = np.zeros((5, 6, 9), np.uint8)
    visible[4, 0, 8] = 1  # in the last, partial macrocell of every axis
    visible[1, 2, 3] = 1
    coarse = macrocell_visible(visible, 4)
    assert coarse.shape == (2, 2, 3)
    assert coarse[1, 0, 2] == 1 and coarse[0, 0, 0] == 1 and coarse.sum() == 2


@pytest.mark.parametrize("variant", ["ESS", "FAST"])
def test_macrocells_jump_further_for_the_same_image(device, variant):
    volume = shell(64, radius=0.12, thickness=2.0)  # a small ball in a large empty box
    camera = Camera.orbit_volume(volume, 30.0, 20.0)
    settings = S.with_(brick=4)
    # the visible bricks' box off: it would cut the empty space the macrocells are to jump
    coarse = Renderer(device, visible_box=False).render(volume, TF, camera, settings, variant)
    bricks = Renderer(device, macrocells=False, visible_box=False).render(volume, TF, camera, settings, variant)
    assert np.array_equal(coarse.image, bricks.image)
    assert coarse.image[..., 3].max() > 0.01
    assert 0 < coarse.counters["bricks_skipped"] < 0.6 * bricks.counters["bricks_skipped"], \
        (coarse.counters, bricks.counters)
    assert (coarse.counters["macrocell_bricks"], bricks.counters["macrocell_bricks"]) == (4, 1)


# ---------------------------------------------------------------- the visible bricks' box
def test_the_visible_box_is_the_faces_of_its_outermost_bricks():
    visible = np.zeros((3, 4, 5), np.uint8)  # (z, y, x) bricks of 8 over a 37 x 30 x 20 box
    visible[1, 2, 1] = visible[2, 3, 4] = 1
    lo, hi = visible_box(visible, 8, (37, 30, 20))
    assert lo == (8 - 0.5, 16 - 0.5, 8 - 0.5)
    assert hi == (37 - 0.5, 30 - 0.5, 20 - 0.5)  # the last bricks end at the box's faces, not past them
    visible[:] = 0
    visible[0, 0, 0] = 1
    assert visible_box(visible, 8, (37, 30, 20)) == ((-0.5,) * 3, (8 - 0.5,) * 3)
    assert visible_box(np.zeros((3, 4, 5), np.uint8), 8, (37, 30, 20)) is None


def off_centre_ball(n: int = 48) -> Volume:
    """A small ball away from the centre of a large empty box, with a faint shell at one corner."""
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32)
    r = np.sqrt((x - 0.3 * n) ** 2 + (y - 0.62 * n) ** 2 + (z - 0.55 * n) ** 2)
    data = np.clip(1.0 - np.abs(r - 0.12 * n) / 1.5, 0.0, 1.0)
    return Volume(data.astype(np.float32), name="off-centre ball", value_range=(0.0, 1.0))


CUT_CAMERAS = {
    "perspective": lambda v: Camera.orbit_volume(v, 33.0, -21.0),
    "ortho-x": lambda v: Camera.orbit_volume(v, 0.0, 0.0, projection="orthographic"),  # rays parallel to 4 faces
    # the eye inside the box, between the ball and a face: rays start at the eye, not at a face
    "inside": lambda v: Camera(position=tuple(v.center + np.array([0.0, 0.3, 0.0]) * v.extent),
                               target=tuple(v.origin + np.array([0.3, 0.62, 0.55]) * (np.array(v.shape_xyz) - 1)),
                               fov_deg=70.0),
}


@pytest.mark.parametrize("lanes", [1, 8])
@pytest.mark.parametrize("cam", sorted(CUT_CAMERAS))
def test_cut_rays_take_the_same_samples_for_the_same_image(device, cam, lanes):
    volume = off_centre_ball()
    camera = CUT_CAMERAS[cam](volume)
    settings = RenderSettings(width=48, height=40, step=0.5, brick=4)
    cut, whole = Renderer(device, lanes=lanes), Renderer(device, lanes=lanes, visible_box=False)
    for variant in ("ESS", "FAST", "AUTO"):
        a, b = cut.render(volume, TF, camera, settings, variant), whole.render(volume, TF, camera, settings, variant)
        assert a.image[..., 3].max() > 0.05, (cam, variant)
        assert np.array_equal(a.image, b.image), (cam, variant)  # the same samples, composited in the same order
        for key in ("samples_taken", "samples_shaded", "rays_terminated"):
            assert a.counters[key] == b.counters[key], (cam, variant, key)
        assert a.counters["bricks_skipped"] < b.counters["bricks_skipped"], (cam, variant)
        if cam != "inside":  # a box behind a perspective eye covers the whole image either way
            assert a.counters["rays_launched"] < 0.7 * b.counters["rays_launched"], (cam, variant)
        # every pixel launched on both sides: the kernel's own cut is what saves the jumps
        every = {on: Renderer(device, lanes=lanes, footprint=False, visible_box=on).render(volume, TF, camera, settings,
                                                                                           variant) for on in (True, False)}
        assert np.array_equal(every[True].image, a.image)
        assert every[True].counters["bricks_skipped"] < every[False].counters["bricks_skipped"], (cam, variant)
    # the variants that skip nothing march the whole box: no cut there
    for variant in ("BVR", "TVS"):
        a, b = cut.render(volume, TF, camera, settings, variant), whole.render(volume, TF, camera, settings, variant)
        assert a.counters == b.counters and np.array_equal(a.image, b.image)


def test_nothing_visible_launches_no_ray_and_a_box_of_visible_bricks_cuts_nothing(device):
    volume = off_centre_ball(32)
    camera = Camera.orbit_volume(volume, 40.0, 25.0)
    settings = RenderSettings(width=32, height=32, step=0.5)
    hidden = TransferFunction(points=((0.0, 0, 0, 0, 0), (1.0, 0, 0, 0, 0)), name="nothing")
    for footprint in (True, False):
        result = Renderer(device, footprint=footprint).render(volume, hidden, camera, settings, "FAST")
        assert not result.image.any() and result.counters["samples_taken"] == 0
        assert result.counters["rays_launched"] == (0 if footprint else 32 * 32)
    # everything visible: the cut box is the volume's, the same rays and jumps as without it
    everywhere = TransferFunction(points=((0.0, 1, 1, 1, 0.05), (1.0, 1, 1, 1, 0.5)), name="fog")
    a = Renderer(device).render(volume, everywhere, camera, settings, "ESS")
    b = Renderer(device, visible_box=False).render(volume, everywhere, camera, settings, "ESS")
    assert a.counters == b.counters and np.array_equal(a.image, b.image)


# ---------------------------------------------------------------- specular power
def test_integer_shininess_is_taken_by_squaring():
    assert shininess_define(32.0) == 32 and shininess_define(1) == 1
    assert shininess_define(20.5) == 0 and shininess_define(0.0) == 0 and shininess_define(4096) == 0


@pytest.mark.parametrize("shininess", [32.0, 7.0, 20.5])
def test_specular_power_matches_the_reference(renderers, shininess):
    volume = shell(24)
    settings = S.with_(shading=ShadingSettings(specular=0.6, shininess=shininess))
    camera = Camera.orbit_volume(volume, 30.0, 20.0)
    result = renderers["volume"].render(volume, TF, camera, settings, "BVR")
    assert f"-DSHININESS_INT={shininess_define(shininess)}" in result.build_options
    table = TF.step_table(volume.value_range, settings.step / TF.unit_step)
    ref = render_reference(volume, table, camera.basis(S.width, S.height), settings).image
    assert image_error(result.image, ref)["max_abs_error"] < 2e-4


# ---------------------------------------------------------------- iteration delaying
@pytest.mark.parametrize("lanes_waiting", [1, 3, 8])
def test_delay_renders_rbdvs_image_at_every_threshold(device, lanes_waiting):
    renderer = Renderer(device, lanes=8, delay_lanes=lanes_waiting)
    volume = shell(32)
    camera = Camera.orbit_volume(volume, 30.0, 20.0)
    rbdv = renderer.render(volume, TF, camera, S, "RBDV")
    delay = renderer.render(volume, TF, camera, S, "DELAY")
    assert f"-DDELAY_LANES={lanes_waiting}" in delay.build_options
    assert np.array_equal(delay.image, rbdv.image)
    for counter in ("samples_taken", "samples_shaded"):
        assert delay.counters[counter] == rbdv.counters[counter]


@pytest.mark.parametrize("waiting", [1, 16, 64])
def test_delay_on_one_ray_per_work_item_votes_over_the_group_for_rbdvs_image(device, waiting):
    renderer = Renderer(device, lanes=1, delay_lanes=waiting)
    assert renderer.group_vote and renderer.delay_shape == (8, 8)
    volume = shell(32)
    camera = Camera.orbit_volume(volume, 40.0, 25.0)
    settings = RenderSettings(width=37, height=29, step=0.5)  # groups that overhang the rect on both axes
    rbdv = renderer.render(volume, TF, camera, settings, "RBDV")
    delay = renderer.render(volume, TF, camera, settings, "DELAY")
    assert f"-DDELAY_LANES={waiting}" in delay.build_options and "-DLANES=1" in delay.build_options
    assert np.array_equal(delay.image, rbdv.image)
    for counter in ("samples_taken", "samples_shaded"):
        assert delay.counters[counter] == rbdv.counters[counter]


def test_the_sequential_baseline_delays_nothing(device):
    sequential = Renderer(device, sequential=True)
    assert not sequential.group_vote and sequential.delay_lanes == 1


def test_a_gradient_volume_that_fails_to_build_falls_back_to_six_reads(device, monkeypatch):
    from addon.core.errors import KernelBuildError
    from addon.core.render import renderer as renderer_module

    def refuse(*args, **kwargs):
        raise KernelBuildError("building gradient.cl failed: a compiler that refuses it")

    monkeypatch.setattr(renderer_module, "build_gradient", refuse)
    volume = shell(24)
    camera = Camera.orbit_volume(volume)
    result = Renderer(device).render(volume, TF, camera, S, "FAST")
    assert result.storage["gradient"]["type"] is None and "-DGRADIENT_VOLUME=0" in result.build_options
    assert any("refuses it" in note for note in result.notes)
    six = Renderer(device, gradient_volume=False).render(volume, TF, camera, S, "FAST")
    assert np.array_equal(result.image, six.image)


def _measured_storage(device, rule: dict) -> dict:
    """A measurement file whose entry for ``device``'s driver holds the storage ``rule``."""
    times = {kind: {"compact": 0.30, "float": 0.20, "volumes": ["abdomen_ct"]} for kind in rule}
    return {"source": "bench/drivers.py", "machine": "test CPU", "date": "2026-01-01", "order": [],
            "drivers": {device.platform.name.strip(): {"lanes": 8, "geomean_s": {"8": 0.2}, "storage": rule,
                                                       "storage_s": times}}}


def test_storage_follows_the_measured_rule_for_the_volumes_gradient_type(device, monkeypatch):
    from addon.core.opencl import devices

    ct = noise(np.int16, -1000, 3000)   # compact: short + short4 gradients
    byte = noise(np.uint8, 0, 255)      # compact: uchar + packed uint gradients
    camera = CAMERAS["oblique"](ct)
    monkeypatch.setattr(devices, "_measured", _measured_storage(device, {"short4": "float", "uint": "compact"}))
    follows = Renderer(device, lanes=8)
    wide = follows.render(ct, TF, camera, S, "FAST")
    assert wide.storage["type"] == "float" and wide.storage["gradient"]["type"] == "float4"
    assert "float32: measured" in wide.storage["choice"] and "0.200 s" in wide.storage["choice"]
    narrow = follows.render(byte, TF, camera, S, "FAST")
    assert narrow.storage["type"] == "uchar" and narrow.storage["choice"].startswith("compact: measured")
    forced = Renderer(device, lanes=8, compact_storage=True).render(ct, TF, camera, S, "FAST")
    assert forced.storage["type"] == "short" and "asked for" in forced.storage["choice"]
    assert np.abs(wide.image - forced.image).max() <= SAME  # the storage changes the cost, not the image
    # float32 that would not fit stays compact, and says why
    tight = Renderer(device, lanes=8, max_alloc_bytes=ct.data.size * 12)
    kept = tight.render(ct, TF, camera, S, "FAST")
    assert kept.storage["type"] == "short" and "would not fit" in kept.storage["choice"]
    # the rule was measured with a gradient volume: six reads keep compact storage
    six = Renderer(device, lanes=8, gradient_volume=False).render(ct, TF, camera, S, "FAST")
    assert six.storage["type"] == "short" and "no gradient volume" in six.storage["choice"]
    # measured on CPUs: a GPU of the same platform keeps compact storage
    gpu = type("Gpu", (), {"platform": device.platform, "type": int(devices.import_pyopencl().device_type.GPU)})()
    assert devices.preferred_storage(gpu, "short4").compact
    # a driver without a storage measurement keeps compact storage
    monkeypatch.setattr(devices, "_measured", {})
    plain = Renderer(device, lanes=8).render(ct, TF, camera, S, "FAST")
    assert plain.storage["type"] == "short" and "not measured" in plain.storage["choice"]


def test_the_storage_choice_needs_its_margin_on_every_volume_of_a_type():
    from bench.drivers import STORAGE_MARGIN, choose_storage

    def row(volume, kind, compact_s, float_s, platform="P"):
        return {"volume": volume, "variant": "FAST", "platform": platform, "lanes": 8, "compact_type": "short",
                "gradient_type": kind, "compact_s": compact_s, "float_s": float_s}

    clear = choose_storage([row("a", "short4", 0.30, 0.25), row("b", "short4", 0.20, 0.18),
                            row("c", "uint", 0.10, 0.12)])
    assert clear["P"]["storage"] == {"short4": "float", "uint": "compact"}
    assert clear["P"]["storage_s"]["short4"]["volumes"] == ["a", "b"]
    within = choose_storage([row("a", "short4", 0.30 * (STORAGE_MARGIN - 0.01), 0.30)])
    assert within["P"]["storage"]["short4"] == "compact"  # inside the noise: the standing compact stays
    split = choose_storage([row("a", "short4", 0.30, 0.20), row("b", "short4", 0.20, 0.21)])
    assert split["P"]["storage"]["short4"] == "compact"  # slower on one volume of the type: not chosen
    assert choose_storage([row("a", None, 0.3, 0.1)]) == {}  # six reads: no gradient type to decide for


# ---------------------------------------------------------------- fused gradient records
FUSABLE = {
    "int16 CT (signed, negative values)": noise(np.int16, -1000, 3000),
    # unsigned values above 32767 (span 30000: still short4): the record's top bits are not a sign
    "uint16 above 32767": noise(np.uint16, 30000, 60000),
    # 8-bit values: their separate records are three 10-bit fields (uint); fused ones are short4
    "uint8 (packed uint records when separate)": noise(np.uint8, 0, 255),
}


@pytest.mark.parametrize("lanes", [1, 8])
@pytest.mark.parametrize("case", sorted(FUSABLE))
def test_fused_records_render_the_separate_records_image(device, case, lanes):
    """Every variant samples the records' values and shades from the same records: the image and the
    counters stay those of separate records, DELAY's held lanes (shaded after others moved) included."""
    from addon.core.render.settings import CHOICES

    volume = FUSABLE[case]
    pair = {f: Renderer(device, lanes=lanes, compact_storage=True, fused_records=f, delay_lanes=min(lanes, 6))
            for f in (False, True)}
    for cam in ("oblique", "along x"):
        camera = CAMERAS[cam](volume)
        for variant in CHOICES:
            fused, separate = (pair[f].render(volume, TF, camera, S, variant) for f in (True, False))
            assert fused.storage["gradient"]["fused"] and "-DGRADIENT_FUSED=1" in fused.build_options
            assert not separate.storage["gradient"]["fused"] and "-DGRADIENT_FUSED=0" in separate.build_options
            assert separate.image[..., 3].max() > 0.05, "the view must see something"
            assert np.array_equal(fused.image, separate.image), (variant, cam,
                                                                 np.abs(fused.image - separate.image).max())
            assert fused.counters == separate.counters, variant


def test_8_bit_records_stay_separate_where_the_widened_ones_would_not_fit(device):
    """20^3 voxels: uint records take 32000 bytes and fit a 48000-byte buffer, short4 ones (64000) do not."""
    volume = FUSABLE["uint8 (packed uint records when separate)"]
    tight = Renderer(device, compact_storage=True, fused_records=True, max_alloc_bytes=48000)
    result = tight.render(volume, TF, CAMERAS["oblique"](volume), S, "FAST")
    gradient = result.storage["gradient"]
    assert (gradient["type"], gradient["fused"], gradient["separate_type"]) == ("uint", False, "uint")
    assert "would not fit" in gradient["records"] and "not fused" in gradient["reason"]
    assert "-DGRADIENT_FUSED=0" in result.build_options


def _measured_records(device, rule: dict) -> dict:
    """A measurement file whose entry for ``device``'s driver holds the records ``rule``."""
    times = {kind: {"separate": 0.25, "fused": 0.20, "volumes": ["abdomen_ct"]} for kind in rule}
    return {"source": "bench/drivers.py", "machine": "test CPU", "date": "2026-01-01", "order": [],
            "drivers": {device.platform.name.strip(): {"lanes": 8, "geomean_s": {"8": 0.2}, "records": rule,
                                                       "records_s": times}}}


def test_records_fuse_where_measured_faster_per_gradient_type_and_only_integer_records(device, monkeypatch):
    from addon.core.opencl import devices

    ct, byte = noise(np.int16, -1000, 3000), noise(np.uint8, 0, 255)
    camera = CAMERAS["oblique"](ct)
    monkeypatch.setattr(devices, "_measured", _measured_records(device, {"short4": "fused"}))
    follows = Renderer(device, compact_storage=True)
    fused = follows.render(ct, TF, camera, S, "FAST").storage["gradient"]
    assert fused["fused"] and fused["records"].startswith("fused: measured") and "0.200 s" in fused["records"]
    packed = follows.render(byte, TF, camera, S, "FAST").storage["gradient"]  # uint records: measured apart
    assert packed["type"] == "uint" and not packed["fused"] and "uint records not measured" in packed["records"]
    monkeypatch.setattr(devices, "_measured", _measured_records(device, {"short4": "separate", "uint": "fused"}))
    both = Renderer(device, compact_storage=True)
    widened = both.render(byte, TF, camera, S, "FAST").storage["gradient"]
    assert widened["type"] == "short4" and widened["fused"] and "for uint records" in widened["records"]
    assert not both.render(ct, TF, camera, S, "FAST").storage["gradient"]["fused"]  # its own type's rule
    monkeypatch.setattr(devices, "_measured", _measured_records(device, {"short4": "fused"}))
    asked = Renderer(device, compact_storage=True, fused_records=False).render(ct, TF, camera, S, "FAST")
    assert not asked.storage["gradient"]["fused"] and "asked for" in asked.storage["gradient"]["records"]
    floats = Renderer(device, compact_storage=False, fused_records=True).render(ct, TF, camera, S, "FAST")
    assert floats.storage["gradient"]["type"] == "float4" and not floats.storage["gradient"]["fused"]
    assert "only the integer records" in floats.storage["gradient"]["records"]
    monkeypatch.setattr(devices, "_measured", _measured_records(device, {"short4": "separate"}))
    kept = Renderer(device, compact_storage=True).render(ct, TF, camera, S, "FAST").storage["gradient"]
    assert not kept["fused"] and kept["records"].startswith("separate: measured")
    gpu = type("Gpu", (), {"platform": device.platform, "type": int(devices.import_pyopencl().device_type.GPU)})()
    assert devices.preferred_records(gpu, "short4")[0] is False
    monkeypatch.setattr(devices, "_measured", {})
    plain = Renderer(device, compact_storage=True).render(ct, TF, camera, S, "FAST").storage["gradient"]
    assert not plain["fused"] and "not measured" in plain["records"]


def test_the_records_choice_needs_its_margin_on_every_volume():
    from bench.drivers import RECORDS_MARGIN, choose_records

    def row(volume, separate_s, fused_s, platform="P"):
        return {"volume": volume, "variant": "FAST", "platform": platform, "lanes": 8, "values": "short",
                "gradient_type": "short4", "separate_s": separate_s, "fused_s": fused_s}

    clear = choose_records([row("a", 0.30, 0.25), row("b", 0.20, 0.18), row("a", 0.1, 0.1, platform="Q")])
    assert clear["P"]["records"] == {"short4": "fused"} and clear["Q"]["records"] == {"short4": "separate"}
    assert clear["P"]["records_s"]["short4"]["volumes"] == ["a", "b"]
    within = choose_records([row("a", 0.30 * (RECORDS_MARGIN - 0.01), 0.30)])
    assert within["P"]["records"]["short4"] == "separate"  # inside the noise: separate records stay
    split = choose_records([row("a", 0.30, 0.20), row("b", 0.20, 0.21)])
    assert split["P"]["records"]["short4"] == "separate"  # slower on one volume: not chosen
    assert choose_records([]) == {}


# ---------------------------------------------------------------- lanes left waiting
def test_lane_use_counts_the_trips_of_each_packets_busiest_lane():
    from addon.core.render.renderer import lane_use

    counts = np.zeros((2, 10, 4), np.int32)
    counts[0, :8, 0] = 5                     # one full packet, all lanes equally busy: 8 x 5 trips used
    counts[0, 8, 0], counts[0, 8, 2] = 2, 2  # the row's last packet: one lane (4 trips) and 7 idle lanes
    counts[1, 3, 0] = 8                      # one busy lane in a packet of 8: 8 of 64 lane-trips used
    use = lane_use(counts, 8)
    assert use == pytest.approx((40 + 4 + 8) / (8 * (5 + 4 + 8)))
    assert lane_use(counts, 1) is None
    assert lane_use(np.full((1, 16, 4), 3, np.int32), 8) == 1.0


def test_lane_use_of_packets_over_two_rows():
    from addon.core.render.renderer import lane_use

    counts = np.zeros((3, 5, 4), np.int32)
    counts[0:2, 0:4, 0] = 6                  # one 4x2 packet, all lanes equally busy: 8 x 6 trips used
    counts[0, 4, 0] = 3                      # the row's last packet: 1 busy lane of 8 for 3 trips
    counts[2, 0, 2] = 2                      # the last row's packet: 1 lane jumping for 2 trips (row 4 padded)
    assert lane_use(counts, 8, 2) == pytest.approx((48 + 3 + 2) / (8 * (6 + 3 + 2)))
    # the same pixels as rows of eight: two packets each pad columns 5..7, the first is busy 6 trips
    assert lane_use(counts, 8) == pytest.approx((48 + 3 + 2) / (8 * (6 + 6 + 2)))
    assert lane_use(np.full((4, 4, 4), 3, np.int32), 8, 4) == 1.0  # 2x4 packets tile it exactly


def test_every_packet_shape_casts_the_same_rays(device):
    # a rect that no shape tiles (the packets overhang both edges), every variant, with skipping
    volume = shell(32)
    camera = Camera.orbit_volume(volume, 40.0, 25.0)
    settings = RenderSettings(width=37, height=29, step=0.5)
    shapes = {(8, 1): Renderer(device, lanes=8, packet_rows=1), (8, 2): Renderer(device, lanes=8, packet_rows=2),
              (8, 4): Renderer(device, lanes=8, packet_rows=4), (4, 2): Renderer(device, lanes=4, packet_rows=2)}
    for variant in ("BVR", "ERT", "ESS", "TVS", "RBDV", "DELAY", "FAST"):
        results = {shape: r.render(volume, TF, camera, settings, variant) for shape, r in shapes.items()}
        base = results[(8, 1)]
        _x0, _y0, rw, rh = base.rect
        assert rw % 2 and rh % 2, base.rect  # 27 x 27: the test needs packets over both edges of the rect
        for shape, res in results.items():
            assert np.abs(res.image - base.image).max() <= 1e-6, (variant, shape)  # measured: 0
            for key in ("samples_taken", "samples_shaded", "bricks_skipped", "rays_terminated"):
                assert res.counters[key] == base.counters[key], (variant, shape, key)
    # the shape is the renderer's, recorded with its reason
    assert shapes[(8, 2)].info["packet"] == [4, 2] and shapes[(8, 4)].info["packet"] == [2, 4]
    assert all(r.info["packet_reason"] for r in shapes.values())
    with pytest.raises(SettingsError, match="does not divide"):
        Renderer(device, lanes=8, packet_rows=3)
    assert Renderer(device, lanes=1, packet_rows=2).packet_rows == 1  # one ray per work-item: no packet


@pytest.mark.parametrize("camera", [
    # along x exactly: rays parallel to the y and z faces (the slab test's d == 0 branch), the rect's
    # margin pixels outside them
    lambda v: Camera.orbit_volume(v, 0.0, 0.0, projection="orthographic"),
    lambda v: Camera.orbit_volume(v, 90.0, 0.0, projection="orthographic"),
    lambda v: Camera.orbit_volume(v, 33.0, -21.0),  # perspective: every ray its own direction
], ids=["ortho-x", "ortho-y", "perspective"])
def test_packets_cast_the_rays_of_cast_ray(device, camera):
    # lanes.h casts a packet's rays on whole vectors; they must be volray.h's cast_ray, lane for lane.
    # sample_only.cl with one ray per work-item calls cast_ray itself: the independent count.
    from bench.limit import sample_only

    volume = shell(24)
    settings = RenderSettings(width=41, height=35, step=0.5)
    one, packets = Renderer(device, lanes=1), Renderer(device, lanes=8, packet_rows=2)
    cam = camera(volume)
    scalar = sample_only(packets, volume, cam, settings, repeats=1, lanes=1)["samples"]
    assert scalar > 0
    assert sample_only(packets, volume, cam, settings, repeats=1, lanes=8)["samples"] == scalar
    for variant in ("BVR", "FAST"):
        a = one.render(volume, TF, cam, settings, variant)
        b = packets.render(volume, TF, cam, settings, variant)
        assert np.abs(a.image - b.image).max() <= 1e-6, variant  # measured: 0
        for key in ("samples_taken", "samples_shaded", "bricks_skipped", "rays_terminated"):
            assert a.counters[key] == b.counters[key], (variant, key)
        if variant == "BVR":
            assert b.counters["samples_taken"] == scalar


def test_the_packet_shape_follows_what_was_measured(device):
    from addon.core.opencl import devices

    if not int(device.type) & int(devices.import_pyopencl().device_type.CPU):
        pytest.skip("packet shapes are measured on CPU drivers")
    name = device.platform.name.strip()
    entry = {"lanes": 8, "packet_rows": 2, "packet_lanes": 8, "packet_s": {"1": 0.20, "2": 0.18, "4": 0.19},
             "packet_lane_use": {"1": 0.93, "2": 0.96, "4": 0.96}}
    measured = {"drivers": {name: entry}, "source": "bench/drivers.py", "machine": "M", "date": "D"}
    choice = devices.preferred_packet(device, 8, measured)
    assert choice.rows == 2 and "4x2 pixels per packet" in choice.reason and "lane use 0.96" in choice.reason
    assert devices.preferred_packet(device, 4, measured).rows == 1       # measured at 8 lanes, not 4
    assert devices.preferred_packet(device, 1, measured).rows == 1       # one ray per work-item
    assert "not measured" in devices.preferred_packet(device, 8, {"drivers": {}}).reason
    broken = {"drivers": {name: {**entry, "packet_rows": 3}}}
    assert devices.preferred_packet(device, 8, broken).rows == 1         # not a divisor of the lanes
    gpu = type("Gpu", (), {"platform": device.platform, "type": int(devices.import_pyopencl().device_type.GPU)})()
    assert devices.preferred_packet(gpu, 8, measured).rows == 1


def _machine(cpu: str, storage: str, name: str) -> dict:
    """One CPU model's entry of cpu_drivers.json: ``name``'s driver at 8 lanes, uint storage ``storage``."""
    return {"cpu": cpu, "source": "bench/drivers.py", "machine": f"{cpu}, 2 logical cores", "date": "2026-01-01",
            "order": [name], "drivers": {name: {"lanes": 8, "geomean_s": {"8": 0.2}, "storage": {"uint": storage},
                                                "storage_s": {"uint": {"compact": 0.3, "float": 0.2}}}}}


def test_the_defaults_follow_the_entry_measured_on_the_devices_cpu(device, tmp_path):
    from addon.core.opencl import devices

    if not int(device.type) & int(devices.import_pyopencl().device_type.CPU):
        pytest.skip("the drivers part measures CPU drivers")
    name, cpu = device.platform.name.strip(), devices.cpu_model(device)
    assert cpu and not cpu.startswith("pthread-") and devices.cpu_model_name("pthread-AMD EPYC") == "AMD EPYC"
    path = tmp_path / "cpu_drivers.json"
    path.write_text(json.dumps({"machines": [_machine("Other CPU", "compact", name), _machine(cpu, "float", name)]}))
    mine = devices.measured_cpu_drivers(path, device)
    assert mine["cpu"] == cpu and mine["matched"]
    choice = devices.preferred_storage(device, "uint", mine)
    assert not choice.compact and f"on {cpu}, 2 logical cores" in choice.reason and "not measured" not in choice.reason
    # a CPU no entry was measured on takes the first entry, and its reasons say so
    path.write_text(json.dumps({"machines": [_machine("Other CPU", "compact", name)]}))
    other = devices.measured_cpu_drivers(path, device)
    assert other["cpu"] == "Other CPU" and not other["matched"]
    reason = devices.preferred_storage(device, "uint", other).reason
    assert reason.startswith("compact: measured") and f"this CPU ({cpu}) was not measured" in reason
    # one machine's choice without "machines" (the file's earlier layout) is that choice, on any CPU
    path.write_text(json.dumps(_machine("Other CPU", "float", name)))
    assert not devices.preferred_storage(device, "uint", devices.measured_cpu_drivers(path, device)).compact


def test_saving_a_choice_replaces_only_its_own_cpus_entry(tmp_path):
    from bench.drivers import save_choice

    pocl = "Portable Computing Language"
    path = tmp_path / "cpu_drivers.json"
    old = {k: v for k, v in _machine("Intel(R) Xeon(R) Processor @ 2.00GHz", "compact", pocl).items() if k != "cpu"}
    path.write_text(json.dumps(old))  # one machine's choice, the earlier layout: its CPU from its machine text

    def results(lanes: int) -> dict:
        return {"settings": {"width": 512, "height": 512, "step": 0.5, "repeats": 3}, "volumes": ["engine_ct"],
                "variants": ["FAST"], "devices": {pocl: {"name": "pthread-AMD EPYC"}},
                "choice": {"drivers": {pocl: {"lanes": lanes, "geomean_s": {str(lanes): 0.1}}}, "order": [pocl]}}

    host = {"cpu": "AMD EPYC", "cores": 2, "date": "2026-12-21"}
    save_choice(results(8), host, path)
    first = json.loads(path.read_text())["machines"]
    assert [m["cpu"] for m in first] == ["Intel(R) Xeon(R) Processor @ 2.00GHz", "AMD EPYC"]
    assert first[0]["drivers"] == old["drivers"]
    save_choice(results(16), host, path)  # the same CPU again: its entry replaced in place, the other kept
    again = json.loads(path.read_text())["machines"]
    assert [m["cpu"] for m in again] == [m["cpu"] for m in first] and again[0] == first[0]
    assert again[1]["drivers"][pocl]["lanes"] == 16


def test_a_quick_runs_drivers_file_is_not_saved_as_the_choice(tmp_path, monkeypatch):
    from addon.core.opencl import devices
    from bench.drivers import main

    target = tmp_path / "cpu_drivers.json"
    monkeypatch.setattr(devices, "MEASURED_PATH", target)
    quick = tmp_path / "drivers.json"
    quick.write_text(json.dumps({"host": {"cpu": "AMD EPYC"}, "volumes": ["engine_like"], "choice": {"drivers": {}}}))
    assert main(["--save-choice-from", str(quick)]) == 2 and not target.exists()
    assert main(["--save-choice-from", str(tmp_path / "missing.json")]) == 2 and not target.exists()


def test_the_packet_choice_needs_its_margin():
    from bench.drivers import PACKET_MARGIN, choose_packet

    def rows(platform, times, use=(0.9, 0.95, 0.95)):
        out = []
        for case in ("a", "b"):
            for n, t, u in zip((1, 2, 4), times, use):
                out.append({"volume": case, "variant": "FAST", "platform": platform, "lanes": 8, "packet_rows": n,
                            "kernel_s": t, "lane_use": u, "max_abs_diff": 0.0})
        return out

    clear = choose_packet(rows("P", (0.30, 0.25, 0.27)))["P"]
    assert clear["packet_rows"] == 2 and clear["packet_cases"] == 2 and clear["packet_lanes"] == 8
    assert clear["packet_lane_use"]["2"] == pytest.approx(0.95)
    close = choose_packet(rows("P", (0.30, 0.30 / (PACKET_MARGIN * 0.999), 0.31)))["P"]
    assert close["packet_rows"] == 1  # within the margin: one row stays
    assert choose_packet(rows("P", (None, 0.2, 0.2))) == {}  # one row never rendered: nothing to compare with
    # the choice file gets the shape only at the lanes the driver was chosen for
    from bench.drivers import choose

    lanes_rows = [{"volume": v, "variant": var, "platform": "P", "lanes": n, "kernel_s": t}
                  for v in ("a", "b") for var in ("FAST", "AUTO") for n, t in ((1, 0.9), (8, 0.3))]
    merged = choose({"rows": lanes_rows, "packet_rows": rows("P", (0.30, 0.25, 0.27))})
    assert merged["drivers"]["P"]["packet_rows"] == 2 and any("packets of 4x2" in r for r in merged["reasons"])
    other = [{**r, "lanes": 4} for r in rows("P", (0.30, 0.25, 0.27))]
    assert "packet_rows" not in choose({"rows": lanes_rows, "packet_rows": other})["drivers"]["P"]


def test_a_committed_choice_changes_only_where_a_run_beats_it_by_its_margin(device, tmp_path):
    from addon.core.opencl import devices
    from bench.drivers import (
        LANES_MARGIN,
        MARGIN,
        PACKET_MARGIN,
        RECORDS_MARGIN,
        STORAGE_MARGIN,
        choose,
        choose_packet,
        choose_records,
        choose_storage,
        committed_choice,
    )

    p, q = "P", "Q"
    committed = {"order": [q, p], "drivers": {
        p: {"lanes": 16, "storage": {"short4": "float"}, "records": {"short4": "fused"}, "packet_rows": 4,
            "packet_lanes": 8},
        q: {"lanes": 8, "storage": {"short4": "odd"}}}}  # a value that is no option: the fixed default stands

    def storage(compact_s, float_s, platform=p):
        return {"volume": "a", "variant": "FAST", "platform": platform, "lanes": 8, "compact_type": "short",
                "gradient_type": "short4", "compact_s": compact_s, "float_s": float_s}

    # float32 committed: compact must now beat it by the margin, the way float32 had to beat compact
    kept = choose_storage([storage(0.30 / (STORAGE_MARGIN - 0.02), 0.30)], committed)[p]
    assert kept["storage"]["short4"] == "float"
    assert kept["storage_s"]["short4"]["standing"] == "float" and kept["storage_s"]["short4"]["standing_from"] == "committed"
    assert choose_storage([storage(0.30 / (STORAGE_MARGIN + 0.02), 0.30)], committed)[p]["storage"]["short4"] == "compact"
    assert choose_storage([storage(0.30 / (STORAGE_MARGIN - 0.02), 0.30)])[p]["storage"]["short4"] == "compact"
    odd = choose_storage([storage(0.30, 0.30 / (STORAGE_MARGIN - 0.02), q)], committed)[q]
    assert odd["storage"]["short4"] == "compact" and odd["storage_s"]["short4"]["standing_from"] == "standing"

    def records(separate_s, fused_s):
        return {"volume": "a", "variant": "FAST", "platform": p, "lanes": 8, "values": "short",
                "gradient_type": "short4", "separate_s": separate_s, "fused_s": fused_s}

    assert choose_records([records(0.30, 0.30 * (RECORDS_MARGIN - 0.02))], committed)[p]["records"]["short4"] == "fused"
    assert choose_records([records(0.30, 0.30 * (RECORDS_MARGIN + 0.02))], committed)[p]["records"]["short4"] == "separate"

    def shapes(times, lanes=8):
        return [{"volume": case, "variant": "FAST", "platform": p, "lanes": lanes, "packet_rows": n, "kernel_s": t,
                 "lane_use": 0.9, "max_abs_diff": 0.0} for case in ("a", "b") for n, t in zip((1, 2, 4), times)]

    close = (0.30, 0.25 / (PACKET_MARGIN - 0.01), 0.25)  # 4 x 2 a little faster than the committed 2 x 4
    assert choose_packet(shapes(close), committed)[p]["packet_rows"] == 4
    assert choose_packet(shapes(close))[p]["packet_rows"] == 2  # against one row, the fastest shape
    assert choose_packet(shapes((0.30, 0.25 / (PACKET_MARGIN + 0.01), 0.25)), committed)[p]["packet_rows"] == 2
    # a shape committed at other lanes is not this one's standing: one row is
    assert choose_packet(shapes(close, lanes=16), committed)[p]["packet_standing"] == 1

    def lanes_rows(times):
        return [{"volume": v, "variant": var, "platform": platform, "lanes": n, "kernel_s": t}
                for v in ("a", "b") for var in ("FAST", "AUTO") for (platform, n), t in times.items()]

    # the committed 16 lanes and the committed driver Q stay within their margins; the fixed defaults would not
    p16 = 0.30 / (LANES_MARGIN - 0.02)  # a little faster than 8 lanes: not enough to leave the fixed 8
    times = {(p, 8): 0.30, (p, 16): p16, (q, 8): p16 * (MARGIN - 0.02)}  # Q a little slower than P
    held = choose({"rows": lanes_rows(times), "committed": committed})
    fixed = choose({"rows": lanes_rows(times)})
    assert held["drivers"][p]["lanes"] == 16 and fixed["drivers"][p]["lanes"] == 8
    assert held["order"][0] == q and "the committed default" in held["reasons"][-1]
    assert any("another count than the committed 16" in r for r in held["reasons"])
    # the committed entry is this CPU's only: another CPU's entry is no standing
    name, cpu = device.platform.name.strip(), devices.cpu_model(device)
    path = tmp_path / "cpu_drivers.json"
    mine = {"cpu": cpu, "date": "2026-01-01", "order": [name], "drivers": {name: {"lanes": 8, "packet_rows": 2}}}
    path.write_text(json.dumps({"machines": [{**mine, "cpu": "Other CPU"}, mine]}))
    got = committed_choice([(name, device)], path)
    assert got["cpu"] == cpu and got["drivers"][name]["packet_rows"] == 2 and got["order"] == [name]
    path.write_text(json.dumps({"machines": [{**mine, "cpu": "Other CPU"}]}))
    assert committed_choice([(name, device)], path) == {}
    assert committed_choice([], path) == {}


def test_renders_report_their_lane_use(device):
    volume = shell(32)
    camera = Camera.orbit_volume(volume, 30.0, 20.0)
    packets = Renderer(device, lanes=8)
    fast = packets.render(volume, TF, camera, S, "FAST").counters["lane_use"]
    bvr = packets.render(volume, TF, camera, S, "BVR").counters["lane_use"]
    assert 0.0 < fast < bvr <= 1.0  # ERT and the jumps end lanes of a packet at different trips
    assert packets.render(volume, TF, camera, S, "DELAY").counters["lane_use"] is None
    assert Renderer(device, lanes=1).render(volume, TF, camera, S, "FAST").counters["lane_use"] is None


def test_pocl_gets_a_work_group_shape_of_its_own(device):
    from addon.core.render.renderer import POCL_LOCAL_SIZE, default_local_size

    renderer = Renderer(device)
    if device.platform.name.strip() == "Portable Computing Language":
        assert renderer.local_size == POCL_LOCAL_SIZE and renderer.info["local_size"] == list(POCL_LOCAL_SIZE)
    assert Renderer(device, local_size=(4, 2)).local_size == (4, 2)  # asked for: kept
    assert Renderer(device, sequential=True).local_size == (1, 1)
    assert default_local_size(device) in (POCL_LOCAL_SIZE, None)


#: A child process renders 16-lane packets (one AVX-512 register) against 8-lane ones: PoCL 3.0 once
#: crashed at 16 on an AVX2 EPYC, and a crash must not take the test session with it.
_SIXTEEN_LANES = """
import json
import numpy as np
from addon.core.volumes import phantoms
from addon.core.render.camera import Camera
from addon.core.opencl.devices import choose_device
from addon.core.render.renderer import Renderer
from addon.core.render.settings import RenderSettings
from addon.core.look.first_look import preset_for
from tests.volumes import TF, shell

device = choose_device().device
volume = shell(32)
camera = Camera.orbit_volume(volume, 40.0, 25.0)
base = Renderer(device, lanes=8, packet_rows=2)
shapes = {rows: Renderer(device, lanes=16, packet_rows=rows) for rows in (1, 4)}
out = {"info": {rows: r.info["packet"] for rows, r in shapes.items()}, "cases": []}
# every variant at 4 x 4 on the dense layout; BVR and FAST also at 16 x 1 and on the sparse layout
# (each case is a build of its own, which takes seconds on PoCL)
cases = [("dense", v, 4) for v in ("BVR", "ERT", "ESS", "TVS", "RBDV", "DELAY", "FAST")]
cases += [(layout, v, rows) for layout, rows in (("dense", 1), ("sparse", 4)) for v in ("BVR", "FAST")]
for layout, variant, rows in cases:
    settings = RenderSettings(width=37, height=29, step=0.5, layout=layout)
    a = base.render(volume, TF, camera, settings, variant)
    b = shapes[rows].render(volume, TF, camera, settings, variant)
    keys = ("samples_taken", "samples_shaded", "bricks_skipped", "rays_terminated")
    out["cases"].append({"case": [layout, variant, rows], "diff": float(np.abs(a.image - b.image).max()),
                         "counters": [[a.counters[k], b.counters[k]] for k in keys],
                         "lanes16": "-DLANES=16" in b.build_options})
# 16-bit values in fused records: each lane's eight corner records are loaded into the Grid
ct = phantoms.abdomen_like(24)
tf, cam = preset_for(ct), Camera.orbit_volume(ct)
# compact storage as asked: float32, which cpu_drivers.json may choose for 16-bit volumes, has no records to fuse
fused = [Renderer(device, lanes=n, packet_rows=rows, fused_records=True, compact_storage=True)
         for n, rows in ((8, 2), (16, 4))]
settings = RenderSettings(width=37, height=29, step=0.5)
for variant in ("BVR", "FAST"):
    a, b = (r.render(ct, tf, cam, settings, variant) for r in fused)
    assert a.storage["gradient"]["fused"] and b.storage["gradient"]["fused"]
    out["cases"].append({"case": ["fused", variant, 4], "diff": float(np.abs(a.image - b.image).max()),
                         "counters": [[a.counters[k], b.counters[k]] for k in keys],
                         "lanes16": "-DLANES=16" in b.build_options})
print(json.dumps(out))
"""


def test_sixteen_lanes_cast_the_same_rays_as_eight():
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", _SIXTEEN_LANES], cwd=root, capture_output=True, text=True,
                          timeout=900, check=False)
    if done.returncode < 0:  # the driver crashed: the renderer uses 16 only where bench/drivers.py probed it
        pytest.skip(f"the OpenCL driver crashed at 16 lanes here (signal {-done.returncode}); bench/drivers.py "
                    "probes 16 in a child process and leaves it out where it does not survive")
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["info"] == {"1": [16, 1], "4": [4, 4]}
    assert len(out["cases"]) == 7 + 4 + 2
    for case in out["cases"]:
        assert case["lanes16"], case["case"]
        assert case["diff"] <= 1e-6, case  # measured: 0
        assert all(a == b for a, b in case["counters"]), case


def test_a_packet_holds_one_of_the_lane_counts_the_kernels_build(device):
    with pytest.raises(SettingsError, match="lanes 3"):
        Renderer(device, lanes=3)


def test_the_lanes_stage_renders_each_count_at_its_squarest_packet():
    from bench.drivers import LANES, square_rows

    assert {n: square_rows(n) for n in (1, 4, 8, 16)} == {1: 1, 4: 2, 8: 2, 16: 4}
    assert 16 in LANES and all(n % square_rows(n) == 0 for n in LANES)


def test_a_lane_count_whose_probe_dies_is_reported_with_its_signal():
    import subprocess

    from bench.drivers import probe_lanes

    def run(returncode: int, stderr: str = ""):
        return lambda cmd, **kw: subprocess.CompletedProcess(cmd, returncode, "", stderr)

    assert probe_lanes("Portable Computing Language", 16, run=run(0)) is None
    assert "killed by signal 11" in probe_lanes("Portable Computing Language", 16, run=run(-11))
    why = probe_lanes("X", 16, run=run(2, "noise\nFAST (dense) at 16 lanes: a non-finite pixel\n"))
    assert "exit status 2" in why and why.endswith("a non-finite pixel")

    def hang(cmd, **kw):
        raise subprocess.TimeoutExpired(cmd, kw["timeout"])

    assert "did not finish" in probe_lanes("X", 16, run=hang)


# ---------------------------------------------------------------- the table's visible span
def _classified_tau(table: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The optical depth kernels/volray.h's classify gives, in float32 (NaN: 0)."""
    s = s.astype(np.float32)
    f = s * np.float32(LUT_SIZE - 1)
    safe = np.where(np.isnan(f), 0, f)
    i = np.minimum(np.trunc(safe).astype(np.int64), LUT_SIZE - 2)
    w = (safe - i.astype(np.float32)).astype(np.float32)
    a, b = table[i, 3], table[i + 1, 3]
    tau = (a + (b - a) * w).astype(np.float32)
    return np.where(np.isnan(f), np.float32(0), tau), f


def _entry(i: int) -> float:
    return i / (LUT_SIZE - 1)


#: Tables and the span each must get: its bounds (None: finite, to be checked for tightness).
SPAN_TABLES = {
    "ramp from mid-range": (((0.0, 0, 0, 0, 0), (0.4, 0, 0, 0, 0), (1.0, 1, 1, 1, 0.8)), (None, np.inf)),
    "bump in the middle": (((0.0, 1, 1, 1, 0), (0.3, 1, 1, 1, 0), (0.35, 1, 1, 1, 0.6), (0.4, 1, 1, 1, 0),
                            (1.0, 1, 1, 1, 0)), (None, None)),
    "visible from entry 2": (((0.0, 0, 0, 0, 0), (_entry(1), 0, 0, 0, 0), (_entry(2), 0, 0, 0, 0.5),
                              (1.0, 0, 0, 0, 0.5)), (1.0, np.inf)),
    "visible from entry 1": (((0.0, 0, 0, 0, 0), (_entry(1), 0, 0, 0, 0.5), (1.0, 0, 0, 0, 0.5)),
                             (-np.inf, np.inf)),
    "visible up to entry L - 3": (((0.0, 0, 0, 0, 0.2), (_entry(LUT_SIZE - 3), 0, 0, 0, 0.2),
                                   (_entry(LUT_SIZE - 2), 0, 0, 0, 0), (1.0, 0, 0, 0, 0)), (-np.inf, LUT_SIZE - 2)),
    "visible up to entry L - 2": (((0.0, 0, 0, 0, 0.2), (_entry(LUT_SIZE - 2), 0, 0, 0, 0.2), (1.0, 0, 0, 0, 0)),
                                  (-np.inf, np.inf)),
    "nothing visible": (((0.0, 1, 0, 0, 0), (1.0, 0, 1, 0, 0)), (0.0, 0.0)),
    "all visible": (((0.0, 1, 1, 1, 0.3), (1.0, 1, 1, 1, 0.3)), (-np.inf, np.inf)),
}


@pytest.mark.parametrize("name", sorted(SPAN_TABLES))
def test_every_sample_with_optical_depth_lies_in_the_tables_visible_span(name):
    points, expected = SPAN_TABLES[name]
    table = TransferFunction(points=points).step_table((0.0, 1.0), 0.5)
    lo, hi = visible_span(table)
    for got, want in zip((lo, hi), expected):
        assert np.isfinite(got) if want is None else got == want
    entries = np.arange(LUT_SIZE, dtype=np.float64)
    # every entry edge and its float32 neighbours, a dense sweep, values a rounding error outside 0..1
    # (not a whole entry below 0: the kernels would read before the table, and no storage makes those)
    edges = np.concatenate([entries / (LUT_SIZE - 1), np.linspace(-1e-4, 1.0 + 1e-3, 200_001)]).astype(np.float32)
    s = np.concatenate([edges, np.nextafter(edges, np.float32(-1)), np.nextafter(edges, np.float32(2)),
                        np.float32([np.nan, -1e-7, 1.0 + 1e-7])])
    tau, f = _classified_tau(table, s)
    inside = (f >= np.float32(lo)) & (f < np.float32(hi))
    assert not np.any(tau[~inside] != 0), "a sample outside the span has optical depth"
    # tight: within one entry of each finite bound some sample has depth
    if np.isfinite(lo) and lo < hi:
        assert np.any(tau[(f >= lo) & (f < lo + 1)] > 0)
    if np.isfinite(hi) and lo < hi:
        assert np.any(tau[(f >= hi - 1) & (f < hi)] > 0)


SPAN_CASES = {
    "float32 shell": shell(),
    "uint8 noise": noise(np.uint8, 0, 255),
    "int16 CT noise": noise(np.int16, -1000, 3000),
}


@pytest.fixture(scope="module")
def span_renderers(device) -> dict[bool, Renderer]:
    return {on: Renderer(device, compact_storage=True, table_span=on) for on in (True, False)}


@pytest.mark.parametrize("variant", ["BVR", "TVS", "FAST", "DELAY"])
@pytest.mark.parametrize("case", sorted(SPAN_CASES))
def test_the_span_test_keeps_the_image_to_the_bit(span_renderers, case, variant):
    volume = SPAN_CASES[case]
    tf = TransferFunction(points=SPAN_TABLES["bump in the middle"][0])
    camera = Camera.orbit_volume(volume, 30.0, 20.0)
    on, off = (span_renderers[state].render(volume, tf, camera, S, variant) for state in (True, False))
    assert "-DLUT_SPAN=1" in on.build_options and "-DLUT_SPAN=0" in off.build_options
    assert on.image.max() > 0.05
    assert np.array_equal(on.image, off.image)
    assert on.counters == off.counters


@pytest.mark.parametrize("lanes", [1, 8])
def test_packets_outside_the_span_skip_the_table(device, monkeypatch, lanes):
    # The span the host computes decides: told that nothing is visible, the kernel never reads the
    # table and renders nothing; told that everything may be, it renders the image of the true span.
    import addon.core.render.renderer as renderer_module

    volume = shell()
    camera = Camera.orbit_volume(volume, 30.0, 20.0)
    true_span = Renderer(device, lanes=lanes).render(volume, TF, camera, S, "TVS")
    assert true_span.image[..., 3].max() > 0.5
    monkeypatch.setattr(renderer_module, "visible_span", lambda table: (0.0, 0.0))
    empty = Renderer(device, lanes=lanes).render(volume, TF, camera, S, "TVS")
    assert not empty.image.any() and empty.counters["samples_shaded"] == 0
    assert empty.counters["samples_taken"] == true_span.counters["samples_taken"]
    monkeypatch.setattr(renderer_module, "visible_span", lambda table: (-np.inf, np.inf))
    everything = Renderer(device, lanes=lanes).render(volume, TF, camera, S, "TVS")
    assert np.array_equal(everything.image, true_span.image)
