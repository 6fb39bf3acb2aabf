"""OpenVDB files: list grids, read one grid (as its bricks, or densely), write a fog volume for Blender.

This is the only module that touches OpenVDB's Python module, whose name and
availability changed across Blender versions (``pyopenvdb`` before 4.4,
``openvdb`` since, reachable in the ``bpy`` PyPI module only after
``bpy.utils.expose_bundled_modules()``).  :func:`openvdb_module` hides that.

Index order: OpenVDB's numpy interface indexes arrays ``(x, y, z)``;
Volray's arrays are ``(z, y, x)``.  Both sides are C-contiguous: the bindings
scramble Fortran-ordered or strided arrays silently, so every array handed to
them is made C-contiguous first.
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from ..errors import ReaderError, VolumeError
from .readers._common import check_file, check_voxels, describe, file_stem, guarded, make_volume, value_range
from .readers.vdb_layout import check_layout
from .readers.vdb_select import SCALAR_TYPES, choose_grid, refuse_grid
from .sparse import CELL, CELL_BRICKS, MAX_EDGE, Assembler, SparseVolume, replicate_outside
from .volume import Volume

#: Metadata names OpenVDB sets itself; a caller's value would clash.
_RESERVED = (
    "name",
    "class",
    "file_",
    "value_type",
    "vector_type",
    "is_local_space",
    "is_saved_as_half_float",
)
_LEVELSET = ("refuse", "inside")
_LAYOUTS = ("sparse", "dense")
_METHODS = ("cells", "leaves")
#: A box may hold up to 2^24 voxels however sparse; beyond that it must be at least 1/64 active.
_SPARSE_BOX = 1 << 24
_SPARSE_RATIO = 64
_module = None


#: Distributions (``/etc/os-release`` ``ID`` or ``ID_LIKE``) whose package of OpenVDB's Python
#: bindings is known, and its name.  Their Blender packages have no OpenVDB module of their own
#: (blender.org builds bundle one: ``pyopenvdb`` before 4.4, ``openvdb`` since).
_SYSTEM_PACKAGES = {"debian": "python3-openvdb", "ubuntu": "python3-openvdb"}


def _os_release(path: str = "/etc/os-release") -> dict[str, str]:
    """``/etc/os-release`` as a dict (empty where there is none: macOS, Windows)."""
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return {}
    pairs = (line.split("=", 1) for line in lines if "=" in line and not line.startswith("#"))
    return {key.strip(): value.strip().strip('"') for key, value in pairs}


def missing_openvdb_message(os_release: dict[str, str] | None = None) -> str:
    """What to do when no OpenVDB module imports, for this system.

    Every Volray import goes through a ``.vdb`` file (Blender's volume objects read nothing else),
    so without the module nothing can be imported.  Linux distributions build Blender against the
    system Python without OpenVDB's bindings; the fix there is a system package, named where it is
    known (``python3-openvdb`` on Debian and Ubuntu).
    """
    release = _os_release() if os_release is None else os_release
    ids = [release.get("ID", ""), *release.get("ID_LIKE", "").split()]
    package = next((_SYSTEM_PACKAGES[i] for i in ids if i in _SYSTEM_PACKAGES), None)
    base = "OpenVDB's Python module is not available, and Volray reads and writes volumes through it"
    if package:
        name = release.get("PRETTY_NAME") or release.get("NAME") or "this system"
        return (f"{base}: on {name} install the package {package} (sudo apt install {package}) and "
                f"restart Blender, or use a blender.org build of Blender, which bundles OpenVDB")
    return (f"{base}: use a blender.org build of Blender (it bundles OpenVDB; the bpy module from 4.4), "
            f"or install your system's Python bindings of OpenVDB ('openvdb' or 'pyopenvdb') for this Python")


def openvdb_module():
    """Return OpenVDB's Python module, importing it the way this Blender needs.

    Tries ``openvdb`` (Blender 4.4+), then exposes Blender's bundled modules
    when ``bpy`` is importable (the ``bpy`` PyPI module) and retries, then
    ``pyopenvdb`` (Blender before 4.4).  ``bpy`` is imported only here, and only
    when the plain import failed, because it is slow to load.

    Raises
    ------
    ReaderError
        When no OpenVDB module can be imported.
    """
    global _module
    if _module is not None:
        return _module
    try:
        import openvdb as module
    except ImportError:
        module = None
    if module is None:
        try:
            import bpy
        except ImportError:
            bpy = None
        expose = getattr(getattr(bpy, "utils", None), "expose_bundled_modules", None)
        if expose is not None:
            try:
                expose()
                import openvdb as module
            except Exception:  # noqa: BLE001 - any failure here just means "not available"
                module = None
    if module is None:
        try:
            import pyopenvdb as module
        except ImportError:
            raise ReaderError(missing_openvdb_message()) from None
    _module = module
    return module


def has_openvdb() -> bool:
    """Whether :func:`openvdb_module` can find a module (for skips and UI hints)."""
    try:
        openvdb_module()
    except ReaderError:
        return False
    return True


@guarded
def list_vdb_grids(path: str) -> list[dict]:
    """Describe every grid of a ``.vdb`` file from its metadata (trees are not loaded).

    Returns
    -------
    list of dict
        In file order: ``name``, ``index`` (position in the file, which tells
        apart grids with the same name), ``class`` (``fog volume``, ``level
        set``...), ``type`` (``float``, ``double``, ``vec3s``, ``ptdataidx32``...),
        ``active_voxels``, ``bbox`` (index-space ``[min, max]``), ``voxel_size``.
    """
    path = check_file(path, ".vdb file")
    layout = check_layout(path)
    vdb = openvdb_module()
    try:
        grids = vdb.readAllGridMetadata(path)
    except Exception as exc:  # noqa: BLE001 - OSError "not a VDB file", RuntimeError on truncated streams...
        if layout and _unsupported_type(exc):
            return _listed_by_layout(layout)
        raise ReaderError(f"{path} is not a readable OpenVDB file ({describe(exc)}); re-export it") from None
    out = []
    for index, grid in enumerate(grids):
        try:
            meta = dict(grid.metadata)
            out.append(
                {
                    "name": str(grid.name),
                    "index": index,
                    "class": str(grid.gridClass),
                    "type": str(grid.valueTypeName),
                    "active_voxels": int(meta.get("file_voxel_count", -1)),
                    "bbox": [
                        list(meta.get("file_bbox_min", ())),
                        list(meta.get("file_bbox_max", ())),
                    ],
                    "voxel_size": [float(v) for v in grid.transform.voxelSize()],
                }
            )
        except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
            raise ReaderError(f"grid {index} of {path} has unreadable metadata ({describe(exc)})") from None
    if not out:
        raise ReaderError(f"{path} holds no grids; export a density grid")
    return out


def _unsupported_type(exc: Exception) -> bool:
    """Whether the OpenVDB module refused a grid type it was built without (Debian's ``pyopenvdb`` has no
    double or point data grids: "Tree_double_5_4_3 is not a supported OpenVDB grid type")."""
    return isinstance(exc, TypeError) and "not a supported OpenVDB grid type" in str(exc)


def _listed_by_layout(layout: list[dict]) -> list[dict]:
    """:func:`list_vdb_grids`' entries from the header walk, where the module cannot list a grid's type:
    enough to choose a grid and to refuse a point or vector grid with its own message."""
    out = []
    for index, grid in enumerate(layout):
        meta = grid["metadata"]
        out.append({"name": grid["name"], "index": index, "class": str(meta.get("class", "unknown")),
                    "type": grid["type"], "active_voxels": int(meta.get("file_voxel_count", -1)),
                    "bbox": [list(meta.get("file_bbox_min", ())), list(meta.get("file_bbox_max", ()))],
                    "voxel_size": None, "listed_by": "the file's header (the OpenVDB module lacks its type)"})
    return out


def module_lacks(path: str, entry: dict, exc: Exception) -> ReaderError:
    """The error for a grid whose type the OpenVDB module was built without."""
    return ReaderError(f"grid '{entry['name']}' of {path} is a {entry['type']} grid, which this OpenVDB module "
                       f"({openvdb_module().__name__}, built without that type) cannot load; save it as a float grid, "
                       "or use Blender 4.4 or later, whose module reads it")


@guarded
def vdb_metadata(path: str, index: int = 0) -> dict:
    """The metadata of one grid (user keys and OpenVDB's ``file_*`` statistics), e.g. a cache key.

    Raises
    ------
    ReaderError
        When the file cannot be read or has no grid ``index``.
    """
    path = check_file(path, ".vdb file")
    check_layout(path)
    vdb = openvdb_module()
    try:
        grids = vdb.readAllGridMetadata(path)
    except Exception as exc:  # noqa: BLE001 - OSError, RuntimeError... become one ReaderError
        raise ReaderError(f"{path} is not a readable OpenVDB file ({describe(exc)})") from None
    if not 0 <= int(index) < len(grids):
        raise ReaderError(f"{path} has {len(grids)} grid(s); no index {index}")
    return dict(grids[int(index)].metadata)


@guarded
def read_vdb(
    path: str,
    grid: str | None = None,
    index: int | None = None,
    levelset: str = "refuse",
    name: str | None = None,
    layout: str = "sparse",
    method: str = "cells",
) -> Volume | SparseVolume:
    """Read one scalar grid of a ``.vdb`` file over its active bounding box.

    Parameters
    ----------
    path : str
        The ``.vdb`` file.
    grid : str, optional
        Grid name.  Default: ``density``, else the first fog volume, else the
        first other scalar grid.
    index : int, optional
        Position of the grid in the file (see :func:`list_vdb_grids`); tells
        apart grids with the same name.
    levelset : {"refuse", "inside"}
        A level set is a signed distance, not a density: refused by default;
        ``"inside"`` turns it into density 1 inside, 0 outside, with a one-voxel
        linear ramp across the surface.
    name : str, optional
        Volume name; defaults to the grid name.
    layout : {"sparse", "dense"}
        ``"sparse"`` (default): a :class:`~.sparse.SparseVolume` of the grid's non-constant
        bricks, read cell by cell (128^3 voxels, OpenVDB's lower nodes) without ever
        allocating the box.  ``"dense"``: a :class:`Volume` of the whole active box (refused
        when the box is far larger than its active voxels).  Both hold the same values.
    method : {"cells", "leaves"}
        How the sparse read copies values out of OpenVDB (same result): ``"cells"`` one
        ``copyToArray`` of 129^3 values per cell that holds leaves (default: faster, OpenVDB
        fills tiles in blocks), ``"leaves"`` one ``copyToArray`` of 9^3 values per brick that
        needs it (``make bench`` measures both).

    Returns
    -------
    Volume or SparseVolume
        Spacing is the transform's voxel size, origin the world position of the
        active box's first voxel.  ``info`` holds ``grid``, ``grid_index``,
        ``grid_class``, ``value_type``, ``active_bbox``, ``active_voxels``,
        ``background``, ``original_range``, ``nan_count`` and, when sparse, ``read``
        (what the sparse read did and how long it took).
    """
    path = check_file(path, ".vdb file")
    if levelset not in _LEVELSET:
        raise ReaderError(f"levelset must be 'refuse' or 'inside'; got {levelset!r}")
    if layout not in _LAYOUTS:
        raise ReaderError(f"layout must be 'sparse' or 'dense'; got {layout!r}")
    if method not in _METHODS:
        raise ReaderError(f"method must be 'cells' or 'leaves'; got {method!r}")
    entries = list_vdb_grids(path)
    entry, notes = choose_grid(path, entries, grid, index)
    refuse_grid(path, entry, entries, levelset)
    started = time.perf_counter()
    found = _load(path, entry, entries)
    spacing, origin_of, transform_note = _geometry(path, found.transform)
    if layout == "sparse":
        return _read_sparse(path, entry, entries, found, spacing, origin_of, notes, transform_note, name,
                            time.perf_counter() - started, method)
    dense, lo, hi = _densify(path, entry, found)
    origin = origin_of(lo)
    data = dense.transpose(2, 1, 0)
    info = {
        **_grid_info(entry, entries, found, lo, hi, int(found.activeVoxelCount())),
        "original_dtype": str(dense.dtype),
        "original_range": value_range(data),
    }
    if entry["class"] == "level set":
        # Signed distance (negative inside) in world units -> density in 0..1
        # over a ramp one voxel wide, so the surface is anti-aliased.
        width = float(min(spacing))
        data = np.clip(0.5 - data.astype(np.float32) / np.float32(width), 0.0, 1.0).astype(np.float32)
        notes.append("level set converted: inside 1, outside 0, one-voxel ramp across the surface")
        info["levelset"] = "inside"
    if transform_note:
        notes.append(transform_note)
    if notes:
        info["note"] = "; ".join(notes)
    return make_volume(data, path, "vdb", info, spacing=spacing, origin=origin, name=name or file_stem(path))


@guarded
def read_vdb_vector(path: str, grid: str, name: str | None = None) -> tuple[Volume, Volume, Volume]:
    """A vector grid (``vec3s``, ``vec3d``: a colour) of a ``.vdb`` file as three dense scalar volumes, x, y, z,
    over its active box: what the material model reads as one colour grid.  Refused with one line when
    the grid is not a vector grid or its box is too sparse to make dense.
    """
    path = check_file(path, ".vdb file")
    entries = list_vdb_grids(path)
    entry, _notes = choose_grid(path, entries, grid, None)
    if not entry["type"].startswith("vec3"):
        raise ReaderError(f"grid '{entry['name']}' of {path} is a {entry['type']} grid, not a vector grid")
    found = _load(path, entry, entries)
    spacing, origin_of, _note = _geometry(path, found.transform)
    label = f"grid '{entry['name']}' of {path}"
    active, lo, hi, dims = _active_box(found, label)
    check_voxels(dims[::-1], f"the active box of {label}")
    box = dims[0] * dims[1] * dims[2]
    if box > _SPARSE_BOX and box > _SPARSE_RATIO * active:
        raise ReaderError(f"{label} has {active} active voxels spread over a box of {box} ({dims}); too sparse to "
                          "make dense: crop it to the region of interest first")
    dense = np.empty(tuple(dims) + (3,), dtype=np.float32)  # (x, y, z, 3)
    try:
        found.copyToArray(dense, ijk=lo)
    except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
        raise ReaderError(f"could not read {label} ({describe(exc)})") from None
    origin = origin_of(lo)
    info = {**_grid_info(entry, entries, found, lo, hi, active), "vector": True}
    return tuple(make_volume(np.ascontiguousarray(dense[..., c].transpose(2, 1, 0)), path, "vdb",
                             {**info, "component": "xyz"[c]}, spacing=spacing, origin=origin,
                             name=f"{name or entry['name']}.{'xyz'[c]}") for c in range(3))


def _load(path: str, entry: dict, entries: list[dict]):
    """Read the chosen grid's tree: by name when the name is unique, else all grids by position."""
    vdb = openvdb_module()
    try:
        if sum(e["name"] == entry["name"] for e in entries) == 1:
            return vdb.read(path, entry["name"])
        grids, _ = vdb.readAll(path)
        return grids[entry["index"]]
    except Exception as exc:  # noqa: BLE001 - truncated or corrupt tree data
        if _unsupported_type(exc):
            raise module_lacks(path, entry, exc) from None
        raise ReaderError(
            f"could not read grid '{entry['name']}' of {path} ({describe(exc)}); the file may be damaged"
        ) from None


def _grid_info(entry: dict, entries: list, found, lo, hi, active: int) -> dict:
    """What both layouts' ``info`` say of the grid read: its name, class, type, active box and origin."""
    return {
        "grid": entry["name"],
        "grid_index": entry["index"],
        "grid_class": entry["class"],
        "value_type": entry["type"],
        "grids_in_file": len(entries),
        "active_bbox": [list(lo), list(hi)],
        "active_voxels": active,
        "background": _plain(found.background),
        **_converted_from(found),
    }


def _active_box(found, label: str) -> tuple[int, tuple, tuple, tuple[int, int, int]]:
    """The grid's active voxel count, its active box's index corners and the box's size ``(x, y, z)``."""
    active = int(found.activeVoxelCount())
    if active == 0:
        raise ReaderError(f"{label} has no active voxels; there is nothing to show")
    lo, hi = (tuple(int(v) for v in corner) for corner in found.evalActiveVoxelBoundingBox())
    return active, lo, hi, tuple(h - low + 1 for low, h in zip(lo, hi))


def _read_sparse(path, entry, entries, found, spacing, origin_of, notes, transform_note, name, load_s, method):
    """The chosen grid as a :class:`SparseVolume` (see :func:`read_vdb`)."""
    label = f"grid '{entry['name']}' of {path}"
    active, lo, hi, dims = _active_box(found, label)
    if max(dims) > MAX_EDGE or min(dims) < 1:
        raise ReaderError(f"{label} has an active box of {dims} voxels; the file is damaged")
    t0 = time.perf_counter()
    try:
        assembler, read = _bricks(found, SCALAR_TYPES[entry["type"]], lo, dims, method)
    except MemoryError:
        raise ReaderError(f"{label}: not enough memory for its bricks; crop it first") from None
    except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
        raise ReaderError(f"could not read the bricks of {label} ({describe(exc)})") from None
    read["load_s"] = load_s
    read["bricks_s"] = time.perf_counter() - t0
    info: dict = {}
    try:
        volume = assembler.build(spacing=spacing, origin=origin_of(lo), name=name or file_stem(path), info=info)
    except VolumeError as exc:
        raise ReaderError(f"{path}: {exc}") from None
    read["stored_bricks"] = volume.stored_bricks
    original_range = list(volume.value_range)
    if entry["class"] == "level set":
        width = float(min(spacing))

        def inside(values):  # signed distance (negative inside), world units -> density over a one-voxel ramp
            return np.clip(0.5 - values.astype(np.float32) / np.float32(width), 0.0, 1.0).astype(np.float32)

        volume = SparseVolume(atlas=inside(volume.atlas), coords=volume.coords, constants=inside(volume.constants),
                              top=volume.top, blocks=volume.blocks, shape=volume.shape, lead=volume.lead,
                              spacing=volume.spacing, origin=volume.origin, name=volume.name, info=info)
        notes.append("level set converted: inside 1, outside 0, one-voxel ramp across the surface")
    if transform_note:
        notes.append(transform_note)
    nan_count = inf_count = 0
    if volume.nonfinite_count:
        nan_count, inf_count = _nonfinite_kinds(volume)
    info.update({
        "format": "vdb",
        "path": os.fspath(path),
        **_grid_info(entry, entries, found, lo, hi, active),
        "original_dtype": SCALAR_TYPES[entry["type"]].__name__,
        "original_range": original_range,
        "shape_zyx": list(dims[::-1]),
        "dtype": str(volume.atlas.dtype),
        "nan_count": nan_count,
        "inf_count": inf_count,
        "range": list(volume.value_range),
        "read": read,
    })
    if entry["class"] == "level set":
        info["levelset"] = "inside"
    if notes:
        info["note"] = "; ".join(notes)
    return volume


def _converted_from(found) -> dict:
    """``volray_source`` (and its dtype and format, and a density map's mean and rms) when Volray wrote
    this file from another format, else nothing.

    A converted scan is a fog grid too; knowing what it was keeps its first look (a CT ramp, not
    smoke; a density map's threshold) the same in a later session that reads it back from the cache.
    """
    try:
        meta = dict(found.metadata)
    except Exception:  # noqa: BLE001 - metadata is optional here
        return {}
    if "volray_source" not in meta:
        return {}
    found_info = {"volray_source": str(meta["volray_source"]),
                  "volray_source_dtype": str(meta.get("volray_source_dtype"))}
    if meta.get("volray_source_format"):
        found_info["volray_source_format"] = str(meta["volray_source_format"])
    for key in ("map_mean", "map_rms"):
        if f"volray_{key}" in meta:
            found_info[key] = float(meta[f"volray_{key}"])
    return found_info


def _nonfinite_kinds(volume: SparseVolume) -> tuple[int, int]:
    """NaN and Inf voxels of the box, counted from the bricks and the constants' voxel counts."""
    inside = volume.interior_mask()
    own = volume.atlas[:, :8, :8, :8]
    nan = int(np.count_nonzero(np.isnan(own) & inside))
    inf = int(np.count_nonzero(np.isinf(own) & inside))
    if not np.isfinite(volume.constants).all():
        voxels = volume.slot_voxels()[len(volume.atlas):]
        nan += int(voxels[np.isnan(volume.constants)].sum())
        inf += int(voxels[np.isinf(volume.constants)].sum())
    return nan, inf


def _bricks(found, dtype, lo: tuple, dims: tuple, method: str = "cells") -> tuple[Assembler, dict]:
    """Walk the grid's tree a cell (128^3, a lower node) at a time and assemble its bricks.

    1. One probe per cell: a value depth of 2 or 3 at its first voxel means a lower node
       (mixed cell); else the whole cell holds one tile or background value.
    2. One probe per brick of each mixed cell: depth 3 means a leaf (values may vary).
    3. A uniform cell stays uniform unless a + neighbour (which its apron reaches) is mixed or
       has another value.  Every other cell is copied (``method``) and only its leaves, and
       bricks whose apron reaches a leaf or another value, are tested and stored.
    """
    lead = tuple(v & (CELL - 1) for v in lo)
    start = tuple(v - le for v, le in zip(lo, lead))  # grid origin in index space, a multiple of 128
    storage = np.uint8 if dtype == np.bool_ else dtype
    assembler = Assembler(dims, lead, storage)
    cx_n, cy_n, cz_n = (int(c) for c in assembler.cells)
    accessor = found.getConstAccessor()
    depth_of, value_of = accessor.getValueDepth, accessor.getValue
    mixed = np.zeros((cz_n, cy_n, cx_n), dtype=bool)
    uniform: dict[tuple, object] = {}
    for cz in range(cz_n):
        for cy in range(cy_n):
            for cx in range(cx_n):
                ijk = (start[0] + cx * CELL, start[1] + cy * CELL, start[2] + cz * CELL)
                if depth_of(ijk) >= 2:
                    mixed[cz, cy, cx] = True
                else:
                    uniform[(cx, cy, cz)] = value_of(ijk)
    leaves: dict[tuple, np.ndarray] = {}
    steps = range(0, CELL, CELL // CELL_BRICKS)
    for cz, cy, cx in zip(*np.nonzero(mixed)):
        x0, y0, z0 = start[0] + int(cx) * CELL, start[1] + int(cy) * CELL, start[2] + int(cz) * CELL
        mask = np.fromiter((depth_of((x0 + x, y0 + y, z0 + z)) == 3 for x in steps for y in steps for z in steps),
                           dtype=bool, count=CELL_BRICKS**3)
        leaves[(int(cx), int(cy), int(cz))] = mask.reshape((CELL_BRICKS,) * 3)  # [x, y, z]
    empty = np.zeros((CELL_BRICKS,) * 3, dtype=bool)
    region = np.empty((CELL + 1,) * 3, dtype=dtype)  # [x, y, z], as copyToArray wants
    brick = np.empty((9, 9, 9), dtype=dtype)
    copies = 0
    for cz in range(cz_n):
        for cy in range(cy_n):
            for cx in range(cx_n):
                cell = (cx, cy, cz)
                if cell in uniform:
                    value = uniform[cell]
                    neighbours = [(cx + dx, cy + dy, cz + dz) for dx, dy, dz in np.ndindex(2, 2, 2) if dx or dy or dz]
                    inside = [n for n in neighbours if n[0] < cx_n and n[1] < cy_n and n[2] < cz_n]
                    if all(n in uniform and _same(uniform[n], value) for n in inside):
                        assembler.add_uniform(cell, value)
                        continue
                mask = np.zeros((CELL_BRICKS + 1,) * 3, dtype=bool)
                mask[:-1, :-1, :-1] = leaves.get(cell, empty)
                for dx, dy, dz in np.ndindex(2, 2, 2):
                    if not (dx or dy or dz):
                        continue
                    other = leaves.get((cx + dx, cy + dy, cz + dz))
                    if other is not None:
                        sl = tuple(slice(CELL_BRICKS, None) if d else slice(0, CELL_BRICKS) for d in (dx, dy, dz))
                        src = tuple(slice(0, 1) if d else slice(None) for d in (dx, dy, dz))
                        mask[sl] = other[src]
                origin = (start[0] + cx * CELL, start[1] + cy * CELL, start[2] + cz * CELL)
                box_start = tuple(c * CELL - le for c, le in zip(cell, lead))
                if method == "cells":
                    found.copyToArray(region, ijk=origin)
                    copies += 1
                    replicate_outside(region, box_start, dims)
                    assembler.add_cell(cell, region, mask)
                    continue
                # "leaves": the first voxel of every brick by accessor, then 9^3 per candidate brick
                first = np.empty((CELL_BRICKS + 1,) * 3, dtype=dtype)
                for i, j, k in np.ndindex(*first.shape):
                    ijk = [min(b * 8, lim) for b, lim in zip((i, j, k), (dims[a] - 1 - box_start[a] for a in range(3)))]
                    ijk = [max(v, -box_start[a]) for a, v in enumerate(ijk)]  # clamped into the box
                    first[i, j, k] = value_of(tuple(o + v for o, v in zip(origin, ijk)))
                candidates = assembler.candidates(cell, first, mask)
                chosen = np.empty((int(candidates.sum()), 9, 9, 9), dtype=dtype)
                for n, (bx, by, bz) in enumerate(zip(*np.nonzero(candidates))):
                    found.copyToArray(brick, ijk=(origin[0] + int(bx) * 8, origin[1] + int(by) * 8,
                                                  origin[2] + int(bz) * 8))
                    copies += 1
                    replicate_outside(brick, tuple(b + 8 * int(v) for b, v in zip(box_start, (bx, by, bz))), dims)
                    chosen[n] = brick
                assembler.add_bricks(cell, first[:-1, :-1, :-1], candidates, chosen)
    unit = "128^3 cell" if method == "cells" else "9^3 brick"
    read = {"method": f"openvdb value-depth walk, copyToArray per {unit}", "cells": cx_n * cy_n * cz_n,
            "mixed_cells": int(mixed.sum()), "copies": copies,
            "leaves": int(sum(m.sum() for m in leaves.values()))}
    return assembler, read


def _same(a, b) -> bool:
    """Tile values equal (NaN never equals: such a cell is copied and tested)."""
    return bool(a == b)


def _densify(path: str, entry: dict, found) -> tuple[np.ndarray, tuple, tuple]:
    """The active bounding box as a dense ``(x, y, z)`` array, with its index corners.

    A box far larger than the voxels in it is refused: densifying it wastes memory, and a
    damaged tree looks just like that (one test file grew a 866-million-voxel box).
    """
    label = f"grid '{entry['name']}' of {path}"
    active, lo, hi, dims = _active_box(found, label)
    check_voxels(dims[::-1], f"the active box of {label}")
    box = dims[0] * dims[1] * dims[2]
    if box > _SPARSE_BOX and box > _SPARSE_RATIO * active:
        raise ReaderError(
            f"{label} has {active} active voxels spread over a box of {box} ({dims}); "
            "too sparse to make dense (or damaged): crop it to the region of interest first"
        )
    dense = np.empty(dims, dtype=SCALAR_TYPES[entry["type"]])  # (x, y, z), C-contiguous
    try:
        found.copyToArray(dense, ijk=lo)
    except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
        raise ReaderError(f"could not densify {label} ({describe(exc)})") from None
    return dense, lo, hi


def _geometry(path: str, transform):
    """Spacing, a function giving the world centre of an index voxel, and a note on odd transforms.

    Raises
    ------
    ReaderError
        When the voxel size is not positive and finite (a damaged transform).
    """
    size = tuple(float(v) for v in transform.voxelSize())
    if not all(np.isfinite(v) and v > 0 for v in size):
        raise ReaderError(f"{path} has a grid transform with voxel size {size}; the file is damaged")

    def world(ijk) -> tuple[float, float, float]:
        return tuple(float(v) for v in transform.indexToWorld(tuple(float(c) for c in ijk)))

    steps = [np.subtract(world(np.eye(3)[i]), world((0, 0, 0))) for i in range(3)]
    aligned = all(abs(steps[i][i] - size[i]) <= 1e-6 * size[i] for i in range(3))
    note = None
    if not transform.isLinear or not aligned:
        note = "transform is rotated, mirrored or not linear: only voxel size and first-voxel position are kept"
    return size, world, note


def _plain(value):
    """A grid background as a JSON-ready number."""
    return value.item() if hasattr(value, "item") else (float(value) if not isinstance(value, bool) else value)


def write_vdb(volume: Volume | SparseVolume, path: str, metadata: dict | None = None) -> None:
    """Write a volume as a float fog grid named ``density`` that Blender can load.

    Parameters
    ----------
    volume : Volume or SparseVolume
        Any dtype is stored as float32.  NaN and Inf voxels are written as 0
        (Blender cannot render them); their count is stored as
        ``volray_nonfinite_voxels``.  A sparse volume is written brick by brick
        (constant bricks and cells as tiles), never made dense.
    path : str
        Target ``.vdb`` file.  Written to a temporary file beside it and moved
        into place, so a failure never leaves a half-written file.
    metadata : dict, optional
        Grid metadata (str, bool, int, float, or 3-tuples of numbers), e.g. a
        cache key.  Values survive a re-read.

    Raises
    ------
    ReaderError
        On a bad path or metadata, or when OpenVDB fails to write.
    """
    vdb = openvdb_module()
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not path.lower().endswith(".vdb"):
        raise ReaderError(f"{path}: a VDB file name must end in .vdb (Blender goes by the extension)")
    if not os.path.isdir(folder):
        raise ReaderError(f"cannot write {path}: folder {folder} does not exist")
    meta = _metadata(metadata)
    if volume.layout == "sparse":
        grid, bad, dtype = _sparse_grid(vdb, volume)
    else:
        grid, bad, dtype = _dense_grid(vdb, volume)
    # Facts about the voxels written: they override a caller's keys of the same name.
    meta["volray_nonfinite_voxels"] = bad
    meta["volray_source_dtype"] = dtype
    meta["volray_value_min"], meta["volray_value_max"] = (float(v) for v in volume.value_range)
    grid.name = "density"
    grid.gridClass = vdb.GridClass.FOG_VOLUME
    grid.saveFloatAsHalf = False  # the default, stated: half floats would lose 12-bit CT precision
    grid.transform = _transform(vdb, volume.spacing, volume.origin)
    for key, value in meta.items():
        grid[key] = value
    fd, temp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    os.close(fd)
    try:
        vdb.write(temp, grid)
        os.replace(temp, path)
    except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
        raise ReaderError(f"could not write {path} ({describe(exc)}); check the disk space and permissions") from None
    finally:
        if os.path.exists(temp):
            os.remove(temp)


def write_grids(path: str, grids: dict, vectors: dict | None = None, voxel_size=None, origin=None,
                half: bool = False) -> None:
    """Write several named fog grids (and vector grids) to one ``.vdb``, as other programs write smoke and
    fire (``density``, ``flame``, ``temperature``, a ``color`` vector grid) or as Mantaflow writes its cache.

    ``grids`` maps a name to a ``(z, y, x)`` array (or a :class:`Volume`, whose spacing and origin then
    apply); ``vectors`` a name to a ``(z, y, x, 3)`` array.  ``voxel_size`` (a number or three) and
    ``origin`` (the world position of voxel (0, 0, 0)) place arrays; ``half`` stores floats as half
    precision (Mantaflow's default).  Zero voxels stay inactive.
    """
    vdb = openvdb_module()
    path = os.fspath(path)
    out = []
    for name, value in grids.items():
        volume = value if isinstance(value, Volume) else Volume(np.asarray(value, dtype=np.float32),
                                                              spacing=_triple(voxel_size), origin=_triple(origin, 0.0))
        grid, _bad, _dtype = _dense_grid(vdb, volume)
        grid.name = name
        grid.gridClass = vdb.GridClass.FOG_VOLUME
        grid.saveFloatAsHalf = bool(half)
        grid.transform = _transform(vdb, volume.spacing, volume.origin)
        out.append(grid)
    for name, value in (vectors or {}).items():
        xyz = np.ascontiguousarray(np.asarray(value, dtype=np.float32).transpose(2, 1, 0, 3))
        grid = vdb.Vec3SGrid()
        grid.copyFromArray(xyz, tolerance=(0.0, 0.0, 0.0))
        grid.name = name
        grid.saveFloatAsHalf = bool(half)
        grid.transform = _transform(vdb, _triple(voxel_size), _triple(origin, 0.0))
        out.append(grid)
    try:
        vdb.write(path, out)
    except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
        raise ReaderError(f"could not write {path} ({describe(exc)})") from None


def _triple(value, default: float = 1.0) -> tuple[float, float, float]:
    if value is None:
        return (default,) * 3
    if np.ndim(value) == 0:
        return (float(value),) * 3
    return tuple(float(v) for v in value)


def value_iteration_rate(path: str, limit: int = 200_000) -> dict:
    """Seconds per value of OpenVDB's Python value iterator over the first grid's active values.

    The other way to get voxels out without densifying, measured so the benchmark can say why it
    is not used: it yields one Python object per voxel.
    """
    vdb = openvdb_module()
    grid = vdb.read(os.fspath(path), list_vdb_grids(path)[0]["name"])
    count = 0
    t0 = time.perf_counter()
    for item in grid.citerOnValues():
        count += item.count
        if count >= limit:
            break
    seconds = time.perf_counter() - t0
    return {"values": count, "seconds": seconds, "seconds_per_value": seconds / max(1, count),
            "active_voxels": int(grid.activeVoxelCount())}


def write_fog_pieces(path: str, pieces, voxel_size: float = 1.0, name: str = "density") -> dict:
    """Write a float fog grid made of dense pieces, without ever holding its box (generated scenes).

    Parameters
    ----------
    pieces : iterable of (tuple, numpy.ndarray)
        ``(ijk, values)``: a ``(x, y, z)``-indexed float32 array placed with its first voxel at
        index ``ijk``.  Where pieces overlap the larger value wins; zeros stay inactive.

    Returns
    -------
    dict
        ``active_voxels``, ``leaves`` and ``bbox`` of the grid written.
    """
    vdb = openvdb_module()
    grid = vdb.FloatGrid()
    for ijk, values in pieces:
        values = np.ascontiguousarray(values, dtype=np.float32)
        ijk = tuple(int(v) for v in ijk)
        old = np.zeros_like(values)
        grid.copyToArray(old, ijk=ijk)
        np.maximum(values, old, out=values)
        grid.copyFromArray(values, ijk=ijk, tolerance=0.0)
    grid.name = name
    grid.gridClass = vdb.GridClass.FOG_VOLUME
    grid.transform = vdb.createLinearTransform(voxelSize=float(voxel_size))
    vdb.write(os.fspath(path), grid)
    lo, hi = grid.evalActiveVoxelBoundingBox()
    return {"active_voxels": int(grid.activeVoxelCount()), "leaves": int(grid.leafCount()),
            "bbox": [list(lo), list(hi)]}


def _dense_grid(vdb, volume: Volume):
    """A float grid of a dense volume (box voxel ``(i, j, k)`` at index ``(i, j, k)``), its bad-voxel count."""
    # One C-ordered (x, y, z) float32 copy (never a view: the caller's array is not touched).
    # float64 beyond float32's range becomes Inf and is then counted with NaN.
    with np.errstate(over="ignore", invalid="ignore"):
        xyz = np.array(np.asarray(volume.data).transpose(2, 1, 0), dtype=np.float32, order="C")
    bad = ~np.isfinite(xyz)
    xyz[bad] = 0.0
    grid = vdb.FloatGrid()
    # tolerance 0: only voxels exactly equal to the background (0) become inactive: lossless.
    grid.copyFromArray(xyz, ijk=(0, 0, 0), tolerance=0.0)
    _pin_corners(grid, xyz.shape, lambda corner: float(xyz[corner]))
    return grid, int(np.count_nonzero(bad)), str(volume.data.dtype)


def _pin_corners(grid, shape_xyz, value_at) -> None:
    """Zero border voxels are inactive, so the active box would shrink and a re-read would give
    another shape and origin; two active corners pin it."""
    access = grid.getAccessor()
    for corner in ((0, 0, 0), tuple(int(n) - 1 for n in shape_xyz)):
        access.setValueOn(corner, value_at(corner))


def _sparse_grid(vdb, volume: SparseVolume):
    """A float grid of a sparse volume, brick by brick: stored bricks copied, constants as tiles."""
    grid = vdb.FloatGrid()
    nx, ny, nz = volume.shape
    lx, ly, lz = volume.lead
    bad = 0

    def clean(values: np.ndarray) -> tuple[np.ndarray, int]:
        with np.errstate(over="ignore", invalid="ignore"):
            out = np.array(values, dtype=np.float32, order="C")
        mask = ~np.isfinite(out)
        out[mask] = 0.0
        return out, int(np.count_nonzero(mask))

    def box_of(b, size):  # box-relative [lo, hi] (inclusive) of a brick or cell, clipped to the box
        lo = [int(b[a]) * size - lead for a, lead in enumerate((lx, ly, lz))]
        hi = [min(lo[a] + size, n) - 1 for a, n in enumerate((nx, ny, nz))]
        return [max(v, 0) for v in lo], hi, lo

    inside = volume.interior_mask()
    for slot, coords in enumerate(volume.coords):
        lo, hi, raw_lo = box_of(coords, 8)
        own, _ = clean(volume.atlas[slot, :8, :8, :8])
        bad += int(np.count_nonzero(~np.isfinite(volume.atlas[slot, :8, :8, :8]) & inside[slot]))
        part = own[lo[0] - raw_lo[0]:hi[0] - raw_lo[0] + 1, lo[1] - raw_lo[1]:hi[1] - raw_lo[1] + 1,
                   lo[2] - raw_lo[2]:hi[2] - raw_lo[2] + 1]
        grid.copyFromArray(np.ascontiguousarray(part), ijk=tuple(lo), tolerance=0.0)
    constants, _ = clean(volume.constants)
    voxels = volume.slot_voxels()[volume.stored_bricks:]
    bad += int(voxels[~np.isfinite(volume.constants)].sum())
    stored = volume.stored_bricks
    uz, uy, ux = np.nonzero(volume.top < 0)
    for cz, cy, cx in zip(uz, uy, ux):
        value = constants[-int(volume.top[cz, cy, cx]) - 1 - stored]
        if value != 0.0:
            lo, hi, _ = box_of((cx, cy, cz), 128)
            grid.fill(tuple(lo), tuple(hi), float(value), True)
    for (cx, cy, cz), block in zip(volume.block_cells(), volume.blocks):
        for bz, by, bx in zip(*np.nonzero(block >= stored)):
            value = constants[int(block[bz, by, bx]) - stored]
            if value != 0.0:
                lo, hi, _ = box_of((cx * 16 + bx, cy * 16 + by, cz * 16 + bz), 8)
                if all(h >= low for low, h in zip(lo, hi)):
                    grid.fill(tuple(lo), tuple(hi), float(value), True)
    corner_values = clean(volume.values_at(np.array([0, nx - 1]), np.array([0, ny - 1]), np.array([0, nz - 1])))[0]
    _pin_corners(grid, (nx, ny, nz), lambda corner: float(corner_values[0 if corner == (0, 0, 0) else 1]))
    return grid, bad, str(volume.atlas.dtype)


def _transform(vdb, spacing, origin):
    """Linear transform putting voxel ``(i, j, k)``'s centre at ``origin + (i, j, k) * spacing``.

    OpenVDB's matrix multiplies row vectors: the last row is the translation.
    """
    sx, sy, sz = (float(s) for s in spacing)
    ox, oy, oz = (float(o) for o in origin)
    matrix = [[sx, 0.0, 0.0, 0.0], [0.0, sy, 0.0, 0.0], [0.0, 0.0, sz, 0.0], [ox, oy, oz, 1.0]]
    try:
        return vdb.createLinearTransform(matrix)
    except TypeError:  # older pyopenvdb builds take the matrix by keyword only
        return vdb.createLinearTransform(matrix=matrix)


def _metadata(metadata: dict | None) -> dict:
    """Check a caller's metadata: plain names and types OpenVDB stores faithfully."""
    out = {}
    for key, value in (metadata or {}).items():
        if not isinstance(key, str) or not key or key.startswith(_RESERVED):
            raise ReaderError(f"metadata name {key!r} is empty, not a string, or reserved by OpenVDB")
        if isinstance(value, np.generic):
            value = value.item()
        if (
            isinstance(value, (list, tuple))
            and len(value) == 3
            and all(isinstance(v, (int, float, np.number)) for v in value)
        ):
            kind = int if all(isinstance(v, (int, np.integer)) for v in value) else float
            value = tuple(kind(v) for v in value)
        elif not isinstance(value, (str, bool, int, float)):
            raise ReaderError(f"metadata '{key}' is a {type(value).__name__}; use str, bool, int, float or 3 numbers")
        if isinstance(value, int) and not isinstance(value, bool) and not -(2**63) <= value < 2**63:
            raise ReaderError(f"metadata '{key}' = {value} does not fit in 64 bits")
        out[key] = value
    return out
