"""Blender volume objects made from Volray imports, and the voxels behind them.

Blender cannot hand Python the voxels of a volume grid, so each object
remembers its VDB file and grid in custom properties, and the voxels are read
through the core (and kept in memory for the session).  A ``.vdb`` is read as
its bricks (:class:`~..core.sparse.SparseVolume`): memory follows the active
voxels, not the box.
"""

from __future__ import annotations

from pathlib import Path

import bpy

from ..core.errors import VolrayError
from ..core.importing import ImportPlan
from ..core.sparse import SparseVolume
from ..core.volume import Volume
from .preferences import PACKAGE, preferences

#: Voxels of the objects rendered this session, keyed by (file, grid name, grid index); the index tells
#: apart grids with the same name (Houdini writes several "density" grids to one file).
_VOXELS: dict[tuple[str, str, int], Volume | SparseVolume] = {}


def cache_dir(context) -> Path:
    """Where converted VDB files go: the preferences' folder, else beside the .blend, else the user folder."""
    prefs = preferences(context)
    if prefs is not None and prefs.cache_dir:
        return Path(bpy.path.abspath(prefs.cache_dir))
    if bpy.data.filepath:
        return Path(bpy.path.abspath("//volray_cache"))
    return Path(bpy.utils.extension_path_user(PACKAGE, path="cache", create=True))


def grid_index_of(plan: ImportPlan) -> int:
    """Position of the chosen grid in the file Blender loads: the user's own .vdb, else -1 (one grid)."""
    if Path(plan.vdb_path).resolve() != Path(plan.source).resolve():
        return -1  # a converted file holds a single "density" grid
    return int(plan.volume.info.get("grid_index", -1))


def blender_path(path: Path) -> str:
    """``path`` as the datablock stores it: relative (``//...``) inside a saved .blend's folder, so the
    file and its cache folder move together; absolute otherwise."""
    if bpy.data.filepath:
        blend_dir = Path(bpy.path.abspath("//")).resolve()
        if Path(path).resolve().is_relative_to(blend_dir):
            return bpy.path.relpath(str(path))
    return str(path)


def create_volume_object(context, plan: ImportPlan, scale: float) -> bpy.types.Object:
    """A volume object for ``plan`` in the active collection; nothing is left behind on failure."""
    volume = plan.volume
    index = grid_index_of(plan)
    data = obj = None
    try:
        data = bpy.data.volumes.new(volume.name)
        data.filepath = blender_path(plan.vdb_path)
        data.grids.load()
        if not data.grids.is_loaded:
            raise VolrayError(f"Blender could not load {plan.vdb_path}: {data.grids.error_message}")
        names = list(data.grids.keys())
        if 0 <= index < len(names) and names[index] == plan.grid:
            data.grids.active_index = index  # Blender lists grids in file order, same names included
        elif plan.grid in names:
            data.grids.active_index = names.index(plan.grid)
        obj = bpy.data.objects.new(volume.name, data)
        obj.scale = (scale, scale, scale)
        obj["volray_vdb"] = str(plan.vdb_path)
        obj["volray_grid"] = plan.grid
        obj["volray_grid_index"] = index
        obj["volray_source"] = str(plan.source)
        obj["volray_nonfinite"] = int(volume.nonfinite_count)
        context.collection.objects.link(obj)
    except Exception:
        if obj is not None:
            bpy.data.objects.remove(obj)
        if data is not None:
            bpy.data.volumes.remove(data)
        plan.discard()
        raise
    _VOXELS[(str(Path(plan.vdb_path).resolve()), plan.grid, index)] = volume
    return obj


def is_volray_volume(obj) -> bool:
    """True for a volume object that Volray can render."""
    return obj is not None and obj.type == "VOLUME" and bool(obj.get("volray_vdb") or obj.data.filepath)


def active_grid_name(data) -> str:
    """The name of the volume datablock's active grid ("density" when none is loaded)."""
    grids = data.grids
    if not grids.is_loaded:
        grids.load()
    if 0 <= grids.active_index < len(grids):
        return grids[grids.active_index].name
    return "density"


def voxels_of(obj) -> Volume | SparseVolume:
    """The voxels of a volume object, read once per session."""
    if not is_volray_volume(obj):
        raise VolrayError("the active object is not a volume: import one with Volray or select a volume object")
    # The datablock's path first: Blender remaps it when the .blend is saved elsewhere.
    path = bpy.path.abspath(obj.data.filepath) if obj.data.filepath else str(obj.get("volray_vdb"))
    path = str(Path(path).resolve())
    grid = str(obj.get("volray_grid") or active_grid_name(obj.data))
    index = int(obj.get("volray_grid_index", -1))
    key = (path, grid, index)
    if key not in _VOXELS:
        from ..core.vdb_io import read_vdb

        if not Path(path).exists():
            raise VolrayError(f"the volume file {path} is missing: re-import the volume")
        volume = read_vdb(path, grid=grid, index=index if index >= 0 else None)
        volume.name = obj.name
        _VOXELS[key] = volume
    return _VOXELS[key]


def forget_voxels() -> None:
    """Drop the in-memory voxels (on unregister)."""
    _VOXELS.clear()
