"""DICOM series reader: a folder of single-frame slices, through pydicom.

Slices are grouped by ``SeriesInstanceUID`` and ordered by their position
(``ImagePositionPatient``) projected on the slice normal, never by file name
or ``InstanceNumber``, which exporters get wrong.  The slice spacing comes
from those positions, not from ``SliceThickness`` (slices may overlap or have
gaps between them).  A series whose gaps are not uniform is refused: a missing
slice would otherwise stretch the volume silently.
"""

from __future__ import annotations

import functools
import os
import warnings

import numpy as np

from ...errors import ReaderError
from ..volume import Volume
from ._common import check_dir, check_voxels, describe, guarded, make_volume, rescale

# DICOM patient axes: +x towards the patient's left, +y posterior, +z superior.
_LETTERS = (("R", "L"), ("A", "P"), ("I", "S"))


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
    folder = _folder(path)
    groups, _ = _scan(folder)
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


@guarded
@_quiet
def read_dicom(path: str, series: str | int | None = None, name: str | None = None) -> Volume:
    """Read one DICOM series as a volume.

    Parameters
    ----------
    path : str
        The series folder, or one slice file of it (its series is then taken).
    series : str or int, optional
        ``SeriesInstanceUID`` or ``SeriesNumber`` of the series to read; needed
        when the folder holds several series.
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

    if os.path.isfile(os.fspath(path)) and series is None:
        try:
            series = str(pydicom.dcmread(os.fspath(path), stop_before_pixels=True).SeriesInstanceUID)
        except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
            raise ReaderError(
                f"{path} is not a DICOM slice with a series UID ({type(exc).__name__}); give the series folder"
            ) from None
    folder = _folder(path)
    groups, skipped = _scan(folder)
    uid, heads = _choose(folder, groups, series)
    geometry = _geometry(uid, heads)
    rows, cols = geometry["rows"], geometry["columns"]
    check_voxels((len(heads), rows, cols), folder)
    stored, slopes, inters = _pixels(geometry)
    if len(set(slopes)) == 1 and len(set(inters)) == 1:
        data = rescale(stored, slopes[0], inters[0])
        scaling = {"rescale_slope": slopes[0], "rescale_intercept": inters[0]}
    else:
        # Per-slice scaling (PET, some MR): float32, slice by slice.
        data = stored.astype(np.float32) * np.float32(slopes)[:, None, None] + np.float32(inters)[:, None, None]
        scaling = {"rescale_slope": "per slice", "rescale_intercept": "per slice"}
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
        **scaling,
    }
    if info["photometric"] == "MONOCHROME1":
        info["note"] = "MONOCHROME1: higher values are displayed darker; values kept as stored"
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


def _folder(path: str) -> str:
    """The series folder: ``path`` itself or, for a slice file, its parent."""
    path = os.fspath(path)
    if os.path.isfile(path):
        return os.path.dirname(os.path.abspath(path))
    return check_dir(path, "DICOM slices")


def _scan(folder: str) -> tuple[dict[str, list], int]:
    """Read every slice header in ``folder``; group image slices by series UID.

    Files that are not DICOM (or DICOM without an image, as DICOMDIR) are
    skipped and counted, so a README or a thumbnail beside the slices is harmless.
    """
    import pydicom

    groups: dict[str, list] = {}
    skipped = 0
    for entry in sorted(os.listdir(folder)):
        file = os.path.join(folder, entry)
        if not os.path.isfile(file):
            continue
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
    """Pick the series asked for, or the only one; refuse an ambiguous folder."""
    if series is None:
        if len(groups) == 1:
            return next(iter(groups.items()))
        listing = "; ".join(
            f"{uid} (number {_number(h[0][1])}, '{h[0][1].get('SeriesDescription', '')}', {len(h)} slices)"
            for uid, h in _ordered(groups)
        )
        raise ReaderError(f"{folder} holds {len(groups)} series: {listing}; pass series=<UID or number>")
    key = str(series).strip()
    if key in groups:
        return key, groups[key]
    matches = [(uid, h) for uid, h in groups.items() if str(_number(h[0][1])) == key]
    if len(matches) == 1:
        return matches[0]
    known = ", ".join(f"{uid} (number {_number(h[0][1])})" for uid, h in _ordered(groups))
    raise ReaderError(f"no single series '{series}' in {folder}; it holds {known}")


def _geometry(uid: str, heads: list) -> dict:
    """Order the slices along their normal and derive spacing and origin.

    Raises
    ------
    ReaderError
        On mixed orientations or sizes, a slice without a position, slices at
        the same position, or non-uniform gaps (a missing slice).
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
        same = np.allclose([float(v) for v in ds.ImageOrientationPatient], iop, atol=1e-4)
        if not same or int(ds.Rows) != rows or int(ds.Columns) != cols:
            raise ReaderError(
                f"{file} differs in orientation or size from the rest of series {uid}; it is not one volume"
            )
    row, col = iop[:3], iop[3:]
    normal = np.cross(row, col)
    if iop.shape != (6,) or not np.isfinite(iop).all() or np.linalg.norm(normal) < 0.5:
        raise ReaderError(f"series {uid} has an invalid ImageOrientationPatient {iop.tolist()}")
    depth = positions @ normal
    order = np.argsort(depth, kind="stable")
    depth = depth[order]
    if len(heads) > 1:
        gaps = np.diff(depth)
        if gaps.min() < 1e-4:
            raise ReaderError(
                f"series {uid} has several slices at one position (time or echo series?); export one volume"
            )
        usual = float(np.median(gaps))
        worst = int(np.argmax(np.abs(gaps - usual)))
        if abs(gaps[worst] - usual) > 0.01 * usual + 1e-3:
            raise ReaderError(
                f"series {uid} has non-uniform slice gaps: {gaps[worst]:.4g} mm between slices at {depth[worst]:.4g} "
                f"and {depth[worst + 1]:.4g} mm, the usual gap is {usual:.4g} mm (missing slice?); "
                "give a complete series"
            )
        dz = float((depth[-1] - depth[0]) / (len(heads) - 1))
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
    }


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
