"""Empty space skipping's tables: value range per brick and visibility under a transfer function.

The min/max table depends only on the volume and the brick size, so it is built
once; visibility is re-derived from it whenever the transfer function changes.
"""

from __future__ import annotations

import numpy as np

from .volume import Volume


def _padded_reduce(values: np.ndarray, brick: int, reduce) -> np.ndarray:
    """``reduce`` over every brick's voxels plus one voxel of padding on each side.

    Brick ``b`` covers voxels ``bB .. (b+1)B - 1`` of an axis; with padding,
    ``bB - 1 .. (b+1)B`` (clamped).  A reduction over a box is separable, so each
    axis is reduced in turn: the brick's own segment (a reshape) combined with
    the one voxel before and after it.  The first pass reads the volume once in
    its own dtype; later passes work on arrays already shrunk by ``brick``.
    """
    out = values
    for axis in range(3):
        n = out.shape[axis]
        starts = np.arange(0, n, brick)
        nb = len(starts)
        if nb * brick != n:  # repeat the last voxel so every brick is whole: min/max unchanged
            pad = [(0, 0)] * out.ndim
            pad[axis] = (0, nb * brick - n)
            out = np.pad(out, pad, mode="edge")
        shape = out.shape[:axis] + (nb, brick) + out.shape[axis + 1:]
        segment = reduce.reduce(out.reshape(shape), axis=axis + 1)
        before = out.take(np.maximum(starts - 1, 0), axis=axis)
        after = out.take(np.minimum(starts + brick, n - 1), axis=axis)
        out = reduce(reduce(segment, before), after)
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
    if np.issubdtype(raw.dtype, np.floating) and volume.nonfinite_count:
        raw = np.where(np.isfinite(raw), raw, np.nan)  # fmin/fmax skip NaN; Inf must not count either
    lo = _padded_reduce(raw, brick, np.fmin).astype(np.float64)
    hi = _padded_reduce(raw, brick, np.fmax).astype(np.float64)
    # Normalisation is monotonic, so the range maps through it endpoint by endpoint.
    vlo, vhi = volume.value_range
    scale = 1.0 / (vhi - vlo) if vhi > vlo else 0.0
    ranges = np.stack([lo, hi], axis=-1)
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
