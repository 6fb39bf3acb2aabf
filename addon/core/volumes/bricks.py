"""Empty space skipping's tables: value range per brick and visibility under a transfer function.

The min/max table depends only on the volume and the brick size, so it is built
once; visibility is re-derived from it whenever the transfer function changes.
Dense volumes have one range per brick of the box (padded by a voxel on each
side); sparse volumes one per slot, over the slot's 9^3 values, which are all a
trilinear read from that slot can touch.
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


def _normalized_range(lo: np.ndarray, hi: np.ndarray, value_range) -> np.ndarray:
    """Raw (min, max) mapped to the normalised axis (monotonic, so endpoint by endpoint), float32."""
    vlo, vhi = value_range
    scale = 1.0 / (vhi - vlo) if vhi > vlo else 0.0
    ranges = np.stack([lo.astype(np.float64), hi.astype(np.float64)], axis=-1)
    ranges = np.clip((ranges - vlo) * scale, 0.0, 1.0)
    return ranges.astype(np.float32)


def device_value_error(storage_type: str, scale: float, offset: float, raw_max: float) -> float:
    """A bound of the kernels' float32 error on a sample's normalised (0..1) value.

    Float storage interpolates values in 0..1: a few ulps of 1.  Integer storage interpolates the
    raw integers (up to ``raw_max`` in size) and maps them with ``raw * scale + offset``: the
    rounding is relative to those magnitudes, which can dwarf the 0..1 result when the value range
    is narrow and far from zero (a window of 10 at 60000 loses about six table entries).
    Eight float32 half-ulps of the largest magnitude bound the few operations involved.
    """
    eps = 8.0 * 2.0**-24
    if storage_type == "float":
        return eps
    return eps * (abs(scale) * abs(raw_max) + abs(offset) + 1.0)


def slot_ranges(volume) -> np.ndarray:
    """Normalised value range of every slot of a sparse volume (stored bricks, then constants).

    Returns
    -------
    numpy.ndarray
        ``(N + K, 2)`` float32 (min, max); NaN where a slot holds no finite value.
    """
    atlas = volume.atlas.reshape(len(volume.atlas), -1)
    lo = np.empty(len(atlas) + len(volume.constants), dtype=atlas.dtype)
    hi = np.empty_like(lo)
    floating = np.issubdtype(atlas.dtype, np.floating)
    step = 4096  # bricks per chunk: bounded temporaries
    for start in range(0, len(atlas), step):
        part = atlas[start:start + step]
        if floating and not np.isfinite(part).all():
            part = np.where(np.isfinite(part), part, np.nan)  # fmin/fmax skip NaN; Inf must not count either
        lo[start:start + len(part)] = np.fmin.reduce(part, axis=1)
        hi[start:start + len(part)] = np.fmax.reduce(part, axis=1)
    constants = volume.constants
    if floating:
        constants = np.where(np.isfinite(constants), constants, np.nan)
    lo[len(atlas):] = hi[len(atlas):] = constants
    return _normalized_range(lo, hi, volume.value_range)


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
    lo = _padded_reduce(raw, brick, np.fmin)
    hi = _padded_reduce(raw, brick, np.fmax)
    return _normalized_range(lo, hi, volume.value_range)


def visible_bricks(ranges: np.ndarray, table: np.ndarray, exact: bool = False,
                   value_error: float | None = None) -> np.ndarray:
    """Which bricks any sample inside could be visible in, under a step table.

    A brick is visible when a table entry that a value in its range can
    interpolate from has optical depth above zero.  The kernel's float32
    arithmetic may land a sample outside the exact range, which matters only
    next to an entry edge, so the range is widened by that error (plus a
    hundredth of an entry) and the entry above its top is always included.

    Parameters
    ----------
    value_error : float, optional
        Bound of the device's error on a sample's normalised value (see
        :func:`device_value_error`); default one whole table entry.
    exact : bool
        The device holds normalised float32 values, so a brick whose range is a single value
        is sampled as exactly that value (every lerp of equal corners is exact): it reads the
        entries the kernel's own ``classify`` reads for it, and no more.  A constant
        background of 0 is then invisible under a table whose opacity starts at 0, however
        steeply it rises after.  Off (integer storage, mapped to 0..1 in float32 per sample),
        constant bricks get the margin too.

    Returns
    -------
    numpy.ndarray
        ``uint8`` array of shape ``ranges.shape[:-1]``, 1 for visible.
    """
    size = len(table)
    positive = np.concatenate([[0], np.cumsum(table[:, 3] > 0)])
    lo = ranges[..., 0]
    hi = ranges[..., 1]
    empty = np.isnan(lo)
    flo = np.nan_to_num(lo).astype(np.float64) * (size - 1)
    fhi = np.nan_to_num(hi).astype(np.float64) * (size - 1)
    margin = 1.0 if value_error is None else 1e-2 + float(value_error) * (size - 1)  # in table entries
    i0 = np.floor(flo - margin).astype(np.int64).clip(0, size - 1)
    i1 = (np.floor(fhi + margin).astype(np.int64) + 1).clip(0, size - 1)
    if exact:
        # classify(): f = s * (LUT_SIZE - 1) in float32, i = (int) f, entries i and i + 1 (weight f - i).
        point = (lo == hi) & ~empty
        f32 = np.nan_to_num(lo).astype(np.float32) * np.float32(size - 1)
        k = np.minimum(f32.astype(np.int64), size - 2)
        upper = np.where(f32 - k.astype(np.float32) != 0, k + 1, k)
        i0 = np.where(point, k, i0)
        i1 = np.where(point, upper, i1)
    visible = (positive[i1 + 1] - positive[i0]) > 0
    return np.where(empty, 0, visible).astype(np.uint8)


def macrocell_visible(visible: np.ndarray, factor: int) -> np.ndarray:
    """Visibility of macrocells, blocks of ``factor``^3 bricks: visible when any of its bricks is.

    Parameters
    ----------
    visible : numpy.ndarray
        Per-brick flags, shape ``(bz, by, bx)``.
    factor : int
        Bricks per macrocell edge; the last macrocell of an axis may hold fewer.

    Returns
    -------
    numpy.ndarray
        ``uint8`` flags of shape ``ceil(brick dims / factor)``, the coarse level the kernels test
        first so a ray leaves empty space a macrocell at a time (``kernels/dense.h``).
    """
    dims = visible.shape
    padded_dims = tuple(-(-n // factor) * factor for n in dims)
    padded = np.zeros(padded_dims, np.uint8)
    padded[:dims[0], :dims[1], :dims[2]] = visible
    m = [n // factor for n in padded_dims]
    return padded.reshape(m[0], factor, m[1], factor, m[2], factor).max(axis=(1, 3, 5))


def visible_box(visible: np.ndarray, brick: int, shape_xyz) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The box the visible bricks fill, in index coordinates: where empty space skipping rays start and end.

    Parameters
    ----------
    visible : numpy.ndarray
        Per-brick flags, shape ``(bz, by, bx)`` (see :func:`visible_bricks`).
    brick : int
        Brick edge in voxels.  Brick ``b`` of an axis holds the points ``[b B - 1/2, (b + 1) B - 1/2)``
        (``kernels/dense.h``), the last one up to the box's face at ``n - 1/2``.
    shape_xyz : tuple of int
        Voxels along x, y, z.

    Returns
    -------
    tuple or None
        ``(lo_xyz, hi_xyz)``: the smallest box of brick faces that holds every visible brick, within
        the volume's box ``[-1/2, n - 1/2]``; ``None`` when no brick is visible.  Every sample outside
        it lies in an invisible brick, so cutting rays to it changes no image (``clip_packet`` in
        ``kernels/lanes.h``).
    """
    flags = np.asarray(visible).astype(bool)
    if not flags.any():
        return None
    lo, hi = [], []
    for axis_xyz, n in enumerate(shape_xyz):
        axis = 2 - axis_xyz  # flags are (z, y, x)
        others = tuple(a for a in range(3) if a != axis)
        used = np.flatnonzero(flags.any(axis=others))
        lo.append(float(used[0] * brick) - 0.5)
        hi.append(min(float((used[-1] + 1) * brick) - 0.5, float(n) - 0.5))
    return tuple(lo), tuple(hi)
