"""MRC / CCP4 density maps: the axis order honoured voxel for voxel, voxel size and origin from the header,
the map's statistics kept for the first look, and one clear line for what cannot be read.

The maps are written here with mrcfile itself (the library the reader uses, so the files are what
cryo-EM programs write); each voxel holds a distinct value, so a permuted or flipped read shows.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.errors import ReaderError
from addon.core.look import preset, preset_for
from addon.core.look.first_look import THRESHOLD_RMS
from addon.core.volumes.readers import detect_format, read_volume
from tests.test_readers import write_mrc

mrcfile = pytest.importorskip("mrcfile")

SECTIONS = (4, 5, 6)  # sections, rows, columns: unequal, so any axis mix-up shows


def distinct(shape=SECTIONS) -> np.ndarray:
    s, r, c = np.indices(shape)
    return (100.0 * s + 10.0 * r + c).astype(np.float32)


@pytest.mark.parametrize("name", ["map.mrc", "map.map", "map.ccp4", "map.mrc.gz"])
def test_usual_order_voxels_spacing_and_origin(tmp_path, name):
    data = distinct()
    path = write_mrc(tmp_path / name, data, origin__x=10.0, origin__y=-20.0, origin__z=30.0)
    assert detect_format(str(path)) == "mrc"
    volume = read_volume(path)
    # columns x, rows y, sections z: the array is already (z, y, x)
    np.testing.assert_array_equal(volume.data, data)
    assert volume.spacing == pytest.approx((1.5, 2.0, 2.5))
    assert volume.origin == pytest.approx((10.0, -20.0, 30.0)) and volume.info["origin_from"] == "origin"
    assert volume.info["axis_order"] == {"MAPC": 1, "MAPR": 2, "MAPS": 3} and volume.info["units"] == "angstrom"


@pytest.mark.parametrize("order", [(3, 1, 2), (2, 3, 1), (3, 2, 1), (1, 3, 2)])
def test_a_permuted_axis_order_is_transposed_voxel_for_voxel(tmp_path, order):
    data = distinct()
    starts = (4, 5, 6)  # nxstart, nystart, nzstart: along the columns', rows' and sections' axes
    path = write_mrc(tmp_path / "p.mrc", data, voxel=(1.5, 2.0, 2.5), order=order,
                     nxstart=starts[0], nystart=starts[1], nzstart=starts[2])
    volume = read_volume(path)
    mapc, mapr, maps = order
    size = {mapc: SECTIONS[2], mapr: SECTIONS[1], maps: SECTIONS[0]}  # spatial axis (1 x) -> voxels along it
    assert volume.data.shape == (size[3], size[2], size[1])
    for s, r, c in [(0, 0, 0), (3, 4, 5), (1, 2, 3), (2, 0, 5)]:
        xyz = {mapc: c, mapr: r, maps: s}  # the voxel's spatial indices
        assert volume.data[xyz[3], xyz[2], xyz[1]] == data[s, r, c]
    spacing = (1.5, 2.0, 2.5)
    start = {mapc: starts[0], mapr: starts[1], maps: starts[2]}
    assert volume.origin == pytest.approx(tuple(start[a] * spacing[a - 1] for a in (1, 2, 3)))
    assert volume.info["origin_from"] == "start indices"


def test_statistics_from_the_header_else_from_the_data(tmp_path):
    rng = np.random.default_rng(3)
    data = rng.normal(0.2, 0.05, SECTIONS).astype(np.float32)
    volume = read_volume(write_mrc(tmp_path / "h.mrc", data))
    assert volume.info["stats_from"] == "header"
    assert volume.info["map_mean"] == pytest.approx(data.mean(), rel=1e-5)
    assert volume.info["map_rms"] == pytest.approx(data.std(), rel=1e-4)
    unset = read_volume(write_mrc(tmp_path / "u.mrc", data, rms=-1.0, dmean=0.0, dmin=1.0, dmax=0.0))
    assert unset.info["stats_from"] == "data"
    assert unset.info["map_mean"] == pytest.approx(float(data.astype(np.float64).mean()), rel=1e-9)
    assert unset.info["map_rms"] == pytest.approx(float(data.astype(np.float64).std()), rel=1e-9)


def test_the_first_look_thresholds_a_few_rms_above_the_mean(tmp_path):
    rng = np.random.default_rng(4)
    data = rng.normal(0.0, 0.1, (24, 24, 24)).astype(np.float32)
    data[8:16, 8:16, 8:16] += 2.0  # the molecule
    volume = read_volume(write_mrc(tmp_path / "m.mrc", data))
    tf = preset_for(volume)
    look = tf.meta["first_look"]
    level = volume.info["map_mean"] + THRESHOLD_RMS * volume.info["map_rms"]
    assert look["threshold"] == pytest.approx(level) and not look["kept"]
    table = tf.step_table(volume.value_range, 1.0)
    lo, hi = volume.value_range

    def at(value):
        return table[round((value - lo) / (hi - lo) * (len(table) - 1)), 3]

    assert at(level - 0.05 * (hi - lo)) == 0.0, "below the threshold is clear"
    assert at(2.0) > 0.0, "the molecule shows"
    assert tf.points[-1][1:] == preset("density-map").points[-1][1:]


def test_a_volume_stack_takes_its_frame(tmp_path):
    stack = np.stack([distinct(), distinct() + 1000.0])
    path = tmp_path / "stack.mrc"
    with mrcfile.new(str(path)) as mrc:
        mrc.set_data(stack)  # four dimensions: mrcfile marks it a volume stack (ISPG 401)
        assert mrc.is_volume_stack()
    np.testing.assert_array_equal(read_volume(path, frame=1).data, stack[1])
    with pytest.raises(ReaderError, match=r"stack of 2 volumes; frame 2 does not exist"):
        read_volume(path, frame=2)


@pytest.mark.parametrize(("kind", "message"), [
    ("oblique", r"non-orthogonal cell \(alpha, beta, gamma = 90, 90, 120 degrees\).*resample"),
    ("complex", r"complex values \(MRC mode 4"),
    ("image", r"image of shape \(1, 5, 6\).*not a volume"),
    ("garbage", r"not a readable MRC map"),
    ("bad order", r"axis order MAPC, MAPR, MAPS = \(1, 1, 3\)"),
])
def test_what_cannot_be_read_is_one_line(tmp_path, kind, message):
    path = tmp_path / f"{kind.replace(' ', '_')}.mrc"
    if kind == "oblique":
        write_mrc(path, distinct(), cellb__gamma=120.0)
    elif kind == "complex":
        write_mrc(path, distinct().astype(np.complex64))
    elif kind == "image":
        write_mrc(path, distinct((1, 5, 6)))
    elif kind == "garbage":
        path.write_bytes(b"not a density map" * 100)
    else:
        write_mrc(path, distinct(), order=(1, 1, 3))
    with pytest.raises(ReaderError, match=message) as caught:
        read_volume(path)
    assert "\n" not in str(caught.value)
