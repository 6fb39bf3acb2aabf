"""Voxels read from files, kept for the session within a memory budget (least recently used dropped).

The render engine's frames, the viewport's worker thread and the panel's operators all ask for
voxels by ``(file, grid name, grid index)``; a sequence's frames already read stay here, so
scrubbing back costs nothing until the budget is spent.  bpy-free and thread-safe: the viewport
reads files off Blender's main thread.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path

from ..errors import VolrayError


def nbytes(volume) -> int:
    """Host memory a volume's voxels take."""
    return int(volume.nbytes if volume.layout in ("sparse", "components") else volume.data.nbytes)


class _Components:
    """A vector grid's three component volumes, kept as one entry of the cache."""

    layout = "components"

    def __init__(self, parts) -> None:
        self.parts = tuple(parts)
        self.nbytes = sum(int(p.data.nbytes) for p in self.parts)


class VoxelCache:
    """``(file, grid, index) -> volume``, least recently used first, at most ``budget`` bytes (one always kept)."""

    def __init__(self, budget: int) -> None:
        self.budget = int(budget)
        self._items: OrderedDict[tuple, object] = OrderedDict()
        self._lock = threading.RLock()
        self.reads = 0  # files read, so tests can see a hit

    def get(self, key: tuple):
        """The volume kept under ``key`` (made most recent), or None."""
        with self._lock:
            volume = self._items.get(key)
            if volume is not None:
                self._items.move_to_end(key)
            return volume

    def put(self, key: tuple, volume) -> None:
        """Keep ``volume``; drop the least recently used beyond the budget."""
        with self._lock:
            self._items[key] = volume
            self._items.move_to_end(key)
            total = sum(nbytes(v) for v in self._items.values())
            while total > self.budget and len(self._items) > 1:
                _key, dropped = self._items.popitem(last=False)
                total -= nbytes(dropped)

    def load(self, path: str, grid: str, index: int):
        """The volume of ``(path, grid, index)`` (index -1: by name), read once."""
        key = (str(path), str(grid), int(index))
        volume = self.get(key)
        if volume is None:
            from .vdb_io import read_vdb

            if not Path(path).exists():
                raise VolrayError(f"the volume file {path} is missing: re-import the volume")
            volume = read_vdb(path, grid=grid, index=index if index >= 0 else None)
            with self._lock:
                self.reads += 1
            self.put(key, volume)
        return volume

    def load_vector(self, path: str, grid: str) -> tuple:
        """The three component volumes of the vector grid ``grid`` of ``path``, read once."""
        key = (str(path), str(grid), "vector")
        found = self.get(key)
        if found is None:
            from .vdb_io import read_vdb_vector

            if not Path(path).exists():
                raise VolrayError(f"the volume file {path} is missing: re-import the volume")
            found = _Components(read_vdb_vector(path, grid))
            with self._lock:
                self.reads += 1
            self.put(key, found)
        return found.parts

    def bytes(self) -> int:
        """Memory held now."""
        with self._lock:
            return sum(nbytes(v) for v in self._items.values())

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
