"""Blender volume objects made from Volray imports, and the voxels behind them.

Blender cannot hand Python the voxels of a volume grid, so each object
remembers its VDB file and grid in custom properties, and the voxels are read
through the core (and kept in memory for the session).  A ``.vdb`` is read as
its bricks (:class:`~..core.volumes.sparse.SparseVolume`): memory follows the active
voxels, not the box.
"""

from __future__ import annotations

from pathlib import Path

import bpy

from ..core.errors import VolrayError
from ..core.volumes import ImportPlan, SparseVolume, Volume, VoxelCache
from .preferences import PACKAGE, preferences

#: Voxels read this session, keyed by (file, grid name, grid index); the index tells apart grids with the
#: same name (Houdini writes several "density" grids to one file).  Bounded by the preferences' Voxel
#: Memory: scrubbing back through a sequence already read costs nothing.
VOXELS = VoxelCache(4096 << 20)


def _budget() -> int:
    prefs = preferences(bpy.context)
    return (prefs.memory_mb << 20) if prefs is not None else VOXELS.budget


def cached_bytes() -> int:
    """Memory held by the voxels kept in this session."""
    return VOXELS.bytes()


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
        if plan.frames:  # a time series: Blender's volume sequence, file f at scene frame f, the last held after
            # (set after the first file is loaded: the datablock's own frame is 0 until the depsgraph evaluates it)
            data.is_sequence = True
            data.frame_start, data.frame_duration, data.sequence_mode = 1, len(plan.frames), "EXTEND"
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
    VOXELS.budget = _budget()
    VOXELS.put((str(Path(plan.vdb_path).resolve()), plan.grid, index), volume)
    return obj


def is_volray_volume(obj) -> bool:
    """True for a volume object that Volray can render."""
    return obj is not None and obj.type == "VOLUME" and bool(obj.get("volray_vdb") or obj.data.filepath)


def active_grid_name(data) -> str:
    """The name of the volume datablock's active grid ("density" when none is loaded); a vector grid
    (a colour) is no transfer function's input, so then "density", else the first scalar grid."""
    grids = data.grids
    if not grids.is_loaded:
        grids.load()
    if 0 <= grids.active_index < len(grids):
        active = grids[grids.active_index]
        if not str(getattr(active, "data_type", "FLOAT")).startswith("VECTOR"):
            return active.name
        scalars = [g.name for g in grids if not str(getattr(g, "data_type", "FLOAT")).startswith("VECTOR")]
        if scalars:
            return "density" if "density" in scalars else scalars[0]
    return "density"


def volume_file(obj, depsgraph=None) -> tuple[str, str, int]:
    """``(file, grid name, grid index)`` of a volume object for the current frame.

    A Volume datablock that is a sequence (Blender's own import of ``name_0001.vdb`` ...) names
    the current frame's file on its evaluated copy (``grids.frame_filepath``), after the frame's
    sequence mode, start, offset and duration; ``depsgraph`` evaluates it (default: the context's).
    """
    if not is_volray_volume(obj):
        raise VolrayError("the active object is not a volume: import one with Volray or select a volume object")
    original = getattr(obj, "original", obj)
    data = original.data
    path = None
    if data.is_sequence:
        graph = depsgraph or bpy.context.evaluated_depsgraph_get()
        evaluated = original.evaluated_get(graph).data
        evaluated.grids.load()
        path = evaluated.grids.frame_filepath or None
        if not path:
            raise VolrayError(f"the sequence '{data.name}' has no file for frame {graph.scene.frame_current} "
                              "(see its Frame Start, Duration and Mode)")
    # The datablock's path first: Blender remaps it when the .blend is saved elsewhere.
    path = path or (bpy.path.abspath(data.filepath) if data.filepath else str(original.get("volray_vdb")))
    path = str(Path(bpy.path.abspath(path)).resolve())
    grid = str(original.get("volray_grid") or active_grid_name(data))
    index = int(original.get("volray_grid_index", -1))
    if data.is_sequence:
        index = -1  # the files of a sequence are told apart by name: Volray's grid index is its first file's
    return path, grid, index


def voxels_of(obj, depsgraph=None) -> Volume | SparseVolume:
    """The voxels of a volume object for the current frame, read once and kept within the memory budget."""
    VOXELS.budget = _budget()
    volume = VOXELS.load(*volume_file(obj, depsgraph))
    volume.name = getattr(obj, "original", obj).name
    return volume


def forget_voxels() -> None:
    """Drop the in-memory voxels (on unregister)."""
    VOXELS.clear()
