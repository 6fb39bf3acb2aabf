"""Sample volumes: determinism, kinds, geometry, speed, and the thesis's EVIC order."""

from __future__ import annotations

import time

import numpy as np
import pytest

from addon.core.errors import VolumeError
from addon.core.measure.evic import evic
from addon.core.volumes.phantoms import (
    SAMPLES,
    abdomen_like,
    anisotropic,
    engine_like,
    make_sample,
    marschner_lobb,
    marschner_lobb_exact,
    metal_plate,
    single_voxel,
    slab,
    thin_shell,
)
from addon.core.volumes.volume import Volume


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_every_sample_is_a_deterministic_volume(name):
    a, b = make_sample(name, 24), make_sample(name, 24)
    assert isinstance(a, Volume) and a.name and a.data.flags.c_contiguous
    np.testing.assert_array_equal(a.data, b.data)
    assert a.nonfinite_count == 0 and a.value_range[1] > a.value_range[0]


def test_unknown_sample_and_bad_size():
    with pytest.raises(VolumeError, match=r"unknown sample volume 'teapot'.*engine"):
        make_sample("teapot")
    with pytest.raises(VolumeError, match="integer"):
        make_sample("engine", 2.5)
    with pytest.raises(VolumeError):
        engine_like(0)


def test_kinds_and_dtypes():
    assert engine_like(32).data.dtype == np.uint8 and metal_plate(32).data.dtype == np.uint8
    assert thin_shell(16).data.dtype == np.float32 and anisotropic(16).data.dtype == np.uint16
    assert make_sample("single_voxel").data.shape == (9, 9, 9)


def test_abdomen_is_hounsfield_ct_with_few_slices():
    vol = abdomen_like(128)
    assert vol.data.dtype == np.int16 and vol.data.shape == (22, 128, 128)  # 86 / 512 of the rows
    assert vol.spacing[2] > vol.spacing[0] and vol.info["units"] == "HU"
    d = vol.data
    assert abs(np.median(d[:, :4, :4]) + 1000) < 20  # air in the corner
    assert abs(np.median(d[:, 60, 10:14]) + 100) < 30  # subcutaneous fat at the side
    assert abs(np.median(d[:, 40, 64]) - 40) < 20  # soft tissue in front of the spine
    assert (d >= 700).mean() > 0.003 and d.max() >= 1150  # vertebrae
    assert -1024 <= d.min() and d.max() <= 3071


def test_marschner_lobb_samples_its_exact_function():
    vol = marschner_lobb(41)
    assert vol.spacing == (0.05, 0.05, 0.05) and vol.origin == (-1.0, -1.0, -1.0) and vol.value_range == (0.0, 1.0)
    k = np.array([0, 7, 20, 33, 40])
    x = -1.0 + k * 0.05
    np.testing.assert_allclose(vol.data[k[2], k[1], k[4]], marschner_lobb_exact(x[4], x[1], x[2]), atol=1e-7)
    grid = np.linspace(-1, 1, 101)
    values = marschner_lobb_exact(grid[:, None, None], grid[None, :, None], grid[None, None, :])
    assert values.min() >= 0.0 and values.max() <= 1.0
    assert marschner_lobb_exact(0.0, 0.0, -1.0) == pytest.approx(1.0)  # (2 + 0.25 * 2) / 2.5


def test_single_voxel_and_slab_geometry():
    vol = single_voxel(5)
    assert vol.data.sum() == 255 and vol.data[2, 2, 2] == 255
    s = slab(16, axis=0, thickness=4)
    assert (s.data[:, :, 6:10] == 1).all() and s.data.sum() == 16 * 16 * 4
    assert (slab(16, axis=2, thickness=3).data.sum(axis=(1, 2)) > 0).sum() == 3


def test_thin_shell_is_hollow_and_thin():
    vol = thin_shell(64, radius=20, thickness=2)
    d = vol.data
    assert d[32, 32, 32] == 0 and d[0, 0, 0] == 0
    profile = d[32, 32, :]  # along x through the middle (between voxel centres 31 and 32)
    ring = np.flatnonzero(profile > 0.5)
    assert len(ring) == 4 and abs((ring[-1] - ring[0]) / 2 - 20) < 1.5


def test_anisotropic_spacing_makes_a_cube():
    vol = anisotropic(48, spacing=(1.0, 1.0, 3.0))
    assert vol.data.shape == (16, 48, 48) and vol.spacing == (1.0, 1.0, 3.0)
    np.testing.assert_allclose(vol.extent, (48, 48, 48))


@pytest.mark.parametrize("name", ["engine", "metal_plate", "abdomen"])
def test_generation_is_fast(name):
    start = time.perf_counter()
    make_sample(name, 128)
    assert time.perf_counter() - start < 0.8  # measured 0.07 s (engine), 0.06 s (plate), 0.01 s (abdomen)


@pytest.mark.parametrize("n", [32, 64, 128])
def test_evic_orders_the_samples_like_the_thesis(n):
    # Thesis: Engine Block 21.3 > Abdomen 16.6 > Metal Plate 8.2.  Measured here (normalised, signed,
    # wrapping, voxel order): n = 64: 157.7 > 38.5 > 19.2;  n = 128: 368.9 > 80.5 > 37.2.
    engine, abdomen, plate = (evic(make(n)).value for make in (engine_like, abdomen_like, metal_plate))
    assert engine > 2.5 * abdomen and abdomen > 1.5 * plate
