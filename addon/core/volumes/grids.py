"""Several grids of one volume (density, colour, flame, temperature...), sampled at the same positions.

The material model reads every grid its material names at each sample.  A :class:`GridStack` holds
them as they were read, each a :class:`~.volume.Volume` (dense) or :class:`~.sparse.SparseVolume`
(bricks) on one lattice (the grids of one VDB file share its transform), and turns them into what
the device holds, :class:`Channels`, in either layout:

* **dense**: the union of the grids' boxes, one float32 plane per channel, ``(C, nz, ny, nx)``;
* **sparse**: the atlas of every 8^3 brick that varies in *any* grid, 9^3 values per channel, with
  one two-level index shared by all channels (the sparse layout of :mod:`.sparse`: a brick constant
  in every grid points at a constant slot, one per distinct tuple of values), so one lookup finds a
  sample's slot for every grid.  The box is never made dense.

A vector grid (a colour) is three channels, ``name.x``, ``name.y``, ``name.z``.  Values are the grids'
own (a density, a temperature), not mapped to 0..1: the material's expressions read them as they are.
Outside a grid's own box the grid reads 0, its background, and the union box has one voxel of it on
every side: a trilinear read near the data's edge then falls to 0 over the last voxel, as Cycles'
reads of a grid do (the transfer-function model's box clamps to its edge voxels instead).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import VolumeError
from .sparse import BRICK, CELL, CELL_BRICKS, DENSIFY_LIMIT, STORED, SparseVolume
from .volume import BoxGeometry, Volume, new_token

#: Bricks gathered per chunk when building the multi-channel atlas (about 3 million values per channel).
_CHUNK_BRICKS = 4096
#: Voxels of background around the union of the grids' boxes (see the module docstring).
BORDER = 1


def map_voxels(volume, fn, key) -> tuple:
    """``fn`` applied to each voxel of ``volume`` (dense or sparse): one volume per channel of its result
    (``fn(values)`` has the values' shape, or that shape plus 3).

    A sparse grid's stored bricks and constant slots are mapped; outside them it reads 0, so ``fn(0)``
    must be 0 there (the callers' functions are).  Made once per (grid, ``key``), ``key`` naming
    ``fn``: the same result for the same grid keeps the device's caches warm across renders.
    """
    memo_key = (volume.content_key(), key)
    found = _MAPPED.get(memo_key)
    if found is not None:
        return found
    if len(_MAPPED) > 64:
        _MAPPED.clear()
    if volume.layout == "sparse":
        from dataclasses import replace

        atlas, constants = np.asarray(fn(volume.atlas)), np.asarray(fn(volume.constants))
        parts = [(atlas, constants)] if atlas.ndim == volume.atlas.ndim else \
            [(atlas[..., c], constants[..., c]) for c in range(atlas.shape[-1])]
        found = tuple(replace(volume, atlas=np.ascontiguousarray(a, np.float32),
                              constants=np.ascontiguousarray(k, np.float32), value_range=None) for a, k in parts)
    else:
        data = np.asarray(fn(volume.data))
        parts = [data] if data.ndim == volume.data.ndim else [data[..., c] for c in range(data.shape[-1])]
        found = tuple(Volume(np.ascontiguousarray(d, np.float32), volume.spacing, volume.origin, name=volume.name,
                             info=volume.info) for d in parts)
    _MAPPED[memo_key] = found
    return found


_MAPPED: dict = {}


def vector_channels(name: str) -> tuple[str, str, str]:
    """The channel names of a vector grid."""
    return f"{name}.x", f"{name}.y", f"{name}.z"


@dataclass
class GridStack:
    """The grids of one volume on one lattice.

    Parameters
    ----------
    grids : dict
        Channel name to a :class:`Volume` or :class:`SparseVolume` (a vector grid gives three,
        :func:`vector_channels`), all with the same spacing.
    vectors : tuple of str
        Names of the vector grids among them.
    primary : str
        The grid that names the volume and whose geometry a transfer function would use.
    """

    grids: dict
    vectors: tuple = ()
    primary: str = "density"
    name: str = "volume"
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.grids:
            raise VolumeError(f"volume '{self.name}' has no grid")
        spacing = {tuple(np.round(g.spacing, 9)) for g in self.grids.values()}
        if len(spacing) > 1:
            raise VolumeError(f"volume '{self.name}': its grids have different voxel sizes {sorted(spacing)}; "
                              "resample them to one lattice")
        if self.primary not in self.grids and f"{self.primary}.x" not in self.grids:
            self.primary = next(iter(self.grids))

    @classmethod
    def single(cls, volume, name: str = "density") -> GridStack:
        """A stack of one grid."""
        return cls({name: volume}, primary=name, name=volume.name)

    @property
    def names(self) -> list[str]:
        """Grid names as a material names them (a vector grid once)."""
        out = []
        for channel in self.grids:
            base = channel.rsplit(".", 1)[0] if "." in channel and channel.rsplit(".", 1)[0] in self.vectors \
                else channel
            if base not in out:
                out.append(base)
        return out

    def channels_of(self, name: str) -> tuple[str, ...]:
        """The channels of grid ``name`` (three for a vector grid), or () when the volume lacks it."""
        if name in self.vectors:
            return vector_channels(name)
        return (name,) if name in self.grids else ()

    def content_key(self) -> tuple:
        """Identity of the content: its grids' own (a stack made again of the same volumes, as each frame
        of the render engine makes it, is the same stack to the device caches)."""
        return ("grids", tuple((name, grid.content_key()) for name, grid in sorted(self.grids.items())),
                tuple(self.vectors))

    # -------------------------------------------------------------- the common box
    def _offsets(self) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
        """The union box's origin (world), each grid's box offset in it (voxels), the union's size."""
        spacing = np.asarray(next(iter(self.grids.values())).spacing, dtype=np.float64)
        starts = {n: np.asarray(g.origin, dtype=np.float64) / spacing for n, g in self.grids.items()}
        lo = np.min(np.stack(list(starts.values())), axis=0) - BORDER
        offsets = {}
        for n, s in starts.items():
            off = s - lo
            rounded = np.round(off)
            if np.abs(off - rounded).max() > 1e-3:
                raise VolumeError(f"volume '{self.name}': grid '{n}' is not on the lattice of the others "
                                  f"(offset {off} voxels)")
            offsets[n] = rounded.astype(np.int64)
        ends = np.max(np.stack([offsets[n] + np.asarray(g.shape_xyz) for n, g in self.grids.items()]), axis=0)
        return lo * spacing, offsets, (ends + BORDER).astype(np.int64)

    def to_channels(self, layout: str, names: list[str] | None = None) -> Channels:
        """The device's form of the channels ``names`` (default all), in ``layout`` ("dense" or "sparse");
        built once per (layout, names) and kept."""
        names = list(names if names is not None else self.grids)
        missing = [n for n in names if n not in self.grids]
        if missing:
            raise VolumeError(f"volume '{self.name}' has no grid {', '.join(missing)}")
        key = (self.content_key(), layout, tuple(names))
        found = _CHANNELS.get(key)
        if found is None:
            if len(_CHANNELS) >= 8:  # a few frames' worth: a sequence's next frame makes new ones
                _CHANNELS.pop(next(iter(_CHANNELS)))
            found = _CHANNELS[key] = (_dense(self, names) if layout == "dense" else _sparse(self, names))
        return found


#: Channels made, by (stack content, layout, channels): built once however often a frame makes its stack.
_CHANNELS: dict[tuple, Channels] = {}


def _lookup(grid, offset: np.ndarray, ix, iy, iz) -> np.ndarray:
    """Values of ``grid`` at union-box voxels (integer arrays), 0 outside its own box, as float32."""
    gx, gy, gz = ix - offset[0], iy - offset[1], iz - offset[2]
    nx, ny, nz = grid.shape_xyz
    inside = (gx >= 0) & (gy >= 0) & (gz >= 0) & (gx < nx) & (gy < ny) & (gz < nz)
    out = np.zeros(np.shape(ix), dtype=np.float32)
    if not inside.any():
        return out
    if grid.layout == "dense":
        out[inside] = grid.data[gz[inside], gy[inside], gx[inside]]
    else:
        out[inside] = grid.values_at(gx[inside], gy[inside], gz[inside])
    return out


def _dense(stack: GridStack, names: list[str]) -> Channels:
    origin, offsets, shape = stack._offsets()
    nx, ny, nz = (int(v) for v in shape)
    if nx * ny * nz * len(names) > DENSIFY_LIMIT:
        raise VolumeError(f"volume '{stack.name}': {len(names)} grids over a {nx}x{ny}x{nz} box are too large for "
                          "the dense layout; use the sparse layout")
    planes = np.zeros((len(names), nz, ny, nx), dtype=np.float32)
    for c, name in enumerate(names):
        grid, off = stack.grids[name], offsets[name]
        gx, gy, gz = (int(v) for v in off)
        sx, sy, sz = grid.shape_xyz
        values = grid.data if grid.layout == "dense" else grid.to_dense().data
        planes[c, gz:gz + sz, gy:gy + sy, gx:gx + sx] = values
    spacing = next(iter(stack.grids.values())).spacing
    return Channels(tuple(names), "dense", (nx, ny, nz), tuple(spacing), tuple(origin), stack.name, planes=planes)


def _sparse(stack: GridStack, names: list[str]) -> Channels:
    """The multi-channel atlas: every brick that varies in any channel, from the grids' own bricks."""
    origin, offsets, shape = stack._offsets()
    first = stack.grids[names[0]]
    # the union's bricks line up with every grid's: lead = (union start) mod 128 in the lattice's index
    ref_lead = np.asarray(first.lead if first.layout == "sparse" else (0, 0, 0), dtype=np.int64)
    lead = (ref_lead - offsets[names[0]]) % CELL
    span = shape + lead
    bricks = -(-span // BRICK)
    cells = -(-span // CELL)
    stored: set[tuple[int, int, int]] = set()
    for name in names:
        grid, off = stack.grids[name], offsets[name]
        if grid.layout == "sparse":
            shift = (np.asarray(grid.lead) * 0 + off + lead - np.asarray(grid.lead))
            if np.any(shift % BRICK):
                raise VolumeError(f"volume '{stack.name}': grid '{name}' does not line up with the others' bricks")
            coords = grid.coords.astype(np.int64) + shift // BRICK
        else:
            coords = _varying_bricks(grid, off, lead)
        stored.update(map(tuple, coords.tolist()))
        # where the grid's box ends inside the union with values that are not its background
        stored.update(_face_bricks(grid, off, lead, bricks))
    coords = np.array(sorted(stored, key=lambda c: (c[2], c[1], c[0])), dtype=np.int64).reshape(-1, 3)
    # bricks that are constant in every channel: their value per channel, at their first box voxel
    all_bricks = np.stack(np.meshgrid(*(np.arange(int(b)) for b in bricks), indexing="ij"), -1).reshape(-1, 3)
    is_stored = np.zeros(tuple(int(b) for b in bricks), dtype=bool)
    if len(coords):
        is_stored[coords[:, 0], coords[:, 1], coords[:, 2]] = True
    constant_bricks = all_bricks[~is_stored[all_bricks[:, 0], all_bricks[:, 1], all_bricks[:, 2]]]
    probe = np.clip(constant_bricks * BRICK - lead, 0, shape - 1)
    values = np.stack([_lookup(stack.grids[n], offsets[n], probe[:, 0], probe[:, 1], probe[:, 2]) for n in names],
                      axis=1) if len(constant_bricks) else np.zeros((0, len(names)), np.float32)
    tuples, constant_id = (np.unique(values, axis=0, return_inverse=True) if len(values)
                           else (np.zeros((1, len(names)), np.float32), np.zeros(0, np.int64)))
    constant_id = constant_id.reshape(-1)
    n_stored = len(coords)
    slot_of = np.zeros(tuple(int(b) for b in bricks), dtype=np.int64)
    if n_stored:
        slot_of[coords[:, 0], coords[:, 1], coords[:, 2]] = np.arange(n_stored)
    if len(constant_bricks):
        slot_of[constant_bricks[:, 0], constant_bricks[:, 1], constant_bricks[:, 2]] = n_stored + constant_id
    # the atlas, channel by channel, a chunk of bricks at a time
    atlas = np.empty((len(names), n_stored, STORED, STORED, STORED), dtype=np.float32)
    local = np.arange(STORED)
    for start in range(0, n_stored, _CHUNK_BRICKS):
        part = coords[start:start + _CHUNK_BRICKS]
        vx = np.clip(part[:, 0, None] * BRICK - lead[0] + local[None, :], 0, shape[0] - 1)
        vy = np.clip(part[:, 1, None] * BRICK - lead[1] + local[None, :], 0, shape[1] - 1)
        vz = np.clip(part[:, 2, None] * BRICK - lead[2] + local[None, :], 0, shape[2] - 1)
        ix = np.broadcast_to(vx[:, :, None, None], (len(part), STORED, STORED, STORED))
        iy = np.broadcast_to(vy[:, None, :, None], ix.shape)
        iz = np.broadcast_to(vz[:, None, None, :], ix.shape)
        for c, n in enumerate(names):
            atlas[c, start:start + len(part)] = _lookup(stack.grids[n], offsets[n], ix, iy, iz)
    # the two-level index (sparse.h): a cell is uniform when all its bricks share one constant slot
    cz_, cy_, cx_ = (int(cells[2]), int(cells[1]), int(cells[0]))
    padded = np.full((cx_ * CELL_BRICKS, cy_ * CELL_BRICKS, cz_ * CELL_BRICKS), -1, dtype=np.int64)
    padded[:bricks[0], :bricks[1], :bricks[2]] = slot_of
    view = padded.reshape(cx_, CELL_BRICKS, cy_, CELL_BRICKS, cz_, CELL_BRICKS).transpose(4, 2, 0, 5, 3, 1)
    top = np.zeros((cz_, cy_, cx_), dtype=np.int32)
    blocks = []
    for cz in range(cz_):
        for cy in range(cy_):
            for cx in range(cx_):
                block = view[cz, cy, cx]                    # [z, y, x] bricks of the cell
                inside = block[block >= 0]
                if inside.size and (inside >= n_stored).all() and (inside == inside[0]).all():
                    top[cz, cy, cx] = -(int(inside[0]) + 1)
                else:
                    filled = np.where(block >= 0, block, inside[0] if inside.size else 0)
                    top[cz, cy, cx] = len(blocks)
                    blocks.append(filled.astype(np.int32))
    blocks_arr = np.stack(blocks) if blocks else np.zeros((0,) + (CELL_BRICKS,) * 3, np.int32)
    spacing = next(iter(stack.grids.values())).spacing
    return Channels(tuple(names), "sparse", tuple(int(v) for v in shape), tuple(spacing), tuple(origin), stack.name,
                    atlas=atlas, constants=tuples.T.astype(np.float32).copy(), coords=coords.astype(np.int32),
                    top=top, blocks=blocks_arr, lead=tuple(int(v) for v in lead))


def _varying_bricks(volume: Volume, offset: np.ndarray, lead: np.ndarray) -> np.ndarray:
    """Union-grid coordinates of the bricks of a dense grid whose 9^3 values are not all equal."""
    sparse = _dense_as_sparse(volume)
    shift = offset + lead
    if np.any(shift % BRICK):  # a dense grid off the union's bricks: every brick it covers is stored
        lo = (offset + lead) // BRICK
        hi = -(-(offset + lead + np.asarray(volume.shape_xyz)) // BRICK)
        grid = np.stack(np.meshgrid(*(np.arange(a, b) for a, b in zip(lo, hi)), indexing="ij"), -1)
        return grid.reshape(-1, 3)
    return sparse.coords.astype(np.int64) + shift // BRICK


def _dense_as_sparse(volume: Volume) -> SparseVolume:
    from .sparse import from_dense

    return from_dense(volume)


def _face_bricks(grid, offset: np.ndarray, lead: np.ndarray, bricks: np.ndarray) -> list[tuple[int, int, int]]:
    """Union-grid bricks on the faces of a grid's box where the grid is not 0 there (a brick whose + apron
    crosses from its values to the background varies), and their outside neighbours, whose apron reaches in."""
    size = np.asarray(grid.shape_xyz)
    lo = (offset + lead) // BRICK
    hi = (offset + lead + size - 1) // BRICK
    out = set()
    for axis in range(3):
        for face, inner in ((lo[axis], lo[axis]), (hi[axis], hi[axis]), (lo[axis] - 1, lo[axis]),
                            (hi[axis] + 1, hi[axis])):
            if face < 0 or face >= bricks[axis]:
                continue
            ranges = [np.arange(max(lo[a] - 1, 0), min(hi[a] + 2, int(bricks[a]))) for a in range(3)]
            ranges[axis] = np.array([inner])
            cand = np.stack(np.meshgrid(*ranges, indexing="ij"), -1).reshape(-1, 3)
            # the grid's value at the candidate's voxels nearest the face, clamped into the grid's box
            probe = np.clip(cand * BRICK - lead - offset + (BRICK // 2), 0, size - 1)
            edge = probe.copy()
            edge[:, axis] = 0 if inner == lo[axis] else size[axis] - 1
            keep = _lookup(grid, np.zeros(3, np.int64), edge[:, 0], edge[:, 1], edge[:, 2]) != 0
            cand[:, axis] = face
            out.update(map(tuple, cand[keep].tolist()))
    return list(out)


@dataclass
class Channels(BoxGeometry):
    """Grids on the device's terms: float32 channels of one box, dense planes or a shared brick atlas.

    ``constants`` is ``(C, K)``: constant slot ``N + k`` holds ``constants[:, k]``.  The sparse index
    (``top``, ``blocks``, ``lead``, ``coords``) is :class:`~.sparse.SparseVolume`'s.
    """

    names: tuple
    layout: str
    shape: tuple
    spacing: tuple
    origin: tuple
    name: str = "volume"
    planes: np.ndarray | None = None
    atlas: np.ndarray | None = None
    constants: np.ndarray | None = None
    coords: np.ndarray | None = None
    top: np.ndarray | None = None
    blocks: np.ndarray | None = None
    lead: tuple = (0, 0, 0)
    value_range: tuple = (0.0, 1.0)

    def __post_init__(self) -> None:
        self._token = new_token()

    @property
    def shape_xyz(self) -> tuple[int, int, int]:
        return tuple(int(v) for v in self.shape)

    @property
    def count(self) -> int:
        return len(self.names)

    @property
    def stored_bricks(self) -> int:
        return 0 if self.atlas is None else int(self.atlas.shape[1])

    @property
    def cells_xyz(self) -> tuple[int, int, int]:
        return tuple(int(v) for v in self.top.shape[::-1])

    @property
    def box_bricks(self) -> int:
        return int(np.prod([-(-(n + lo) // BRICK) for n, lo in zip(self.shape, self.lead)]))

    def content_key(self) -> tuple:
        return ("channels", self._token)

    @property
    def nbytes(self) -> int:
        """Bytes the channels take on the device (values and the index)."""
        if self.layout == "dense":
            return int(self.planes.nbytes)
        return int(self.atlas.nbytes + self.constants.nbytes * STORED**3 + self.top.nbytes + self.blocks.nbytes)

    def device_values(self) -> np.ndarray:
        """What the kernels read, channel-major: dense ``(C, nz, ny, nx)``; sparse ``(C, slots, 9, 9, 9)``
        (the atlas, then one 9^3 block per constant)."""
        if self.layout == "dense":
            return np.ascontiguousarray(self.planes)
        c, n = self.atlas.shape[:2]
        k = self.constants.shape[1]
        out = np.empty((c, n + k, STORED, STORED, STORED), dtype=np.float32)
        out[:, :n] = self.atlas
        out[:, n:] = self.constants[:, :, None, None, None]
        return out

    def device_index(self) -> np.ndarray:
        return np.ascontiguousarray(np.concatenate([self.top.reshape(-1), self.blocks.reshape(-1)]), dtype=np.int32)

    def channel_stride(self) -> int:
        """Values between one channel's first value and the next's on the device."""
        if self.layout == "dense":
            return int(np.prod(self.planes.shape[1:]))
        return (self.atlas.shape[1] + self.constants.shape[1]) * STORED**3

    def ranges(self, brick: int = BRICK) -> tuple[np.ndarray, np.ndarray]:
        """Per channel, the raw value range of every unit empty space skipping tests: ``(C, bz, by, bx)``
        for the dense layout's bricks of ``brick`` voxels (padded by the voxel a trilinear read reaches,
        as :func:`~.bricks.brick_ranges`), ``(C, slots)`` for the sparse layout's slots."""
        if self.layout == "sparse":
            n = self.stored_bricks
            if not n:
                return self.constants.copy(), self.constants.copy()
            flat = self.atlas.reshape(self.count, n, -1)
            with np.errstate(invalid="ignore"):
                lo, hi = np.nanmin(flat, axis=2), np.nanmax(flat, axis=2)
            return np.concatenate([lo, self.constants], axis=1), np.concatenate([hi, self.constants], axis=1)
        from .bricks import _padded_reduce

        lo = np.stack([_padded_reduce(self.planes[c], brick, np.fmin) for c in range(self.count)])
        hi = np.stack([_padded_reduce(self.planes[c], brick, np.fmax) for c in range(self.count)])
        return lo, hi

    def index_volume(self) -> SparseVolume:
        """The sparse index as a :class:`~.sparse.SparseVolume` of the first channel: what the layout's
        own helpers (the visible box, the slot lookups) read."""
        if self.layout != "sparse":
            raise VolumeError(f"'{self.name}' is held dense")
        if getattr(self, "_index_volume", None) is None:
            self._index_volume = SparseVolume(atlas=self.atlas[0], coords=self.coords, constants=self.constants[0],
                                              top=self.top, blocks=self.blocks, shape=self.shape, lead=self.lead,
                                              spacing=self.spacing, origin=self.origin, name=self.name,
                                              value_range=(0.0, 1.0), nonfinite_count=0)
        return self._index_volume

    def sample(self, points_index: np.ndarray) -> np.ndarray:
        """Trilinear values ``(C, N)`` at index coordinates ``(N, 3)`` (x, y, z), clamped to the box as the
        kernels clamp, in float64: the reference's read."""
        p = np.asarray(points_index, dtype=np.float64)
        hi = np.asarray(self.shape_xyz, dtype=np.float64) - 1
        p = np.clip(p, 0.0, hi)
        i0 = np.floor(p).astype(np.int64)
        w = p - i0
        i1 = np.minimum(i0 + 1, hi.astype(np.int64))
        out = np.zeros((self.count, len(p)))
        for dx, dy, dz in np.ndindex(2, 2, 2):
            ix = i1[:, 0] if dx else i0[:, 0]
            iy = i1[:, 1] if dy else i0[:, 1]
            iz = i1[:, 2] if dz else i0[:, 2]
            weight = ((w[:, 0] if dx else 1 - w[:, 0]) * (w[:, 1] if dy else 1 - w[:, 1])
                      * (w[:, 2] if dz else 1 - w[:, 2]))
            out += weight[None, :] * self.values_at(ix, iy, iz)
        return out

    def values_at(self, ix, iy, iz) -> np.ndarray:
        """Voxel values ``(C, N)`` at box voxels (integer arrays)."""
        if self.layout == "dense":
            return self.planes[:, iz, iy, ix].astype(np.float64)
        gx, gy, gz = (np.asarray(i, dtype=np.int64) + lead for i, lead in zip((ix, iy, iz), self.lead))
        entry = self.top[gz >> 7, gy >> 7, gx >> 7].astype(np.int64)
        uniform = entry < 0
        block = np.where(uniform, 0, entry)
        slot = (self.blocks[block, (gz >> 3) & 15, (gy >> 3) & 15, (gx >> 3) & 15].astype(np.int64)
                if len(self.blocks) else np.zeros_like(entry))
        slot = np.where(uniform, -entry - 1, slot)
        n = self.stored_bricks
        out = np.empty((self.count, len(slot)))
        stored = slot < n
        if stored.any():
            s = slot[stored]
            out[:, stored] = self.atlas[:, s, gx[stored] & 7, gy[stored] & 7, gz[stored] & 7]
        out[:, ~stored] = self.constants[:, slot[~stored] - n]
        return out

    def summary(self) -> dict:
        return {"name": self.name, "layout": self.layout, "channels": list(self.names),
                "shape": [self.shape[2], self.shape[1], self.shape[0]], "shape_order": "zyx",
                "device_bytes": self.nbytes, "stored_bricks": self.stored_bricks if self.layout == "sparse" else None,
                "bytes_per_channel": self.nbytes // max(1, self.count)}
