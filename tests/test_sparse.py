"""The sparse layout: bricks read from OpenVDB without densifying, rendered like the dense box.

Every grid here is written with OpenVDB at an offset that is not a multiple of 8 or 128 (so the
brick grid's ``lead`` is not zero), read both ways, and rendered by every variant on both device
layouts.  Tolerances: the sparse image equals the dense one within 1e-5 per channel (measured: 0,
the same floats are read and combined in the same order); BVR meets the bounds of
``test_raycast.py`` against the float64 reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.errors import DeviceError, ReaderError, VolumeError
from addon.core.measure.evic import evic
from addon.core.measure.metrics import image_error
from addon.core.opencl.devices import choose_device
from addon.core.render.camera import Camera
from addon.core.render.reference import render_reference
from addon.core.render.renderer import Renderer
from addon.core.render.settings import VARIANTS, RenderSettings
from addon.core.volumes import sparse, vdb_io
from addon.core.volumes.bricks import slot_ranges, visible_bricks
from addon.core.volumes.volume import Volume
from tests.volumes import TF

SIZE = 40
SETTINGS = RenderSettings(width=SIZE, height=SIZE, step=0.5)
PARITY = 1e-5
BVR_MIN_PSNR_DB = 100.0
BVR_MAX_ABS = 2e-4

needs_openvdb = pytest.mark.skipif(not vdb_io.has_openvdb(), reason="no OpenVDB Python module (bpy 4.4+)")


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(choose_device().device)


# ---------------------------------------------------------------------------------------- grids
def _ball(n: int, centre, radius: float) -> np.ndarray:
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32)
    return np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2) - radius


def puffs() -> tuple[np.ndarray, list]:
    """Three Gaussian puffs, values cut below 0.01 (inactive), in empty space."""
    n = 44
    data = np.zeros((n, n, n), np.float32)
    for c, s in (((10, 12, 30), 3.5), ((30, 28, 12), 4.0), ((33, 8, 34), 2.5)):
        d = _ball(n, c, 0.0)
        data = np.maximum(data, np.exp(-(d**2) / (2 * s * s)).astype(np.float32))
    data[data < 0.01] = 0
    return data, []


def thin_shell() -> tuple[np.ndarray, list]:
    """A spherical shell 1.5 voxels thick: bricks with a few voxels each, crossing every border."""
    d = _ball(40, (19.5, 19.5, 19.5), 13.0)
    return np.clip(1.0 - np.abs(d) / 1.5, 0.0, 1.0).astype(np.float32), []


def face_leaves() -> tuple[np.ndarray, list]:
    """Values on all six faces of the box, edges and corners: clamping and the apron at the box edge."""
    n = 27
    data = np.zeros((n, n, n), np.float32)
    data[:, :, 0] = data[:, :, -1] = 0.7
    data[0, :, :] = data[-1, :, :] = np.linspace(0.2, 1.0, n, dtype=np.float32)[None, :]
    data[:, 0, 5:9] = 0.9
    data[-1, -1, -1] = data[0, 0, 0] = 1.0
    return data, []


def constant_tile() -> tuple[np.ndarray, list]:
    """A visible constant tile (16^3, aligned to the leaves: OpenVDB keeps it as tiles) beside a puff."""
    data, _ = puffs()
    return data, [((16, 16, 16), (31, 31, 31), 0.45)]  # index-space corners relative to the array, and value


def nan_voxels() -> tuple[np.ndarray, list]:
    """NaN voxels inside a puff and a whole NaN brick: transparent, on both layouts."""
    data, _ = puffs()
    data[12, 10, 30] = np.nan
    data[28, 28, 12] = np.nan
    data[0:8, 0:8, 0:8] = np.nan
    return data, []


def far_apart() -> tuple[np.ndarray, list]:
    """Two blobs 250 voxels apart: uniform cells between them (no block), jumped whole."""
    n = 260
    data = np.zeros((24, 24, n), np.float32)
    data[4:14, 6:16, 3:15] = np.linspace(0.2, 1.0, 12, dtype=np.float32)
    data[8:20, 4:18, n - 14:n - 2] = 0.7
    return data, []


GRIDS = {"puffs": puffs, "thin_shell": thin_shell, "face_leaves": face_leaves, "constant_tile": constant_tile,
         "nan_voxels": nan_voxels, "far_apart": far_apart}
#: Index position of the array's first voxel: not a multiple of 8 (or 128) on any axis, one negative.
OFFSET = (-37, 5, 131)


def write_grid(path, data: np.ndarray, tiles: list, offset=OFFSET, spacing=(0.5, 0.5, 0.5)) -> str:
    """Write ``data`` (z, y, x) at index ``offset`` as a fog grid; zeros inactive; ``tiles`` filled after."""
    vdb = vdb_io.openvdb_module()
    grid = vdb.FloatGrid()
    grid.copyFromArray(np.ascontiguousarray(data.transpose(2, 1, 0)), ijk=offset, tolerance=0.0)
    for lo, hi, value in tiles:
        grid.fill(tuple(o + v for o, v in zip(offset, lo)), tuple(o + v for o, v in zip(offset, hi)), value, True)
    grid.name = "density"
    grid.gridClass = vdb.GridClass.FOG_VOLUME
    grid.transform = vdb.createLinearTransform(voxelSize=spacing[0])
    vdb.write(str(path), grid)
    return str(path)


@pytest.fixture(scope="module", params=sorted(GRIDS))
def pair(request, tmp_path_factory):
    """(sparse, dense) reads of one grid."""
    if not vdb_io.has_openvdb():
        pytest.skip("no OpenVDB Python module (bpy 4.4+)")
    data, tiles = GRIDS[request.param]()
    path = write_grid(tmp_path_factory.mktemp("grids") / f"{request.param}.vdb", data, tiles)
    bricks = vdb_io.read_vdb(path)
    dense = vdb_io.read_vdb(path, layout="dense")
    assert bricks.layout == "sparse" and dense.layout == "dense"
    return request.param, bricks, dense


CAMERAS = {
    "orbit": lambda v: Camera.orbit_volume(v, 30.0, 20.0),
    "ortho-axis": lambda v: Camera.orbit_volume(v, 0.0, 0.0, projection="orthographic"),
}


# ------------------------------------------------------------------------------- reading
@needs_openvdb
def test_bricks_hold_the_dense_voxels(pair):
    _name, bricks, dense = pair
    assert bricks.lead != (0, 0, 0), "the grids sit off the brick grid so lead is exercised"
    np.testing.assert_array_equal(bricks.to_dense().data, dense.data)
    assert bricks.value_range == dense.value_range and bricks.nonfinite_count == dense.nonfinite_count
    assert bricks.origin == dense.origin and bricks.shape_xyz == dense.shape_xyz
    assert bricks.stored_bricks < bricks.box_bricks, "some bricks are constant and not stored"


def clamped_slot(dense: np.ndarray, volume, bx: int, by: int, bz: int) -> np.ndarray:
    """What the 9^3 slot of brick (bx, by, bz) must hold: the dense box, clamped, [x, y, z]."""
    nz, ny, nx = dense.shape
    ix, iy, iz = (np.clip(b * 8 - lead + np.arange(9), 0, n - 1)
                  for b, lead, n in zip((bx, by, bz), volume.lead, (nx, ny, nz)))
    return dense[np.ix_(iz, iy, ix)].transpose(2, 1, 0)


@needs_openvdb
def test_every_slot_holds_its_brick_and_apron_as_the_dense_box_clamps_them(pair):
    """The apron (what the candidate rule must get right) as well as each brick's own voxels."""
    name, bricks, dense = pair
    slots = bricks.brick_slots()
    atlas = bricks.slot_bricks()
    bz_n, by_n, bx_n = slots.shape
    first = [b // 8 for b in bricks.lead]  # bricks below the box's first voxel are never read
    for bz in range(first[2], bz_n):
        for by in range(first[1], by_n):
            for bx in range(first[0], bx_n):
                expected = clamped_slot(dense.data, bricks, bx, by, bz)
                np.testing.assert_array_equal(atlas[slots[bz, by, bx]], expected, err_msg=f"{name} {bx, by, bz}")


def test_integer_storage_with_a_narrow_window_far_from_zero_skips_nothing_visible(renderer):
    """Raw values near 60000 with a window of 10: float32 loses several table entries there."""
    data = np.full((32, 32, 32), 60003, np.uint16)
    data[0, 0, 0], data[0, 0, 1] = 60000, 60010
    dense = Volume(data, name="narrow")
    tf = TF.__class__(points=((0.0, 1, 1, 1, 0.0), (0.3005, 1, 1, 1, 0.0), (0.302, 1, 1, 1, 0.5),
                              (1.0, 1, 1, 1, 0.5)), name="edge")
    camera = Camera.orbit_volume(dense, 30.0, 20.0)
    for volume in (dense, sparse.from_dense(dense)):
        images = {v: renderer.render(volume, tf, camera, SETTINGS, v) for v in ("BVR", "ESS", "FAST")}
        assert images["BVR"].storage["type"] == "ushort" and images["BVR"].image[..., 3].max() > 0.5
        for variant in ("ESS", "FAST"):
            assert np.abs(images[variant].image - images["BVR"].image).max() <= PARITY, (volume.layout, variant)


@needs_openvdb
def test_an_integer_grid_renders_the_same_on_both_layouts(renderer, tmp_path):
    vdb = vdb_io.openvdb_module()
    if not hasattr(vdb, "Int32Grid"):
        pytest.skip("this OpenVDB module (Debian's pyopenvdb: Blender 4.2's environment) writes no int grids; "
                    "the other environments run this")
    grid = vdb.Int32Grid()
    labels = np.zeros((20, 18, 30), np.int32)
    labels[3:12, 4:15, 5:25] = 3
    labels[8:16, 2:9, 12:28] = 7
    grid.copyFromArray(np.ascontiguousarray(labels.transpose(2, 1, 0)), ijk=(-11, 3, 70), tolerance=0)
    grid.name = "labels"
    vdb.write(str(tmp_path / "labels.vdb"), grid)
    bricks = vdb_io.read_vdb(tmp_path / "labels.vdb")
    dense = vdb_io.read_vdb(tmp_path / "labels.vdb", layout="dense")
    assert bricks.dtype == np.int32
    camera = Camera.orbit_volume(dense)
    for variant in VARIANTS:
        a = renderer.render(bricks, TF, camera, SETTINGS, variant)
        b = renderer.render(dense, TF, camera, SETTINGS, variant)
        assert a.storage["type"] == b.storage["type"] == "uchar"
        assert np.abs(a.image - b.image).max() <= PARITY, variant
    assert evic(bricks).region_changes == evic(dense).region_changes > 0


def test_sample_order_evic_takes_the_slices_of_a_sparse_box():
    bricks = sparse.from_dense(Volume(np.zeros((7, 5, 9), np.float32) + 0.5))
    result = evic(bricks, order="samples", samples=np.array([[0.1, 0.9, 0.2]]))
    assert result.slices == 7 and result.region_changes == 1


@needs_openvdb
def test_a_constant_tile_is_a_constant_slot_not_voxels(tmp_path):
    data, tiles = constant_tile()
    bricks = vdb_io.read_vdb(write_grid(tmp_path / "tile.vdb", data, tiles))
    assert np.float32(0.45) in bricks.constants
    # the tile covers index voxels OFFSET + 16 .. OFFSET + 31; in box coordinates:
    box_lo = bricks.info["active_bbox"][0]
    start = [o + 16 - b for o, b in zip(OFFSET, box_lo)]
    x, y, z = np.meshgrid(*(np.arange(s, s + 16) for s in start), indexing="ij")
    assert (bricks.values_at(x, y, z) == np.float32(0.45)).all()
    slots = bricks.slots_at(x, y, z)
    assert (slots >= bricks.stored_bricks).any(), "a brick inside the tile points at a constant slot"


@needs_openvdb
def test_a_level_set_is_still_refused_with_its_message(tmp_path):
    vdb = vdb_io.openvdb_module()
    grid = vdb.createLevelSetSphere(radius=14.0, center=(0, 0, 0), voxelSize=0.5, halfWidth=3.0)
    grid.name = "surface"
    vdb.write(str(tmp_path / "ls.vdb"), grid)
    with pytest.raises(ReaderError, match="level set.*levelset='inside'"):
        vdb_io.read_vdb(tmp_path / "ls.vdb")
    inside = vdb_io.read_vdb(tmp_path / "ls.vdb", levelset="inside")
    dense = vdb_io.read_vdb(tmp_path / "ls.vdb", levelset="inside", layout="dense")
    np.testing.assert_array_equal(inside.to_dense().data, dense.data)
    assert 1.0 in inside.constants, "the interior tile (-halfwidth) became a constant slot of density 1"


@needs_openvdb
def test_sparse_write_matches_dense_write(tmp_path, pair):
    _name, bricks, dense = pair
    vdb_io.write_vdb(bricks, tmp_path / "s.vdb")
    vdb_io.write_vdb(dense, tmp_path / "d.vdb")
    a = vdb_io.read_vdb(tmp_path / "s.vdb", layout="dense")
    b = vdb_io.read_vdb(tmp_path / "d.vdb", layout="dense")
    np.testing.assert_array_equal(a.data, b.data)
    assert a.origin == b.origin
    assert vdb_io.vdb_metadata(tmp_path / "s.vdb")["volray_nonfinite_voxels"] == dense.nonfinite_count


# ------------------------------------------------------------------------------- rendering
@needs_openvdb
@pytest.mark.parametrize("cam", sorted(CAMERAS))
def test_every_variant_renders_the_same_image_on_both_layouts(renderer, pair, cam):
    name, bricks, dense = pair
    camera = CAMERAS[cam](dense)
    for variant in VARIANTS:
        a = renderer.render(bricks, TF, camera, SETTINGS, variant)
        b = renderer.render(dense, TF, camera, SETTINGS, variant)
        assert a.layout == "sparse" and b.layout == "dense"
        assert np.abs(a.image - b.image).max() <= PARITY, (name, variant)  # measured: 0, the same floats
        assert a.counters["samples_shaded"] <= a.counters["samples_taken"]


@needs_openvdb
def test_every_packet_shape_renders_the_sparse_layout_alike(renderer, pair):
    name, bricks, _dense = pair
    camera = CAMERAS[min(CAMERAS)](bricks)
    shapes = {n: Renderer(choose_device().device, lanes=8, packet_rows=n) for n in (1, 2, 4)}
    for variant in ("BVR", "FAST"):
        one_row = shapes[1].render(bricks, TF, camera, SETTINGS, variant)
        for n in (2, 4):
            other = shapes[n].render(bricks, TF, camera, SETTINGS, variant)
            assert one_row.layout == other.layout == "sparse"
            assert np.abs(one_row.image - other.image).max() <= PARITY, (name, variant, n)
            assert one_row.counters["samples_taken"] == other.counters["samples_taken"]


@needs_openvdb
@pytest.mark.parametrize("cam", sorted(CAMERAS))
def test_sparse_bvr_meets_the_float64_reference(renderer, pair, cam):
    _name, bricks, dense = pair
    camera = CAMERAS[cam](dense)
    image = renderer.render(bricks, TF, camera, SETTINGS, "BVR").image
    table = TF.step_table(dense.value_range, SETTINGS.step / TF.unit_step)
    ref = render_reference(dense, table, camera.basis(SIZE, SIZE), SETTINGS).image
    assert ref[..., 3].max() > 0.05, "the view must see something"
    err = image_error(image, ref)
    assert err["psnr_db"] > BVR_MIN_PSNR_DB and err["max_abs_error"] < BVR_MAX_ABS, err


@needs_openvdb
def test_the_counters_show_the_sparse_skipping(renderer, pair):
    name, bricks, _dense = pair
    if name == "face_leaves":
        pytest.skip("every brick of this box touches a face: nothing to skip")
    counts = {v: renderer.render(bricks, TF, Camera.orbit_volume(bricks), SETTINGS, v).counters for v in VARIANTS}
    assert counts["BVR"]["bricks_skipped"] == 0 and counts["BVR"]["samples_shaded"] == counts["BVR"]["samples_taken"]
    assert counts["ESS"]["bricks_skipped"] > 0
    assert counts["ESS"]["samples_taken"] < counts["BVR"]["samples_taken"]
    assert counts["TVS"]["samples_shaded"] < counts["TVS"]["samples_taken"]
    assert counts["FAST"]["samples_taken"] <= counts["ESS"]["samples_taken"]
    assert counts["FAST"]["bricks_stored"] == bricks.stored_bricks < counts["FAST"]["bricks_total"]


def test_empty_space_is_jumped_a_cell_at_a_time(renderer):
    """Two puffs at opposite corners of a 300^3 box: most rays cross only empty (uniform) cells."""
    n = 300
    data = np.zeros((n, n, n), np.float32)
    data[2:10, 3:9, 4:12] = 0.8
    data[-10:-2, -9:-3, -12:-4] = 0.6
    dense = Volume(data, name="corners")
    bricks = sparse.from_dense(dense)
    assert bricks.stored_bricks <= 2 * 2 * 2 * 2 * 2 and (bricks.top < 0).sum() > 0
    camera = Camera.orbit_volume(dense, 30.0, 20.0)
    a = renderer.render(bricks, TF, camera, SETTINGS, "ESS")
    b = Renderer(renderer.device, macrocells=False).render(dense, TF, camera, SETTINGS, "ESS")
    c = renderer.render(dense, TF, camera, SETTINGS, "ESS")
    assert np.abs(a.image - b.image).max() <= PARITY and np.abs(c.image - b.image).max() <= PARITY
    # dense ESS on bricks alone steps through every 8^3 brick of empty space, with macrocells through 32^3
    # blocks of them; the sparse layout jumps whole 128^3 cells
    assert a.counters["bricks_skipped"] * 4 < b.counters["bricks_skipped"]
    assert a.counters["bricks_skipped"] < c.counters["bricks_skipped"] < b.counters["bricks_skipped"]


def test_a_4096_box_renders_from_a_few_bricks(renderer, tmp_path):
    """A 4096^3 box (68 billion voxels if dense) with two small blobs at opposite corners."""
    if not vdb_io.has_openvdb():
        pytest.skip("no OpenVDB Python module (bpy 4.4+)")
    vdb = vdb_io.openvdb_module()
    grid = vdb.FloatGrid()
    blob = np.full((32, 32, 32), 0.9, np.float32)
    grid.copyFromArray(blob, ijk=(0, 0, 0), tolerance=0.0)
    grid.copyFromArray(blob, ijk=(4064, 4064, 4064), tolerance=0.0)
    grid.name = "density"
    vdb.write(str(tmp_path / "far.vdb"), grid)
    bricks = vdb_io.read_vdb(tmp_path / "far.vdb")
    assert bricks.shape_xyz == (4096, 4096, 4096)
    # 4^3 bricks per blob and the low neighbours their apron reaches; a 32^3 top table
    assert bricks.nbytes < 8 << 20 and bricks.stored_bricks <= 2 * 5**3 and bricks.top.shape == (32, 32, 32)
    settings = RenderSettings(width=32, height=32, step=1.0)
    result = renderer.render(bricks, TF, Camera.orbit_volume(bricks, 45.0, 35.0), settings, "AUTO")
    assert result.layout == "sparse" and result.auto["layout"] == "sparse"
    assert "does not fit" in result.auto["reasons"][0]
    assert result.counters["bricks_total"] == 512**3
    near = Camera(position=(260.0, 200.0, 160.0), target=(16.0, 16.0, 16.0), fov_deg=30.0)
    seen = renderer.render(bricks, TF, near, settings, "FAST")
    assert seen.image[..., 3].max() > 0.5, "the blob at the near corner is seen"
    assert seen.counters["bricks_skipped"] > 0


def test_too_many_bricks_for_one_device_buffer_is_one_clear_line(renderer):
    data = np.random.default_rng(3).random((64, 64, 64)).astype(np.float32)
    bricks = sparse.from_dense(Volume(data, name="noise"))
    small = Renderer(renderer.device, max_alloc_bytes=1 << 20)
    with pytest.raises(DeviceError) as caught:
        small.render(bricks, TF, Camera.orbit_volume(bricks), SETTINGS, "FAST")
    message = str(caught.value)
    assert "\n" not in message
    assert "512 stored bricks of 9^3 values" in message and "needs 1.4 MiB" in message
    assert "allows 1.0 MiB per buffer" in message


def test_auto_chooses_the_layout_and_says_why(renderer):
    rng = np.random.default_rng(0)
    ct = Volume(rng.integers(0, 255, (64, 64, 64)).astype(np.uint8), name="ct")  # every brick varies
    result = renderer.render(ct, TF, Camera.orbit_volume(ct), SETTINGS, "AUTO")
    assert result.layout == "dense" and result.auto["layout"] == "dense"
    assert result.auto["reasons"][0].startswith("dense layout")
    assert result.auto["measured"]["stored_brick_fraction"] == 1.0
    big = np.zeros((320, 320, 330), np.uint8)  # 33.8 M voxels, two small blobs
    big[10:20, 10:20, 10:20] = 200
    big[300:310, 300:310, 300:310] = 120
    sparse_scene = Volume(big, name="blobs")
    result = renderer.render(sparse_scene, TF, Camera.orbit_volume(sparse_scene), SETTINGS, "AUTO")
    assert result.layout == "sparse" and result.auto["reasons"][0].startswith("sparse layout")
    assert result.storage["type"] == "uchar", "compact storage holds on the sparse layout too"
    # and a sparse volume with a small, busy box is made dense for AUTO
    small = sparse.from_dense(ct)
    result = renderer.render(small, TF, Camera.orbit_volume(ct), SETTINGS, "AUTO")
    assert result.layout == "dense"


def test_layout_setting_forces_either_layout(renderer):
    data, _ = puffs()
    dense = Volume(data)
    forced = renderer.render(dense, TF, Camera.orbit_volume(dense), SETTINGS.with_(layout="sparse"), "FAST")
    assert forced.layout == "sparse" and "-DLAYOUT_SPARSE=1" in forced.build_options
    base = renderer.render(dense, TF, Camera.orbit_volume(dense), SETTINGS, "FAST")
    assert base.layout == "dense" and np.abs(base.image - forced.image).max() <= PARITY
    conversions = renderer.conversions
    renderer.render(dense, TF, Camera.orbit_volume(dense), SETTINGS.with_(layout="sparse"), "BVR")
    assert renderer.conversions == conversions, "the bricked copy is kept"


# ------------------------------------------------------------------------------- EVIC
@needs_openvdb
@pytest.mark.parametrize("options", [{}, {"intensities": "raw", "absolute": True}, {"wrap_rows": False},
                                     {"intensities": "shifted"}])
def test_evic_over_bricks_equals_the_dense_evic(pair, options):
    _name, bricks, dense = pair
    a, b = evic(bricks, **options), evic(dense, **options)
    assert (a.value, a.region_changes, a.pairs, a.nan_excluded, a.pairs_excluded) == (
        b.value, b.region_changes, b.pairs, b.nan_excluded, b.pairs_excluded)
    assert a.threshold == b.threshold and a.slices == b.slices
    assert a.options["backend"] == "numpy-sparse"


def test_evic_of_integer_bricks_is_exact():
    rng = np.random.default_rng(7)
    data = np.full((20, 21, 140), 3, np.int16)
    data[3:9, 4:6, 100:130] = rng.integers(-500, 900, (6, 2, 30))
    dense = Volume(data)
    bricks = sparse.from_dense(dense)
    for options in ({}, {"intensities": "raw"}, {"absolute": True, "wrap_rows": False}):
        a, b = evic(bricks, **options), evic(dense, **options)
        assert (a.region_changes, a.pairs, a.threshold) == (b.region_changes, b.pairs, b.threshold)


# ------------------------------------------------------------------------------- the model
@pytest.mark.parametrize("shape", [(1, 1, 1), (5, 7, 9), (40, 33, 70), (130, 20, 140)])
def test_from_dense_and_back_is_lossless(shape):
    rng = np.random.default_rng(sum(shape))
    data = np.zeros(shape, np.float32)
    data[tuple(slice(0, max(1, n // 3)) for n in shape)] = rng.random(tuple(max(1, n // 3) for n in shape))
    data[-1, -1, -1] = 0.5
    if data.size > 1:
        data[0, -1, 0] = np.nan
    dense = Volume(data)
    bricks = sparse.from_dense(dense)
    np.testing.assert_array_equal(bricks.to_dense().data, data)
    z, y, x = np.nonzero(np.ones(shape, bool))
    np.testing.assert_array_equal(bricks.values_at(x, y, z), data[z, y, x])
    assert bricks.slot_voxels().sum() == data.size
    assert bricks.nonfinite_count == dense.nonfinite_count and bricks.value_range == dense.value_range


def test_assembler_refuses_gaps_and_repeats():
    assembler = sparse.Assembler((200, 10, 10), (0, 0, 0), np.float32)
    assembler.add_uniform((0, 0, 0), 0.0)
    with pytest.raises(VolumeError, match="given twice"):
        assembler.add_uniform((0, 0, 0), 0.0)
    with pytest.raises(VolumeError, match="never given"):
        assembler.build()


def test_densify_limit_is_a_clear_error():
    bricks = sparse.from_dense(Volume(np.zeros((9, 9, 9), np.float32)))
    with pytest.raises(VolumeError, match="too large to make dense"):
        bricks.to_dense(limit=100)


@needs_openvdb
def test_both_read_methods_give_the_same_bricks(tmp_path, pair):
    name, bricks, _dense = pair
    data, tiles = GRIDS[name]()
    by_leaf = vdb_io.read_vdb(write_grid(tmp_path / f"{name}.vdb", data, tiles), method="leaves")
    assert by_leaf.info["read"]["method"].endswith("per 9^3 brick")
    assert bricks.info["read"]["method"].endswith("per 128^3 cell")
    np.testing.assert_array_equal(by_leaf.atlas, bricks.atlas)
    np.testing.assert_array_equal(by_leaf.coords, bricks.coords)
    np.testing.assert_array_equal(by_leaf.blocks, bricks.blocks)
    np.testing.assert_array_equal(by_leaf.top, bricks.top)
    np.testing.assert_array_equal(by_leaf.constants, bricks.constants)


# ------------------------------------------------------------------------------- the visible bricks' box
def _cut_and_whole(renderer):
    return renderer, Renderer(renderer.device, visible_box=False)


def _visible_box_by_lookup(bricks, flags):
    """The box of visible bricks found the other way: each brick's slot looked up through the index."""
    axes = []
    for a in range(3):
        b = np.arange(bricks.bricks_xyz[a])
        start = b * sparse.BRICK - bricks.lead[a]
        inside = (start < bricks.shape[a]) & (start + sparse.BRICK > 0)  # bricks that overlap the box
        axes.append((b[inside], np.clip(start[inside], 0, bricks.shape[a] - 1)))
    bx, by, bz = np.meshgrid(*(v for _, v in axes), indexing="ij")
    gx, gy, gz = np.meshgrid(*(b for b, _ in axes), indexing="ij")
    seen = np.asarray(flags, bool)[bricks.slots_at(bx.ravel(), by.ravel(), bz.ravel())]
    if not seen.any():
        return None
    lo, hi = [], []
    for a, g in enumerate((gx.ravel()[seen], gy.ravel()[seen], gz.ravel()[seen])):
        first = int(g.min()) * sparse.BRICK - bricks.lead[a]
        lo.append(-0.5 if first <= 0 else float(first))
        hi.append(min(float((int(g.max()) + 1) * sparse.BRICK - bricks.lead[a]), bricks.shape[a] - 0.5))
    return tuple(lo), tuple(hi)


def test_the_visible_box_holds_visible_constants_in_cells_and_blocks():
    """A constant that fills whole cells and constant bricks in blocks, a stored puff, random flags."""
    n = 300
    data = np.zeros((n, n, n), np.float32)  # (z, y, x)
    data[120:, 120:, 120:] = 0.7          # uniform 128^3 cells of a visible constant, and constant bricks
    data[16:24, 200:208, 40:48] = 0.6       # one constant 8^3 brick inside a block
    data[280:284, 30:33, 250:258] = 0.8     # a small stored puff
    bricks = sparse.from_dense(Volume(data, name="constants"))
    assert (bricks.top < 0).any() and len(bricks.constants) > 1 and len(bricks.blocks)
    flags = visible_bricks(slot_ranges(bricks), TF.step_table(bricks.value_range, 0.5), exact=True)
    box = bricks.visible_box(flags)
    assert box == _visible_box_by_lookup(bricks, flags)
    z, y, x = np.nonzero(data > 0.15)  # every visible voxel is inside
    assert all(a <= v for a, v in zip(box[0], (x.min(), y.min(), z.min())))
    assert all(b >= v for b, v in zip(box[1], (x.max(), y.max(), z.max())))
    constant = np.zeros_like(flags)
    constant[-int(bricks.top[1, 1, 1]) - 1] = 1  # only the constant of the uniform cells
    assert bricks.visible_box(constant) == _visible_box_by_lookup(bricks, constant)
    assert bricks.visible_box(constant)[1] == (n - 0.5,) * 3
    rng = np.random.default_rng(3)
    for share in (0.001, 0.05):
        some = (rng.random(flags.size) < share).astype(np.uint8)
        assert bricks.visible_box(some) == _visible_box_by_lookup(bricks, some), share
    assert bricks.visible_box(np.zeros_like(flags)) is None


@pytest.mark.parametrize("variant", ["ESS", "FAST"])
def test_sparse_rays_cut_to_the_visible_box_take_the_same_samples(renderer, variant):
    n = 200
    data = np.zeros((n, n, n), np.float32)
    data[150:170, 40:52, 60:90] = 0.8  # off-centre, so the cut box is a small part of the box
    data[120:136, 30:46, 70:86] = 0.5
    bricks = sparse.from_dense(Volume(data, name="puffs"))
    cut, whole = _cut_and_whole(renderer)
    for camera in (Camera.orbit_volume(bricks, 30.0, 20.0), Camera.orbit_volume(bricks, 0.0, 0.0, projection="orthographic")):
        a = cut.render(bricks, TF, camera, SETTINGS, variant)
        b = whole.render(bricks, TF, camera, SETTINGS, variant)
        assert a.layout == b.layout == "sparse" and a.image[..., 3].max() > 0.05
        assert np.array_equal(a.image, b.image)
        for key in ("samples_taken", "samples_shaded", "rays_terminated"):
            assert a.counters[key] == b.counters[key], key
        assert a.counters["bricks_skipped"] < b.counters["bricks_skipped"]
        assert a.counters["rays_launched"] < 0.5 * b.counters["rays_launched"]
        # every pixel launched on both sides: the kernel's own cut is what saves the jumps
        every = {cut: Renderer(renderer.device, footprint=False, visible_box=cut).render(bricks, TF, camera, SETTINGS,
                                                                                          variant) for cut in (True, False)}
        assert np.array_equal(every[True].image, a.image)
        assert every[True].counters["bricks_skipped"] < every[False].counters["bricks_skipped"]


@needs_openvdb
def test_every_grid_cuts_to_the_same_image(renderer, pair):
    name, bricks, _dense = pair
    cut, whole = _cut_and_whole(renderer)
    camera = Camera.orbit_volume(bricks, 30.0, 20.0)
    for variant in ("ESS", "FAST"):
        a, b = cut.render(bricks, TF, camera, SETTINGS, variant), whole.render(bricks, TF, camera, SETTINGS, variant)
        assert np.array_equal(a.image, b.image), (name, variant)
        assert a.counters["samples_taken"] == b.counters["samples_taken"], (name, variant)
        assert a.counters["bricks_skipped"] <= b.counters["bricks_skipped"], (name, variant)
