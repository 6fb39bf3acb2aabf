"""EVIC over a sparse volume: the dense definition over the box, brick by brick, never densified.

EVIC is defined over the volume's box in storage order (x fastest), inactive voxels holding
their value (the background, or a tile's value): exactly what :func:`~.evic.evic` computes on
the box made dense.  Here every term is gathered from where the sparse layout keeps it:

* the mean: each stored brick's own 8^3 voxels inside the box, plus each constant slot's value
  times the number of box voxels it stands for, summed exactly (:class:`~.evic_counting.ExactSum`, or
  Python integers), so the order of the sum cannot move the threshold;
* pairs along a row, ``(x, x + 1)``: the brick holding ``x`` owns the pair, and its stored 9^3
  values hold both voxels (the apron is the next brick's first voxel).  A constant brick's pairs
  all have difference 0 (its apron equals it, or it would be stored), so they are counted, not
  visited;
* with ``wrap_rows``, the pairs from the last voxel of a row to the first of the next: two
  faces of the box, looked up through the index a slab at a time.

Every difference is computed with the dense path's operations, so counts are identical.
"""

from __future__ import annotations

import numpy as np

from ..volumes.sparse import BRICK, SparseVolume
from ..volumes.sparse import _finite_range as finite_range
from .evic_counting import EvicResult, ExactSum, count_changes, intensity_units, is_integral

#: Stored bricks per chunk: about 3 million values, a few float64 copies of them at a time.
_BRICKS_PER_CHUNK = 4096
#: Rows of the box faces looked up per chunk for the row-wrap pairs.
_ROWS_PER_CHUNK = 1 << 20


def evic_sparse(volume: SparseVolume, *, intensities: str, absolute: bool, wrap_rows: bool, slices: int | None,
                options: dict) -> EvicResult:
    """:func:`~.evic.evic` in voxel order for a :class:`~..volumes.sparse.SparseVolume` (arguments as there)."""
    nz = volume.shape[2]
    data_lo, data_hi = finite_range(volume.atlas, volume.constants)
    offset, scale, clip = intensity_units(volume, intensities, data_lo, data_hi)
    integer = (np.issubdtype(volume.atlas.dtype, np.integer) and max(abs(data_lo), abs(data_hi)) < 2.0**62
               and is_integral(offset, *(clip or ())))

    def transform(values: np.ndarray) -> np.ndarray:
        """Intensities in offset units, as the dense path's ``block`` makes them."""
        if integer:
            vals = np.asarray(values).astype(np.int64)
            if clip is not None:
                np.clip(vals, int(clip[0]), int(clip[1]), out=vals)
            return vals - int(offset)
        vals = np.asarray(values).astype(np.float64)
        vals[~np.isfinite(vals)] = np.nan
        if clip is not None:
            np.clip(vals, clip[0], clip[1], out=vals)
        return vals - offset

    stored = volume.stored_bricks
    inside = volume.interior_mask() if stored else np.zeros((0, BRICK, BRICK, BRICK), bool)
    constants = transform(volume.constants)
    voxels = volume.slot_voxels()[stored:]

    # Pass 1: the mean over the box's finite voxels, summed exactly.
    total, count = 0, 0
    exact = ExactSum()
    for start in range(0, stored, _BRICKS_PER_CHUNK):
        vals = transform(volume.atlas[start:start + _BRICKS_PER_CHUNK, :BRICK, :BRICK, :BRICK])
        mask = inside[start:start + _BRICKS_PER_CHUNK]
        if integer:
            picked = vals[mask]
            total += _int_sum(picked)
            count += picked.size
        else:
            mask = mask & ~np.isnan(vals)
            exact.add(vals[mask])
            count += int(np.count_nonzero(mask))
    for value, times in zip(constants, voxels):
        if times == 0 or (not integer and np.isnan(value)):
            continue
        if integer:
            total += int(value) * int(times)
        else:
            exact.add_repeated(value, int(times))
        count += int(times)
    nan_excluded = volume.voxel_count - count
    slices = slices or nz
    if count == 0:
        return EvicResult(0.0, float("nan"), 0, slices, 0, nan_excluded, 0, options)
    mean = total / count if integer else exact.mean(count)
    cut = total // count if integer else mean

    # Pass 2a: row pairs owned by stored bricks, both voxels in the box.
    changes, pairs, skipped = 0, 0, 0
    x_next = _x_has_next(volume)
    for start in range(0, stored, _BRICKS_PER_CHUNK):
        vals = transform(volume.atlas[start:start + _BRICKS_PER_CHUNK, :, :BRICK, :BRICK])
        diff = vals[:, 1:] - vals[:, :-1]  # (M, 8, 8, 8): pair (x, x + 1) at x
        valid = inside[start:start + _BRICKS_PER_CHUNK] & x_next[start:start + _BRICKS_PER_CHUNK]
        c, p, s = count_changes(diff[valid], cut, absolute, integer)
        changes, pairs, skipped = changes + c, pairs + p, skipped + s
    # Pass 2b: row pairs owned by constant bricks: difference 0, or NaN for a NaN constant.
    owned = volume.slot_voxels(owned_x_pairs=True)[stored:]
    zero = 0 if integer else 0.0
    for value, times in zip(constants, owned):
        if times == 0:
            continue
        if not integer and np.isnan(value):
            skipped += int(times)
        else:
            pairs += int(times)
            changes += int(times) if zero > cut else 0
    # Pass 2c: the wrap from each row's last voxel to the next row's first.
    if wrap_rows:
        c, p, s = _wrap_pairs(volume, transform, cut, absolute, integer)
        changes, pairs, skipped = changes + c, pairs + p, skipped + s
    out = dict(options, backend="numpy-sparse")
    return EvicResult(changes / slices, mean * scale, changes, slices, pairs, nan_excluded, skipped, out)


def _int_sum(values: np.ndarray) -> int:
    """Exact sum of int64 values (split in 31-bit halves when an int64 sum could overflow)."""
    if values.size == 0:
        return 0
    if max(abs(int(values.min())), abs(int(values.max()))) * values.size < 2**62:
        return int(values.sum(dtype=np.int64))
    return (int((values >> 31).sum()) << 31) + int((values & 0x7FFFFFFF).sum())


def _x_has_next(volume: SparseVolume) -> np.ndarray:
    """``(N, 8, 1, 1)`` bool: voxel x of each stored brick has its x + 1 neighbour in the box."""
    start = volume.coords[:, 0].astype(np.int64) * BRICK - volume.lead[0]
    pos = start[:, None] + np.arange(BRICK)[None, :]
    return (pos + 1 < volume.shape[0])[:, :, None, None]


def _wrap_pairs(volume: SparseVolume, transform, cut, absolute: bool, integer: bool) -> tuple[int, int, int]:
    """Pairs (last voxel of row r, first voxel of row r + 1), rows in storage order (y, then z)."""
    nx, ny, nz = volume.shape
    rows = ny * nz
    changes = pairs = skipped = 0
    previous = None
    for start in range(0, rows, _ROWS_PER_CHUNK):
        r = np.arange(start, min(rows, start + _ROWS_PER_CHUNK), dtype=np.int64)
        y, z = r % ny, r // ny
        first = transform(volume.values_at(np.zeros_like(r), y, z))
        last = transform(volume.values_at(np.full_like(r, nx - 1), y, z))
        if previous is None:  # the first row has no row before it
            diff = first[1:] - last[:-1]
        else:
            diff = first - np.concatenate(([previous], last[:-1]))
        previous = last[-1]
        c, p, s = count_changes(diff, cut, absolute, integer)
        changes, pairs, skipped = changes + c, pairs + p, skipped + s
    return changes, pairs, skipped
