"""Empty space skipping's tables: value range per brick and visibility under a transfer function.

The min/max table depends only on the volume and the brick size, so it is built
once; visibility is re-derived from it whenever the transfer function changes.
"""

from __future__ import annotations

import numpy as np

from .volume import Volume


def _dilate(values: np.ndarray, reduce) -> np.ndarray:
    """Each voxel replaced by ``reduce`` over its 3x3x3 neighbourhood, edges clamped.

    Separable: three passes of one-voxel shifts.  ``np.fmin``/``np.fmax`` skip NaN.
    """
    out = values
    for axis in range(3):
        lower = np.concatenate([out.take([0], axis), out.take(range(out.shape[axis] - 1), axis)], axis)
        upper = np.concatenate([out.take(range(1, out.shape[axis]), axis), out.take([-1], axis)], axis)
        out = reduce(reduce(out, lower), upper)
    return out


def _block_reduce(values: np.ndarray, brick: int, reduce) -> np.ndarray:
    """``reduce`` over each ``brick``^3 block (the last partial block included).

    ``reduceat`` needs no padding, so a brick larger than the volume costs
    nothing extra.
    """
    out = values
    for axis in range(3):
        out = reduce.reduceat(out, np.arange(0, out.shape[axis], brick), axis=axis)
    return out


def brick_ranges(volume: Volume, brick: int) -> np.ndarray:
    """Normalised value range of every brick, padded by one voxel for trilinear reads.

    Parameters
    ----------
    volume : Volume
        The volume.
    brick : int
        Brick edge in voxels.

    Returns
    -------
    numpy.ndarray
        ``(bz, by, bx, 2)`` float32 of (min, max) on the normalised axis; NaN
        where a brick holds no finite voxel.
    """
    raw = volume.data
    if not np.issubdtype(raw.dtype, np.floating):
        raw = raw.astype(np.float32)  # integer voxels: exact in float32 up to 2**24
    elif volume.nonfinite_count:
        raw = np.where(np.isfinite(raw), raw, np.nan)
    lo = _block_reduce(_dilate(raw, np.fmin), brick, np.fmin)
    hi = _block_reduce(_dilate(raw, np.fmax), brick, np.fmax)
    # Normalisation is monotonic, so the range maps through it endpoint by endpoint.
    vlo, vhi = volume.value_range
    scale = 1.0 / (vhi - vlo) if vhi > vlo else 0.0
    ranges = np.stack([lo, hi], axis=-1).astype(np.float64)
    ranges = np.clip((ranges - vlo) * scale, 0.0, 1.0)
    return ranges.astype(np.float32)


def visible_bricks(ranges: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Which bricks any sample inside could be visible in, under a step table.

    A brick is visible when a table entry that a value in its range can
    interpolate from (with one entry of margin) has optical depth above zero.

    Returns
    -------
    numpy.ndarray
        ``uint8`` array of shape ``ranges.shape[:3]``, 1 for visible.
    """
    size = len(table)
    positive = np.concatenate([[0], np.cumsum(table[:, 3] > 0)])
    lo = ranges[..., 0]
    hi = ranges[..., 1]
    empty = np.isnan(lo)
    # One entry of margin each side: the kernel's float32 interpolation may land
    # an ulp outside the exact range, which matters only next to an entry edge.
    i0 = (np.floor(np.nan_to_num(lo) * (size - 1)).astype(np.int64) - 1).clip(0, size - 1)
    i1 = (np.ceil(np.nan_to_num(hi) * (size - 1)).astype(np.int64) + 1).clip(0, size - 1)
    visible = (positive[i1 + 1] - positive[i0]) > 0
    return np.where(empty, 0, visible).astype(np.uint8)
