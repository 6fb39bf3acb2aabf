"""EVIC, the thesis's estimate of volume image complexity (its Figure 3), in numpy.

The literal algorithm::

    threshold = mean(intensity)                       # over the entire volume
    for i in 1 .. N-1:                                # C storage order, x fastest
        if intensity[i] - intensity[i-1] > threshold: region_change += 1
    EVIC = region_change / slice_number               # slice_number = z extent

The thesis leaves open what the intensities are, whether the difference is signed, whether the
last voxel of a row pairs with the first of the next, and whether EVIC runs over voxels or over
ray samples.  Each reading is an option here; the defaults are the literal ones except for the
intensities, which default to the normalised ``0..1`` values the renderer classifies, because the
literal algorithm is not invariant to an offset (see ``docs/evic.md``).

Counting is exact on integer data: the comparison ``diff > mean`` is done in integer arithmetic
(``diff > floor(sum / count)`` is the same test for an integer ``diff``), and the three intensity
choices differ only by an offset and a positive scale, so every count is computed in offset units
and never rounded.  Float data is summed exactly too (:class:`ExactSum`) and the mean rounded
once, so the threshold does not depend on the order of the sum: a sparse volume
(:mod:`evic_sparse`), which visits its voxels brick by brick, gets the dense result exactly.
"""

from __future__ import annotations

import numpy as np

from ..errors import SettingsError, VolumeError
from ..volumes.volume import BoxGeometry, Volume
from .evic_counting import INTENSITIES, EvicResult, ExactSum, count_changes, intensity_units, is_integral
from .evic_sparse import evic_sparse

#: Voxels per chunk along z: bounds the extra memory to a few int64/float64 copies of this many
#: voxels (about 100 MB), so 512^3 volumes run in well under 2 GB.
CHUNK_VOXELS = 1 << 22


def evic(volume_or_array, *, intensities: str = "normalized", absolute: bool = False, wrap_rows: bool = True,
         order: str = "voxel", samples: np.ndarray | None = None, slices: int | None = None) -> EvicResult:
    """Estimate the volume image complexity.

    Parameters
    ----------
    volume_or_array : Volume or numpy.ndarray or None
        The volume (an array is wrapped in a :class:`Volume` with its finite range).  In sample
        order it supplies the value range and the slice count, and may be ``None`` when
        ``intensities="normalized"`` and ``slices`` is given.
    intensities : {"normalized", "raw", "shifted"}
        ``"normalized"``: ``(v - lo) / (hi - lo)`` clipped, with the volume's value range (the
        values the transfer function sees).  ``"raw"``: data units as stored.  ``"shifted"``: data
        units minus the finite minimum, so the smallest value is 0.
    absolute : bool
        Compare ``|diff|`` instead of the literal signed difference (which counts rising edges only).
    wrap_rows : bool
        ``True`` (literal): every consecutive pair in storage order, including the last voxel of a
        row with the first of the next (and across slices).  ``False``: pairs within one x-row only.
    order : {"voxel", "samples"}
        ``"voxel"``: Figure 3 over the voxels.  ``"samples"``: over ray samples, given by ``samples``.
    samples : numpy.ndarray, optional
        Sample order only: ``(rays, n)`` normalised values along each ray, front to back, as the
        renderer reads them; pad shorter rays with NaN.  Pairs lie within one ray.
    slices : int, optional
        Override the divisor (default: the volume's z extent).

    Returns
    -------
    EvicResult
    """
    if intensities not in INTENSITIES:
        raise SettingsError(f"EVIC intensities must be one of {', '.join(INTENSITIES)}; got {intensities!r}")
    if order not in ("voxel", "samples"):
        raise SettingsError(f"EVIC order must be 'voxel' or 'samples'; got {order!r}")
    if slices is not None and (not isinstance(slices, int) or slices < 1):
        raise SettingsError(f"EVIC slices must be a positive integer; got {slices!r}")
    options = {"intensities": intensities, "absolute": bool(absolute), "wrap_rows": bool(wrap_rows), "order": order}
    volume = None
    if volume_or_array is not None:
        volume = (volume_or_array if isinstance(volume_or_array, BoxGeometry)
                  else Volume(volume_or_array, name="array"))
    if order == "samples":
        return _evic_samples(volume, samples, intensities, absolute, slices, options)
    if volume is None:
        raise VolumeError("EVIC in voxel order needs a volume")
    if samples is not None:
        raise SettingsError("EVIC samples are only used with order='samples'")
    if volume.layout == "sparse":
        return evic_sparse(volume, intensities=intensities, absolute=absolute, wrap_rows=wrap_rows, slices=slices,
                           options=options)
    data = volume.data
    data_lo, data_hi = _finite_range(data)
    offset, scale, clip = intensity_units(volume, intensities, data_lo, data_hi)
    nx = data.shape[2]
    # int64 holds every value and every difference when |v| < 2^62 (uint64 beyond that would wrap).
    integer = (np.issubdtype(data.dtype, np.integer) and max(abs(data_lo), abs(data_hi)) < 2.0**62
               and is_integral(offset, *(clip or ())))
    chunk = max(1, CHUNK_VOXELS // (data.shape[1] * nx))
    # A chunk's int64 sum overflows only for huge values; then it is split into exact 31-bit halves.
    split_sum = integer and max(abs(data_lo), abs(data_hi)) * chunk * data.shape[1] * nx >= 2.0**62

    def block(z0: int) -> np.ndarray:
        """Intensities of slices ``z0 .. z0 + chunk`` in offset units (int64 exact, or float64 with NaN)."""
        part = data[z0:z0 + chunk]
        if integer:
            vals = part.astype(np.int64)
            if clip is not None:
                np.clip(vals, int(clip[0]), int(clip[1]), out=vals)
            return vals - int(offset)
        vals = part.astype(np.float64)
        vals[~np.isfinite(vals)] = np.nan
        if clip is not None:
            np.clip(vals, clip[0], clip[1], out=vals)  # NaN stays NaN
        return vals - offset

    # Pass 1: the mean, summed exactly (Python int, or ExactSum for floats).
    total, count = 0, 0
    exact = ExactSum()
    for z0 in range(0, data.shape[0], chunk):
        vals = block(z0)
        if split_sum:
            total += (int((vals >> 31).sum()) << 31) + int((vals & 0x7FFFFFFF).sum())
            count += vals.size
        elif integer:
            total += int(vals.sum(dtype=np.int64))
            count += vals.size
        else:
            finite = ~np.isnan(vals)
            exact.add(vals[finite])
            count += int(np.count_nonzero(finite))
    nan_excluded = data.size - count
    slices = slices or data.shape[0]
    if count == 0:
        return EvicResult(0.0, float("nan"), 0, slices, 0, nan_excluded, 0, options)
    # For integer diffs, diff > total / count  <=>  diff > floor(total / count): exact, no rounding.
    # Float diffs are compared with the exact mean rounded once.
    mean = total / count if integer else exact.mean(count)  # exact ratio of Python ints, rounded once
    cut = total // count if integer else mean

    # Pass 2: count the pairs, carrying the last voxel of each chunk into the next when rows wrap.
    changes, pairs, skipped = 0, 0, 0
    previous = None
    for z0 in range(0, data.shape[0], chunk):
        vals = block(z0)
        if wrap_rows:
            flat = vals.reshape(-1)
            diff = np.diff(flat) if previous is None else np.diff(np.concatenate(([previous], flat)))
            previous = flat[-1]
        else:
            diff = np.diff(vals.reshape(-1, nx), axis=1)
        c, p, s = count_changes(diff, cut, absolute, integer)
        changes, pairs, skipped = changes + c, pairs + p, skipped + s
    return EvicResult(changes / slices, mean * scale, changes, slices, pairs, nan_excluded, skipped, options)


def _finite_range(data: np.ndarray) -> tuple[float, float]:
    """Finite minimum and maximum (``(0, 0)`` when there is none), by z chunks for float data."""
    if np.issubdtype(data.dtype, np.integer):
        return float(data.min()), float(data.max())
    lo, hi = np.inf, -np.inf
    step = max(1, CHUNK_VOXELS // (data.shape[1] * data.shape[2]))
    for z0 in range(0, data.shape[0], step):
        part = data[z0:z0 + step]
        part = part[np.isfinite(part)]
        if part.size:
            lo, hi = min(lo, float(part.min())), max(hi, float(part.max()))
    return (lo, hi) if lo <= hi else (0.0, 0.0)


def _sparse_range(volume) -> tuple[float, float]:
    """Finite minimum and maximum of a sparse volume's box."""
    from ..volumes.sparse import _finite_range as sparse_range

    return sparse_range(volume.atlas, volume.constants)


def _evic_samples(volume: Volume | None, samples, intensities: str, absolute: bool, slices: int | None,
                  options: dict) -> EvicResult:
    """EVIC over ray samples: pairs are consecutive samples of one ray; NaN marks no sample."""
    if samples is None:
        raise SettingsError("EVIC order='samples' needs the samples array (rays, n)")
    vals = np.asarray(samples, dtype=np.float64)
    if vals.ndim != 2:
        raise VolumeError(f"EVIC samples must have shape (rays, n); got {vals.shape}")
    if slices is None:
        if volume is None:
            raise SettingsError("EVIC in sample order needs the volume or an explicit slices count")
        slices = volume.shape_xyz[2]
    if intensities != "normalized":
        if volume is None:
            raise SettingsError(f"EVIC intensities={intensities!r} on samples needs the volume's value range")
        lo, hi = volume.value_range
        vals = lo + vals * (hi - lo)  # back to data units
        if intensities == "shifted":
            vals = vals - (_finite_range(volume.data) if volume.layout == "dense" else _sparse_range(volume))[0]
    vals = np.where(np.isfinite(vals), vals, np.nan)
    finite = ~np.isnan(vals)
    count = int(np.count_nonzero(finite))
    nan_excluded = vals.size - count
    if count == 0:
        return EvicResult(0.0, float("nan"), 0, slices, 0, nan_excluded, 0, options)
    threshold = float(vals.sum(where=finite)) / count
    changes, pairs, skipped = count_changes(np.diff(vals, axis=1), threshold, absolute, integer=False)
    return EvicResult(changes / slices, threshold, changes, slices, pairs, nan_excluded, skipped, options)
