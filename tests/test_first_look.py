"""The automatic transfer function shows the object, not a background that is not the minimum."""

from __future__ import annotations

import numpy as np

from addon.core.look.first_look import fit_onset, histogram, preset_for, preset_onset
from addon.core.look.transfer import preset
from addon.core.opencl.devices import choose_device
from addon.core.render.camera import Camera
from addon.core.render.renderer import Renderer
from addon.core.render.settings import RenderSettings
from addon.core.volumes.sparse import from_dense
from addon.core.volumes.volume import Volume


def cube_in_noise(background: float, noise: float, seed: int = 0) -> Volume:
    """A bright cube in a noisy background at ``background`` (uint8, like a raw industrial CT)."""
    rng = np.random.default_rng(seed)
    data = np.clip(rng.normal(background, noise, (48, 48, 48)), 0, 255)
    data[16:32, 16:32, 16:32] = np.clip(rng.normal(200, noise, (16, 16, 16)), 0, 255)
    data[0, 0, 0], data[-1, -1, -1] = 0, 255  # the full range, so the background is not the minimum
    return Volume(data.astype(np.uint8), name="cube")


def test_a_noisy_background_above_the_preset_onset_is_made_clear():
    volume = cube_in_noise(70, 12)
    tf = preset_for(volume)
    look = tf.meta["first_look"]
    assert not look["kept"] and look["preset_onset"] == 0.2
    assert 70 / 255 < look["onset"] < 200 / 255, look
    assert "first valley" in look["reason"] and "would show as fog" in look["reason"]
    # the background now classifies clear, the cube does not
    table = tf.step_table(volume.value_range, 1.0)

    def entry(value: float) -> float:
        return table[round(value / 255 * (len(table) - 1)), 3]

    assert entry(70 + 3 * 12) == 0 and entry(200) > 0
    assert preset("industrial-ct").step_table(volume.value_range, 1.0)[round(106 / 255 * 1023), 3] > 0


def test_the_background_really_disappears_from_the_image():
    volume = cube_in_noise(70, 12)
    renderer = Renderer(choose_device().device)
    settings = RenderSettings(width=32, height=32)
    camera = Camera.orbit_volume(volume, 0.0, 0.0, projection="orthographic")  # the box face spans pixels 7..25
    corner = (16, 9)  # a pixel whose ray crosses the box but only background
    fog = renderer.render(volume, preset("industrial-ct"), camera, settings, "FAST").image
    clear = renderer.render(volume, preset_for(volume), camera, settings, "FAST").image
    assert fog[corner][3] > 0.5, "the preset alone shows the background as fog"
    assert clear[corner][3] < 0.02 and clear[16, 16, 3] > 0.5


def test_a_clear_background_keeps_the_preset():
    volume = cube_in_noise(0, 1)
    tf = preset_for(volume)
    assert tf.meta["first_look"]["kept"] and tf.points == preset("industrial-ct").points


def test_exact_zero_fog_keeps_the_smoke_preset_and_a_zero_spike_is_cut_just_above():
    fog = np.zeros((40, 40, 40), np.float32)
    fog[10:30, 10:30, 10:30] = np.random.default_rng(1).uniform(0.05, 1.0, (20, 20, 20))
    volume = Volume(fog, info={"grid_class": "fog volume"})
    assert preset_for(volume).meta["first_look"]["kept"]
    signed = fog.copy()
    signed[0, 0, 0] = -0.5  # zero is now in the middle of the value range: a spike above the onset
    moved = preset_for(Volume(signed, info={"grid_class": "fog volume"}))
    look = moved.meta["first_look"]
    assert not look["kept"] and "single value" in look["reason"]
    assert abs(look["onset"] - (look["background_mode"] + 0.5 / 256)) < 1e-9


def test_hounsfield_windows_are_measured_and_kept():
    rng = np.random.default_rng(2)
    ct = Volume(rng.normal(-1000, 30, (32, 32, 32)).astype(np.int16), name="air")
    ct.data[8:24, 8:24, 8:24] = 700  # bone
    ct = Volume(np.clip(ct.data, -1024, 3071).astype(np.int16))
    tf = preset_for(ct)
    assert tf.name == "ct-soft-tissue" and tf.meta["first_look"]["kept"]
    assert "Hounsfield" in tf.meta["first_look"]["reason"]


def test_sparse_and_dense_histograms_agree():
    volume = cube_in_noise(0, 1)
    dense = histogram(volume)
    bricks = histogram(from_dense(volume))
    assert dense.sum() == volume.data.size and abs(bricks.sum() - dense.sum()) < 1e-6 * dense.sum()
    assert np.argmax(bricks) == np.argmax(dense)


def test_onset_of_a_preset_and_the_decision_is_reported_once_per_volume():
    volume = cube_in_noise(70, 12)
    assert preset_onset(preset("industrial-ct"), volume) == 0.2
    assert preset_onset(preset("smoke"), volume) == 0.0
    assert fit_onset(preset("industrial-ct"), volume) is fit_onset(preset("industrial-ct"), volume)


def test_a_scan_read_back_from_its_converted_vdb_keeps_its_first_look(tmp_path):
    from addon.core.volumes.vdb_io import has_openvdb, read_vdb, write_vdb

    if not has_openvdb():
        import pytest

        pytest.skip("no OpenVDB Python module")
    scan = cube_in_noise(70, 12)
    write_vdb(scan, tmp_path / "scan.vdb", {"volray_source": "scan.npy"})  # as an import writes it
    again = read_vdb(tmp_path / "scan.vdb")  # a later session reads the cache back: a fog grid
    assert again.info["volray_source"] == "scan.npy"
    first, later = preset_for(scan), preset_for(again)
    assert later.name == first.name and later.points == first.points
    assert first.name.startswith("industrial-ct (onset")
