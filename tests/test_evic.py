"""EVIC (thesis Figure 3) on small volumes whose counts are written out by hand."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from addon.core.errors import SettingsError, VolumeError
from addon.core.measure import evic as evic_module
from addon.core.measure.evic import evic
from addon.core.volumes.volume import Volume

# Shape (z, y, x) = (2, 2, 3).  In storage order the values are
#   -5 -1 -4 | 1 -3 4 || -2 -2 3 | -5 0 2          (| row boundary, || slice boundary)
# sum -12 over 12 voxels: raw mean -1; minimum -5, so shifted = v + 5 with mean 4; normalised = shifted / 9.
# Consecutive differences (11 pairs, wrapping):  4 -3 [5] -4 7 [-6] 0 5 [-8] 5 2
# where [.] marks the 3 pairs that cross a row boundary; the other 8 lie within an x-row.
HAND = np.array([[[-5, -1, -4], [1, -3, 4]], [[-2, -2, 3], [-5, 0, 2]]], dtype=np.int16)

# (intensities, absolute, wrap_rows) -> region changes, worked out from the differences above:
EXPECTED = {
    ("raw", False, True): 7,        # d > -1: 4 5 7 0 5 5 2
    ("raw", False, False): 6,       # same, without the crossing 5
    ("raw", True, True): 11,        # |d| > -1: every pair (the offset effect)
    ("raw", True, False): 8,
    ("shifted", False, True): 4,    # d > 4: 5 7 5 5 (4 itself is not "greater")
    ("shifted", False, False): 3,   # 7 5 5
    ("shifted", True, True): 6,     # |d| > 4: 5 7 6 5 8 5
    ("shifted", True, False): 3,    # 7 5 5
    ("normalized", False, True): 4,  # shifted / 9 against 4 / 9: the same comparisons
    ("normalized", False, False): 3,
    ("normalized", True, True): 6,
    ("normalized", True, False): 3,
}
THRESHOLD = {"raw": -1.0, "shifted": 4.0, "normalized": 4.0 / 9.0}


@pytest.mark.parametrize("dtype", [np.int16, np.float32, np.float64])
@pytest.mark.parametrize("key", sorted(EXPECTED))
def test_every_option_by_hand(key, dtype):
    intensities, absolute, wrap = key
    res = evic(HAND.astype(dtype), intensities=intensities, absolute=absolute, wrap_rows=wrap)
    assert res.region_changes == EXPECTED[key]
    assert res.slices == 2 and res.value == EXPECTED[key] / 2
    assert res.pairs == (11 if wrap else 8) and res.nan_excluded == 0 and res.pairs_excluded == 0
    assert res.threshold == pytest.approx(THRESHOLD[intensities], rel=1e-15)
    assert res.options == {"intensities": intensities, "absolute": absolute, "wrap_rows": wrap, "order": "voxel"}


def test_defaults_are_literal_except_the_intensities():
    res = evic(HAND)
    assert res.options == {"intensities": "normalized", "absolute": False, "wrap_rows": True, "order": "voxel"}
    assert res.region_changes == 4


def test_a_window_clips_before_normalising():
    # value_range (-3, 2): clipped values -3 -1 -3 1 -3 2 -2 -2 2 -3 0 2, minus -3: 0 2 0 4 0 5 1 1 5 0 3 5,
    # mean 26/12; differences 2 -2 4 -4 5 -4 0 4 -5 3 2, of which 4 5 4 3 exceed 13/6.
    res = evic(Volume(HAND, value_range=(-3.0, 2.0)))
    assert res.region_changes == 4 and res.threshold == pytest.approx(26 / 12 / 5, rel=1e-15)
    shifted = evic(Volume(HAND, value_range=(-3.0, 2.0)), intensities="shifted")
    assert shifted.threshold == 4.0  # shifted ignores the window: it uses the data's own minimum


def test_nan_voxels_are_excluded_and_counted():
    # (z, y, x) = (1, 2, 3): 1 NaN 3 | 0 5 2.  Finite mean 11 / 5 = 2.2; pairs (1, NaN) and (NaN, 3) are
    # skipped, leaving 3 -> 0 (-3), 0 -> 5 (5), 5 -> 2 (-3): one change above 2.2.
    data = np.array([[[1.0, np.nan, 3.0], [0.0, 5.0, 2.0]]])
    res = evic(data, intensities="raw")
    assert (res.region_changes, res.pairs, res.pairs_excluded, res.nan_excluded) == (1, 3, 2, 1)
    assert res.threshold == pytest.approx(2.2) and res.value == 1.0
    data[0, 1, 0] = np.inf  # infinities are treated like NaN
    res = evic(data, intensities="raw")
    assert (res.nan_excluded, res.pairs, res.pairs_excluded) == (2, 1, 4)
    assert res.threshold == pytest.approx(11 / 4)


def test_all_nan_volume():
    res = evic(np.full((2, 2, 2), np.nan))
    assert res.value == 0.0 and res.region_changes == 0 and res.nan_excluded == 8
    assert res.to_dict()["threshold"] is None


def test_integer_counts_are_exact_at_ties():
    # Rows 0, m, 2m with m = 2^52 + 1: the mean is exactly m and every rising difference equals it, so
    # nothing is counted.  In float64 the sum 36 m rounds and the mean comes out as m + 1.
    m = 2**52 + 1
    data = np.tile(np.array([0, m, 2 * m], dtype=np.int64), (3, 4, 1))
    for intensities in ("raw", "shifted", "normalized"):
        assert evic(data, intensities=intensities).region_changes == 0
    data[0, 0, 1] += 1  # now one difference is m + 1 > the mean (m + 1/36), and the next one m - 1 is not
    assert evic(data, intensities="raw").region_changes == 1
    naive = data.astype(np.float64)
    assert np.count_nonzero(np.diff(naive.ravel()) > naive.mean()) == 0  # what float64 sums would give


def test_chunks_carry_the_pair_across_their_boundary(monkeypatch):
    rng = np.random.default_rng(1)
    data = rng.integers(0, 50, (9, 5, 7)).astype(np.uint8)
    flat = data.astype(np.int64).ravel()
    mean = flat.mean()
    expect_wrap = int(np.count_nonzero(np.diff(flat) > mean))
    expect_rows = int(np.count_nonzero(np.diff(data.astype(np.int64), axis=2) > mean))
    monkeypatch.setattr(evic_module, "CHUNK_VOXELS", 40)  # one slice (35 voxels) per chunk
    assert evic(data, intensities="raw").region_changes == expect_wrap
    assert evic(data, intensities="raw", wrap_rows=False).region_changes == expect_rows
    floats = data.astype(np.float32)
    floats[4, 2, 3] = np.nan
    res = evic(floats, intensities="raw")
    assert res.pairs_excluded == 2 and res.pairs == data.size - 1 - 2


def test_memory_is_bounded_by_chunks():
    data = np.zeros((48, 512, 512), dtype=np.uint8)
    data[:, :, ::7] = 200
    tracemalloc.start()
    try:
        res = evic(data)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert res.region_changes == 48 * 512 * 73  # rising at x = 7, 14, ..., 511 in every row (x = 0 is 200 too)
    assert peak < 200 * 2**20  # a whole-volume int64 copy and its differences alone would be 200 MB


def test_sample_order_by_hand():
    # Two rays, the first padded with NaN.  Finite mean 3 / 7; differences within rays:
    # ray 0: 0.5 0.5 (1 -> NaN skipped), ray 1: -0.1 0.8 -0.6.
    samples = np.array([[0.0, 0.5, 1.0, np.nan], [0.2, 0.1, 0.9, 0.3]])
    res = evic(None, order="samples", samples=samples, slices=2)
    assert (res.region_changes, res.pairs, res.pairs_excluded, res.nan_excluded) == (3, 5, 1, 1)
    assert res.threshold == pytest.approx(3 / 7) and res.value == 1.5
    assert evic(None, order="samples", samples=samples, slices=2, absolute=True).region_changes == 4
    # With a volume of range -1000 .. 1000 (and minimum -1000), raw = -1000 + 2000 s: mean -142.9,
    # differences 1000 1000 -200 1600 -1200.  Signed: 3; absolute: all 5; shifted (mean 857.1) absolute: 4.
    vol = Volume(np.array([[[-1000, 1000]]], dtype=np.int16))
    assert evic(vol, order="samples", samples=samples, intensities="raw").region_changes == 3
    assert evic(vol, order="samples", samples=samples, intensities="raw", absolute=True).region_changes == 5
    shifted = evic(vol, order="samples", samples=samples, intensities="shifted", absolute=True)
    assert shifted.region_changes == 4 and shifted.slices == 1


def test_hounsfield_offset_changes_the_value():
    # Air at -1000 and a body at 40: the raw mean is negative, so every flat (zero) difference counts.
    data = np.full((4, 8, 8), -1000, dtype=np.int16)
    data[:, 2:6, 2:6] = 40
    raw, normal = evic(data, intensities="raw"), evic(data)
    assert raw.region_changes == data.size - 1 - 4 * 4  # all but the 16 falling edges (40 -> -1000)
    assert normal.region_changes == 4 * 4  # only the rising edges into the body


def test_bad_options_are_refused():
    with pytest.raises(SettingsError, match="intensities"):
        evic(HAND, intensities="hu")
    with pytest.raises(SettingsError, match="order"):
        evic(HAND, order="rays")
    with pytest.raises(SettingsError, match="samples"):
        evic(HAND, order="samples")
    with pytest.raises(SettingsError, match="value range"):
        evic(None, order="samples", samples=np.zeros((2, 2)), slices=1, intensities="raw")
    with pytest.raises(VolumeError):
        evic(np.zeros((3, 3)))
    with pytest.raises(VolumeError, match="rays, n"):
        evic(HAND, order="samples", samples=np.zeros(4))


def test_huge_integers_do_not_overflow():
    # |v| near 2^61: a plain int64 sum of the 40 voxels would overflow; the halves are summed exactly.
    big = 2**61
    data = np.zeros((2, 4, 5), dtype=np.int64)
    data[:, :, 1::2] = big  # rows 0 B 0 B 0: the mean is 2/5 B, each rising difference B counts
    res = evic(data, intensities="raw")
    assert res.region_changes == 2 * 4 * 2 and res.threshold == pytest.approx(0.4 * big)
    unsigned = np.full((1, 1, 3), 2**63, dtype=np.uint64)
    unsigned[0, 0, 1] = 2**64 - 1  # beyond int64: counted in float64 instead of wrapping
    assert evic(unsigned, intensities="shifted").region_changes == 1
