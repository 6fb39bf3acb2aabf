"""TIFF stack reader: one multi-page TIFF, or a folder of single-page TIFFs, through tifffile.

TIFF has no reliable voxel size (ImageJ and OME store theirs in different
places, most exporters none), so the spacing is a parameter, 1 by default.
Pages are the z axis; each page is ``(y, x)``.
"""

from __future__ import annotations

import os
import re

import numpy as np

from ...errors import ReaderError
from ..volume import Volume
from ._common import check_dir, check_file, check_voxels, describe, guarded, make_volume, triple

_SUFFIXES = (".tif", ".tiff")


def tiff_files(folder: str) -> list[str]:
    """The ``.tif``/``.tiff`` files of a folder in natural order (``img2`` before ``img10``)."""
    names = [n for n in os.listdir(folder) if n.lower().endswith(_SUFFIXES) and not n.startswith(".")]
    names.sort(key=lambda n: [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", n)])
    return [os.path.join(folder, n) for n in names if os.path.isfile(os.path.join(folder, n))]


@guarded
def read_tiff(path: str, spacing=1.0, origin=(0.0, 0.0, 0.0), name: str | None = None) -> Volume:
    """Read a TIFF stack.

    Parameters
    ----------
    path : str
        A multi-page ``.tif`` file, or a folder of single-page TIFFs (sorted
        naturally by name: ``slice2`` comes before ``slice10``).
    spacing : float or sequence of 3 floats
        Voxel size ``(x, y, z)``; a single number for cubic voxels.
    origin : sequence of 3 floats
        World position of the centre of voxel ``(0, 0, 0)``.
    name : str, optional
        Volume name; defaults to the file or folder name.

    Returns
    -------
    Volume
        ``info`` holds ``pages`` (or ``files``), ``original_dtype`` and
        ``source`` (``file`` or ``folder``).
    """
    spacing = triple(spacing, "spacing", positive=True)
    origin = triple(origin, "origin", positive=False)
    if os.path.isdir(os.fspath(path)):
        data, info = _read_folder(check_dir(path, "TIFF images"))
    else:
        data, info = _read_file(check_file(path, "TIFF file"))
    if data.dtype.names is not None or np.iscomplexobj(data):
        raise ReaderError(f"{path} holds {data.dtype} pixels; Volray reads scalar grayscale images")
    info["original_dtype"] = str(data.dtype)
    return make_volume(data, path, "tiff", info, spacing=spacing, origin=origin, name=name)


def _read_file(path: str) -> tuple[np.ndarray, dict]:
    """All pages of one TIFF file as ``(z, y, x)``."""
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            pages = len(tif.pages)
            series = tif.series[0]
            check_voxels(series.shape or (0,), path)
            axes = str(series.axes)
            data = series.asarray()
    except ReaderError:
        raise
    except Exception as exc:  # noqa: BLE001 - TiffFileError, ValueError, struct.error... on corrupt files
        raise ReaderError(f"{path} is not a readable TIFF ({describe(exc)}); re-export it") from None
    data = _squeeze(np.asarray(data), path, axes)
    return data, {"source": "file", "pages": pages, "axes": axes}


def _read_folder(folder: str) -> tuple[np.ndarray, dict]:
    """One page per file, all of the same shape and dtype, stacked along z."""
    import tifffile

    files = tiff_files(folder)
    if not files:
        raise ReaderError(f"no .tif or .tiff files in {folder}; give a folder of TIFF slices")
    slices = []
    for file in files:
        try:
            page = np.asarray(tifffile.imread(file))
        except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
            raise ReaderError(f"{file} is not a readable TIFF ({describe(exc)}); fix or remove it") from None
        page = np.squeeze(page)
        if page.ndim != 2:
            raise ReaderError(
                f"{file} holds an image of shape {page.shape}; each file of a folder must be one grayscale slice"
            )
        if slices and (page.shape != slices[0].shape or page.dtype != slices[0].dtype):
            raise ReaderError(
                f"{file} is {page.shape} {page.dtype}, unlike {files[0]} ({slices[0].shape} {slices[0].dtype}); "
                "all slices must match"
            )
        slices.append(page)
        check_voxels((len(slices),) + page.shape, folder)
    return np.stack(slices), {
        "source": "folder",
        "files": len(files),
        "first_file": os.path.basename(files[0]),
    }


def _squeeze(data: np.ndarray, path: str, axes: str) -> np.ndarray:
    """Drop size-1 axes (ImageJ's channel and time axes); refuse colour and single images."""
    shape = data.shape
    if "S" in axes and len(axes) == data.ndim and shape[axes.index("S")] > 1:
        raise ReaderError(f"{path} is a colour image ({axes} {shape}); convert it to grayscale")
    if data.ndim > 3:
        data = np.squeeze(data)
        if data.ndim == 2:
            data = data[None]
    if data.ndim == 2:
        raise ReaderError(f"{path} is a single 2-D image {shape}; give a multi-page TIFF or a folder of slices")
    if data.ndim != 3:
        raise ReaderError(f"{path} has shape {shape} ({axes}); Volray reads one grayscale stack of pages")
    return data
