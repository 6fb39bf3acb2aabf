"""Readers: every format's index order, spacing, scaling and info, and one clear error for every failure.

Test files are written to ``tmp_path`` with the format libraries themselves; arrays have a
distinct value per voxel and unequal axis lengths, so a transposed or flipped read shows.
The real files under ``../shared/data`` are checked when present (skipped with a reason
otherwise). A bounded hypothesis fuzz feeds truncated and corrupted files to every reader.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from addon.core.errors import ReaderError
from addon.core.volumes.readers import detect_format, list_grids, read_volume

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real test files absent: {DATA}")

SHAPE = (3, 4, 5)  # (z, y, x)


def ramp(shape=SHAPE, dtype=np.int16) -> np.ndarray:
    """Value 100*z + 10*y + x: any axis mix-up changes it."""
    z, y, x = np.indices(shape)
    return (100 * z + 10 * y + x).astype(dtype)


# ---------------------------------------------------------------- writers
def write_nifti(path, zyx, affine=None, slope=None, inter=None):
    import nibabel

    img = nibabel.Nifti1Image(
        np.ascontiguousarray(zyx.transpose(2, 1, 0)), affine if affine is not None else np.diag([2.0, 3.0, 4.0, 1.0])
    )
    if slope is not None:
        img.header.set_slope_inter(slope, inter)
    nibabel.save(img, str(path))
    return path


def write_mrc(path, sections, voxel=(1.5, 2.0, 2.5), order=(1, 2, 3), **header):
    """An MRC map of ``sections`` (sections, rows, columns) with the axis order MAPC, MAPR, MAPS = ``order``
    and header fields set after the data (mrcfile computes the statistics from it)."""
    import mrcfile

    with mrcfile.new(str(path), overwrite=True, compression="gzip" if str(path).endswith(".gz") else None) as mrc:
        mrc.set_data(np.ascontiguousarray(sections))
        mrc.voxel_size = voxel
        mrc.header.mapc, mrc.header.mapr, mrc.header.maps = order
        for key, value in header.items():
            target, _, field = key.partition("__")
            if field:
                setattr(getattr(mrc.header, target), field, value)
            else:
                setattr(mrc.header, key, value)
    return path


def write_dicom_series(
    folder,
    zyx,
    *,
    uid=None,
    number=1,
    spacing=(0.5, 0.7),
    gap=2.5,
    z0=-10.0,
    slope=1.0,
    intercept=-1024.0,
    names=None,
    skip=(),
    description="axial",
):
    """One single-frame CT slice per file, positions along +z, written in a scrambled file order."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder = Path(folder)
    folder.mkdir(exist_ok=True)
    uid = uid or generate_uid()
    order = np.random.default_rng(len(zyx)).permutation(len(zyx))  # file order says nothing
    for k in order:
        if k in skip:
            continue
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
        ds.Modality, ds.SeriesInstanceUID, ds.SeriesNumber = "CT", uid, number
        ds.StudyInstanceUID, ds.SeriesDescription = "1.2.3.4", description
        # what a DICOMDIR's patient and study records need (pydicom's FileSet refuses a file without them)
        ds.PatientID, ds.PatientName, ds.StudyID, ds.AccessionNumber = "P1", "Test^Patient", "1", "A1"
        ds.StudyDate, ds.StudyTime = "20260101", "120000"
        ds.InstanceNumber = len(zyx) - k  # deliberately reversed: order must come from positions
        ds.ImagePositionPatient = [1.5, -2.0, round(z0 + k * gap, 4)]
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.PixelSpacing = [spacing[1], spacing[0]]  # (row spacing = y, column spacing = x)
        ds.SliceThickness = 5.0  # not the gap: the reader must use positions
        ds.Rows, ds.Columns = zyx.shape[1], zyx.shape[2]
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated = ds.BitsStored = 16
        ds.HighBit, ds.PixelRepresentation = 15, 0
        ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
        ds.PixelData = np.ascontiguousarray(zyx[k], dtype=np.uint16).tobytes()
        name = names[k] if names else f"IM{hash((uid, k)) & 0xFFFF:05d}"
        ds.save_as(str(folder / name), enforce_file_format=True)
    return uid


# ---------------------------------------------------------------- NIfTI
def test_nifti_transposed_spacing_origin_and_int_kept(tmp_path):
    data = ramp()
    affine = np.diag([2.0, 3.0, 4.0, 1.0])
    affine[:3, 3] = (10, 20, 30)
    vol = read_volume(write_nifti(tmp_path / "a.nii", data, affine))
    np.testing.assert_array_equal(vol.data, data)
    assert vol.data.dtype == np.int16 and vol.spacing == (2.0, 3.0, 4.0) and vol.origin == (10.0, 20.0, 30.0)
    assert vol.info["orientation"] == "RAS" and vol.info["format"] == "nifti"
    assert vol.info["original_dtype"] == "int16" and vol.info["range"] == [0.0, 234.0]
    assert list_grids(tmp_path / "a.nii") == [{"name": "a", "index": 0, "format": "nifti"}]


@pytest.mark.parametrize(
    "slope, inter, dtype, offset",
    [(1.0, -1024.0, np.int32, -1024), (0.5, 0.0, np.float32, None), (1.0, 0.0, np.int16, 0)],
)
def test_nifti_scaling(tmp_path, slope, inter, dtype, offset):
    data = ramp()
    vol = read_volume(write_nifti(tmp_path / "s.nii.gz", data, slope=slope, inter=inter))
    assert vol.data.dtype == dtype
    np.testing.assert_allclose(vol.data, data * slope + inter)
    assert vol.info["scl_slope"] == slope and vol.info["scl_intercept"] == inter


def test_nifti_orientation_reported_and_canonical(tmp_path):
    data = ramp()
    path = write_nifti(tmp_path / "lps.nii", data, np.diag([-2.0, -3.0, 4.0, 1.0]))
    vol = read_volume(path)
    assert vol.info["orientation"] == "LPS" and vol.spacing == (2.0, 3.0, 4.0)
    np.testing.assert_array_equal(vol.data, data)  # stored order by default
    ras = read_volume(path, canonical=True)
    assert ras.info["orientation"] == "RAS"
    np.testing.assert_array_equal(ras.data, data[:, ::-1, ::-1])


def test_nifti_4d_frame(tmp_path):
    import nibabel

    four = np.stack([ramp(), ramp() + 1000], axis=-1).transpose(2, 1, 0, 3)  # (x, y, z, t)
    nibabel.save(nibabel.Nifti1Image(np.ascontiguousarray(four), np.eye(4)), str(tmp_path / "t.nii"))
    vol = read_volume(tmp_path / "t.nii", frame=1)
    np.testing.assert_array_equal(vol.data, ramp() + 1000)
    assert vol.info["frames"] == 2
    with pytest.raises(ReaderError, match="frame 2 does not exist"):
        read_volume(tmp_path / "t.nii", frame=2)


# ---------------------------------------------------------------- NRRD
def test_nrrd_index_order_spacing_origin(tmp_path):
    import nrrd

    data = ramp()
    header = {
        "space": "left-posterior-superior",
        "space directions": np.diag([0.5, 0.25, 2.0]),
        "space origin": np.array([1.0, 2.0, 3.0]),
    }
    nrrd.write(str(tmp_path / "a.nrrd"), data, header, index_order="C")
    vol = read_volume(tmp_path / "a.nrrd")
    np.testing.assert_array_equal(vol.data, data)
    assert vol.spacing == (0.5, 0.25, 2.0) and vol.origin == (1.0, 2.0, 3.0)
    assert vol.info["space"] == "left-posterior-superior" and vol.info["sizes_xyz"] == [5, 4, 3]


def test_nrrd_detached_big_endian_spacings(tmp_path):
    data = ramp(dtype=np.float32)
    (tmp_path / "vol.raw").write_bytes(data.astype(">f4").tobytes())
    (tmp_path / "vol.nhdr").write_text(
        "NRRD0004\ntype: float\ndimension: 3\nsizes: 5 4 3\nspacings: 1.5 1.5 3\n"
        "endian: big\nencoding: raw\ndata file: vol.raw\n"
    )
    vol = read_volume(tmp_path / "vol.nhdr")
    np.testing.assert_array_equal(vol.data, data)
    assert vol.data.dtype.isnative and vol.spacing == (1.5, 1.5, 3.0)


def test_nrrd_vector_volume_refused(tmp_path):
    import nrrd

    nrrd.write(str(tmp_path / "v.nrrd"), np.zeros((3, 4, 5, 3), np.float32), index_order="C")
    with pytest.raises(ReaderError, match="one 3-D scalar volume"):
        read_volume(tmp_path / "v.nrrd")
    rgb = {"kinds": ["RGB-color", "domain", "domain"]}
    nrrd.write(str(tmp_path / "rgb.nrrd"), np.zeros((5, 4, 3), np.uint8), rgb, index_order="C")
    with pytest.raises(ReaderError, match="'RGB-color' axis"):
        read_volume(tmp_path / "rgb.nrrd")


# ---------------------------------------------------------------- DICOM
def test_dicom_series_ordered_by_position_with_hu(tmp_path):
    data = ramp((6, 4, 5), np.uint16) + 1000
    uid = write_dicom_series(tmp_path / "ct", data)
    (tmp_path / "ct" / "README.txt").write_text("not a slice")
    vol = read_volume(tmp_path / "ct")
    np.testing.assert_array_equal(vol.data, data.astype(np.int32) - 1024)
    assert vol.data.dtype == np.int32
    assert vol.spacing == pytest.approx((0.5, 0.7, 2.5))  # the gap, not SliceThickness 5
    assert vol.origin == pytest.approx((1.5, -2.0, -10.0))
    info = vol.info
    assert info["series_uid"] == uid and info["slices"] == 6 and info["skipped_files"] == 1
    assert info["orientation"] == "LPS" and info["rescale_intercept"] == -1024.0
    assert info["slice_thickness"] == 5.0 and info["slice_spacing"] == pytest.approx(2.5)


def test_dicom_mixed_series_needs_a_choice(tmp_path):
    folder = tmp_path / "mixed"
    first = write_dicom_series(folder, ramp((4, 4, 5), np.uint16), number=3, description="first")
    second = write_dicom_series(folder, ramp((5, 4, 5), np.uint16) + 7, number=8, description="second")
    with pytest.raises(ReaderError, match=r"holds 2 series: \[0\] .first. \(CT, 4 slices of 4x5, number 3.*choose one"):
        read_volume(folder)
    assert read_volume(folder, series=second).data.shape == (5, 4, 5)
    assert read_volume(folder, series="3").info["series_uid"] == first  # its SeriesNumber
    assert read_volume(folder, series=1).info["series_uid"] == second  # its index in the listing
    assert read_volume(folder, series="SECOND").info["series_uid"] == second  # its description
    listed = list_grids(folder)
    assert [s["uid"] for s in listed] == [first, second] and [s["slices"] for s in listed] == [4, 5]
    one_file = next(p for p in sorted(folder.iterdir()))
    assert read_volume(one_file).info["series_uid"] in (first, second)
    with pytest.raises(ReaderError, match="no single series 'nope'"):
        read_volume(folder, series="nope")


def test_dicom_missing_slice_refused(tmp_path):
    write_dicom_series(tmp_path / "gap", ramp((6, 4, 5), np.uint16), skip=(3,))
    with pytest.raises(ReaderError, match="non-uniform slice gaps.*missing slice"):
        read_volume(tmp_path / "gap")


def test_dicom_float_scaling_and_empty_folder(tmp_path):
    write_dicom_series(tmp_path / "pet", ramp((3, 4, 5), np.uint16), slope=0.25, intercept=0.0)
    vol = read_volume(tmp_path / "pet")
    assert vol.data.dtype == np.float32
    np.testing.assert_allclose(vol.data, ramp((3, 4, 5)) * 0.25)
    (tmp_path / "none").mkdir()
    (tmp_path / "none" / "x.txt").write_text("hello")
    with pytest.raises(ReaderError, match="holds no DICOM slices and no .tif"):
        read_volume(tmp_path / "none")


# ---------------------------------------------------------------- TIFF
def test_tiff_multipage_and_folder(tmp_path):
    import tifffile

    data = ramp(dtype=np.uint16)
    tifffile.imwrite(tmp_path / "stack.tif", data, photometric="minisblack")
    vol = read_volume(tmp_path / "stack.tif", spacing=(0.1, 0.1, 0.4))
    np.testing.assert_array_equal(vol.data, data)
    assert vol.spacing == (0.1, 0.1, 0.4) and vol.info["pages"] == 3
    folder = tmp_path / "slices"
    folder.mkdir()
    for k in range(3):  # slice10 must come after slice2: natural order
        tifffile.imwrite(folder / f"slice{[1, 2, 10][k]}.tif", data[k])
    stacked = read_volume(folder)
    np.testing.assert_array_equal(stacked.data, data)
    assert stacked.spacing == (1.0, 1.0, 1.0) and stacked.info["files"] == 3


def test_tiff_refusals(tmp_path):
    import tifffile

    tifffile.imwrite(tmp_path / "one.tif", ramp()[0])
    with pytest.raises(ReaderError, match="single 2-D image"):
        read_volume(tmp_path / "one.tif")
    tifffile.imwrite(tmp_path / "rgb.tif", np.zeros((4, 5, 3), np.uint8), photometric="rgb")
    with pytest.raises(ReaderError, match="colour"):
        read_volume(tmp_path / "rgb.tif")
    folder = tmp_path / "mismatch"
    folder.mkdir()
    tifffile.imwrite(folder / "a1.tif", np.zeros((4, 5), np.uint8))
    tifffile.imwrite(folder / "a2.tif", np.zeros((4, 6), np.uint8))
    with pytest.raises(ReaderError, match="all slices must match"):
        read_volume(folder)


# ---------------------------------------------------------------- npy / npz / raw
def test_npy_and_npz(tmp_path):
    data = ramp(dtype=np.float32)
    np.save(tmp_path / "a.npy", np.asfortranarray(data))
    vol = read_volume(tmp_path / "a.npy", spacing=2, origin=(1, 2, 3))
    np.testing.assert_array_equal(vol.data, data)
    assert vol.data.flags.c_contiguous and vol.spacing == (2.0, 2.0, 2.0) and vol.info["fortran_order"]
    np.savez_compressed(tmp_path / "b.npz", first=data, second=data * 2)
    assert read_volume(tmp_path / "b.npz").info["key"] == "first"
    np.testing.assert_array_equal(read_volume(tmp_path / "b.npz", key="second").data, data * 2)
    assert [a["name"] for a in list_grids(tmp_path / "b.npz")] == ["first", "second"]
    with pytest.raises(ReaderError, match="no array 'third'.*first, second"):
        read_volume(tmp_path / "b.npz", key="third")


def test_npy_refusals(tmp_path):
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}] * 8, dtype=object).reshape(2, 2, 2), allow_pickle=True)
    with pytest.raises(ReaderError, match="objects or records"):
        read_volume(tmp_path / "obj.npy")
    np.save(tmp_path / "flat.npy", np.zeros((4, 5)))
    with pytest.raises(ReaderError, match="2-D array"):
        read_volume(tmp_path / "flat.npy")
    np.save(tmp_path / "cplx.npy", np.zeros((2, 2, 2), np.complex64))
    with pytest.raises(ReaderError, match="complex, text or records"):
        read_volume(tmp_path / "cplx.npy")


@pytest.mark.parametrize("endian", ["little", "big"])
def test_raw_with_header_and_endianness(tmp_path, endian):
    data = ramp(dtype=np.int16) - 50
    code = "<" if endian == "little" else ">"
    (tmp_path / "v.raw").write_bytes(b"HEADER" + data.astype(code + "i2").tobytes())
    vol = read_volume(tmp_path / "v.raw", shape=SHAPE, dtype="int16", endian=endian, offset=6, spacing=(1, 2, 3))
    np.testing.assert_array_equal(vol.data, data)
    assert vol.data.dtype == np.int16 and vol.spacing == (1.0, 2.0, 3.0) and vol.info["endian"] == endian


def test_raw_size_mismatch_states_bytes(tmp_path):
    (tmp_path / "v.bin").write_bytes(bytes(100))
    with pytest.raises(ReaderError, match=r"is 100 bytes but .* needs 120 bytes"):
        read_volume(tmp_path / "v.bin", shape=SHAPE, dtype="uint16")
    with pytest.raises(ReaderError, match="give shape"):
        read_volume(tmp_path / "v.bin")
    with pytest.raises(ReaderError, match="endian must be"):
        read_volume(tmp_path / "v.bin", shape=SHAPE, dtype="uint8", endian="middle")
    with pytest.raises(ReaderError, match="unknown dtype"):
        read_volume(tmp_path / "v.bin", shape=SHAPE, dtype="bogus")


# ---------------------------------------------------------------- dispatch and generic errors
def test_detect_format_and_generic_errors(tmp_path):
    assert detect_format(write_nifti(tmp_path / "x.nii.gz", ramp())) == "nifti"
    with pytest.raises(ReaderError, match="no such file or folder"):
        read_volume(tmp_path / "missing.nii")
    (tmp_path / "dir.nii").mkdir()
    with pytest.raises(ReaderError, match="is a folder, expected a NIfTI file"):
        read_volume(tmp_path / "dir.nii", format="nifti")
    (tmp_path / "empty.nrrd").write_bytes(b"")
    with pytest.raises(ReaderError, match="is empty"):
        read_volume(tmp_path / "empty.nrrd")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ReaderError, match="unsupported file type"):
        read_volume(tmp_path / "notes.txt")
    with pytest.raises(ReaderError, match="not accepted by the NIfTI reader"):
        read_volume(tmp_path / "x.nii.gz", grid="density")
    with pytest.raises(ReaderError, match="unknown format"):
        read_volume(tmp_path / "x.nii.gz", format="jpeg")
    (tmp_path / "v.dat").write_bytes(bytes(60))
    assert read_volume(tmp_path / "v.dat", format="raw", shape=SHAPE, dtype="uint8").data.shape == SHAPE


def test_errors_are_one_line(tmp_path):
    (tmp_path / "bad.nii").write_bytes(b"\x00" * 400)
    with pytest.raises(ReaderError) as info:
        read_volume(tmp_path / "bad.nii")
    assert "\n" not in str(info.value) and str(tmp_path / "bad.nii") in str(info.value)


# ---------------------------------------------------------------- real files
@needs_data
def test_engine_npy_and_nrrd_agree():
    npy = read_volume(DATA / "engine_ct" / "engine.npy")
    nrrd = read_volume(DATA / "engine_ct" / "engine.nrrd")
    assert npy.data.shape == nrrd.data.shape == (128, 256, 256)
    assert npy.data.dtype == nrrd.data.dtype == np.uint8
    np.testing.assert_array_equal(npy.data, nrrd.data)
    assert nrrd.spacing == npy.spacing == (1.0, 1.0, 1.0)


@needs_data
def test_abdomen_nifti_hounsfield():
    vol = read_volume(DATA / "abdomen_ct" / "abdomen_ct.nii.gz")
    assert vol.data.shape == (112, 101, 122) and vol.data.dtype == np.int32
    assert vol.spacing == (3.0, 3.0, 3.0) and vol.value_range == (-1207.0, 3382.0)
    assert vol.info["orientation"] == "RAS"


# ---------------------------------------------------------------- fuzz
def _valid_files(root: Path) -> dict[str, tuple[Path, dict]]:
    """One small valid file per format and the read options it needs."""
    import nrrd
    import tifffile

    data = ramp()
    files = {
        "nifti": (write_nifti(root / "f.nii", data), {}),
        "niftigz": (write_nifti(root / "f.nii.gz", data), {}),
        "npy": (root / "f.npy", {}),
        "npz": (root / "f.npz", {}),
        "nrrd": (root / "f.nrrd", {}),
        "tiff": (root / "f.tif", {}),
        "raw": (root / "f.raw", {"shape": SHAPE, "dtype": "int16"}),
        "mrc": (write_mrc(root / "f.mrc", data.astype(np.float32)), {}),
    }
    np.save(files["npy"][0], data)
    np.savez_compressed(files["npz"][0], v=data)
    nrrd.write(str(files["nrrd"][0]), data, {"encoding": "gzip"}, index_order="C")
    tifffile.imwrite(files["tiff"][0], data, photometric="minisblack")
    data.tofile(files["raw"][0])
    series = root / "dicom"
    write_dicom_series(series, ramp((3, 4, 5), np.uint16), names=["s0", "s1", "s2"])
    files["dicom"] = (series / "s1", {})
    return files


@pytest.fixture(scope="module")
def valid_files(tmp_path_factory):
    return _valid_files(tmp_path_factory.mktemp("valid"))


@pytest.mark.parametrize("fmt", ["nifti", "niftigz", "npy", "npz", "nrrd", "tiff", "raw", "dicom", "mrc"])
@settings(
    max_examples=50,
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_fuzz_only_reader_errors(valid_files, tmp_path, fmt, data):
    """Truncated, corrupted or random bytes give a Volume or one ReaderError, never another exception."""
    source, options = valid_files[fmt]
    raw = bytearray(source.read_bytes())
    kind = data.draw(st.sampled_from(["truncate", "flip", "random"]))
    if kind == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    elif kind == "flip":
        for at in data.draw(st.lists(st.integers(0, len(raw) - 1), min_size=1, max_size=8)):
            raw[at] = data.draw(st.integers(0, 255))
    else:
        raw = bytearray(data.draw(st.binary(max_size=400)))
    if fmt == "dicom":  # one damaged slice among good ones, read as a folder
        folder = tmp_path / f"series-{os.getpid()}"
        folder.mkdir(exist_ok=True)
        for other in source.parent.iterdir():
            (folder / other.name).write_bytes(other.read_bytes())
        target = folder / source.name
    else:
        target = tmp_path / ("fuzz" + "".join(source.suffixes))
    target.write_bytes(bytes(raw))
    try:
        read_volume(target.parent if fmt == "dicom" else target, **options)
    except ReaderError as exc:
        assert str(exc) and "\n" not in str(exc)
