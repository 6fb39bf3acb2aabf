"""Volume readers: one entry point for every supported file format.

:func:`read_volume` picks the reader from the path (a folder of DICOM or TIFF
slices, or the file extension) and passes it the options that reader accepts.
Whatever goes wrong, the caller gets one :class:`~...errors.ReaderError` with a
one-line message (what, where, what to do): unexpected exceptions from the
format libraries are wrapped, never let through.

Each reader module imports its library (nibabel, pynrrd, pydicom, tifffile,
mrcfile, openvdb) inside its functions, so a user who never opens DICOM never loads
pydicom.
"""

from __future__ import annotations

import inspect
import os
from importlib import import_module

from ...errors import ReaderError, VolrayError
from ..volume import Volume
from ._common import describe, file_stem

#: format -> (module, read function, list function or None, what it reads)
_FORMATS = {
    "nifti": (".nifti", "read_nifti", None, "NIfTI"),
    "nrrd": (".nrrd", "read_nrrd", None, "NRRD"),
    "dicom": (".dicom", "read_dicom", "list_dicom_series", "DICOM series"),
    "tiff": (".tiff", "read_tiff", "list_tiff_channels", "TIFF stack"),
    "mrc": (".mrc", "read_mrc", None, "MRC map"),
    "npy": (".arrays", "read_npy", None, "NumPy .npy"),
    "npz": (".arrays", "read_npz", "list_npz_arrays", "NumPy .npz"),
    "raw": (".raw", "read_raw", None, "raw volume"),
    "vdb": ("..vdb_io", "read_vdb", "list_vdb_grids", "OpenVDB"),
}

#: Extensions (lower case, longest first) and the format each one means.
EXTENSIONS = (
    (".nii.gz", "nifti"),
    (".mrc.gz", "mrc"),
    (".map.gz", "mrc"),
    (".ccp4.gz", "mrc"),
    (".mrc.bz2", "mrc"),
    (".map.bz2", "mrc"),
    (".ccp4.bz2", "mrc"),
    (".nii", "nifti"),
    (".nrrd", "nrrd"),
    (".nhdr", "nrrd"),
    (".dcm", "dicom"),
    (".tiff", "tiff"),
    (".tif", "tiff"),
    (".npy", "npy"),
    (".npz", "npz"),
    (".raw", "raw"),
    (".bin", "raw"),
    (".vdb", "vdb"),
    (".mrc", "mrc"),
    (".map", "mrc"),
    (".ccp4", "mrc"),
)

__all__ = ["EXTENSIONS", "detect_format", "list_grids", "read_volume", "reader_options"]


def detect_format(path: str) -> str:
    """Name the format of ``path``: ``nifti``, ``nrrd``, ``dicom``, ``tiff``, ``mrc``, ``npy``, ``npz``, ``raw`` or
    ``vdb``.

    A folder is a DICOM series when it holds DICOM slices, else a TIFF stack
    when it holds ``.tif`` files.  A file goes by its extension.

    Raises
    ------
    ReaderError
        When the path is missing or its kind is not supported.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ReaderError(f"no such file or folder: {path}; check the path")
    if os.path.isdir(path):
        return _folder_format(path)
    lower = path.lower()
    for suffix, fmt in EXTENSIONS:
        if lower.endswith(suffix):
            return fmt
    if _looks_dicom(path):  # DICOM slices often have no extension at all
        return "dicom"
    known = " ".join(s for s, _ in EXTENSIONS)
    raise ReaderError(
        f"{path}: unsupported file type; Volray reads {known}, DICOM and TIFF folders (or pass format=...)"
    )


def reader_options(fmt: str) -> list[str]:
    """The keyword options accepted by the reader of ``fmt`` (besides ``format``)."""
    return [p for p in inspect.signature(_function(fmt, 1)).parameters if p != "path"]


def read_volume(path: str, **options) -> Volume:
    """Read a volume from any supported file or folder.

    Parameters
    ----------
    path : str
        A file (by extension, see :data:`EXTENSIONS`) or a folder of DICOM or
        TIFF slices.
    **options
        ``format`` forces a format (e.g. ``format="raw"`` for a ``.dat`` file);
        the rest go to the reader: ``name`` for all; ``frame``, ``canonical``
        (NIfTI); ``frame`` (MRC); ``series``, ``resample`` (DICOM); ``channel``, ``frame`` (TIFF);
        ``spacing``, ``origin`` (TIFF, npy, npz, raw); ``key`` (npz); ``shape``, ``dtype``, ``endian``, ``offset``
        (raw); ``grid``, ``index``, ``levelset`` (VDB).  See ``docs/formats.md``.

    Returns
    -------
    Volume
        ``(z, y, x)`` data with spacing, origin and ``info`` describing what
        the reader did.

    Raises
    ------
    ReaderError
        For every failure, including unknown options and errors inside the
        format libraries.
    """
    fmt = options.pop("format", None)
    try:
        fmt = _check_format(fmt) if fmt is not None else detect_format(path)
        reader = _function(fmt, 1)
        accepted = reader_options(fmt)
        unknown = sorted(set(options) - set(accepted))
        if unknown:
            raise ReaderError(
                f"option(s) {', '.join(unknown)} not accepted by the {_FORMATS[fmt][3]} reader; "
                f"it takes {', '.join(accepted)}"
            )
        return reader(path, **options)
    except ReaderError:
        raise
    except VolrayError as exc:  # e.g. VolumeError from the model: still a failure to read
        raise ReaderError(f"{path}: {exc}") from None
    except MemoryError:
        raise ReaderError(f"{path}: not enough memory to read this volume; crop or downsample it first") from None
    except Exception as exc:  # noqa: BLE001 - a library failure no reader anticipated: one clear line, no traceback
        raise ReaderError(f"could not read {path} as {fmt or 'a volume'} ({describe(exc)})") from None


def list_grids(path: str, format: str | None = None) -> list[dict]:
    """List what can be chosen inside a file: VDB grids, npz arrays, DICOM series, TIFF channels.

    Returns
    -------
    list of dict
        Each with at least ``name`` and ``index``; other keys depend on the
        format (see ``docs/formats.md``).  A single-volume format gives one
        entry named after the file.
    """
    try:
        fmt = _check_format(format) if format is not None else detect_format(path)
        lister = _function(fmt, 2)
        if lister is None:
            return [{"name": file_stem(path), "index": 0, "format": fmt}]
        return lister(path)
    except ReaderError:
        raise
    except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
        raise ReaderError(f"could not list the contents of {path} ({describe(exc)})") from None


def _check_format(fmt) -> str:
    """Validate a ``format=`` option."""
    if fmt not in _FORMATS:
        raise ReaderError(f"unknown format {fmt!r}; use one of {', '.join(_FORMATS)}")
    return fmt


def _function(fmt: str, slot: int):
    """Import the reader module of ``fmt`` lazily and return its read (1) or list (2) function."""
    module_name, name = _FORMATS[fmt][0], _FORMATS[fmt][slot]
    if name is None:
        return None
    return getattr(import_module(module_name, __name__), name)


def _folder_format(path: str) -> str:
    """``dicom`` or ``tiff`` for a folder, by what it holds: DICOM slices (or a DICOMDIR) in it, else
    TIFF files in it, else DICOM slices in its subfolders (a study folder with a folder per series)."""
    from .dicom import dicom_files
    from .tiff import tiff_files

    entries = [os.path.join(path, n) for n in sorted(os.listdir(path))]
    files = [e for e in entries if os.path.isfile(e)]
    for file in files:
        if _looks_dicom(file):
            return "dicom"
    if tiff_files(path):
        return "tiff"
    try:
        if any(_looks_dicom(file) for file in dicom_files(path)):
            return "dicom"
    except ReaderError:  # too many files to be a study: not a DICOM folder either
        pass
    raise ReaderError(f"folder {path} holds no DICOM slices and no .tif files; give a series folder or a file")


def _looks_dicom(file: str) -> bool:
    """True when a file has the DICOM preamble (``DICM`` at byte 128) or a ``.dcm`` name."""
    if file.lower().endswith(".dcm"):
        return True
    try:
        with open(file, "rb") as fh:
            head = fh.read(132)
    except OSError:
        return False
    return len(head) == 132 and head[128:132] == b"DICM"
