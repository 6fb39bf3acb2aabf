"""Sparse volumes: the bricks that are not constant, packed in an atlas, and a two-level index.

The layout follows OpenVDB's own tree, so a ``.vdb`` maps onto it without ever
allocating its box:

* **Bricks** are 8^3 voxels aligned like OpenVDB leaves.  A brick is *stored*
  in the atlas as 9^3 values: its own 8^3 plus a one-voxel apron on the +x,
  +y and +z sides, copied from its neighbours.  Inside a stored brick z varies
  fastest (``[x][y][z]``, OpenVDB's own order, so a file's cells are cut into
  bricks without a transpose); everywhere else Volray's arrays are ``(z, y, x)``.  A trilinear read touches
  ``floor(p)`` and ``floor(p) + 1`` only, so reading from the brick that holds
  ``floor(p)`` finds all eight corners in one 9^3 block: values and central
  differences (each a separate trilinear read) are exact at brick borders
  with no neighbour lookups.
* A brick whose 9^3 values are all equal is **not stored**: it points at a
  *constant slot*, one 9^3 block per distinct constant (the background, a
  tile value).  So empty space costs an index entry, not voxels, and the
  kernels never branch between "stored" and "constant".
* **Cells** are 16^3 bricks (128^3 voxels, an OpenVDB lower internal node).
  The top table has one entry per cell: a *block* of 4096 brick entries, or,
  when every brick of the cell is the same constant, that constant's slot
  directly (a *uniform cell*, which empty space skipping jumps in one step).

Coordinates: the brick grid starts ``lead`` voxels before the box's first
voxel (``lead`` < 128 per axis), so that cells and bricks line up with the
file's nodes.  Box voxel ``i`` (box-relative, as in :class:`~volume.Volume`)
is grid voxel ``i + lead``; its brick is ``(i + lead) >> 3``, its cell
``(i + lead) >> 7``.  Reads clamp to the box exactly as the dense layout
does; so that the apron never needs that clamp, stored voxels that lie
outside the box hold the value of the nearest box voxel.

Memory grows with the stored bricks (9^3 / 8^3 = 1.42 values per stored
voxel) plus 4 bytes per cell and 16 KiB per non-uniform cell: a 4096^3 box
has a top table of 32^3 entries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import as_strided

from ..errors import VolumeError
from .volume import BoxGeometry, Volume, check_geometry, check_value_range, new_token, normalize_values

#: Brick edge in voxels (an OpenVDB leaf).
BRICK = 8
#: Stored brick edge: the brick and its one-voxel apron on the + sides.
STORED = BRICK + 1
#: Bricks per cell edge (an OpenVDB lower internal node: 16^3 leaves).
CELL_BRICKS = 16
#: Cell edge in voxels.
CELL = BRICK * CELL_BRICKS
#: Values per stored brick.
STORED_VOXELS = STORED**3
#: Largest box edge: the kernels hold index coordinates in float32, exact for integers up to 2^24.
MAX_EDGE = 1 << 24
#: Largest box a sparse volume may be densified into for the dense layout or a test.
DENSIFY_LIMIT = 1 << 28

_CORNERS = tuple(d for d in np.ndindex(2, 2, 2) if any(d))  # the 7 neighbours an apron reaches


def _grid_dims(shape_xyz, lead) -> tuple[np.ndarray, np.ndarray]:
    """Bricks and cells along x, y, z covering ``lead + box``."""
    span = np.asarray(shape_xyz, dtype=np.int64) + np.asarray(lead, dtype=np.int64)
    return -(-span // BRICK), -(-span // CELL)


@dataclass
class SparseVolume(BoxGeometry):
    """A scalar volume stored as an atlas of non-constant bricks and a two-level index.

    Built by :func:`from_dense`, by :class:`Assembler` (the OpenVDB reader), or
    directly.  Treated as immutable once built.

    Parameters
    ----------
    atlas : numpy.ndarray
        ``(N, 9, 9, 9)`` stored bricks indexed ``[slot, x, y, z]``, in the data's own dtype.
    coords : numpy.ndarray
        ``(N, 3)`` int32 brick coordinates ``(bx, by, bz)`` of each stored brick in the brick grid.
    constants : numpy.ndarray
        ``(K,)`` the values of the constant slots; slot ``N + k`` holds ``constants[k]``.
    top : numpy.ndarray
        ``(cz, cy, cx)`` int32 per cell: a block number ``>= 0``, or ``-(slot + 1)`` for a uniform cell.
    blocks : numpy.ndarray
        ``(B, 16, 16, 16)`` int32 slots of each brick of a non-uniform cell, ``[block, z, y, x]``.
    shape : tuple of int
        Box size ``(nx, ny, nz)`` in voxels.
    lead : tuple of int
        ``(x, y, z)`` voxels from the brick grid's origin to the box's first voxel, each below 128.
    spacing, origin, name, value_range, info
        As for :class:`~volume.Volume`; ``value_range`` defaults to the finite min/max of the box.
    nonfinite_count : int, optional
        NaN/Inf voxels in the box; counted when not given.
    """

    atlas: np.ndarray
    coords: np.ndarray
    constants: np.ndarray
    top: np.ndarray
    blocks: np.ndarray
    shape: tuple[int, int, int]
    lead: tuple[int, int, int] = (0, 0, 0)
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "volume"
    value_range: tuple[float, float] | None = None
    info: dict = field(default_factory=dict)
    nonfinite_count: int | None = None

    #: Only non-constant bricks are in memory.
    layout = "sparse"

    def __post_init__(self) -> None:
        self.spacing, self.origin = check_geometry(self.name, self.spacing, self.origin)  # type: ignore[assignment]
        shape = tuple(int(n) for n in self.shape)
        lead = tuple(int(v) for v in self.lead)
        if len(shape) != 3 or min(shape) < 1 or max(shape) > MAX_EDGE:
            raise VolumeError(f"volume '{self.name}': box {self.shape} must have three edges of 1 to {MAX_EDGE}")
        if len(lead) != 3 or not all(0 <= v < CELL for v in lead):
            raise VolumeError(f"volume '{self.name}': lead {self.lead} must be three integers in 0..{CELL - 1}")
        self.shape, self.lead = shape, lead  # type: ignore[assignment]
        atlas = np.asarray(self.atlas)
        if atlas.ndim != 4 or atlas.shape[1:] != (STORED,) * 3:
            raise VolumeError(f"volume '{self.name}': atlas must have shape (N, 9, 9, 9); got {atlas.shape}")
        if not np.issubdtype(atlas.dtype, np.number) or np.iscomplexobj(atlas):
            raise VolumeError(f"volume '{self.name}' has non-numeric or complex dtype {atlas.dtype}")
        constants = np.asarray(self.constants, dtype=atlas.dtype).reshape(-1)
        coords = np.asarray(self.coords, dtype=np.int32).reshape(-1, 3)
        top = np.asarray(self.top, dtype=np.int32)
        blocks = np.asarray(self.blocks, dtype=np.int32).reshape(-1, CELL_BRICKS, CELL_BRICKS, CELL_BRICKS)
        bricks_xyz, cells_xyz = _grid_dims(shape, lead)
        slots = len(atlas) + len(constants)
        if len(coords) != len(atlas):
            raise VolumeError(f"volume '{self.name}': {len(coords)} brick coordinates for {len(atlas)} bricks")
        if top.shape != tuple(int(c) for c in cells_xyz[::-1]):
            raise VolumeError(f"volume '{self.name}': top table {top.shape} does not match cells "
                              f"{tuple(int(c) for c in cells_xyz[::-1])}")
        if slots == 0:
            raise VolumeError(f"volume '{self.name}' has no bricks and no constants")
        if top.size and (top.max() >= len(blocks) or top.min() < -slots):
            raise VolumeError(f"volume '{self.name}': top table points outside its blocks or slots")
        if blocks.size and (blocks.min() < 0 or blocks.max() >= slots):
            raise VolumeError(f"volume '{self.name}': a block points outside the {slots} slots")
        if len(coords) and ((coords < 0).any() or (coords >= bricks_xyz).any()):
            raise VolumeError(f"volume '{self.name}': a brick lies outside the brick grid {tuple(bricks_xyz)}")
        self.atlas, self.constants, self.coords, self.top, self.blocks = atlas, constants, coords, top, blocks
        if self.value_range is None:
            self.value_range = _finite_range(atlas, constants)
        else:
            self.value_range = check_value_range(self.name, self.value_range)
        if self.nonfinite_count is None:
            self.nonfinite_count = self._count_nonfinite()
        self._token = new_token()

    # ---------------------------------------------------------------- geometry
    @property
    def shape_xyz(self) -> tuple[int, int, int]:
        """Number of voxels of the box along x, y and z."""
        return self.shape

    @property
    def bricks_xyz(self) -> tuple[int, int, int]:
        """Bricks of the brick grid along x, y, z (the grid covers ``lead`` plus the box)."""
        return tuple(int(b) for b in _grid_dims(self.shape, self.lead)[0])  # type: ignore[return-value]

    @property
    def cells_xyz(self) -> tuple[int, int, int]:
        """Cells of the top table along x, y, z."""
        return tuple(int(c) for c in _grid_dims(self.shape, self.lead)[1])  # type: ignore[return-value]

    @property
    def stored_bricks(self) -> int:
        """Bricks in the atlas (constant slots not counted)."""
        return len(self.atlas)

    @property
    def box_bricks(self) -> int:
        """Bricks that overlap the box, stored or not."""
        span = [(lead + n - 1) // BRICK - lead // BRICK + 1 for lead, n in zip(self.lead, self.shape)]
        return span[0] * span[1] * span[2]

    @property
    def occupancy(self) -> float:
        """Fraction of the box's bricks that are stored."""
        return self.stored_bricks / self.box_bricks

    @property
    def nbytes(self) -> int:
        """Host memory of the atlas, the constants and the index."""
        return int(self.atlas.nbytes + self.constants.nbytes + self.coords.nbytes + self.top.nbytes
                   + self.blocks.nbytes)

    @property
    def dtype(self) -> np.dtype:
        """The data's own dtype."""
        return self.atlas.dtype

    def content_key(self) -> tuple:
        """Identity of the content for device caches (volumes are treated as immutable)."""
        return ("sparse", self._token, self.atlas.shape, str(self.atlas.dtype), self.shape, self.lead,
                tuple(self.value_range), self.spacing, self.origin)

    # ---------------------------------------------------------------- slots
    def slot_bricks(self) -> np.ndarray:
        """Every slot as a 9^3 block in the data's dtype: the atlas, then one block per constant.

        What the device holds: the kernels read a constant brick exactly like a stored one.
        """
        constant = np.broadcast_to(self.constants[:, None, None, None], (len(self.constants),) + (STORED,) * 3)
        return np.concatenate([self.atlas, constant], axis=0)

    def normalized_slots(self) -> np.ndarray:
        """:meth:`slot_bricks` mapped to ``0..1`` float32 (NaN kept), exactly as :meth:`Volume.normalized`."""
        n = len(self.atlas)
        out = np.empty((n + len(self.constants),) + (STORED,) * 3, dtype=np.float32)
        normalize_values(self.atlas, self.value_range, True, out=out[:n])
        out[n:] = normalize_values(self.constants, self.value_range, True)[:, None, None, None]
        return out

    def raw_extremes(self) -> tuple[float, float]:
        """Smallest and largest stored value (NaN-propagating, like ``ndarray.min``) over slots."""
        parts = [p for p in (self.atlas, self.constants) if p.size]
        return min(float(p.min()) for p in parts), max(float(p.max()) for p in parts)

    def device_index(self) -> np.ndarray:
        """The index as one int32 array: the top table (x fastest), then the blocks."""
        return np.ascontiguousarray(np.concatenate([self.top.reshape(-1), self.blocks.reshape(-1)]), dtype=np.int32)

    def block_cells(self) -> np.ndarray:
        """``(B, 3)`` cell coordinates ``(cx, cy, cz)`` of each block."""
        cz, cy, cx = np.nonzero(self.top >= 0)
        order = np.argsort(self.top[cz, cy, cx])
        return np.stack([cx[order], cy[order], cz[order]], axis=1)

    def slot_voxels(self, owned_x_pairs: bool = False) -> np.ndarray:
        """``(N + K,)`` int64: how many voxels of the box each slot stands for.

        With ``owned_x_pairs``: how many pairs of x-neighbours ``(x, x + 1)``, both in the box,
        have their first voxel in a brick of that slot (EVIC's row pairs).
        """
        counts = np.zeros(len(self.atlas) + len(self.constants), dtype=np.int64)
        local = np.arange(CELL_BRICKS, dtype=np.int64)
        cells = self.block_cells()
        for first, chunk in _chunks(len(cells), 256):
            part = cells[first:first + chunk].astype(np.int64)
            ext = [self._brick_extent(part[:, a, None] * CELL_BRICKS + local[None, :], a, owned_x_pairs and a == 0)
                   for a in range(3)]
            per = ext[2][:, :, None, None] * ext[1][:, None, :, None] * ext[0][:, None, None, :]
            counts += np.bincount(self.blocks[first:first + chunk].reshape(-1), weights=per.reshape(-1),
                                  minlength=len(counts)).astype(np.int64)
        uz, uy, ux = np.nonzero(self.top < 0)
        if len(ux):
            ext = [self._cell_extent(c, a, owned_x_pairs and a == 0) for a, c in enumerate((ux, uy, uz))]
            np.add.at(counts, -self.top[uz, uy, ux].astype(np.int64) - 1, ext[0] * ext[1] * ext[2])
        return counts

    def _brick_extent(self, bricks: np.ndarray, axis: int, pairs: bool = False) -> np.ndarray:
        """Box voxels of each brick along one axis (0 outside the box); ``pairs``: those with a next one."""
        return self._extent(bricks * BRICK - self.lead[axis], BRICK, axis, pairs)

    def _cell_extent(self, cells: np.ndarray, axis: int, pairs: bool = False) -> np.ndarray:
        return self._extent(cells.astype(np.int64) * CELL - self.lead[axis], CELL, axis, pairs)

    def _extent(self, start: np.ndarray, size: int, axis: int, pairs: bool) -> np.ndarray:
        end = self.shape[axis] - (1 if pairs else 0)  # a pair needs its second voxel in the box too
        return np.clip(np.minimum(start + size, end) - np.maximum(start, 0), 0, size)

    def interior_mask(self) -> np.ndarray:
        """``(N, 8, 8, 8)`` bool ``[slot, x, y, z]``: which voxels of each stored brick's own 8^3 lie in the box."""
        masks = []
        for a in range(3):
            start = self.coords[:, a].astype(np.int64) * BRICK - self.lead[a]
            pos = start[:, None] + np.arange(BRICK)[None, :]
            masks.append((pos >= 0) & (pos < self.shape[a]))
        return masks[0][:, :, None, None] & masks[1][:, None, :, None] & masks[2][:, None, None, :]

    def _count_nonfinite(self) -> int:
        if not np.issubdtype(self.atlas.dtype, np.floating):
            return 0
        if all(part.size == 0 or (np.isfinite(part.min()) and np.isfinite(part.max()))
               for part in (self.atlas, self.constants)):
            return 0
        bad_const = ~np.isfinite(self.constants)
        inside = self.interior_mask()
        count = int(np.count_nonzero(~np.isfinite(self.atlas[:, :BRICK, :BRICK, :BRICK]) & inside))
        if bad_const.any():
            count += int(self.slot_voxels()[len(self.atlas):][bad_const].sum())
        return count

    def visible_box(self, visible: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """The box the visible slots fill, in box index coordinates: where empty space skipping rays start and end.

        Parameters
        ----------
        visible : numpy.ndarray
            One flag per slot (stored bricks, then constants; see :func:`~.bricks.visible_bricks`).

        Returns
        -------
        tuple or None
            ``(lo_xyz, hi_xyz)``: the smallest box of brick faces holding every brick of a visible slot,
            the stored ones and those of a visible constant (in a block, or a whole uniform cell), within
            the volume's box ``[-1/2, n - 1/2]``; ``None`` when none is visible.  A sample reads the slot
            of the brick of ``floor(p)``, ``p`` clamped into ``[0, n - 1]`` (``kernels/sparse.h``), so a
            brick starting at or before the box's first voxel reaches the box's face at ``-1/2``.  Every
            sample outside the box lies in an invisible brick or cell, so cutting rays to it changes no
            image (``clip_packet`` in ``kernels/lanes.h``).
        """
        flags = np.asarray(visible).astype(bool)
        stored = len(self.atlas)
        regions = []  # (brick-grid voxel of each region's first corner, region edge), xyz
        if flags[:stored].any():
            regions.append((self.coords[flags[:stored]].astype(np.int64) * BRICK, BRICK))
        if flags[stored:].any():  # a visible constant: the cells and bricks that hold it
            top = self.top.astype(np.int64)
            uniform = top < 0
            cz, cy, cx = np.nonzero(uniform & flags[np.where(uniform, -top - 1, 0)])
            regions.append((np.stack([cx, cy, cz], axis=1) * CELL, CELL))
            if len(self.blocks):
                block, z, y, x = np.nonzero((self.blocks >= stored) & flags[self.blocks])
                regions.append(((self.block_cells()[block].astype(np.int64) * CELL_BRICKS
                                 + np.stack([x, y, z], axis=1)) * BRICK, BRICK))
        lead, shape = np.asarray(self.lead, dtype=np.int64), np.asarray(self.shape, dtype=np.int64)
        lo, hi = np.full(3, np.iinfo(np.int64).max), np.full(3, np.iinfo(np.int64).min)
        for corner, size in regions:
            start = corner - lead  # box index coordinates
            start = start[((start < shape) & (start + size > 0)).all(axis=1)]  # regions that overlap the box
            if len(start):
                lo, hi = np.minimum(lo, start.min(axis=0)), np.maximum(hi, start.max(axis=0) + size)
        if (lo > hi).any():
            return None
        return (tuple(-0.5 if v <= 0 else float(v) for v in lo),
                tuple(min(float(v), float(n) - 0.5) for v, n in zip(hi, self.shape)))

    # ---------------------------------------------------------------- lookups
    def slots_at(self, ix: np.ndarray, iy: np.ndarray, iz: np.ndarray) -> np.ndarray:
        """Slot of the brick holding each box voxel ``(ix, iy, iz)`` (integer arrays, inside the box)."""
        gx, gy, gz = (np.asarray(i, dtype=np.int64) + lead for i, lead in zip((ix, iy, iz), self.lead))
        entry = self.top[gz >> 7, gy >> 7, gx >> 7].astype(np.int64)
        uniform = entry < 0
        block = np.where(uniform, 0, entry)
        local = ((gz >> 3) & 15, (gy >> 3) & 15, (gx >> 3) & 15)
        if len(self.blocks):
            slot = self.blocks[block, local[0], local[1], local[2]].astype(np.int64)
        else:
            slot = np.zeros_like(entry)
        return np.where(uniform, -entry - 1, slot)

    def values_at(self, ix, iy, iz) -> np.ndarray:
        """Voxel values at box voxels ``(ix, iy, iz)`` (integer arrays), in the data's dtype."""
        gx, gy, gz = (np.asarray(i, dtype=np.int64) + lead for i, lead in zip((ix, iy, iz), self.lead))
        slot = self.slots_at(ix, iy, iz)
        stored = slot < len(self.atlas)
        out = np.empty(slot.shape, dtype=self.atlas.dtype)
        s = slot[stored]
        out[stored] = self.atlas[s, gx[stored] & 7, gy[stored] & 7, gz[stored] & 7]
        out[~stored] = self.constants[slot[~stored] - len(self.atlas)]
        return out

    # ---------------------------------------------------------------- conversions
    def to_dense(self, limit: int = DENSIFY_LIMIT) -> Volume:
        """The box as a dense :class:`~volume.Volume` (same value range), for boxes up to ``limit`` voxels.

        Raises
        ------
        VolumeError
            When the box holds more than ``limit`` voxels.
        """
        if self.voxel_count > limit:
            raise VolumeError(f"volume '{self.name}': its box of {self.voxel_count} voxels "
                              f"({'x'.join(map(str, self.shape))}) is too large to make dense (limit {limit})")
        bx, by, bz = self.bricks_xyz
        padded = np.empty((bz * BRICK, by * BRICK, bx * BRICK), dtype=self.atlas.dtype)
        slots = self.brick_slots()
        values = np.concatenate([self.atlas[:, 0, 0, 0], self.constants])  # any value: stored ones are overwritten
        view = padded.reshape(bz, BRICK, by, BRICK, bx, BRICK).transpose(0, 2, 4, 1, 3, 5)
        view[...] = values[slots][..., None, None, None]
        if len(self.atlas):
            cx, cy, cz = self.coords.T
            view[cz, cy, cx] = self.atlas[:, :BRICK, :BRICK, :BRICK].transpose(0, 3, 2, 1)
        lx, ly, lz = self.lead
        nx, ny, nz = self.shape
        data = np.ascontiguousarray(padded[lz:lz + nz, ly:ly + ny, lx:lx + nx])
        info = {**self.info, "densified_from": "sparse"}
        return Volume(data, spacing=self.spacing, origin=self.origin, name=self.name, value_range=self.value_range,
                      info=info)

    def brick_slots(self) -> np.ndarray:
        """``(bz, by, bx)`` slot of every brick of the grid (small volumes: one int per brick)."""
        bx, by, bz = self.bricks_xyz
        cx, cy, cz = self.cells_xyz
        grid = np.empty((cz, cy, cx) + (CELL_BRICKS,) * 3, dtype=np.int32)
        uniform = self.top < 0
        grid[uniform] = (-self.top[uniform] - 1)[:, None, None, None]
        grid[~uniform] = self.blocks[self.top[~uniform]]
        full = grid.transpose(0, 3, 1, 4, 2, 5).reshape(cz * CELL_BRICKS, cy * CELL_BRICKS, cx * CELL_BRICKS)
        return full[:bz, :by, :bx]

    def summary(self) -> dict:
        """JSON-ready description used by the render script and the results table."""
        nx, ny, nz = self.shape
        return {
            "name": self.name,
            "shape": [nz, ny, nx],
            "shape_order": "zyx",
            "layout": "sparse",
            "stored_bricks": self.stored_bricks,
            "box_bricks": self.box_bricks,
            "occupancy": self.occupancy,
            "constant_slots": len(self.constants),
            "uniform_cells": int(np.count_nonzero(self.top < 0)),
            "cells": int(self.top.size),
            "sparse_bytes": self.nbytes,
            "spacing": list(self.spacing),
            "origin": list(self.origin),
            "dtype": str(self.atlas.dtype),
            "value_range": list(self.value_range),  # type: ignore[arg-type]
            "nonfinite_voxels": self.nonfinite_count,
            "info": self.info,
        }


def _chunks(total: int, size: int):
    for start in range(0, total, size):
        yield start, min(size, total - start)


def _finite_range(atlas: np.ndarray, constants: np.ndarray) -> tuple[float, float]:
    """Finite min and max over stored values and constants; ``(0, 0)`` when none is finite."""
    lo, hi = math.inf, -math.inf
    for part in (atlas, constants):
        if part.size == 0:
            continue
        low, high = float(part.min()), float(part.max())  # NaN or Inf show up here: then look closer
        if not (math.isfinite(low) and math.isfinite(high)):
            finite = part[np.isfinite(part)]
            if finite.size == 0:
                continue
            low, high = float(finite.min()), float(finite.max())
        lo, hi = min(lo, low), max(hi, high)
    return (lo, hi) if lo <= hi else (0.0, 0.0)


# ------------------------------------------------------------------------------------ building
class Assembler:
    """Collects cells one at a time and assembles a :class:`SparseVolume`.

    Every cell of the grid must be given, either as :meth:`add_uniform` (all of
    its box voxels have one value, and so has its apron) or as :meth:`add_cell`
    with its 129^3 values.  The OpenVDB reader feeds it cell by cell, so
    memory holds one cell's values plus the stored bricks.

    Parameters
    ----------
    shape_xyz : tuple of int
        Box size in voxels.
    lead : tuple of int
        Voxels from the grid origin to the box's first voxel (each below 128).
    dtype : numpy.dtype
        The data's dtype.
    """

    def __init__(self, shape_xyz, lead, dtype) -> None:
        self.shape = tuple(int(n) for n in shape_xyz)
        self.lead = tuple(int(v) for v in lead)
        self.dtype = np.dtype(dtype)
        self.bricks, self.cells = _grid_dims(self.shape, self.lead)
        self._top = np.zeros(tuple(int(c) for c in self.cells[::-1]), dtype=np.int64)
        self._given = np.zeros(self._top.shape, dtype=bool)
        self._atlas: list[np.ndarray] = []
        self._coords: list[np.ndarray] = []
        self._blocks: list[np.ndarray] = []
        self._constants: dict[bytes, int] = {}
        self._values: list = []
        self.stored = 0

    # Entries while assembling: stored bricks >= 0 (final slot), constants -(k + 1), outside the box OUTSIDE.
    OUTSIDE = np.iinfo(np.int64).min

    def constant_ids(self, values: np.ndarray) -> np.ndarray:
        """Constant numbers ``k`` of ``values`` (registering new ones); all NaNs share one."""
        values = np.asarray(values, dtype=self.dtype).reshape(-1)
        unique, inverse = np.unique(values, return_inverse=True)
        ids = np.empty(len(unique), dtype=np.int64)
        floating = np.issubdtype(self.dtype, np.floating)
        for i, value in enumerate(unique):
            key = b"nan" if floating and np.isnan(value) else value.tobytes()
            k = self._constants.get(key)
            if k is None:
                k = self._constants[key] = len(self._values)
                self._values.append(value)
            ids[i] = k
        return ids[inverse.reshape(-1)]

    def inside_bricks(self, cell) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per axis (x, y, z), which of the cell's 16 bricks overlap the box."""
        out = []
        for a in range(3):
            start = (np.int64(cell[a]) * CELL_BRICKS + np.arange(CELL_BRICKS)) * BRICK - self.lead[a]
            out.append((start + BRICK > 0) & (start < self.shape[a]))
        return tuple(out)  # type: ignore[return-value]

    def add_uniform(self, cell, value) -> None:
        """Cell ``(cx, cy, cz)``: every box voxel it covers, and its apron, has ``value``."""
        (k,) = self.constant_ids(np.asarray([value]))
        self._set(cell, -(k + 1))

    def _set(self, cell, entry: int) -> None:
        cx, cy, cz = (int(c) for c in cell)
        if self._given[cz, cy, cx]:
            raise VolumeError(f"cell {cell} given twice")
        self._given[cz, cy, cx] = True
        self._top[cz, cy, cx] = entry

    def add_cell(self, cell, region: np.ndarray, leaves: np.ndarray | None = None) -> None:
        """Cell ``(cx, cy, cz)`` from its values.

        Parameters
        ----------
        region : numpy.ndarray
            ``(129, 129, 129)`` values ``[x, y, z]`` of grid voxels ``cell * 128 + 0 .. 128``: the
            cell and its + apron, with voxels outside the box holding the nearest box voxel's
            value (:func:`replicate_outside` does that).  Any strides; C order (z fastest, as
            OpenVDB's ``copyToArray`` fills it) is the fast one.
        leaves : numpy.ndarray, optional
            ``(17, 17, 17)`` bool ``[x, y, z]``: the bricks (this cell's 16^3 and the first of the
            next cells) whose values may vary.  Any other brick is constant over its 8^3, so it
            is stored only if an apron neighbour differs from it.  ``None``: test every brick.
        """
        region = np.asarray(region, dtype=self.dtype)  # any strides: the bricks are read through a view
        if region.shape != (CELL + 1,) * 3:
            raise VolumeError(f"cell {cell}: region must be 129^3; got {region.shape}")
        first = region[::BRICK, ::BRICK, ::BRICK]  # (17, 17, 17): each brick's first voxel
        candidates = self.candidates(cell, first, leaves)
        n = CELL_BRICKS
        sx, sy, sz = region.strides
        view = as_strided(region, (n, n, n, STORED, STORED, STORED),
                          (BRICK * sx, BRICK * sy, BRICK * sz, sx, sy, sz), writeable=False)
        self.add_bricks(cell, first[:n, :n, :n], candidates, view[candidates])

    def candidates(self, cell, first: np.ndarray, leaves: np.ndarray | None) -> np.ndarray:
        """``(16, 16, 16)`` bool: the cell's bricks that must be tested (and stored unless constant).

        ``first``: ``(17, 17, 17)`` first voxel of each brick and of the next cells' first bricks;
        ``leaves`` as for :meth:`add_cell`.  A brick outside the box is never a candidate.
        """
        ix, iy, iz = self.inside_bricks(cell)
        inside = ix[:, None, None] & iy[None, :, None] & iz[None, None, :]
        if leaves is None:
            return inside
        n = CELL_BRICKS
        candidates = leaves[:n, :n, :n].copy()
        base = first[:n, :n, :n]
        for dx, dy, dz in _CORNERS:
            candidates |= leaves[dx:dx + n, dy:dy + n, dz:dz + n]
            candidates |= first[dx:dx + n, dy:dy + n, dz:dz + n] != base  # NaN != NaN: tested
        return candidates & inside

    def add_bricks(self, cell, first: np.ndarray, candidates: np.ndarray, chosen: np.ndarray) -> None:
        """Cell ``(cx, cy, cz)`` from the 9^3 values of its candidate bricks.

        Parameters
        ----------
        first : numpy.ndarray
            ``(16, 16, 16)`` ``[x, y, z]`` first voxel of each brick: the value of every brick
            inside the box that is not a candidate (it is constant over its 9^3).
        candidates : numpy.ndarray
            ``(16, 16, 16)`` bool, from :meth:`candidates`.
        chosen : numpy.ndarray
            ``(M, 9, 9, 9)`` ``[x, y, z]`` values of the candidates, in ``numpy.nonzero`` order.
        """
        n = CELL_BRICKS
        ix, iy, iz = self.inside_bricks(cell)
        inside = ix[:, None, None] & iy[None, :, None] & iz[None, None, :]
        chosen = np.asarray(chosen, dtype=self.dtype)
        flat = chosen.reshape(len(chosen), STORED_VOXELS)
        lo, hi = flat.min(axis=1), flat.max(axis=1)  # NaN propagates: a brick with NaN is never constant
        constant = lo == hi
        entries = np.full((n, n, n), self.OUTSIDE, dtype=np.int64)  # [x, y, z] until stored
        plain = inside & ~candidates
        const_values = np.concatenate([np.asarray(first, dtype=self.dtype)[plain], lo[constant]])
        ids = -(self.constant_ids(const_values) + 1) if len(const_values) else np.zeros(0, np.int64)
        entries[plain] = ids[: np.count_nonzero(plain)]
        cand_entries = np.empty(len(chosen), dtype=np.int64)
        cand_entries[constant] = ids[np.count_nonzero(plain):]
        keep = ~constant
        stored = int(np.count_nonzero(keep))
        cand_entries[keep] = np.arange(self.stored, self.stored + stored)
        entries[candidates] = cand_entries
        if stored:
            self._atlas.append(chosen[keep] if stored < len(chosen) else chosen)
            bx, by, bz = np.nonzero(candidates)
            base_brick = np.asarray(cell, dtype=np.int64) * CELL_BRICKS
            self._coords.append(np.stack([bx[keep], by[keep], bz[keep]], axis=1) + base_brick)
            self.stored += stored
        inside_entries = entries[inside]
        if stored == 0 and inside_entries.size and (inside_entries == inside_entries[0]).all():
            self._set(cell, int(inside_entries[0]))  # uniform cell: its constant, no block
            return
        self._set(cell, len(self._blocks))
        # Bricks outside the box are never read (reads clamp to the box): any valid entry does.
        entries[entries == self.OUTSIDE] = inside_entries[0] if inside_entries.size else 0
        self._blocks.append(entries.transpose(2, 1, 0))  # blocks are [z, y, x], as the kernels index them

    def build(self, **fields) -> SparseVolume:
        """The :class:`SparseVolume`; ``fields`` go to its constructor (spacing, origin, name, info...)."""
        missing = int(np.count_nonzero(~self._given))
        if missing:
            raise VolumeError(f"{missing} cell(s) of the grid were never given")
        stored = self.stored
        constants = np.asarray(self._values, dtype=self.dtype)
        if stored + len(constants) == 0:
            raise VolumeError("nothing was given: no bricks and no constants")

        def final(entries: np.ndarray) -> np.ndarray:  # constants -(k + 1) -> slot stored + k
            return np.where(entries < 0, stored - entries - 1, entries)

        top = self._top.copy()
        uniform = top < 0
        top[uniform] = -(final(top[uniform]) + 1)
        blocks = (np.stack([final(b) for b in self._blocks]) if self._blocks
                  else np.zeros((0,) + (CELL_BRICKS,) * 3, np.int64))
        atlas = (np.concatenate(self._atlas) if self._atlas
                 else np.zeros((0,) + (STORED,) * 3, dtype=self.dtype))
        coords = np.concatenate(self._coords) if self._coords else np.zeros((0, 3), np.int64)
        self._atlas, self._blocks = [], []
        return SparseVolume(atlas=atlas, coords=coords, constants=constants, top=top.astype(np.int32),
                            blocks=blocks.astype(np.int32), shape=self.shape, lead=self.lead, **fields)


def replicate_outside(region: np.ndarray, start_xyz, shape_xyz) -> np.ndarray:
    """Give the voxels of a ``region`` (``[x, y, z]``) outside the box the nearest box voxel's value.

    ``start_xyz`` is the box index of ``region[0, 0, 0]`` on each axis (``cell * 128 - lead`` for a
    cell, ``brick * 8 - lead`` for a brick).  In place; returns ``region``.  Only regions on the
    box's faces have such voxels.
    """
    for axis in range(3):
        start, size = int(start_xyz[axis]), region.shape[axis]
        first = max(0, -start)
        last = min(size - 1, int(shape_xyz[axis]) - 1 - start)
        index = [slice(None)] * 3
        if first > 0:
            index[axis] = slice(first, first + 1)
            edge = region[tuple(index)].copy()
            index[axis] = slice(0, first)
            region[tuple(index)] = edge
        if last < size - 1:
            index[axis] = slice(last, last + 1)
            edge = region[tuple(index)].copy()
            index[axis] = slice(last + 1, size)
            region[tuple(index)] = edge
    return region


def from_dense(volume: Volume) -> SparseVolume:
    """Brick a dense volume: constant bricks become constant slots (same values, same value range).

    The brick grid starts at the box's first voxel (``lead`` 0).  Cost: one pass over the voxels
    for the brick ranges, then a copy of the bricks that are stored.
    """
    data = volume.data
    nz, ny, nx = data.shape
    assembler = Assembler(volume.shape_xyz, (0, 0, 0), data.dtype)
    lo, hi = one_sided_ranges(data)
    varying = ~(lo == hi)  # (bz, by, bx); NaN bricks vary
    last = np.array([nx - 1, ny - 1, nz - 1])
    cells = [int(c) for c in assembler.cells]
    for cz in range(cells[2]):
        for cy in range(cells[1]):
            for cx in range(cells[0]):
                own = tuple(slice(c * CELL_BRICKS, (c + 1) * CELL_BRICKS) for c in (cz, cy, cx))
                values = lo[own].reshape(-1)
                # A brick's one-sided range covers its + apron, so constant bricks that all share one
                # value make a uniform cell, the apron into the next cells included.
                if not varying[own].any() and (values == values[0]).all():
                    assembler.add_uniform((cx, cy, cz), values[0])
                else:
                    _dense_cell(assembler, data, (cx, cy, cz), varying, last)
    info = {**volume.info, "bricked_from": "dense"}
    return assembler.build(spacing=volume.spacing, origin=volume.origin, name=volume.name,
                           value_range=volume.value_range, info=info, nonfinite_count=volume.nonfinite_count)


def _dense_cell(assembler: Assembler, data: np.ndarray, cell, varying: np.ndarray, last: np.ndarray) -> None:
    """One cell of a dense array: its 129^3 values (clamped to the box) and which bricks vary."""
    idx = [np.minimum(c * CELL + np.arange(CELL + 1), last[a]) for a, c in enumerate(cell)]
    region = data[np.ix_(idx[2], idx[1], idx[0])].transpose(2, 1, 0)  # [x, y, z] view
    apron = varying[tuple(slice(c * CELL_BRICKS, (c + 1) * CELL_BRICKS + 1) for c in cell[::-1])]
    leaves = np.zeros((CELL_BRICKS + 1,) * 3, dtype=bool)
    part = apron.transpose(2, 1, 0)
    leaves[:part.shape[0], :part.shape[1], :part.shape[2]] = part
    assembler.add_cell(cell, region, leaves)


def one_sided_ranges(data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max over each brick's 9^3 stored values (own 8^3 and + apron, clamped to the box).

    Brick grid from voxel 0; ``(bz, by, bx)`` arrays in the data's dtype; NaN propagates (a brick
    with a NaN has NaN bounds and is never constant).
    """
    lo, hi = data, data
    for axis in range(3):
        lo = _one_sided(lo, axis, np.minimum)
        hi = _one_sided(hi, axis, np.maximum)
    return lo, hi


def _one_sided(values: np.ndarray, axis: int, reduce) -> np.ndarray:
    """``reduce`` over voxels ``8b .. 8b + 8`` (clamped) of each brick ``b`` along ``axis``."""
    n = values.shape[axis]
    nb = -(-n // BRICK)
    if nb * BRICK != n:  # repeat the last voxel: the reduction is unchanged, the bricks are whole
        pad = [(0, 0)] * values.ndim
        pad[axis] = (0, nb * BRICK - n)
        values = np.pad(values, pad, mode="edge")
    shape = values.shape[:axis] + (nb, BRICK) + values.shape[axis + 1:]
    segment = reduce.reduce(values.reshape(shape), axis=axis + 1)
    after = values.take(np.minimum(np.arange(nb) * BRICK + BRICK, n - 1), axis=axis)
    return reduce(segment, after)


def constant_fraction(volume: Volume) -> float:
    """Fraction of a dense volume's bricks that the sparse layout would not store (cheap: no copy)."""
    lo, hi = one_sided_ranges(volume.data)
    return float(np.count_nonzero(lo == hi) / lo.size)
