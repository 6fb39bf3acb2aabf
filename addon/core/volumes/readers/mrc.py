"""MRC / CCP4 density maps (``.mrc``, ``.map``, ``.ccp4``, gzip or bzip2 compressed) through mrcfile.

Cryo-EM and crystallography maps store their voxels as sections of rows of columns, and the header
says which spatial axis each of those is (``MAPC``, ``MAPR``, ``MAPS``: 1 is x, 2 y, 3 z). Most maps
are in the usual order (columns x, rows y, sections z), but maps from crystallographic programs are
often permuted; a reader that ignores the three fields shows a permuted map transposed. Here the array
is transposed by those fields to Volray's ``(z, y, x)``.

The voxel size is the cell's edge over its sampling (``cella / (mx, my, mz)``, what mrcfile's
``voxel_size`` is), in ångström. A map's origin is the MRC2014 ``origin`` field where it is set,
else the start indices (``nxstart``, ``nystart``, ``nzstart``, in column, row, section order) times the
voxel size, which is what older CCP4 maps use. A cell whose angles are not right angles is refused:
its voxels are not a box in space, and drawing them as one would shear the map.

The header's mean and rms (its standard deviation) are kept in ``info`` (from the data where the
header does not set them): the first look sets its threshold a few rms above the mean, as density
map viewers do (:func:`addon.core.look.first_look.preset_for`).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ...errors import ReaderError
from ..volume import Volume
from ._common import check_file, check_voxels, describe, guarded, make_volume, value_range

#: A cell angle this close to 90 degrees is a right angle (headers store them as float32).
RIGHT_ANGLE_TOLERANCE = 1e-3
#: The MRC modes that hold complex numbers (Fourier transforms), which Volray does not render.
COMPLEX_MODES = (3, 4)
#: ISPG of a stack of volumes (the MRC2014 convention: 401 to 630).
VOLUME_STACK_ISPG = range(401, 631)


@guarded
def read_mrc(path: str, frame: int = 0, name: str | None = None) -> Volume:
    """Read an MRC or CCP4 map.

    Parameters
    ----------
    path : str
        ``.mrc``, ``.map``, ``.ccp4`` or one of those with ``.gz`` or ``.bz2``.
    frame : int
        Which volume of a volume stack (ISPG 401 and above) to take.
    name : str, optional
        Volume name; defaults to the file name without suffix.

    Returns
    -------
    Volume
        The stored dtype (int8, int16, uint16, float16 or float32 by the MRC mode), spacing in
        ångström, ``info`` with ``axis_order`` (the MAPC, MAPR, MAPS fields), ``cell``, ``cell_angles``,
        ``origin_from``, ``map_mean``, ``map_rms`` and ``stats_from`` (``header`` or ``data``).
    """
    import mrcfile

    path = check_file(path, "MRC map")
    with _open(mrcfile, path, header_only=True) as probe:  # the header first: its sizes before any allocation
        header = probe.header.copy()
    mode = int(header.mode)
    if mode in COMPLEX_MODES:
        raise ReaderError(f"{path} stores complex values (MRC mode {mode}, a Fourier transform); "
                          "Volray reads real-space density maps")
    columns, rows, sections = int(header.nx), int(header.ny), int(header.nz)
    check_voxels((sections, rows, columns), path)
    order = (int(header.mapc), int(header.mapr), int(header.maps))
    if sorted(order) != [1, 2, 3]:
        raise ReaderError(f"{path} has axis order MAPC, MAPR, MAPS = {order}, which is not a permutation of "
                          "1, 2, 3; the header is corrupt")
    angles = tuple(float(a) for a in (header.cellb.alpha, header.cellb.beta, header.cellb.gamma))
    unset_angles = all(a == 0.0 for a in angles)  # some writers leave the angles 0: an orthogonal cell
    if not unset_angles and any(abs(a - 90.0) > RIGHT_ANGLE_TOLERANCE for a in angles):
        raise ReaderError(f"{path} has a non-orthogonal cell (alpha, beta, gamma = {angles[0]:g}, {angles[1]:g}, "
                          f"{angles[2]:g} degrees); Volray renders box grids: resample the map onto an orthogonal "
                          "grid first (ChimeraX: volume resample)")
    with _open(mrcfile, path) as mrc:
        data = np.asarray(mrc.data)
        original = str(data.dtype)
        if data.dtype == np.float16:  # mode 12: the device reads float32
            data = data.astype(np.float32)
        stack = int(header.ispg) in VOLUME_STACK_ISPG and data.ndim == 4
        voxel = tuple(float(v) for v in (mrc.voxel_size.x, mrc.voxel_size.y, mrc.voxel_size.z))
    frames = data.shape[0] if stack else 1
    if stack:
        if not 0 <= int(frame) < frames:
            raise ReaderError(f"{path} is a stack of {frames} volumes; frame {frame} does not exist "
                              f"(use 0..{frames - 1})")
        data = data[int(frame)]
    elif int(frame) != 0:
        raise ReaderError(f"{path} holds one volume; frame {frame} does not exist (use 0)")
    if data.ndim != 3 or min(data.shape) < 2:
        raise ReaderError(f"{path} holds an image of shape {data.shape} (sections, rows, columns), not a volume; "
                          "Volray needs at least 2 voxels along every axis")
    # Array axis k (sections, rows, columns) lies along spatial axis `along[k]` (0 x, 1 y, 2 z).
    along = (order[2] - 1, order[1] - 1, order[0] - 1)
    data = data.transpose([along.index(axis) for axis in (2, 1, 0)])
    spacing = tuple(v if math.isfinite(v) and v > 0 else 1.0 for v in voxel)
    origin, origin_from = _origin(header, order, spacing)
    mean, rms, stats_from = _statistics(header, data)
    info = {
        "original_dtype": original,
        "stored_range": value_range(data),
        "mode": mode,
        "axis_order": {"MAPC": order[0], "MAPR": order[1], "MAPS": order[2]},
        "cell": [float(header.cella.x), float(header.cella.y), float(header.cella.z)],
        "cell_angles": list(angles),
        "sampling": [int(header.mx), int(header.my), int(header.mz)],
        "origin_from": origin_from,
        "map_mean": mean,
        "map_rms": rms,
        "stats_from": stats_from,
        "units": "angstrom",
        "frames": frames,
        "frame": int(frame),
    }
    notes = []
    if spacing != voxel:
        notes.append(f"voxel size {voxel} from the header is not positive: 1 used")
    if unset_angles:
        notes.append("the cell angles are unset (0): read as right angles")
    if notes:
        info["note"] = "; ".join(notes)
    return make_volume(data, path, "mrc", info, spacing=spacing, origin=origin, name=name)


def _open(mrcfile, path: str, header_only: bool = False):
    """The file opened read-only; mrcfile's complaints about an invalid file as one ReaderError."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a warning (long data block) is not a failure
            return mrcfile.open(path, mode="r", header_only=header_only)
    except (ValueError, OSError, EOFError) as exc:
        raise ReaderError(f"{path} is not a readable MRC map ({describe(exc)}); re-export it") from None


def _origin(header, order: tuple[int, int, int], spacing) -> tuple[tuple[float, float, float], str]:
    """The world position of voxel (0, 0, 0) (x, y, z) and where it came from."""
    origin = tuple(float(v) for v in (header.origin.x, header.origin.y, header.origin.z))
    if any(v != 0.0 for v in origin) and all(math.isfinite(v) for v in origin):
        return origin, "origin"
    # nxstart, nystart, nzstart count columns, rows and sections: each along its own spatial axis
    starts = [0.0, 0.0, 0.0]
    for start, axis in zip((header.nxstart, header.nystart, header.nzstart), order):
        starts[axis - 1] = float(start)
    return tuple(s * d for s, d in zip(starts, spacing)), "start indices"


def _statistics(header, data: np.ndarray) -> tuple[float, float, str]:
    """The map's mean and rms deviation: the header's where it sets them, else measured."""
    mean, rms = float(header.dmean), float(header.rms)
    # MRC2014: rms < 0 is "not set", and dmax < dmin says the density statistics are not either
    if math.isfinite(mean) and math.isfinite(rms) and rms > 0 and float(header.dmax) >= float(header.dmin):
        return mean, rms, "header"
    values = data[np.isfinite(data)] if data.dtype.kind == "f" else data
    if values.size == 0:
        return 0.0, 0.0, "data"
    values = values.astype(np.float64, copy=False)
    return float(values.mean()), float(values.std()), "data"
