"""Importing real files in Blender: what is referenced, what is written, what is refused.

The real volumes live in ``../shared/data`` (see its README); tests that need
them skip when it is absent.  Every test points the extension's cache folder
at ``tmp_path``, so "no cache file written" can be checked by listing it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.blender

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def data_file(relative: str) -> Path:
    path = DATA / relative
    if not path.exists():
        pytest.skip(f"{path} is absent: the real volumes come from ../shared/data (see its README)")
    return path


def digest(path: Path) -> tuple[float, str]:
    """Modification time and content hash: a file Volray must not touch keeps both."""
    return path.stat().st_mtime_ns, hashlib.blake2b(path.read_bytes(), digest_size=16).hexdigest()


def scene_state(bpy) -> tuple:
    """What a refused import must leave as it was."""
    return (len(bpy.data.objects), len(bpy.data.volumes), len(bpy.data.images), len(bpy.data.textures),
            len(bpy.context.scene.collection.all_objects))


def listing(folder: Path) -> dict[str, tuple]:
    return {p.name: digest(p) for p in sorted(folder.iterdir())} if folder.exists() else {}


@pytest.fixture
def cache(blender, clean_scene, tmp_path):
    """The cache folder, set in the preferences to a fresh folder under ``tmp_path``."""
    import bpy

    prefs = bpy.context.preferences.addons[blender].preferences
    folder = tmp_path / "cache"
    prefs.cache_dir = str(folder)
    yield folder
    prefs.cache_dir = ""


def import_ok(bpy, path, **kwargs):
    assert bpy.ops.volray.import_volume(filepath=str(path), **kwargs) == {"FINISHED"}
    return bpy.context.active_object


def world_box_size(modules, obj) -> np.ndarray:
    """Size of the volume's box in Blender units, from the object's world matrix (not ``obj.dimensions``,
    which Blender rounds up to 8-voxel blocks)."""
    vol = modules("blender.volume_objects").voxels_of(obj)
    m = np.array(obj.matrix_world)
    corners = np.array([[x, y, z, 1.0] for x in (vol.box_min[0], vol.box_max[0])
                        for y in (vol.box_min[1], vol.box_max[1]) for z in (vol.box_min[2], vol.box_max[2])])
    world = corners @ m.T
    return world[:, :3].max(axis=0) - world[:, :3].min(axis=0)


# ---------------------------------------------------------------------- OpenVDB files
def test_vdb_is_referenced_directly_and_left_untouched(cache, modules):
    import bpy

    path = data_file("vdb/smoke1.vdb")
    before = digest(path)
    obj = import_ok(bpy, path)
    assert obj.type == "VOLUME" and Path(bpy.path.abspath(obj.data.filepath)) == path.resolve()
    assert obj["volray_vdb"] == str(path.resolve()) and obj["volray_grid"] == "density"
    assert obj.data.grids.is_loaded and obj.data.grids[obj.data.grids.active_index].name == "density"
    assert listing(cache) == {}, "a .vdb must not be converted into the cache folder"
    assert digest(path) == before
    vol = modules("blender.volume_objects").voxels_of(obj)
    # read as its bricks: the box (111 x 222 x 112, 2.8% of it active) is never made dense
    assert vol.layout == "sparse" and vol.shape_xyz == (111, 222, 112)
    assert vol.stored_bricks < vol.box_bricks


def test_nan_voxels_are_counted_reported_and_render_transparent(cache, capfd):
    import bpy

    path = data_file("vdb/hydrogen_nan.vdb")
    capfd.readouterr()
    obj = import_ok(bpy, path)
    out = capfd.readouterr()
    assert "1 NaN/Inf voxels made transparent" in out.out + out.err, "the INFO report names the bad voxel"
    assert obj["volray_nonfinite"] == 1 and obj["volray_grid"] == "posdensity"
    props = bpy.context.scene.volray
    props.width = props.height = 24
    props.use_fast = False
    assert bpy.ops.volray.render() == {"FINISHED"}
    img = bpy.data.images[bpy.context.scene.volray_results.runs[0].image]
    rgba = np.empty(24 * 24 * 4, np.float32)
    img.pixels.foreach_get(rgba)
    assert np.isfinite(rgba).all() and rgba[3::4].max() > 0.01
    assert listing(cache) == {}


def lacks_double_grids(modules) -> bool:
    """Whether this Blender's OpenVDB module was built without double grids (Debian's pyopenvdb, which
    the Blender 4.2 environment uses: docs/compatibility.md); the listing then comes from the header."""
    entries = modules("core.volumes.vdb_io").list_vdb_grids(str(data_file("vdb/smoke_double.vdb")))
    return "listed_by" in entries[0]


def test_double_grid_imports(cache, modules):
    import bpy

    if lacks_double_grids(modules):  # refused with what to do, and nothing made
        before = scene_state(bpy)
        with pytest.raises(RuntimeError, match=r"is a double grid, which this OpenVDB module \(pyopenvdb, built "
                                               r"without that type\) cannot load; save it as a float grid"):
            bpy.ops.volray.import_volume(filepath=str(data_file("vdb/smoke_double.vdb")))
        assert scene_state(bpy) == before and listing(cache) == {}
        return
    obj = import_ok(bpy, data_file("vdb/smoke_double.vdb"))
    vol = modules("blender.volume_objects").voxels_of(obj)
    assert vol.dtype == np.float64 and vol.shape_xyz[::-1] == (64, 64, 128) and vol.layout == "sparse"
    assert listing(cache) == {}


def test_same_named_grids_are_chosen_by_index(cache, modules):
    import bpy

    path = data_file("vdb/multigrid_same_names.vdb")
    grids = modules("core.volumes.readers").list_grids(str(path))
    assert [g["name"] for g in grids] == ["density"] * 3 and [g["index"] for g in grids] == [0, 1, 2]
    objects = modules("blender.volume_objects")
    shapes = {}
    for index in (1, 0, 2):
        obj = import_ok(bpy, path, grid_index=index)
        assert obj["volray_grid_index"] == index and obj.data.grids.active_index == index
        shapes[index] = objects.voxels_of(obj).shape_xyz[::-1]
        lo, hi = grids[index]["bbox"]
        assert shapes[index] == tuple(int(hi[a] - lo[a] + 1) for a in (2, 1, 0))
    assert shapes[1] != shapes[0], "index 1 is a different grid"
    # Read again from the file (a new session has no voxels in memory): the same grid comes back.
    objects.forget_voxels()
    obj = next(o for o in bpy.data.objects if o.get("volray_grid_index") == 1)
    assert objects.voxels_of(obj).shape_xyz[::-1] == shapes[1]
    assert listing(cache) == {}


@pytest.mark.parametrize(("name", "message"), [
    ("vdb/levelset_sphere.vdb", r"is a level set \(a signed distance, not a density\)"),
    ("vdb/points_sphere.vdb", r"is a point data grid .* not a volume; convert the points"),
])
def test_non_density_grids_are_refused_and_change_nothing(cache, name, message):
    import bpy

    path = data_file(name)
    before, file_before = scene_state(bpy), digest(path)
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.volray.import_volume(filepath=str(path))
    assert scene_state(bpy) == before and listing(cache) == {} and digest(path) == file_before


# ---------------------------------------------------------------------- broken files of every format
def _valid_file(fmt: str, folder: Path) -> Path:
    data = (np.arange(16**3).reshape(16, 16, 16) % 200).astype(np.uint8)
    path = folder / {"vdb": "v.vdb", "nii": "v.nii.gz", "nrrd": "v.nrrd", "npy": "v.npy", "tiff": "v.tif",
                     "mrc": "v.mrc"}[fmt]
    if fmt == "vdb":
        shutil.copy(data_file("vdb/smoke_double.vdb"), path)
    elif fmt == "nii":
        nibabel = pytest.importorskip("nibabel")
        nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), str(path))
    elif fmt == "nrrd":
        nrrd = pytest.importorskip("nrrd")
        nrrd.write(str(path), data)
    elif fmt == "npy":
        np.save(path, data)
    elif fmt == "mrc":
        mrcfile = pytest.importorskip("mrcfile")
        with mrcfile.new(str(path)) as mrc:
            mrc.set_data(data.astype(np.float32))
    else:
        tifffile = pytest.importorskip("tifffile")
        tifffile.imwrite(path, data)
    return path


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
@pytest.mark.parametrize("fmt", ["vdb", "nii", "nrrd", "npy", "tiff", "mrc"])
def test_broken_files_report_and_change_nothing(cache, tmp_path, fmt, damage):
    import bpy

    folder = tmp_path / "files"
    folder.mkdir()
    path = _valid_file(fmt, folder)
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2] if damage == "truncated" else b"\x00not a volume at all" * 20)
    cache.mkdir()
    (cache / "keep.vdb").write_bytes(b"someone else's file")  # the folder must stay exactly as it was
    before, cache_before, file_before = scene_state(bpy), listing(cache), digest(path)
    with pytest.raises(RuntimeError, match=r"(?i)(read|damaged|header|valid|file)"):
        bpy.ops.volray.import_volume(filepath=str(path))
    assert scene_state(bpy) == before
    assert listing(cache) == cache_before
    assert digest(path) == file_before


# ---------------------------------------------------------------------- CT and sizes
@pytest.mark.parametrize(("name", "size_mm"), [
    ("engine_ct/engine.nrrd", (256.0, 256.0, 128.0)),  # 256 x 256 x 128 voxels of 1 mm
    ("abdomen_ct/abdomen_ct.nii.gz", (366.0, 303.0, 336.0)),  # 122 x 101 x 112 voxels of 3 mm
])
def test_ct_imports_with_its_physical_size(cache, modules, name, size_mm):
    import bpy

    obj = import_ok(bpy, data_file(name))
    vol = modules("blender.volume_objects").voxels_of(obj)
    expected = np.array(vol.shape_xyz) * np.array(vol.spacing)
    assert np.allclose(expected, size_mm, rtol=1e-5), "shape x spacing as the README gives it"
    scale = obj.scale[0]
    assert scale == pytest.approx(0.01), "data over 20 units (millimetres) comes in at 1 cm per mm"
    assert np.allclose(world_box_size(modules, obj), expected * scale, rtol=1e-5)
    # Blender's own bounds cover the box, rounded up to whole 8-voxel blocks (before 5.0 they join the
    # voxels' centres, half a voxel in from each face: docs/compatibility.md).
    bounds = np.array(obj.bound_box)
    blender_size = (bounds.max(axis=0) - bounds.min(axis=0)) * scale
    covered = expected if bpy.app.version >= (5, 0, 0) else expected - np.array(vol.spacing)
    assert (blender_size >= covered * scale - 1e-4).all()
    assert (blender_size <= (expected + 8 * np.array(vol.spacing)) * scale + 1e-4).all()
    assert len(listing(cache)) == 1, "converted once into the cache folder"


# ---------------------------------------------------------------------- the cache folder
def test_new_content_gets_a_new_file_and_same_content_reuses_it(cache, tmp_path):
    import bpy

    src = tmp_path / "scan.npy"
    data = np.zeros((12, 12, 12), np.float32)
    data[3:9, 3:9, 3:9] = 1.0
    np.save(src, data)
    first = Path(import_ok(bpy, src)["volray_vdb"])
    assert first.parent == cache and first.name.startswith("scan-")
    stamp = digest(first)

    again = Path(import_ok(bpy, src)["volray_vdb"])
    assert again == first and digest(first) == stamp, "same content: the cached file is reused as it is"

    data[5, 5, 5] = 0.5
    np.save(src, data)
    changed = Path(import_ok(bpy, src)["volray_vdb"])
    assert changed != first, "new content must get a new file name (Blender caches volumes by path)"
    assert digest(first) == stamp and sorted(listing(cache)) == sorted([first.name, changed.name])
    assert {str(first), str(changed)} <= {bpy.path.abspath(o.data.filepath) for o in bpy.data.objects}


def test_user_vdb_inside_the_cache_folder_is_never_rewritten(cache, tmp_path):
    import bpy

    src = tmp_path / "cube.npy"
    np.save(src, np.ones((6, 6, 6), np.float32) * np.arange(6, dtype=np.float32))
    cached = Path(import_ok(bpy, src)["volray_vdb"])
    stamp = digest(cached)
    obj = import_ok(bpy, cached)  # the user picks the converted file itself
    assert Path(obj["volray_vdb"]) == cached and digest(cached) == stamp
    assert len(listing(cache)) == 1


def test_cache_folder_follows_the_blend_file(blender, clean_scene, tmp_path, modules):
    import bpy

    objects = modules("blender.volume_objects")
    prefs = bpy.context.preferences.addons[blender].preferences
    prefs.cache_dir = ""
    user = Path(bpy.utils.extension_path_user(objects.PACKAGE, path="cache"))
    assert objects.cache_dir(bpy.context) == user, "an unsaved file uses the extension's user folder"
    assert user.is_relative_to(os.environ["BLENDER_USER_RESOURCES"]), "tests keep Blender out of the home folder"

    blend = tmp_path / "project" / "scene.blend"
    blend.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    assert objects.cache_dir(bpy.context) == blend.parent / "volray_cache"
    src = tmp_path / "scan.npy"
    np.save(src, np.ones((8, 8, 8), np.float32))
    obj = import_ok(bpy, src)
    assert Path(obj["volray_vdb"]).parent == blend.parent / "volray_cache"
    assert obj.data.filepath.startswith("//volray_cache/"), "relative, so the folder moves with the .blend"

    prefs.cache_dir = str(tmp_path / "elsewhere")
    try:
        assert objects.cache_dir(bpy.context) == tmp_path / "elsewhere"
    finally:
        prefs.cache_dir = ""


def test_a_volume_object_blender_made_renders_too(cache, modules):
    """A volume object that did not come through Volray (no custom properties) is read by its active grid."""
    import bpy

    path = data_file("vdb/smoke1.vdb" if lacks_double_grids(modules) else "vdb/smoke_double.vdb")
    data = bpy.data.volumes.new("plain")
    data.filepath = str(path)
    obj = bpy.data.objects.new("plain", data)
    bpy.context.collection.objects.link(obj)
    objects = modules("blender.volume_objects")
    assert objects.is_volray_volume(obj)
    assert objects.voxels_of(obj).shape_xyz[::-1] == modules("core.volumes").read_volume(path).shape_xyz[::-1]


def test_a_large_sparse_vdb_is_previewed_rendered_benchmarked_and_measured_as_bricks(cache, modules, tmp_path):
    """Two puffs 600 voxels apart: a 640^3 box (1 GiB as dense float) with a few hundred bricks."""
    import resource

    import bpy

    vdb = modules("core.volumes.vdb_io").openvdb_module()
    grid = vdb.FloatGrid()
    n = 40
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32) - (n - 1) / 2
    puff = np.exp(-(x**2 + y**2 + z**2) / 120.0).astype(np.float32)
    puff[puff < 0.02] = 0
    grid.copyFromArray(puff, ijk=(3, 5, 7), tolerance=0.0)
    grid.copyFromArray(puff, ijk=(603, 605, 600), tolerance=0.0)
    grid.name = "density"
    grid.gridClass = vdb.GridClass.FOG_VOLUME
    path = tmp_path / "far_puffs.vdb"
    vdb.write(str(path), grid)
    before = digest(path)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    obj = import_ok(bpy, path)
    vol = modules("blender.volume_objects").voxels_of(obj)
    assert vol.layout == "sparse" and vol.voxel_count > 2.5e8 and vol.nbytes < 16 << 20
    props = bpy.context.scene.volray
    props.width = props.height = 32
    props.repeats = 1
    assert bpy.ops.volray.preview(size=32) == {"FINISHED"}
    assert bpy.ops.volray.render() == {"FINISHED"}
    assert bpy.ops.volray.benchmark() == {"FINISHED"}
    assert bpy.ops.volray.evic() == {"FINISHED"}
    assert props.evic > 0 and props.evic_volume == obj.name
    runs = bpy.context.scene.volray_results.runs
    img = bpy.data.images[runs[0].image]
    rgba = np.empty(32 * 32 * 4, np.float32)
    img.pixels.foreach_get(rgba)
    assert np.isfinite(rgba).all() and rgba[3::4].max() > 0.05, "the puffs are seen"
    import json

    results = json.loads(bpy.context.scene.volray_results.json)
    assert {r["layout"] for r in results["runs"]} == {"sparse"}
    assert results["volumes"][0]["layout"] == "sparse"
    assert listing(cache) == {}, "no densified copy is written"
    assert digest(path) == before
    # ru_maxrss is in KiB on Linux: a dense box would have cost over 1 GiB here
    assert (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before) * 1024 < 512 << 20


def test_a_raw_file_imports_with_its_shape_and_without_it_says_what_to_set(cache, modules, tmp_path):
    import bpy

    data = (np.arange(6 * 5 * 4, dtype=np.uint16).reshape(6, 5, 4) * 50).astype(">u2")
    path = tmp_path / "ramp.raw"
    data.tofile(path)
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match=r"headerless raw file: set Raw Shape \(z, y, x\) and Raw Type"):
        bpy.ops.volray.import_volume(filepath=str(path))
    assert scene_state(bpy) == before and listing(cache) == {}, "a refused raw import changes nothing"
    obj = import_ok(bpy, path, raw_shape=(6, 5, 4), raw_dtype="uint16", raw_endian="big")
    vol = modules("blender.volume_objects").voxels_of(obj)
    assert vol.shape_xyz[::-1] == (6, 5, 4)
    np.testing.assert_array_equal(vol.to_dense().data if vol.layout == "sparse" else vol.data,
                                  data.astype(np.float32))


def test_a_density_map_imports_in_angstrom_and_keeps_its_threshold_through_the_cache(cache, modules, tmp_path):
    """An MRC map with a permuted axis order becomes a volume object with the voxels in place; read back
    from the VDB it was cached as (what a later session sees), its first look is still the density map's
    threshold a few rms above the mean."""
    import bpy

    mrcfile = pytest.importorskip("mrcfile")
    rng = np.random.default_rng(5)
    sections = rng.normal(0.0, 0.1, (10, 12, 14)).astype(np.float32)  # sections, rows, columns
    sections[3:7, 4:8, 5:9] += 2.0
    path = tmp_path / "map.mrc"
    with mrcfile.new(str(path)) as mrc:
        mrc.set_data(sections)
        mrc.voxel_size = (1.2, 1.2, 1.2)
        mrc.header.mapc, mrc.header.mapr, mrc.header.maps = 2, 3, 1  # columns y, rows z, sections x
    obj = import_ok(bpy, path)
    vol = modules("blender.volume_objects").voxels_of(obj)
    dense = vol.to_dense().data if vol.layout == "sparse" else vol.data
    np.testing.assert_array_equal(dense, sections.transpose(1, 2, 0))  # (z, y, x) = (rows, columns, sections)
    look = modules("core.look").preset_for(vol).meta["first_look"]
    mean, rms = float(sections.mean()), float(sections.std())
    assert look["threshold"] == pytest.approx(mean + 3.0 * rms, rel=1e-4), look


def test_a_dicom_folder_of_several_series_offers_them_and_imports_the_one_chosen(cache, modules, tmp_path):
    """The import's Series menu lists a study's series; without a choice the import is refused with each
    series named and nothing created; a choice by index, UID or the menu imports that series; a series with
    a missing slice is refused naming the slice, or resampled when asked."""
    import types

    import bpy

    from tests.test_readers import ramp, write_dicom_series

    root = tmp_path / "study"
    root.mkdir()
    first = write_dicom_series(root / "s1", ramp((4, 4, 5), np.uint16), number=3, description="Axial")
    second = write_dicom_series(root / "s2", ramp((6, 4, 5), np.uint16), number=8, description="Coronal",
                                skip=(2,))
    ops = modules("blender.ops.import_volume")
    items = ops.series_items(types.SimpleNamespace(filepath="", directory=str(root)), bpy.context)
    assert [i[0] for i in items] == ["AUTO", first, second]
    assert items[1][1] == "[0] Axial (CT, 4 slices)" and items[2][1] == "[1] Coronal (CT, 5 slices)"
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match=r"holds 2 series: \[0\] 'Axial'.*\[1\] 'Coronal'"):
        bpy.ops.volray.import_volume(directory=str(root))
    assert scene_state(bpy) == before and listing(cache) == {}
    obj = import_ok(bpy, "", directory=str(root), series=first)
    assert modules("blender.volume_objects").voxels_of(obj).shape_xyz[::-1] == (4, 4, 5)
    with pytest.raises(RuntimeError, match=r"non-uniform slice gaps.*the slice after the gap"):
        bpy.ops.volray.import_volume(directory=str(root), series="1")
    obj = import_ok(bpy, "", directory=str(root), series="1", resample=True)
    vol = modules("blender.volume_objects").voxels_of(obj)
    assert vol.shape_xyz[::-1] == (6, 4, 5), "the missing slice is resampled back"


def test_a_microscopy_stack_imports_an_object_per_channel_each_a_sequence_over_time(cache, modules, tmp_path):
    """A 2-channel OME-TIFF of 3 time points: two volume objects named after their channels, each a
    Blender volume sequence whose frame f is that time point's voxels, each with its own first look; a
    failure part way leaves nothing behind."""
    import bpy

    from tests.test_tiff_channels import tczyx, write_ome

    data = tczyx()
    data[:, 1] += 20000  # the second channel's background is far from the first's: their ramps differ
    path = write_ome(tmp_path / "cells.ome.tif", data)
    before = set(bpy.data.objects)
    assert bpy.ops.volray.import_volume(filepath=str(path)) == {"FINISHED"}
    made = sorted(set(bpy.data.objects) - before, key=lambda o: o.name)
    assert [o.name for o in made] == ["cells.ome DAPI", "cells.ome GFP"]
    objects = modules("blender.volume_objects")
    look = modules("core.look")
    scene = bpy.context.scene
    for k, obj in enumerate(made):
        assert obj.data.is_sequence and obj.data.frame_duration == 3 and obj.data.frame_start == 1
        for frame in (1, 2, 3):
            scene.frame_set(frame)
            graph = bpy.context.evaluated_depsgraph_get()
            assert objects.volume_file(obj, graph)[0].endswith(f"_{frame:04d}.vdb")
            vol = objects.voxels_of(obj, graph)
            dense = vol.to_dense().data if vol.layout == "sparse" else vol.data
            np.testing.assert_array_equal(dense, data[frame - 1, k].astype(np.float32))
    scene.frame_set(1)
    # each channel's first look is measured on its own voxels (its own value range), and its ramp is its own
    ranges = [objects.voxels_of(o).value_range for o in made]
    assert ranges[0][1] < 20000 <= ranges[1][0], ranges
    looks = [look.preset_for(objects.voxels_of(o)).meta["first_look"] for o in made]
    assert all("background_mode" in seen for seen in looks), looks
    made[0].volray.transfer = "grayscale"
    assert made[1].volray.transfer != "grayscale", "the ramp is each object's own"
    assert len(list(cache.glob("*.vdb"))) == 6
