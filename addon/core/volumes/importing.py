"""From a file on disk to a VDB file Blender can load, without touching Blender.

The Blender layer calls :func:`prepare_import`, then creates the object from
the returned plan; if that fails it calls :meth:`ImportPlan.discard`, so a
failed import leaves no cache file behind.  A ``.vdb`` the user gave is
referenced directly and never rewritten or deleted.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ReaderError
from .volume import Volume


@dataclass
class ImportPlan:
    """What an import will create.

    Attributes
    ----------
    volume : Volume or SparseVolume
        The voxels as read (kept in memory for rendering); a ``.vdb`` gives its bricks.
    vdb_path : Path
        The file the Blender volume datablock points at.
    grid : str
        Grid name inside ``vdb_path`` (``density`` for converted files).
    created : bool
        True when this import wrote ``vdb_path`` (so a failure must remove it).
    """

    volume: Volume
    vdb_path: Path
    grid: str
    created: bool
    source: Path
    notes: list[str] = field(default_factory=list)

    def discard(self) -> None:
        """Undo the file side of the import: remove the cache file if this import wrote it."""
        if self.created:
            self.vdb_path.unlink(missing_ok=True)


def content_hash(volume: Volume, options: dict) -> str:
    """A short hash of voxels, geometry and options: new content gets a new file name.

    Blender caches volume files by path for the whole process, so rewriting a
    file under the same name would never be seen.
    """
    h = hashlib.blake2b(digest_size=10)
    if volume.layout == "sparse":
        for part in (volume.atlas, volume.constants, volume.coords, volume.top, volume.blocks):
            h.update(np.ascontiguousarray(part).tobytes())
        h.update(json.dumps([volume.lead], default=str).encode())
    else:
        h.update(np.ascontiguousarray(volume.data).tobytes())
    h.update(json.dumps([list(volume.shape_xyz[::-1]), str(volume.dtype), volume.spacing, volume.origin,
                         options], sort_keys=True, default=str).encode())
    return h.hexdigest()


def prepare_import(path: str | Path, cache_dir: str | Path, **options) -> ImportPlan:
    """Read ``path`` and make sure a VDB for it exists.

    Parameters
    ----------
    path : path
        Any file or folder :func:`readers.read_volume` accepts.
    cache_dir : path
        Where converted files go (beside the .blend, or the extension's user folder).
    **options
        Reader options (``grid``, ``index``, ``levelset``, raw ``shape``...).

    Raises
    ------
    ReaderError
        When the file cannot be read; nothing has been written then.
    """
    from .readers import read_volume
    from .vdb_io import write_vdb

    source = Path(path)
    volume = read_volume(source, **options)
    if source.suffix.lower() == ".vdb" and volume.info.get("grid_class", "fog volume") != "level set":
        grid = str(volume.info.get("grid", "density"))
        return ImportPlan(volume=volume, vdb_path=source.resolve(), grid=grid, created=False, source=source,
                          notes=["the .vdb file is referenced directly"])
    cache = Path(cache_dir)
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReaderError(f"cannot create the cache folder {cache}: {exc.strerror}; choose another in the "
                          "preferences") from None
    key = content_hash(volume, options)
    stem = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in volume.name)[:40] or "volume"
    target = cache / f"{stem}-{key}.vdb"
    if target.exists():
        return ImportPlan(volume=volume, vdb_path=target, grid="density", created=False, source=source,
                          notes=["reused the cached VDB with the same content"])
    metadata = {"volray_source": str(source), "volray_options": json.dumps(options, default=str),
                "volray_value_min": float(volume.value_range[0]), "volray_value_max": float(volume.value_range[1]),
                "volray_source_format": str(volume.info.get("format", ""))}
    for key in ("map_mean", "map_rms"):  # a density map's statistics: its first look in a later session
        if volume.info.get(key) is not None:
            metadata[f"volray_{key}"] = float(volume.info[key])
    write_vdb(volume, target, metadata)
    return ImportPlan(volume=volume, vdb_path=target, grid="density", created=True, source=source)
