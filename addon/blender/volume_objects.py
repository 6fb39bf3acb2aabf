"""Blender volume objects made from Volray imports, and the voxels behind them.

Blender cannot hand Python the voxels of a volume grid, so each object
remembers its VDB file and grid in custom properties, and the voxels are read
through the core (and kept in memory for the session).
"""

from __future__ import annotations

from pathlib import Path

import bpy

from ..core.errors import VolrayError
from ..core.importing import ImportPlan
from ..core.volume import Volume
from .preferences import PACKAGE, preferences

#: Voxels of the objects rendered this session, keyed by (file, grid).
_VOXELS: dict[tuple[str, str], Volume] = {}


def cache_dir(context) -> Path:
    """Where converted VDB files go: the preferences' folder, else beside the .blend, else the user folder."""
    prefs = preferences(context)
    if prefs is not None and prefs.cache_dir:
        return Path(bpy.path.abspath(prefs.cache_dir))
    if bpy.data.filepath:
        return Path(bpy.path.abspath("//volray_cache"))
    return Path(bpy.utils.extension_path_user(PACKAGE, path="cache", create=True))


def create_volume_object(context, plan: ImportPlan, scale: float) -> bpy.types.Object:
    """A volume object for ``plan`` in the active collection; nothing is left behind on failure."""
    volume = plan.volume
    data = obj = None
    try:
        data = bpy.data.volumes.new(volume.name)
        data.filepath = str(plan.vdb_path)
        data.grids.load()
        if not data.grids.is_loaded:
            raise VolrayError(f"Blender could not load {plan.vdb_path}: {data.grids.error_message}")
        if plan.grid and plan.grid in data.grids:
            data.grids.active_index = list(data.grids.keys()).index(plan.grid)
        obj = bpy.data.objects.new(volume.name, data)
        obj.scale = (scale, scale, scale)
        obj["volray_vdb"] = str(plan.vdb_path)
        obj["volray_grid"] = plan.grid
        obj["volray_source"] = str(plan.source)
        context.collection.objects.link(obj)
    except Exception:
        if obj is not None:
            bpy.data.objects.remove(obj)
        if data is not None:
            bpy.data.volumes.remove(data)
        plan.discard()
        raise
    _VOXELS[(str(plan.vdb_path), plan.grid)] = volume
    return obj


def is_volray_volume(obj) -> bool:
    """True for a volume object that Volray can render."""
    return obj is not None and obj.type == "VOLUME" and bool(obj.get("volray_vdb") or obj.data.filepath)


def voxels_of(obj) -> Volume:
    """The voxels of a volume object, read once per session."""
    if not is_volray_volume(obj):
        raise VolrayError("the active object is not a volume: import one with Volray or select a volume object")
    path = str(obj.get("volray_vdb") or bpy.path.abspath(obj.data.filepath))
    grid = str(obj.get("volray_grid") or (obj.data.grids.active.name if obj.data.grids.active else "density"))
    key = (path, grid)
    if key not in _VOXELS:
        from ..core.vdb_io import read_vdb

        if not Path(path).exists():
            raise VolrayError(f"the volume file {path} is missing: re-import the volume")
        volume = read_vdb(path, grid=grid)
        volume.name = obj.name
        _VOXELS[key] = volume
    return _VOXELS[key]


def forget_voxels() -> None:
    """Drop the in-memory voxels (on unregister)."""
    _VOXELS.clear()
