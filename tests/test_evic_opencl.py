"""The OpenCL EVIC kernel against the numpy reference: identical on integer data, every option.

Integer volumes must give the same counts, pairs and threshold bit for bit; float volumes the same
counts (only the order of the float64 sum differs, see ``addon/core/measure/evic_cl.py``).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from addon.core.errors import DeviceError, SettingsError
from addon.core.measure import evic_cl
from addon.core.measure.evic import evic
from addon.core.measure.evic_cl import evic_opencl
from addon.core.opencl.programs import PROGRAMS
from addon.core.volumes import phantoms
from addon.core.volumes.volume import Volume

OPTIONS = [{"intensities": i, "absolute": a, "wrap_rows": w}
           for i, a, w in itertools.product(("raw", "shifted", "normalized"), (False, True), (True, False))]
FIELDS = ("region_changes", "pairs", "nan_excluded", "pairs_excluded", "slices", "value", "threshold")
INT_DTYPES = (np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32, np.uint64, np.int64)


@pytest.fixture(scope="module", autouse=True)
def _device():
    try:
        evic_cl._session(None, None)
    except DeviceError as exc:
        pytest.skip(f"no OpenCL device: {exc}")


def agree(data, exact: bool = True, **options):
    """Run both and compare every field; ``exact=False`` allows the threshold 1e-12 relative."""
    ref, res = evic(data, **options), evic_opencl(data, **options)
    got, want = ({f: getattr(r, f) for f in FIELDS} for r in (res, ref))
    if not exact:
        assert got.pop("threshold") == pytest.approx(want.pop("threshold"), rel=1e-12, nan_ok=True), options
    # NaN == NaN for an all-NaN volume's threshold; everything else must be identical.
    assert all(got[k] == want[k] or (got[k] != got[k] and want[k] != want[k]) for k in want), (options, got, want)
    assert {k: res.options[k] for k in ref.options} == ref.options
    return res


# ------------------------------------------------------------------------------ hand-built volumes
HAND = np.array([[[-5, -1, -4], [1, -3, 4]], [[-2, -2, 3], [-5, 0, 2]]], dtype=np.int16)  # from test_evic


@pytest.mark.parametrize("opts", OPTIONS, ids=lambda o: "-".join(str(v) for v in o.values()))
def test_hand_volume_every_option(opts):
    res = agree(HAND, **opts)
    assert res.options["backend"] == "opencl" and res.options["arithmetic"] == "int64-exact"
    assert res.options["storage"] == "int16" and res.options["device"]
    assert any(o.startswith("-DVOXEL=short") for o in res.options["build_options"])


@pytest.mark.parametrize("shape", [(1, 1, 1), (1, 1, 2), (1, 1, 17), (1, 1, 300), (3, 1, 1), (2, 5, 1), (3, 4, 33)])
def test_small_shapes_single_rows_and_wrapping(shape):
    # Lengths around the 16-lane vectors and the 4096-voxel runs; nx = 1 makes every pair cross a row.
    rng = np.random.default_rng(sum(shape))
    data = rng.integers(0, 40, shape).astype(np.uint8)
    for opts in OPTIONS:
        agree(data, **opts)


def test_row_boundaries_inside_one_work_item():
    # Rows of 5 voxels with a big rise at every row start: only the wrapping pairs exceed the mean.
    data = np.tile(np.array([0, 0, 0, 0, 100], dtype=np.uint8)[::-1], (2, 3, 1))
    wrap, rows = evic_opencl(data, intensities="raw"), evic_opencl(data, intensities="raw", wrap_rows=False)
    assert (wrap.region_changes, rows.region_changes) == (5, 0)
    assert (wrap.pairs, rows.pairs) == (29, 24)


def test_runs_longer_than_one_work_group():
    # 3 x 70 x 257 voxels: several work-groups, runs ending mid-row, rows ending mid-vector.
    data = np.random.default_rng(5).integers(0, 256, (3, 70, 257)).astype(np.uint8)
    for opts in OPTIONS:
        agree(data, **opts)


@pytest.mark.parametrize("dtype", INT_DTYPES, ids=lambda d: np.dtype(d).name)
def test_every_integer_storage(dtype):
    info = np.iinfo(dtype)
    lo, hi = max(info.min, -(2**40)), min(info.max, 2**40)
    data = np.random.default_rng(3).integers(lo, hi, (3, 6, 37), endpoint=True).astype(dtype)
    data[0, 0, :4] = [lo, hi, lo, hi]  # the extremes, so differences span the whole range
    for opts in OPTIONS:
        res = agree(data, **opts)
    assert res.options["storage"] == np.dtype(dtype).name and res.options["arithmetic"] == "int64-exact"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hnp.arrays(np.int16, hnp.array_shapes(min_dims=3, max_dims=3, max_side=9), elements=st.integers(-300, 300)),
       st.sampled_from(OPTIONS), st.booleans())
def test_hypothesis_integer_arrays(data, opts, as_uint8):
    if as_uint8:
        data = data.clip(0, 255).astype(np.uint8)
    agree(data, **opts)


def test_ties_at_two_to_the_52_stay_exact():
    # From test_evic: the mean is exactly m and every rising step equals it; float64 sums get it wrong.
    m = 2**52 + 1
    data = np.tile(np.array([0, m, 2 * m], dtype=np.int64), (3, 4, 1))
    for intensities in ("raw", "shifted", "normalized"):
        assert evic_opencl(data, intensities=intensities).region_changes == 0
    data[0, 0, 1] += 1
    assert agree(data, intensities="raw").region_changes == 1


def test_windows_clip_like_the_reference():
    rng = np.random.default_rng(2)
    data = rng.integers(-1000, 1500, (4, 9, 40)).astype(np.int16)
    for window in [(-160.0, 240.0), (-2000.0, 100.0), (5000.0, 6000.0), (-9000.0, -8000.0), (7.0, 7.0)]:
        for opts in OPTIONS:
            if opts["intensities"] == "normalized":
                assert agree(Volume(data, value_range=window), **opts).options["arithmetic"] == "int64-exact"
    # Windows beyond uint8's range: every voxel clips to one constant the kernel cannot store.
    small = rng.integers(0, 256, (2, 5, 33)).astype(np.uint8)
    for window in [(300.0, 400.0), (-50.0, -10.0), (-50.0, 100.0)]:
        agree(Volume(small, value_range=window), absolute=True)
    # A non-integral window makes the reference use float64 on integer data; so does the kernel.
    res = agree(Volume(data, value_range=(-160.5, 240.25)), exact=False)
    assert res.options["arithmetic"] == "float64" and res.options["storage"] == "int16"


def test_uint64_beyond_two_to_the_62_goes_float64_like_the_reference():
    data = np.array([[[0, 2**63, 5, 2**64 - 1, 7, 2**62]]], dtype=np.uint64)
    for opts in OPTIONS:
        assert agree(data, exact=False, **opts).options["arithmetic"] == "float64"


# ------------------------------------------------------------------------------ float and NaN
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.float16])
def test_float_volumes(dtype):
    data = np.random.default_rng(4).normal(0.0, 1.0, (5, 8, 45)).astype(dtype)
    for opts in OPTIONS:
        res = agree(data, exact=False, **opts)
    assert res.options["arithmetic"] == "float64"


def test_nan_and_inf_voxels_are_excluded_and_counted():
    data = np.random.default_rng(6).uniform(-3, 7, (4, 6, 35)).astype(np.float32)
    data[0, 0, 0] = np.nan           # the first voxel: its only pair starts the volume
    data[1, 2, 16:19] = np.nan       # a run of three across a 16-lane boundary
    data[2, 3, 0] = np.inf           # a row start (a wrapping pair and an inner pair)
    data[3, 5, 34] = -np.inf         # the last voxel
    for opts in OPTIONS:
        res = agree(data, exact=False, **opts)
        assert res.nan_excluded == 6
        assert res.pairs_excluded == (1 + 4 + 2 + 1 if opts["wrap_rows"] else 1 + 4 + 1 + 1)
    assert evic_opencl(np.array([[[1.0, np.nan, 3.0], [0.0, 5.0, 2.0]]]), intensities="raw").region_changes == 1


def test_all_nan_volume():
    res = agree(np.full((2, 3, 20), np.nan, dtype=np.float32))
    assert res.value == 0.0 and res.nan_excluded == 120 and res.to_dict()["threshold"] is None


def test_huge_and_tiny_floats_stay_finite():
    # 1e-30 .. 1e30 in float32: float32 sums would overflow or lose the small values; float64 does not.
    rng = np.random.default_rng(8)
    data = (10.0 ** rng.uniform(-30, 30, (6, 10, 64))).astype(np.float32)
    data[::2] *= -1
    for opts in OPTIONS:
        res = agree(data, exact=False, **opts)
        assert np.isfinite(res.threshold) and res.region_changes > 0


def test_a_value_range_that_is_not_the_data_range_resums():
    # The kernel first guesses the finite range from value_range; a different one forces a second sum.
    data = np.random.default_rng(9).uniform(0, 10, (3, 4, 50))
    for opts in OPTIONS:
        agree(Volume(data, value_range=(2.0, 5.0)), exact=False, **opts)
        agree(Volume(data, value_range=(-5.0, 50.0)), exact=False, **opts)


# ------------------------------------------------------------------------------ phantoms
@pytest.mark.parametrize("name", ["engine_like", "metal_plate", "abdomen_like"])
def test_sample_phantoms_match_numpy(name):
    volume = getattr(phantoms, name)(64)
    for opts in OPTIONS:
        agree(volume, **opts)


# ------------------------------------------------------------------------------ plumbing
def test_chunks_carry_the_boundary_pair(monkeypatch):
    data = np.random.default_rng(10).integers(0, 256, (5, 7, 61)).astype(np.uint8)
    floats = data.astype(np.float32)
    floats[2, 3, 5] = np.nan
    monkeypatch.setattr(evic_cl, "MAX_CHUNK_BYTES", 200)  # 199-voxel chunks: boundaries mid-row and mid-vector
    for opts in OPTIONS:
        assert agree(data, **opts).options["chunks"] == 11
        agree(floats, exact=False, **opts)


def test_unaligned_memory_is_read_from_an_aligned_copy(monkeypatch):
    """An array that starts off the device's alignment (Intel's runtime would copy it at every launch)
    is copied once to aligned memory, every chunk whose start is off it too, and no count changes."""
    data = np.random.default_rng(11).integers(0, 256, (5, 7, 61)).astype(np.int16)
    raw = np.empty(data.nbytes + 256, dtype=np.uint8)
    start = (-raw.ctypes.data) % 128 + 2  # two bytes past a 128-byte boundary: int16-aligned, no more
    unaligned = raw[start:start + data.nbytes].view(np.int16).reshape(data.shape)
    unaligned[...] = data
    aligned = evic_cl.aligned_copy(data, 128)
    assert aligned.ctypes.data % 128 == 0 and np.array_equal(aligned, data)
    monkeypatch.setattr(evic_cl, "POCL_PLATFORM", "none")  # PoCL reads unaligned memory in place: test the copy
    cpu = bool(evic_cl._session(None, None)[2].type & evic_cl.import_pyopencl().device_type.CPU)
    for opts in OPTIONS[:2]:
        memory = agree(unaligned, **opts).options["host_memory"]
        assert memory == ("read in place after a copy to 128-byte alignment (1 of 1 chunks)" if cpu
                          else "copied to the device")
        assert agree(aligned, **opts).options["host_memory"] == ("read in place" if cpu else "copied to the device")
    monkeypatch.setattr(evic_cl, "MAX_CHUNK_BYTES", 402)  # 200-voxel chunks from voxel 199 on: 398 bytes apart
    res = agree(aligned)
    assert res.options["chunks"] == 11
    if cpu:  # the first chunk starts aligned, the others (at voxel 200k - 1) do not
        assert res.options["host_memory"] == "read in place after a copy to 128-byte alignment (10 of 11 chunks)"
    monkeypatch.setattr(evic_cl, "POCL_PLATFORM", evic_cl._session(None, None)[2].platform.name.strip())
    assert agree(unaligned).options["host_memory"] == ("read in place" if cpu else "copied to the device")


def test_contexts_and_programs_are_reused():
    data = np.arange(60, dtype=np.uint8).reshape(3, 4, 5)
    evic_opencl(data)
    sessions, builds = len(evic_cl._SESSIONS), PROGRAMS.builds
    for opts in OPTIONS:
        evic_opencl(data, **opts)
    assert (len(evic_cl._SESSIONS), PROGRAMS.builds) == (sessions, builds)
    ctx, _, dev = evic_cl._session(None, None)
    assert evic_opencl(data, context=ctx).region_changes == evic(data).region_changes
    assert evic_opencl(data, device=dev).options["device"] == dev.name.strip()


def test_missing_fp64_falls_back_to_numpy_loudly(monkeypatch):
    real = evic_cl._Runner.__init__

    def no_fp64(self, *args):
        real(self, *args)
        self.fp64 = False

    monkeypatch.setattr(evic_cl._Runner, "__init__", no_fp64)
    data = np.random.default_rng(11).normal(size=(2, 3, 20)).astype(np.float32)
    with pytest.warns(RuntimeWarning, match="cl_khr_fp64"):
        res = evic_opencl(data)
    assert res.options["backend"] == "numpy" and "cl_khr_fp64" in res.options["fallback"]
    assert res.region_changes == evic(data).region_changes
    assert evic_opencl(data.astype(np.int16)).options["backend"] == "opencl"  # integers need no fp64


def test_bad_options_are_refused():
    with pytest.raises(SettingsError, match="voxel order only"):
        evic_opencl(HAND, order="samples")
    with pytest.raises(SettingsError, match="intensities"):
        evic_opencl(HAND, intensities="hu")
    with pytest.raises(SettingsError, match="slices"):
        evic_opencl(HAND, slices=0)
    assert evic_opencl(HAND, slices=4).value == evic(HAND, slices=4).value


def test_evic_on_device_falls_back_to_numpy_and_says_so(monkeypatch):
    from addon.core.errors import DeviceError
    from addon.core.measure import evic_cl
    from addon.core.measure.evic import evic
    from addon.core.render import pool
    from addon.core.volumes.phantoms import metal_plate

    volume = metal_plate(32)
    assert evic_cl.evic_on_device(volume).options["backend"] == "opencl"

    def no_device(spec=None):
        raise DeviceError("no OpenCL platform found")

    monkeypatch.setattr(pool, "parallel_renderer", no_device)
    result = evic_cl.evic_on_device(volume)
    assert result.options["backend"] == "numpy" and "no OpenCL device" in result.options["fallback"]
    assert result.value == evic(volume).value
