"""NumPy array files: ``.npy`` and ``.npz``, already ``(z, y, x)``.

Pickles are never loaded (``allow_pickle=False``): a ``.npy`` from the web
could otherwise run code.  The header is checked against the file size before
any data is read, so a corrupt shape gives a clear error, not a huge allocation.
"""

from __future__ import annotations

import zipfile

import numpy as np

from ...errors import ReaderError
from ..volume import Volume
from ._common import check_file, check_voxels, describe, guarded, make_volume, triple


@guarded
def read_npy(path: str, spacing=1.0, origin=(0.0, 0.0, 0.0), name: str | None = None) -> Volume:
    """Read a 3-D array saved with :func:`numpy.save`.

    Parameters
    ----------
    path : str
        ``.npy`` file holding a ``(z, y, x)`` array of a real numeric dtype.
    spacing : float or sequence of 3 floats
        Voxel size ``(x, y, z)``.
    origin : sequence of 3 floats
        World position of the centre of voxel ``(0, 0, 0)``.
    name : str, optional
        Volume name; defaults to the file name without suffix.
    """
    path = check_file(path, ".npy file")
    spacing = triple(spacing, "spacing", positive=True)
    origin = triple(origin, "origin", positive=False)
    try:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            shape, fortran, dtype = _header(fh, version)
        _check(shape, dtype, path)
        # mmap refuses a file shorter than its header says; the copy then
        # releases the file (an open map locks it on Windows).
        mapped = np.load(path, mmap_mode="r", allow_pickle=False)
        data = np.array(mapped, copy=True)
        del mapped
    except ReaderError:
        raise
    except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
        raise ReaderError(f"{path} is not a readable .npy file ({describe(exc)}); save it with numpy.save") from None
    info = {"original_dtype": str(dtype), "fortran_order": bool(fortran)}
    return make_volume(data, path, "npy", info, spacing=spacing, origin=origin, name=name)


@guarded
def list_npz_arrays(path: str) -> list[dict]:
    """Names, shapes and dtypes of the arrays in a ``.npz`` file, read from their headers only."""
    return [
        {"name": key, "index": i, "shape": list(shape), "dtype": str(dtype)}
        for i, (key, shape, dtype, _) in enumerate(_members(path))
    ]


@guarded
def read_npz(path: str, key: str | None = None, spacing=1.0, origin=(0.0, 0.0, 0.0), name: str | None = None) -> Volume:
    """Read one array of a ``.npz`` archive.

    Parameters
    ----------
    path : str
        ``.npz`` file from :func:`numpy.savez` or :func:`numpy.savez_compressed`.
    key : str, optional
        Which array; defaults to the only array, or the first one (``info``
        then lists the others in ``keys``).
    spacing, origin, name
        As for :func:`read_npy`.
    """
    spacing = triple(spacing, "spacing", positive=True)
    origin = triple(origin, "origin", positive=False)
    members = _members(path)
    if not members:
        raise ReaderError(f"{path} holds no arrays; save one with numpy.savez")
    names = [m[0] for m in members]
    if key is not None and str(key) not in names:
        raise ReaderError(f"{path} has no array '{key}'; it holds {', '.join(names)}")
    chosen, shape, dtype, stored = members[names.index(str(key)) if key is not None else 0]
    _check(shape, dtype, path)
    needed = int(np.prod(shape)) * dtype.itemsize
    if needed > stored:
        raise ReaderError(f"array '{chosen}' of {path} needs {needed} bytes but stores {stored}; the file is truncated")
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = np.asarray(npz[chosen])
    except Exception as exc:  # noqa: BLE001 - bad CRC, truncated member, decompression error
        raise ReaderError(f"could not read array '{chosen}' of {path} ({describe(exc)})") from None
    info = {"key": chosen, "keys": names, "original_dtype": str(dtype)}
    return make_volume(data, path, "npz", info, spacing=spacing, origin=origin, name=name)


def _members(path: str) -> list[tuple[str, tuple[int, ...], np.dtype, int]]:
    """``(key, shape, dtype, uncompressed bytes)`` of each ``.npy`` member of an archive."""
    path = check_file(path, ".npz file")
    out = []
    try:
        with zipfile.ZipFile(path) as zf:
            for member in zf.infolist():
                if not member.filename.endswith(".npy"):
                    continue
                with zf.open(member) as fh:
                    shape, _, dtype = _header(fh, np.lib.format.read_magic(fh))
                out.append((member.filename[:-4], tuple(shape), dtype, member.file_size))
    except ReaderError:
        raise
    except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
        raise ReaderError(f"{path} is not a readable .npz file ({describe(exc)}); save it with numpy.savez") from None
    return out


def _header(fh, version) -> tuple[tuple[int, ...], bool, np.dtype]:
    """Shape, Fortran flag and dtype from an opened ``.npy`` stream after its magic."""
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(fh)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(fh)
    # numpy writes 3.0 only for record dtypes with non-latin-1 field names,
    # which are no volume anyway.
    raise ReaderError(f".npy format version {version} is not supported; save the array again with numpy.save")


def _check(shape: tuple[int, ...], dtype: np.dtype, path: str) -> None:
    """Refuse what cannot be a volume before reading a byte of data."""
    if dtype.hasobject or dtype.names is not None:
        raise ReaderError(f"{path} holds {dtype} values (objects or records); Volray reads numeric arrays")
    if len(shape) != 3:
        raise ReaderError(f"{path} holds a {len(shape)}-D array of shape {tuple(shape)}; Volray needs 3-D (z, y, x)")
    check_voxels(shape, path)
