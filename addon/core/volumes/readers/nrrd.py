"""NRRD reader (``.nrrd`` with attached data, ``.nhdr`` with a detached data file) through pynrrd.

NRRD lists its axes fastest first (``sizes: x y z``).  pynrrd returns them in
that order by default (``index_order='F'``); ``index_order='C'`` gives the
C-ordered ``(z, y, x)`` array that Volray wants, without a copy.  The header
fields (``sizes``, ``space directions``, ``spacings``) stay in file order, so
header axis 0 is x.
"""

from __future__ import annotations

import numpy as np

from ...errors import ReaderError
from ..volume import Volume
from ._common import check_file, check_voxels, describe, guarded, make_volume

#: NRRD axis kinds that are positions (``???`` and ``none`` mean unknown, treated as such).
_SPATIAL_KINDS = ("domain", "space", "time", "none", "???")


@guarded
def read_nrrd(path: str, name: str | None = None) -> Volume:
    """Read a scalar NRRD volume.

    Parameters
    ----------
    path : str
        ``.nrrd`` or ``.nhdr`` file (raw, gzip, bzip2 or ASCII encoding).
    name : str, optional
        Volume name; defaults to the file name without suffix.

    Returns
    -------
    Volume
        Spacing from the lengths of ``space directions`` (or ``spacings``),
        origin from ``space origin``.  ``info`` holds ``space`` (e.g.
        ``left-posterior-superior``), ``space_directions``, ``oblique``,
        ``encoding`` and ``original_dtype``.
    """
    import nrrd

    path = check_file(path, "NRRD file")
    try:
        header = nrrd.read_header(path)
    except Exception as exc:  # noqa: BLE001 - pynrrd raises NRRDError, ValueError, UnicodeError... for a bad header
        raise ReaderError(f"{path} has no valid NRRD header ({describe(exc)}); re-export it") from None
    sizes = [int(s) for s in np.atleast_1d(header.get("sizes", []))]
    check_voxels(sizes or [0], path)
    # A 4-D file is accepted only when its extra axis has one sample (a
    # degenerate time or component axis); anything else is not one volume.
    if len([s for s in sizes if s > 1]) > 3:
        raise ReaderError(f"{path} has {len(sizes)} axes of sizes {sizes}; Volray reads one 3-D scalar volume")
    if len(sizes) < 3:
        raise ReaderError(f"{path} has {len(sizes)} axes of sizes {sizes}; Volray needs a 3-D volume")
    kinds = [str(k) for k in header.get("kinds", [])]
    for size, kind in zip(sizes, kinds):
        # A colour or vector axis (e.g. 'RGB-color' on a 3 x w x h image) is not a spatial axis.
        if size > 1 and kind not in _SPATIAL_KINDS:
            raise ReaderError(f"{path} has a '{kind}' axis of {size} samples; Volray reads scalar volumes")
    try:
        data, header = nrrd.read(path, index_order="C")
    except Exception as exc:  # noqa: BLE001 - truncated data, bad encoding, missing detached data file
        raise ReaderError(f"could not read the data of {path} ({describe(exc)}); the file may be truncated") from None
    axes = _spatial_axes(sizes)
    # Drop the size-1 extra axes; in C order the header axis i is array axis n-1-i.
    n = len(sizes)
    drop = tuple(n - 1 - i for i in range(n) if i not in axes)
    if drop:
        data = data.reshape([s for k, s in enumerate(data.shape) if k not in drop])
    spacing, directions = _spacing(header, axes)
    origin = header.get("space origin")
    origin = tuple(float(v) for v in origin) if origin is not None and len(origin) == 3 else (0.0, 0.0, 0.0)
    if not all(np.isfinite(origin)):
        origin = (0.0, 0.0, 0.0)
    oblique = directions is not None and bool(np.abs(directions - np.diag(np.diag(directions))).max() > 1e-6)
    info = {
        "original_dtype": str(data.dtype),
        "encoding": str(header.get("encoding")),
        "space": header.get("space"),
        "space_directions": None if directions is None else directions.tolist(),
        "oblique": oblique,
        "sizes_xyz": [sizes[i] for i in axes],
    }
    if oblique:
        info["note"] = "oblique space directions: only their lengths are used as spacing"
    return make_volume(data, path, "nrrd", info, spacing=spacing, origin=origin, name=name)


def _spatial_axes(sizes: list[int]) -> list[int]:
    """Indices (file order) of the three axes kept: all axes but size-1 extras."""
    if len(sizes) == 3:
        return [0, 1, 2]
    axes = [i for i, s in enumerate(sizes) if s > 1]
    # Fewer than three non-trivial axes: keep the first size-1 axes as well.
    for i in range(len(sizes)):
        if len(axes) >= 3:
            break
        if i not in axes:
            axes.append(i)
    return sorted(axes[:3])


def _spacing(header: dict, axes: list[int]) -> tuple[tuple[float, float, float], np.ndarray | None]:
    """Spacing ``(x, y, z)`` and the 3x3 direction rows, from whichever field the header has."""
    dirs = header.get("space directions")
    if dirs is not None:
        rows = np.asarray(dirs, dtype=float)
        if rows.ndim == 2 and rows.shape[1] == 3 and rows.shape[0] > max(axes):
            rows = rows[axes]
            norms = np.linalg.norm(rows, axis=1)
            if np.all(np.isfinite(norms)) and np.all(norms > 0):
                return (float(norms[0]), float(norms[1]), float(norms[2])), rows
    spacings = header.get("spacings")
    if spacings is not None:
        values = np.asarray(spacings, dtype=float)
        if values.ndim == 1 and values.size > max(axes):
            values = values[axes]
            if np.all(np.isfinite(values)) and np.all(values > 0):
                return (float(values[0]), float(values[1]), float(values[2])), None
    return (1.0, 1.0, 1.0), None
