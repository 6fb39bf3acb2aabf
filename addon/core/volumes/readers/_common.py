"""Helpers shared by the format readers: path checks, options, rescaling, info.

Every reader ends with :func:`make_volume`, so each :class:`~..volume.Volume`
carries the same base ``info`` keys (format, path, dtype, range, NaN count)
whatever format it came from.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Sequence

import numpy as np

from ...errors import ReaderError, VolumeError
from ..volume import Volume

#: Largest dense volume a reader builds (1024^3 voxels).  A header is checked
#: against it *before* any allocation, so a corrupt size field gives a clear
#: error instead of a MemoryError or the process being killed.
MAX_VOXELS = 1 << 30


def guarded(func: Callable) -> Callable:
    """Let only :class:`ReaderError` out of a reader: wrap anything unexpected in one.

    The format libraries raise dozens of exception types on corrupt input;
    the Blender layer and the scripts expect one.  The message keeps the
    original type and text for bug reports.
    """

    @functools.wraps(func)
    def wrapper(path, *args, **kwargs):
        try:
            return func(path, *args, **kwargs)
        except ReaderError:
            raise
        except VolumeError as exc:
            raise ReaderError(f"{path}: {exc}") from None
        except MemoryError:
            raise ReaderError(f"{path}: not enough memory to read this volume; crop or downsample it first") from None
        except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
            raise ReaderError(f"could not read {path} ({describe(exc)})") from None

    return wrapper


def describe(exc: BaseException) -> str:
    """``Type: message`` on one line, at most 200 characters: library messages can span lines."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:200] + '...' if len(text) > 200 else text}"


def check_file(path: str, what: str) -> str:
    """Return ``path`` as a string if it is a readable regular file.

    Parameters
    ----------
    path : str or os.PathLike
        The file to check.
    what : str
        Format name used in the message ("NIfTI file").

    Raises
    ------
    ReaderError
        When the path is missing, is a folder, or is empty.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ReaderError(f"no such file: {path}; check the path")
    if os.path.isdir(path):
        raise ReaderError(f"{path} is a folder, expected a {what}; give the file itself")
    if os.path.getsize(path) == 0:
        raise ReaderError(f"{path} is empty (0 bytes); re-export the {what}")
    return path


def check_dir(path: str, what: str) -> str:
    """Return ``path`` as a string if it is an existing folder.

    Raises
    ------
    ReaderError
        When the path is missing or is a file.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ReaderError(f"no such folder: {path}; check the path")
    if not os.path.isdir(path):
        raise ReaderError(f"{path} is a file, expected a folder of {what}; give the folder that holds them")
    return path


def check_voxels(shape: Sequence[int], path: str) -> None:
    """Refuse a declared shape with a non-positive size or over :data:`MAX_VOXELS` voxels."""
    dims = [int(s) for s in shape]
    if any(s < 1 for s in dims):
        raise ReaderError(f"{path} declares an empty or negative size {tuple(dims)}; the file is corrupt")
    count = math.prod(dims)
    if count > MAX_VOXELS:
        raise ReaderError(
            f"{path} declares {count} voxels {tuple(dims)}, over the limit of {MAX_VOXELS}; crop or downsample it first"
        )


def triple(value, what: str, positive: bool) -> tuple[float, float, float]:
    """Turn a scalar or a 3-sequence into three finite floats (``x, y, z``).

    Raises
    ------
    ReaderError
        When the value is not numeric, has the wrong length, or is not positive
        where ``positive`` is asked for.
    """
    try:
        values = [float(value)] * 3 if np.isscalar(value) else [float(v) for v in value]
    except (TypeError, ValueError):
        raise ReaderError(f"{what} must be a number or three numbers (x, y, z); got {value!r}") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ReaderError(f"{what} must be three finite numbers (x, y, z); got {value!r}")
    if positive and min(values) <= 0:
        raise ReaderError(f"{what} must be positive; got {value!r}")
    return values[0], values[1], values[2]


def rescale(data: np.ndarray, slope: float, intercept: float) -> np.ndarray:
    """Apply ``data * slope + intercept`` keeping integers where that is exact.

    CT stores Hounsfield units as integers with slope 1 and an integer
    intercept (often -1024): the result stays integer (int32, or int64 when
    int32 would overflow), so HU survive exactly.  Any other scaling gives
    float32 (float64 when the data already was float64).
    """
    slope = 1.0 if slope is None or not math.isfinite(slope) or slope == 0 else float(slope)
    intercept = 0.0 if intercept is None or not math.isfinite(intercept) else float(intercept)
    if slope == 1.0 and intercept == 0.0:
        return data
    if np.issubdtype(data.dtype, np.integer) and slope.is_integer() and intercept.is_integer():
        lo, hi = (int(data.min()), int(data.max())) if data.size else (0, 0)
        ends = [lo * slope + intercept, hi * slope + intercept]
        info = np.iinfo(np.int32)
        wide = np.int32 if info.min <= min(ends) and max(ends) <= info.max else np.int64
        return data.astype(wide) * wide(slope) + wide(intercept)
    ftype = np.float64 if data.dtype == np.float64 else np.float32
    return data.astype(ftype) * ftype(slope) + ftype(intercept)


def value_range(data: np.ndarray) -> list[float] | None:
    """Finite ``[min, max]`` of an array, ``None`` when nothing is finite."""
    if np.issubdtype(data.dtype, np.floating):
        finite = data[np.isfinite(data)] if not np.isfinite(data).all() else data
        if finite.size == 0:
            return None
        return [float(finite.min()), float(finite.max())]
    return [float(data.min()), float(data.max())]


def make_volume(
    data: np.ndarray,
    path: str,
    fmt: str,
    info: dict,
    spacing=(1.0, 1.0, 1.0),
    origin=(0.0, 0.0, 0.0),
    name: str | None = None,
) -> Volume:
    """Build the :class:`Volume` and complete ``info`` with the shared keys.

    ``info`` gets ``format``, ``path``, ``shape_zyx``, ``dtype``, ``range`` (finite
    min/max after rescaling), ``nan_count`` and ``inf_count``; the reader's own keys
    (``original_dtype``, orientation, grid or series chosen...) are kept.

    Raises
    ------
    ReaderError
        When the array does not make a valid volume (wrong rank, empty, bad
        spacing); the message names the file.
    """
    data = np.ascontiguousarray(data)
    if not data.dtype.isnative:
        # Big-endian files (NRRD, raw): the device and numpy maths want native order.
        data = data.astype(data.dtype.newbyteorder("="))
    if data.ndim != 3:
        raise ReaderError(f"{path} holds a {data.ndim}-D array of shape {data.shape}; Volray needs a 3-D volume")
    if data.dtype.kind not in "biuf":
        raise ReaderError(f"{path} holds {data.dtype} values (complex, text or records); Volray reads real numbers")
    base = {"format": fmt, "path": os.fspath(path)}
    base.update(info)
    base["shape_zyx"] = list(data.shape)
    base["dtype"] = str(data.dtype)
    if np.issubdtype(data.dtype, np.floating):
        nan = int(np.count_nonzero(np.isnan(data)))
        base["nan_count"] = nan
        base["inf_count"] = int(np.count_nonzero(np.isinf(data)))
    else:
        base["nan_count"] = base["inf_count"] = 0
    base["range"] = value_range(data)
    label = name or file_stem(path)
    try:
        return Volume(data=data, spacing=spacing, origin=origin, name=label, info=base)
    except VolumeError as exc:
        raise ReaderError(f"{path}: {exc}") from None


def file_stem(path: str) -> str:
    """File or folder name without its format suffixes (``scan.nii.gz`` -> ``scan``)."""
    base = os.path.basename(os.path.normpath(os.fspath(path)))
    for suffix in (
        ".nii.gz",
        ".nii",
        ".nrrd",
        ".nhdr",
        ".tiff",
        ".tif",
        ".npy",
        ".npz",
        ".raw",
        ".bin",
        ".vdb",
    ):
        if base.lower().endswith(suffix) and len(base) > len(suffix):
            return base[: -len(suffix)]
    return base or "volume"
