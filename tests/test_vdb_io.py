"""OpenVDB access: module lookup, sparse and dense reads of real files, lossless writes, clear refusals.

Every read that checks voxels reads the file both ways (:func:`read_both`): the sparse read,
made dense, must equal the dense read exactly.

The whole module is skipped where no OpenVDB Python module exists (bpy below 4.4 from PyPI);
tests of the real files also skip when ``../shared/data`` is absent (a fresh clone).
"""

from __future__ import annotations

import os
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from addon.core.errors import ReaderError
from addon.core.volumes import vdb_io
from addon.core.volumes.readers import list_grids, read_volume
from addon.core.volumes.vdb_io import list_vdb_grids, read_vdb, vdb_metadata, write_vdb
from addon.core.volumes.volume import Volume

if not vdb_io.has_openvdb():
    pytest.skip("no OpenVDB Python module (needs Blender/bpy 4.4+)", allow_module_level=True)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "vdb"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real test files absent: {DATA}")


def read_both(path, **options) -> Volume:
    """Read ``path`` as bricks and densely; the two must hold the same voxels.  Returns the dense read."""
    dense = read_volume(path, layout="dense", **options)
    sparse = read_volume(path, **options)
    assert sparse.layout == "sparse" and dense.layout == "dense"
    back = sparse.to_dense()
    assert back.data.dtype == dense.data.dtype and back.data.shape == dense.data.shape
    np.testing.assert_array_equal(back.data, dense.data)
    assert sparse.value_range == dense.value_range and sparse.nonfinite_count == dense.nonfinite_count
    assert sparse.origin == dense.origin and sparse.spacing == dense.spacing and sparse.name == dense.name
    for key in ("grid", "grid_index", "grid_class", "value_type", "active_bbox", "active_voxels", "background",
                "nan_count", "inf_count", "levelset", "note", "format", "shape_zyx", "dtype"):
        assert sparse.info.get(key) == dense.info.get(key), key
    assert sparse.info["read"]["stored_bricks"] == sparse.stored_bricks
    return dense


def structured(shape=(6, 7, 9), dtype=np.float32) -> np.ndarray:
    """Distinct values per voxel with a zero border (inactive in a VDB): index mistakes show."""
    data = (np.arange(np.prod(shape)).reshape(shape) % 97 + 1).astype(dtype)
    data[0] = 0
    data[:, -1] = 0
    data[:, :, :2] = 0
    return data


# ---------------------------------------------------------------- module lookup
def test_openvdb_module_is_cached():
    assert vdb_io.openvdb_module() is vdb_io.openvdb_module()


def test_missing_openvdb_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(vdb_io, "_module", None)
    for name in ("openvdb", "pyopenvdb", "bpy"):
        monkeypatch.setitem(sys.modules, name, None)  # makes `import name` fail
    with pytest.raises(ReaderError, match="OpenVDB's Python module is not available"):
        vdb_io.openvdb_module()
    assert not vdb_io.has_openvdb()


def test_the_missing_openvdb_message_names_the_system_package_where_it_is_known(tmp_path):
    debian = {"ID": "debian", "PRETTY_NAME": "Debian GNU/Linux 13 (trixie)"}
    mint = {"ID": "linuxmint", "ID_LIKE": "ubuntu debian", "NAME": "Linux Mint"}
    for release in (debian, mint):
        text = vdb_io.missing_openvdb_message(release)
        assert "install the package python3-openvdb" in text and release.get("PRETTY_NAME", "Linux Mint") in text
    for other in ({"ID": "fedora"}, {}):  # no package name we know: the blender.org build and the bindings
        text = vdb_io.missing_openvdb_message(other)
        assert "python3-openvdb" not in text and "blender.org build of Blender (it bundles OpenVDB" in text
    release = tmp_path / "os-release"
    release.write_text('# comment\nID=ubuntu\nPRETTY_NAME="Ubuntu 24.04 LTS"\n')
    assert vdb_io._os_release(str(release)) == {"ID": "ubuntu", "PRETTY_NAME": "Ubuntu 24.04 LTS"}
    assert vdb_io._os_release(str(tmp_path / "none")) == {}


# ---------------------------------------------------------------- writing
def test_roundtrip_identical_array_spacing_origin(tmp_path):
    data = structured()
    vol = Volume(data, spacing=(0.5, 2.0, 1.25), origin=(-3.0, 4.5, 10.0), name="aniso")
    path = tmp_path / "rt.vdb"
    write_vdb(vol, path, {"key": "abc", "scale": 1.5, "count": 7, "flag": True, "vec": (1.0, 2.0, 3.0)})
    back = read_both(path)
    assert back.data.shape == data.shape and back.data.dtype == np.float32
    assert back.data.flags.c_contiguous
    np.testing.assert_array_equal(back.data, data)
    assert back.spacing == vol.spacing
    np.testing.assert_allclose(back.origin, vol.origin, rtol=0, atol=1e-12)
    meta = vdb_metadata(path)
    assert meta["key"] == "abc" and meta["scale"] == 1.5 and meta["count"] == 7 and meta["flag"] is True
    assert tuple(meta["vec"]) == (1.0, 2.0, 3.0)
    assert meta["volray_nonfinite_voxels"] == 0
    assert back.info["grid"] == "density" and back.info["grid_class"] == "fog volume"


def test_voxel_zero_centre_lands_at_origin(tmp_path):
    vol = Volume(structured(), spacing=(0.5, 2.0, 1.25), origin=(-3.0, 4.5, 10.0))
    write_vdb(vol, tmp_path / "o.vdb")
    vdb = vdb_io.openvdb_module()
    grid = vdb.read(str(tmp_path / "o.vdb"), "density")
    assert grid.gridClass == "fog volume" and grid.valueTypeName == "float"
    np.testing.assert_allclose(grid.transform.indexToWorld((0.0, 0.0, 0.0)), vol.origin)
    np.testing.assert_allclose(grid.transform.indexToWorld((1.0, 1.0, 1.0)), (-2.5, 6.5, 11.25))
    # openvdb indexes (x, y, z): voxel (i, j, k) holds data[k, j, i].
    access = grid.getConstAccessor()
    assert access.getValue((3, 2, 1)) == vol.data[1, 2, 3]


@pytest.mark.parametrize("order", ["F", "strided", "float64", "int16", "bool"])
def test_any_layout_or_dtype_writes_the_same_voxels(tmp_path, order):
    base = structured((5, 6, 7))
    data = {
        "F": np.asfortranarray(base),
        "strided": np.repeat(base, 2, axis=2)[:, :, ::2],
        "float64": base.astype(np.float64),
        "int16": base.astype(np.int16),
        "bool": base > 40,
    }[order]
    write_vdb(Volume(data), tmp_path / "v.vdb")
    back = read_both(tmp_path / "v.vdb")
    np.testing.assert_array_equal(back.data, np.asarray(data, dtype=np.float32))


def test_nan_written_as_zero_and_counted(tmp_path):
    data = structured()
    data[3, 3, 3] = np.nan
    data[2, 2, 4] = np.inf
    vol = Volume(data)
    assert vol.nonfinite_count == 2
    write_vdb(vol, tmp_path / "nan.vdb")
    assert np.isnan(vol.data[3, 3, 3])  # the caller's array is untouched
    back = read_both(tmp_path / "nan.vdb")
    assert back.data[3, 3, 3] == 0 and back.data[2, 2, 4] == 0 and back.nonfinite_count == 0
    assert vdb_metadata(tmp_path / "nan.vdb")["volray_nonfinite_voxels"] == 2


@pytest.mark.parametrize("shape", [(1, 1, 1), (4, 4, 4)])
def test_constant_zero_volume_keeps_its_box(tmp_path, shape):
    write_vdb(Volume(np.zeros(shape, np.float32), origin=(1, 2, 3)), tmp_path / "z.vdb")
    back = read_both(tmp_path / "z.vdb")
    assert back.data.shape == shape and not back.data.any() and back.origin == (1.0, 2.0, 3.0)


def test_failed_write_leaves_nothing_behind(tmp_path, monkeypatch):
    target = tmp_path / "keep.vdb"
    target.write_bytes(b"old content")
    vdb = vdb_io.openvdb_module()

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(vdb, "write", broken)
    with pytest.raises(ReaderError, match="could not write"):
        write_vdb(Volume(structured()), target)
    assert target.read_bytes() == b"old content"
    assert sorted(os.listdir(tmp_path)) == ["keep.vdb"]


@pytest.mark.parametrize(
    "path, metadata, match",
    [
        ("missing/x.vdb", None, "does not exist"),
        ("x.nii", None, "must end in .vdb"),
        ("x.vdb", {"name": "other"}, "reserved"),
        ("x.vdb", {"bad": [1, 2]}, "use str, bool, int"),
        ("x.vdb", {"big": 2**70}, "64 bits"),
    ],
)
def test_write_refusals(tmp_path, path, metadata, match):
    with pytest.raises(ReaderError, match=match):
        write_vdb(Volume(structured()), tmp_path / path, metadata)


# ---------------------------------------------------------------- reading synthetic grids
def test_vector_grid_refused_and_int_grid_read(tmp_path):
    vdb = vdb_io.openvdb_module()
    vec = vdb.Vec3SGrid()
    vec.copyFromArray(np.ones((2, 3, 4, 3), np.float32))
    vec.name = "vel"
    if not hasattr(vdb, "Int32Grid"):  # Debian's pyopenvdb (Blender 4.2's environment) has float, bool, vec3s
        path = str(tmp_path / "vector.vdb")
        vdb.write(path, [vec])
        with pytest.raises(ReaderError, match="vector grid"):
            read_vdb(path, grid="vel")
        return
    ints = vdb.Int32Grid()
    ints.copyFromArray(np.arange(24, dtype=np.int32).reshape(2, 3, 4) + 1)
    ints.name = "labels"
    path = str(tmp_path / "mixed.vdb")
    vdb.write(path, [vec, ints])
    with pytest.raises(ReaderError, match="vector grid"):
        read_vdb(path, grid="vel")
    labels = read_both(path)  # no density, no fog volume: the first scalar grid
    assert labels.info["grid"] == "labels" and labels.data.dtype == np.int32
    assert labels.data.shape == (4, 3, 2) and labels.data[3, 2, 1] == 24


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(ReaderError, match="no such file"):
        read_vdb(tmp_path / "nope.vdb")
    (tmp_path / "junk.vdb").write_bytes(b"definitely not a vdb" * 10)
    with pytest.raises(ReaderError, match="not an OpenVDB file"):
        list_vdb_grids(tmp_path / "junk.vdb")
    with pytest.raises(ReaderError, match="levelset must be"):
        read_vdb(tmp_path / "junk.vdb", levelset="outside")


def _patch(raw: bytes, at: int, new: bytes) -> bytes:
    return raw[:at] + new + raw[at + len(new) :]


def _damage(raw: bytes, kind: str) -> bytes:
    """Damage found by fuzzing that made OpenVDB 12 abort the process or spin for minutes."""
    if kind == "version":
        return _patch(raw, 8, struct.pack("<I", 156))
    if kind == "library":
        return _patch(raw, 16, struct.pack("<I", 26624))
    if kind == "text":  # invalid UTF-8 in a string value: nanobind aborts converting it
        return _patch(raw, raw.index(b"fog volume"), b"\xfc")
    if kind == "fixed":  # an int64 value whose size field lies
        at = raw.index(b"int64\x08\x00\x00\x00") + 5
        return _patch(raw, at, struct.pack("<i", 16))
    # root node tile count: after the map name, the map (120 bytes), buffer count and background
    at = raw.index(b"UniformScaleMap") + len("UniformScaleMap") + 120 + 4 + 4
    return _patch(raw, at, struct.pack("<I", 0xDF000000))


@pytest.mark.parametrize(
    "kind, match",
    [
        ("version", "format version 156"),
        ("library", "library version"),
        ("text", "not valid text"),
        ("fixed", "'int64' value of 16 bytes"),
        ("tiles", "root node of 3741319168 tiles"),
    ],
)
def test_damage_is_refused_before_openvdb_sees_it(tmp_path, valid_vdb, kind, match):
    path = tmp_path / "damaged.vdb"
    path.write_bytes(_damage(valid_vdb, kind))
    with pytest.raises(ReaderError, match=match):
        read_volume(path)


def test_far_too_sparse_box_refused_dense_and_read_as_bricks(tmp_path):
    vdb = vdb_io.openvdb_module()
    grid = vdb.FloatGrid()
    access = grid.getAccessor()
    access.setValueOn((0, 0, 0), 1.0)
    access.setValueOn((400, 400, 400), 1.0)
    grid.name = "density"
    vdb.write(str(tmp_path / "sparse.vdb"), grid)
    with pytest.raises(ReaderError, match="too sparse"):
        read_volume(tmp_path / "sparse.vdb", layout="dense")
    bricks = read_volume(tmp_path / "sparse.vdb")
    assert bricks.shape_xyz == (401, 401, 401) and bricks.nbytes < 1 << 20
    # the two voxels and the bricks whose + apron reaches them (the 7 low neighbours of the far one)
    assert bricks.stored_bricks <= 1 + 8
    assert bricks.values_at(np.array([0, 400, 1]), np.array([0, 400, 1]), np.array([0, 400, 1])).tolist() == [1, 1, 0]


@pytest.fixture(scope="module")
def valid_vdb(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("vdb") / "valid.vdb"
    write_vdb(Volume(structured((8, 8, 8))), path, {"key": "value"})
    return path.read_bytes()


@settings(
    max_examples=40,
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_fuzz_only_reader_errors(tmp_path, valid_vdb, data):
    """Truncated, bit-flipped or random files give a Volume or a ReaderError, nothing else."""
    raw = bytearray(valid_vdb)
    kind = data.draw(st.sampled_from(["truncate", "flip", "random"]))
    if kind == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    elif kind == "flip":
        for at in data.draw(st.lists(st.integers(0, len(raw) - 1), min_size=1, max_size=8)):
            raw[at] = data.draw(st.integers(0, 255))
    else:
        raw = bytearray(data.draw(st.binary(max_size=600)))
    path = tmp_path / "fuzz.vdb"
    path.write_bytes(bytes(raw))
    try:
        read_volume(path)
    except ReaderError as exc:
        assert str(exc) and "\n" not in str(exc)


# ---------------------------------------------------------------- real files
@needs_data
def test_smoke1_density():
    vol = read_both(DATA / "smoke1.vdb")
    assert vol.data.shape == (112, 222, 111)  # active box 111 x 222 x 112 (x, y, z)
    assert vol.data.dtype == np.float32 and vol.data.flags.c_contiguous
    np.testing.assert_allclose(vol.spacing, [0.476190476] * 3, rtol=1e-6)
    assert vol.info["active_bbox"] == [[1, 2, 1], [111, 223, 112]]
    assert vol.info["grid"] == "density" and vol.info["value_type"] == "float"
    # origin: the world centre of the active box's first voxel (1, 2, 1)
    grid = vdb_io.openvdb_module().readGridMetadata(str(DATA / "smoke1.vdb"), "density")
    np.testing.assert_allclose(vol.origin, grid.transform.indexToWorld((1.0, 2.0, 1.0)))
    np.testing.assert_allclose(vol.origin, (-33.5714, -12.1429, -25.9524), atol=1e-3)
    assert 0 < np.count_nonzero(vol.data) <= vol.info["active_voxels"] == 1049275


@needs_data
def test_hydrogen_nan_counted_and_negatives_kept():
    vol = read_both(DATA / "hydrogen_nan.vdb")
    assert vol.info["grid"] == "posdensity"  # no 'density': the first fog volume
    assert vol.data.shape == (81, 81, 81)
    assert vol.nonfinite_count == 1 and vol.info["nan_count"] == 1
    assert vol.value_range[0] < 0 < vol.value_range[1]
    assert vol.origin == (-40.0, -40.0, -40.0)


@needs_data
def test_double_grid_stays_float64():
    entries = list_vdb_grids(DATA / "smoke_double.vdb")
    if "listed_by" in entries[0]:  # a module without double grids: listed from the header, refused with why
        assert entries[0]["type"] == "double" and entries[0]["active_voxels"] > 0
        with pytest.raises(ReaderError, match=r"is a double grid, which this OpenVDB module .* cannot load"):
            read_vdb(DATA / "smoke_double.vdb")
        return
    vol = read_both(DATA / "smoke_double.vdb")
    assert vol.data.dtype == np.float64 and vol.info["value_type"] == "double"
    assert vol.data.shape == (64, 64, 128)


@needs_data
def test_same_names_listed_and_chosen_by_index():
    path = DATA / "multigrid_same_names.vdb"
    grids = list_grids(path)
    assert [g["name"] for g in grids] == ["density"] * 3 and [g["index"] for g in grids] == [
        0,
        1,
        2,
    ]
    assert grids[1]["active_voxels"] == 2222 and grids[1]["bbox"] == [[-9, -13, -9], [9, 5, 12]]
    second = read_both(path, index=1)
    assert second.info["grid_index"] == 1 and second.data.shape == (22, 19, 19)
    assert np.count_nonzero(second.data) <= 2222
    default = read_both(path)
    assert default.info["grid_index"] == 0 and "pass index" in default.info["note"]
    assert read_volume(path, grid="density", index=2).info["active_voxels"] == 803
    with pytest.raises(ReaderError, match="no index 3"):
        read_volume(path, index=3)
    with pytest.raises(ReaderError, match="no grid named 'smoke'"):
        read_volume(path, grid="smoke")


@needs_data
def test_level_set_refused_then_converted():
    path = DATA / "levelset_sphere.vdb"
    with pytest.raises(ReaderError, match="level set.*levelset='inside'"):
        read_volume(path)
    vol = read_both(path, levelset="inside")
    assert vol.data.shape == (125, 125, 125) and vol.info["levelset"] == "inside"
    assert vol.data[62, 62, 62] == 1.0 and vol.data[0, 0, 0] == 0.0
    assert vol.value_range == (0.0, 1.0)
    # A sphere: the filled fraction of its box is about pi / 6 of the inner cube it spans.
    radius_vox = (vol.data[62, 62, :] > 0.5).sum() / 2
    fraction = (vol.data > 0.5).sum() / (4 / 3 * np.pi * radius_vox**3)
    assert 0.9 < fraction < 1.1


@needs_data
def test_points_refused_clearly():
    path = DATA / "points_sphere.vdb"
    assert list_grids(path)[0]["type"].startswith("ptdata")
    with pytest.raises(ReaderError, match="point data grid.*not a volume"):
        read_volume(path)
