"""DICOM series reader: a folder of single-frame slices, through pydicom.

Slices are grouped by ``SeriesInstanceUID`` and ordered by their position
(``ImagePositionPatient``) projected on the slice normal, never by file name
or ``InstanceNumber``, which exporters get wrong.  The slice spacing comes
from those positions, not from ``SliceThickness`` (slices may overlap or have
gaps between them).  A series whose gaps are not uniform is refused, naming the
slice after the gap (a missing slice would otherwise stretch the volume
silently), unless ``resample=True`` asks for it to be resampled onto its usual
gap.

Folders as people have them: a folder of one series, of several (listed, and one
chosen by index, UID, number or description), a study folder with a series per
subfolder, or a DICOMDIR (the index file of a CD or an export, which is followed
to the files it names).
"""

from __future__ import annotations

import functools
import os
import warnings

import numpy as np

from ...errors import ReaderError, SeriesChoiceError
from ..volume import Volume
from ._common import check_dir, check_voxels, describe, guarded, make_volume, rescale

# DICOM patient axes: +x towards the patient's left, +y posterior, +z superior.
_LETTERS = (("R", "L"), ("A", "P"), ("I", "S"))
#: How deep subfolders are looked into (a study folder holds a folder per series, a CD's export a few levels).
MAX_DEPTH = 4
#: More candidate files than this is not a study but a disk: refused before their headers are read.
MAX_FILES = 100_000
#: The index file of a DICOM file-set (a CD, an export), which names the files it holds.
DICOMDIR = "DICOMDIR"


def _quiet(func):
    """Run ``func`` with pydicom's warnings silenced.

    pydicom warns (lazily, when a value is first used) about every malformed value
    of every file it opens; a README or a damaged slice would flood the console.
    Real problems still raise and become a ReaderError.
    """

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", module=r"pydicom(\.|$)")
            return func(*args, **kwargs)

    return wrapper


@guarded
@_quiet
def list_dicom_series(path: str) -> list[dict]:
    """Describe each image series found directly in a folder.

    Returns
    -------
    list of dict
        One entry per series, ordered by series number: ``name``, ``index``,
        ``uid``, ``number``, ``description``, ``modality``, ``slices``, ``rows``,
        ``columns``.
    """
    folder, dicomdir = _folder(path)
    groups, _ = _scan(folder, dicomdir)
    return _listing(groups)


def _listing(groups: dict[str, list]) -> list[dict]:
    """Each series' entry, in :func:`_ordered`'s order (its ``index``)."""
    out = []
    for index, (uid, heads) in enumerate(_ordered(groups)):
        first = heads[0][1]
        out.append(
            {
                "name": str(first.get("SeriesDescription", "") or uid),
                "index": index,
                "uid": uid,
                "number": _number(first),
                "description": str(first.get("SeriesDescription", "")),
                "modality": str(first.get("Modality", "")),
                "slices": len(heads),
                "rows": int(first.get("Rows", 0)),
                "columns": int(first.get("Columns", 0)),
            }
        )
    return out


def series_line(entry: dict) -> str:
    """One series as one line: ``[index] description (modality, slices x rows x columns, number N, UID)``."""
    what = f"'{entry['description']}'" if entry["description"] else "(no description)"
    return (f"[{entry['index']}] {what} ({entry['modality'] or 'no modality'}, {entry['slices']} slices of "
            f"{entry['rows']}x{entry['columns']}, number {entry['number']}, {entry['uid']})")


@guarded
@_quiet
def read_dicom(path: str, series: str | int | None = None, resample: bool = False, name: str | None = None) -> Volume:
    """Read one DICOM series as a volume.

    Parameters
    ----------
    path : str
        The series folder, one slice file of it (its series is then taken), a folder of several
        series (a study, with a folder per series or not), or a DICOMDIR (or the folder holding one).
    series : str or int, optional
        Which series, when the folder holds several: an int is its index in
        :func:`list_dicom_series`' listing; a string its ``SeriesInstanceUID``, else its
        ``SeriesNumber``, else its ``SeriesDescription`` (ignoring case), whichever names exactly one.
    resample : bool
        A series whose slice gaps are not uniform (a missing slice, or variable spacing) is
        resampled onto its usual (median) gap, linearly between its two nearest slices, instead
        of refused.
    name : str, optional
        Volume name; defaults to the series description or the folder name.

    Returns
    -------
    Volume
        ``(z, y, x)`` with z along the slice normal; spacing ``(column spacing,
        row spacing, slice gap)``; origin the position of the first slice's
        first pixel (patient LPS millimetres).  RescaleSlope/Intercept are
        applied (integers kept when they are integral, as for CT).
    """
    import pydicom

    if os.path.isfile(os.fspath(path)) and not _is_dicomdir(path) and series is None:
        try:
            series = str(pydicom.dcmread(os.fspath(path), stop_before_pixels=True).SeriesInstanceUID)
        except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
            raise ReaderError(
                f"{path} is not a DICOM slice with a series UID ({type(exc).__name__}); give the series folder"
            ) from None
    folder, dicomdir = _folder(path)
    groups, skipped = _scan(folder, dicomdir)
    uid, heads = _choose(folder, groups, series)
    geometry = _geometry(uid, heads, bool(resample))
    rows, cols = geometry["rows"], geometry["columns"]
    check_voxels((max(len(heads), len(geometry["targets"])), rows, cols), folder)
    stored, slopes, inters = _pixels(geometry)
    if len(set(slopes)) == 1 and len(set(inters)) == 1:
        data = rescale(stored, slopes[0], inters[0])
        scaling = {"rescale_slope": slopes[0], "rescale_intercept": inters[0]}
    else:
        # Per-slice scaling (PET, some MR): float32, slice by slice.
        data = stored.astype(np.float32) * np.float32(slopes)[:, None, None] + np.float32(inters)[:, None, None]
        scaling = {"rescale_slope": "per slice", "rescale_intercept": "per slice"}
    if geometry["resampled"]:
        data = _resample(data, geometry["depths"], geometry["targets"])
    first = geometry["order"][0][1]
    info = {
        "series_uid": uid,
        "series_number": _number(first),
        "series_description": str(first.get("SeriesDescription", "")),
        "modality": str(first.get("Modality", "")),
        "slices": len(heads),
        "other_series": sorted(u for u in groups if u != uid),
        "skipped_files": skipped,
        "original_dtype": str(stored.dtype),
        "stored_range": [float(stored.min()), float(stored.max())],
        "orientation": geometry["axcodes"],
        "image_orientation_patient": geometry["iop"],
        "oblique": geometry["oblique"],
        "slice_spacing": geometry["spacing"][2],
        "slice_thickness": _float(first.get("SliceThickness")),
        "photometric": str(first.get("PhotometricInterpretation", "")),
        "dicomdir": dicomdir,
        "resampled": geometry["resampled"],
        **scaling,
    }
    notes = []
    if info["photometric"] == "MONOCHROME1":
        notes.append("MONOCHROME1: higher values are displayed darker; values kept as stored")
    if geometry["resampled"]:
        notes.append(geometry["resampled"])
    if notes:
        info["note"] = "; ".join(notes)
    label = name or str(first.get("SeriesDescription", "") or "") or None
    return make_volume(
        data,
        folder,
        "dicom",
        info,
        spacing=geometry["spacing"],
        origin=geometry["origin"],
        name=label,
    )


def _pixels(geometry: dict) -> tuple[np.ndarray, list[float], list[float]]:
    """The ordered slices as one ``(z, y, x)`` array of stored values, with each slice's scaling."""
    import pydicom

    rows, cols = geometry["rows"], geometry["columns"]
    slices, slopes, inters = [], [], []
    for file, _ in geometry["order"]:
        try:
            ds = pydicom.dcmread(file)
        except Exception as exc:  # noqa: BLE001 - the header was readable a moment ago: damage or a race
            raise ReaderError(f"could not read {file} ({describe(exc)}); the file may be damaged") from None
        try:
            pixels = ds.pixel_array
        except Exception as exc:  # noqa: BLE001 - truncated pixel data, or compressed without a decoder
            syntax = getattr(getattr(ds, "file_meta", None), "TransferSyntaxUID", None)
            hint = (
                f"its transfer syntax ({syntax.name}) needs a pydicom decoder plugin such as pylibjpeg or gdcm"
                if getattr(syntax, "is_compressed", False)
                else "the pixel data may be truncated"
            )
            raise ReaderError(f"could not decode the pixels of {file} ({describe(exc)}); {hint}") from None
        if pixels.shape != (rows, cols):
            raise ReaderError(
                f"{file} has pixels of shape {pixels.shape}, not {(rows, cols)}; one grayscale frame expected"
            )
        slices.append(pixels)
        slopes.append(float(ds.get("RescaleSlope", 1.0) or 1.0))
        inters.append(float(ds.get("RescaleIntercept", 0.0) or 0.0))
    return np.stack(slices), slopes, inters


def _is_dicomdir(path) -> bool:
    return os.path.basename(os.fspath(path)).upper() == DICOMDIR and os.path.isfile(os.fspath(path))


def _folder(path: str) -> tuple[str, str | None]:
    """The series folder (``path`` itself or, for a slice file or a DICOMDIR, its parent) and the
    DICOMDIR to follow (``path`` when it is one, else one directly in the folder), or None."""
    path = os.fspath(path)
    if os.path.isfile(path):
        folder = os.path.dirname(os.path.abspath(path))
        return folder, (path if _is_dicomdir(path) else None)
    folder = check_dir(path, "DICOM slices")
    found = [e for e in os.listdir(folder) if e.upper() == DICOMDIR and os.path.isfile(os.path.join(folder, e))]
    return folder, (os.path.join(folder, found[0]) if found else None)


def dicom_files(folder: str) -> list[str]:
    """Every file in ``folder`` and its subfolders to :data:`MAX_DEPTH` levels, sorted (DICOM slices often
    have no extension, so every file is a candidate); refused past :data:`MAX_FILES`."""
    out: list[str] = []
    base = os.path.abspath(folder).rstrip(os.sep).count(os.sep)
    for root, dirs, files in os.walk(folder):
        depth = os.path.abspath(root).rstrip(os.sep).count(os.sep) - base
        dirs[:] = sorted(d for d in dirs if not d.startswith(".")) if depth < MAX_DEPTH else []
        out.extend(os.path.join(root, f) for f in sorted(files) if not f.startswith("."))
        if len(out) > MAX_FILES:
            raise ReaderError(f"{folder} and its subfolders hold over {MAX_FILES} files; give the folder of the "
                              "study or series itself")
    return out


def _dicomdir_files(dicomdir: str) -> list[str]:
    """The image files a DICOMDIR names (its IMAGE records), as paths under its folder."""
    import pydicom
    from pydicom.fileset import FileSet

    try:
        fileset = FileSet(pydicom.dcmread(dicomdir))
    except Exception as exc:  # noqa: BLE001 - a damaged index: one line
        raise ReaderError(f"{dicomdir} is not a readable DICOMDIR ({describe(exc)}); give the folder of the "
                          "series instead") from None
    # pydicom leaves out the records whose file is missing; every IMAGE record has a path
    files = sorted(f for f in (instance.path for instance in fileset) if os.path.isfile(f))
    if not files:
        raise ReaderError(f"{dicomdir} names no file that exists under {os.path.dirname(dicomdir)} (a partial copy "
                          "of a disc?); copy the whole disc or export, or give the folder of the series")
    return files


def _scan(folder: str, dicomdir: str | None = None) -> tuple[dict[str, list], int]:
    """Read every slice header of the folder (what its DICOMDIR names, else every file in it and its
    subfolders); group image slices by series UID.

    Files that are not DICOM (or DICOM without an image, as DICOMDIR) are
    skipped and counted, so a README or a thumbnail beside the slices is harmless.
    """
    import pydicom

    groups: dict[str, list] = {}
    skipped = 0
    for file in (_dicomdir_files(dicomdir) if dicomdir else dicom_files(folder)):
        try:
            ds = pydicom.dcmread(file, stop_before_pixels=True)
            uid = str(ds.SeriesInstanceUID)
            int(ds.Rows), int(ds.Columns)
        except Exception:  # noqa: BLE001 - not DICOM, or no image in it: skipped on purpose
            skipped += 1
            continue
        groups.setdefault(uid, []).append((file, ds))
    if not groups:
        raise ReaderError(f"no DICOM image slices in {folder} ({skipped} other files); give the folder of one series")
    return groups, skipped


def _ordered(groups: dict[str, list]) -> list[tuple[str, list]]:
    """Series sorted by series number, then UID, for stable listings."""
    return sorted(groups.items(), key=lambda item: (_number(item[1][0][1]) or 0, item[0]))


def _choose(folder: str, groups: dict[str, list], series) -> tuple[str, list]:
    """Pick the series asked for (see :func:`read_dicom`), or the only one; refuse an ambiguous folder
    with every series listed (:class:`SeriesChoiceError`)."""
    ordered = _ordered(groups)
    listing = _listing(groups)
    lines = "; ".join(series_line(e) for e in listing)
    if series is None or (isinstance(series, str) and not series.strip()):
        if len(groups) == 1:
            return ordered[0]
        raise SeriesChoiceError(f"{folder} holds {len(groups)} series: {lines}; choose one by index, UID or "
                                "description (series=...)", folder, listing)
    if isinstance(series, (int, np.integer)) and not isinstance(series, bool):
        if 0 <= int(series) < len(ordered):
            return ordered[int(series)]
        raise SeriesChoiceError(f"no series [{series}] in {folder}: it holds {len(groups)} ({lines})", folder, listing)
    key = str(series).strip()
    if key in groups:
        return key, groups[key]
    for test in (lambda h: str(_number(h[0][1])) == key,
                 lambda h: str(h[0][1].get("SeriesDescription", "")).strip().lower() == key.lower()):
        matches = [(uid, h) for uid, h in ordered if test(h)]
        if len(matches) == 1:
            return matches[0]
    raise SeriesChoiceError(f"no single series '{series}' in {folder}: it holds {lines}", folder, listing)


def _geometry(uid: str, heads: list, resample: bool = False) -> dict:
    """Order the slices along their normal and derive spacing and origin.

    With ``resample``, non-uniform gaps give the depths to resample onto (``targets``, the usual
    gap apart) instead of an error.

    Raises
    ------
    ReaderError
        On mixed orientations or sizes, a slice without a position, slices at
        the same position, or non-uniform gaps (a missing slice) without ``resample``.
    """
    first = heads[0][1]
    if int(first.get("NumberOfFrames", 1) or 1) > 1 or int(first.get("SamplesPerPixel", 1) or 1) != 1:
        raise ReaderError(f"series {uid} is multi-frame or colour; Volray reads single-frame grayscale slice series")
    try:
        iop = np.array([float(v) for v in first.ImageOrientationPatient])
        pixel = [float(v) for v in first.PixelSpacing]
        positions = np.array([[float(v) for v in ds.ImagePositionPatient] for _, ds in heads])
    except Exception:  # noqa: BLE001 - a library failure becomes one ReaderError
        raise ReaderError(
            f"series {uid} lacks ImagePositionPatient, ImageOrientationPatient or PixelSpacing; slices cannot be placed"
        ) from None
    rows, cols = int(first.Rows), int(first.Columns)
    for file, ds in heads:
        own = [round(float(v), 4) for v in ds.ImageOrientationPatient]
        if not np.allclose(own, iop, atol=1e-4):
            raise ReaderError(
                f"slice {file} of series {uid} has the orientation {own}, the first slice {iop.round(4).tolist()}: "
                "mixed orientations are not one volume (resampling cannot join them); export one orientation"
            )
        if int(ds.Rows) != rows or int(ds.Columns) != cols:
            raise ReaderError(f"slice {file} of series {uid} is {int(ds.Rows)}x{int(ds.Columns)} pixels, the first "
                              f"{rows}x{cols}: it is not one volume")
    row, col = iop[:3], iop[3:]
    normal = np.cross(row, col)
    if iop.shape != (6,) or not np.isfinite(iop).all() or np.linalg.norm(normal) < 0.5:
        raise ReaderError(f"series {uid} has an invalid ImageOrientationPatient {iop.tolist()}")
    depth = positions @ normal
    order = np.argsort(depth, kind="stable")
    depth = depth[order]
    targets, resampled = depth, None
    if len(heads) > 1:
        gaps = np.diff(depth)
        if gaps.min() < 1e-4:
            raise ReaderError(
                f"series {uid} has several slices at one position (time or echo series?); export one volume"
            )
        usual = float(np.median(gaps))
        worst = int(np.argmax(np.abs(gaps - usual)))
        dz = float((depth[-1] - depth[0]) / (len(heads) - 1))
        if abs(gaps[worst] - usual) > 0.01 * usual + 1e-3:
            after = heads[order[worst + 1]][0]
            if not resample:
                raise ReaderError(
                    f"series {uid} has non-uniform slice gaps: {gaps[worst]:.4g} mm between slices at "
                    f"{depth[worst]:.4g} and {depth[worst + 1]:.4g} mm (the slice after the gap: {after}), the "
                    f"usual gap is {usual:.4g} mm (missing slice?); give a complete series, or resample it"
                )
            count = round((depth[-1] - depth[0]) / usual) + 1
            targets = depth[0] + usual * np.arange(count)
            dz = usual
            resampled = (f"resampled: {len(heads)} slices with gaps {gaps.min():.4g} to {gaps.max():.4g} mm (the "
                         f"most uneven before {os.path.basename(after)}) onto {count} slices {usual:.4g} mm apart, "
                         "linearly between the nearest two")
    else:
        dz = _float(first.get("SpacingBetweenSlices")) or _float(first.get("SliceThickness")) or 1.0
    axes = (row, col, normal)
    codes = "".join(_LETTERS[int(np.argmax(np.abs(a)))][int(a[np.argmax(np.abs(a))] > 0)] for a in axes)
    return {
        "order": [heads[i] for i in order],
        "rows": rows,
        "columns": cols,
        # PixelSpacing is (between rows, between columns) = (y, x).
        "spacing": (pixel[1], pixel[0], dz),
        "origin": tuple(float(v) for v in positions[order[0]]),
        "iop": iop.tolist(),
        "axcodes": codes,
        "oblique": bool(max(np.abs(a).max() for a in axes) < 1 - 1e-4),
        "depths": depth,
        "targets": targets,
        "resampled": resampled,
    }


def _resample(data: np.ndarray, depths: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """The slices at ``depths`` (ascending) resampled to ``targets``, linearly between the two nearest
    (float32; a target on a slice is that slice)."""
    upper = np.clip(np.searchsorted(depths, targets, side="right"), 1, len(depths) - 1)
    lower = upper - 1
    w = np.clip((targets - depths[lower]) / (depths[upper] - depths[lower]), 0.0, 1.0).astype(np.float32)
    values = data.astype(np.float32, copy=False)
    return values[lower] * (1.0 - w)[:, None, None] + values[upper] * w[:, None, None]


def _number(ds) -> int | None:
    """SeriesNumber as an int, ``None`` when absent or malformed."""
    try:
        return int(ds.get("SeriesNumber"))
    except (TypeError, ValueError):
        return None


def _float(value) -> float | None:
    """A DICOM decimal string as a positive float, ``None`` otherwise."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if np.isfinite(out) and out > 0 else None
