"""Headerless raw volumes (``.raw``, ``.bin``): everything about the layout is an option.

A raw file has no header to check, so the only safety is its size: it must be
exactly ``offset + z * y * x * itemsize`` bytes.  Anything else means a wrong
shape, dtype or offset, and reading it would give a scrambled volume.
"""

from __future__ import annotations

import os

import numpy as np

from ...errors import ReaderError
from ..volume import Volume
from ._common import check_file, check_voxels, describe, guarded, make_volume, triple

_ENDIAN = {"little": "<", "big": ">"}


@guarded
def read_raw(
    path: str,
    shape=None,
    dtype=None,
    endian: str = "little",
    offset: int = 0,
    spacing=1.0,
    origin=(0.0, 0.0, 0.0),
    name: str | None = None,
) -> Volume:
    """Read a headerless binary volume.

    Parameters
    ----------
    path : str
        The file.
    shape : sequence of 3 ints
        ``(z, y, x)``: x varies fastest in the file.  Required.
    dtype : str or numpy.dtype
        Voxel type, e.g. ``"uint8"``, ``"int16"``, ``"float32"``.  Required.
    endian : {"little", "big"}
        Byte order of multi-byte voxels.
    offset : int
        Bytes of header to skip at the start of the file.
    spacing : float or sequence of 3 floats
        Voxel size ``(x, y, z)``.
    origin : sequence of 3 floats
        World position of the centre of voxel ``(0, 0, 0)``.
    name : str, optional
        Volume name; defaults to the file name without suffix.

    Raises
    ------
    ReaderError
        When shape or dtype is missing or invalid, or the file size is not
        exactly what they imply (expected and actual bytes are given).
    """
    path = check_file(path, "raw volume file")
    if shape is None or dtype is None:
        raise ReaderError(f"{path} is a raw file: give shape=(z, y, x) and dtype (e.g. 'uint8') to read it")
    try:
        dims = tuple(int(s) for s in shape)
    except (TypeError, ValueError):
        raise ReaderError(f"shape must be three integers (z, y, x); got {shape!r}") from None
    if len(dims) != 3:
        raise ReaderError(f"shape must be three integers (z, y, x); got {shape!r}")
    check_voxels(dims, path)
    try:
        kind = np.dtype(dtype)
    except TypeError:
        raise ReaderError(f"unknown dtype {dtype!r}; use e.g. 'uint8', 'int16', 'float32'") from None
    if kind.kind not in "biuf" or kind.names is not None:
        raise ReaderError(f"dtype {kind} is not a real numeric type; use e.g. 'uint8', 'int16', 'float32'")
    if endian not in _ENDIAN:
        raise ReaderError(f"endian must be 'little' or 'big'; got {endian!r}")
    try:
        offset = int(offset)
    except (TypeError, ValueError):
        raise ReaderError(f"offset must be a whole number of bytes; got {offset!r}") from None
    if offset < 0:
        raise ReaderError(f"offset must not be negative; got {offset}")
    spacing = triple(spacing, "spacing", positive=True)
    origin = triple(origin, "origin", positive=False)
    stored = kind.newbyteorder(_ENDIAN[endian]) if kind.itemsize > 1 else kind
    count = dims[0] * dims[1] * dims[2]
    expected = offset + count * stored.itemsize
    actual = os.path.getsize(path)
    if actual != expected:
        raise ReaderError(
            f"{path} is {actual} bytes but shape {dims} of {kind} with a {offset}-byte header needs {expected} bytes; "
            "check shape, dtype and offset"
        )
    try:
        data = np.fromfile(path, dtype=stored, count=count, offset=offset).reshape(dims)
    except (OSError, ValueError) as exc:
        raise ReaderError(f"could not read {path} ({describe(exc)})") from None
    info = {
        "original_dtype": str(kind),
        "endian": endian,
        "offset": offset,
        "file_bytes": actual,
    }
    return make_volume(data, path, "raw", info, spacing=spacing, origin=origin, name=name)
