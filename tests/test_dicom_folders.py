"""DICOM folders as people have them: several series (listed, one chosen by index, UID or description,
through the reader and the command line), a study with a folder per series, a DICOMDIR, and series with a
gap or mixed orientations (refused naming the slice, or resampled when asked).

Series are written here with pydicom (``tests/test_readers.write_dicom_series``: one CT slice per file,
in a scrambled file order, positions along +z).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from addon.core.cli import main
from addon.core.errors import ReaderError, SeriesChoiceError
from addon.core.volumes.readers import detect_format, list_grids, read_volume
from tests.test_readers import ramp, write_dicom_series

pydicom = pytest.importorskip("pydicom")


def study(root, subfolders: bool):
    """Two series of one study (4 and 5 slices), each in its own subfolder or both in ``root``."""
    first = write_dicom_series(root / "s1" if subfolders else root, ramp((4, 4, 5), np.uint16), number=3,
                               description="Axial 3mm")
    second = write_dicom_series(root / "s2" if subfolders else root, ramp((5, 4, 5), np.uint16) + 7, number=8,
                                description="Coronal")
    return first, second


@pytest.mark.parametrize("subfolders", [False, True])
def test_a_folder_of_several_series_lists_them_and_reads_the_one_chosen(tmp_path, subfolders):
    root = tmp_path / "study"
    root.mkdir()
    first, second = study(root, subfolders)
    assert detect_format(str(root)) == "dicom"
    listed = list_grids(root)
    assert [(s["index"], s["uid"], s["description"], s["modality"], s["slices"]) for s in listed] == [
        (0, first, "Axial 3mm", "CT", 4), (1, second, "Coronal", "CT", 5)]
    with pytest.raises(SeriesChoiceError) as caught:
        read_volume(root)
    assert [s["uid"] for s in caught.value.series] == [first, second] and "\n" not in str(caught.value)
    for choice, expected in [(0, first), (1, second), (first, first), (second, second), ("coronal", second),
                             ("3", first)]:
        assert read_volume(root, series=choice).info["series_uid"] == expected, choice
    np.testing.assert_array_equal(read_volume(root, series=1).data, ramp((5, 4, 5), np.int32) + 7 - 1024)
    for bad in (2, "sagittal"):
        with pytest.raises(SeriesChoiceError, match=r"Axial 3mm.*Coronal"):
            read_volume(root, series=bad)


def test_the_command_line_lists_the_series_with_status_2_and_takes_series(tmp_path, capsys):
    root = tmp_path / "study"
    root.mkdir()
    first, second = study(root, subfolders=True)
    out = tmp_path / "out"
    assert main(["evic", str(root)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].endswith("holds 2 series; choose one with --series INDEX|UID|DESCRIPTION:")
    assert len(err) == 3 and err[1].startswith("  [0] 'Axial 3mm' (CT, 4 slices of 4x5, number 3")
    assert err[2].strip().startswith("[1] 'Coronal'") and second in err[2]
    assert not out.exists()
    for choice, slices in [("1", 5), (first, 4), ("Coronal", 5)]:
        assert main(["render", str(root), "--series", choice, "--size", "8", "8", "--out", str(out)]) == 0, choice
        results = json.loads((out / "results.json").read_text())
        assert results["volumes"][0]["shape"][0] == slices, choice
    capsys.readouterr()


def write_dicomdir(source, target):
    """A file-set of ``source``'s slices under ``target`` (pydicom copies them into its own layout and
    writes the DICOMDIR that names them)."""
    from pydicom.fileset import FileSet

    fileset = FileSet()
    for path in sorted(source.iterdir()):
        fileset.add(pydicom.dcmread(path))
    fileset.write(target)
    return target / "DICOMDIR"


def test_a_dicomdir_is_followed_to_the_files_it_names(tmp_path):
    series = tmp_path / "series"
    data = ramp((6, 4, 5), np.uint16) + 1000
    uid = write_dicom_series(series, data)
    disc = tmp_path / "disc"
    dicomdir = write_dicomdir(series, disc)
    (disc / "stray.dcm").write_bytes((next(series.iterdir())).read_bytes())  # not in the index: not read
    for path in (disc, dicomdir):
        assert detect_format(str(path)) == "dicom"
        volume = read_volume(path)
        np.testing.assert_array_equal(volume.data, data.astype(np.int32) - 1024)
        assert volume.info["series_uid"] == uid and volume.info["dicomdir"] == str(dicomdir)
        assert volume.spacing == pytest.approx((0.5, 0.7, 2.5))
    assert [s["slices"] for s in list_grids(dicomdir)] == [6]
    (dicomdir.parent / "PT000000").rename(dicomdir.parent / "moved")  # a partial copy of the disc
    with pytest.raises(ReaderError, match=r"names no file that exists under .*copy the whole disc"):
        read_volume(dicomdir)


def test_a_gap_names_the_slice_after_it_or_is_resampled_when_asked(tmp_path):
    z = np.arange(7, dtype=np.float64)
    values = (100 + 10 * z[:, None, None] + np.zeros((7, 4, 5))).astype(np.uint16)  # linear along z
    write_dicom_series(tmp_path / "gap", values, skip=(3,), names=[f"slice{k}" for k in range(7)], intercept=0.0)
    with pytest.raises(ReaderError, match=r"non-uniform slice gaps: 5 mm between slices at -5 and 0 mm \(the slice "
                                          r"after the gap: .*slice4\).*resample"):
        read_volume(tmp_path / "gap")
    volume = read_volume(tmp_path / "gap", resample=True)
    # seven slices 2.5 mm apart again; the missing one is the mean of its neighbours, exactly (linear data)
    assert volume.data.shape == (7, 4, 5) and volume.spacing[2] == pytest.approx(2.5)
    np.testing.assert_allclose(volume.data[:, 0, 0], 100 + 10 * z, rtol=0, atol=1e-4)
    assert volume.info["resampled"].startswith("resampled: 6 slices with gaps 2.5 to 5 mm (the most uneven before "
                                               "slice4) onto 7 slices 2.5 mm apart")
    assert main(["evic", str(tmp_path / "gap")]) == 2
    assert main(["evic", str(tmp_path / "gap"), "--resample"]) == 0


def test_mixed_orientations_name_the_slice_and_are_not_resampled(tmp_path):
    folder = tmp_path / "mixed"
    write_dicom_series(folder, ramp((5, 4, 5), np.uint16), names=[f"slice{k}" for k in range(5)])
    odd = pydicom.dcmread(folder / "slice2")
    odd.ImageOrientationPatient = [1, 0, 0, 0, 0, -1]  # a coronal slice in an axial series
    odd.save_as(folder / "slice2", enforce_file_format=True)
    for resample in (False, True):
        with pytest.raises(ReaderError, match=r"slice .*slice2 of series .* has the orientation \[1\.0, 0\.0, 0\.0, "
                                              r"0\.0, 0\.0, -1\.0\].*mixed orientations.*resampling cannot join"):
            read_volume(folder, resample=resample)
