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
from .readers._common import file_stem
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
    #: A time series: every frame's file in order (``vdb_path`` is the first), numbered from 1 so that
    #: Blender's volume sequence finds frame ``f``'s file at scene frame ``f``; empty for one volume.
    frames: list[Path] = field(default_factory=list)

    def discard(self) -> None:
        """Undo the file side of the import: remove the cache files if this import wrote them."""
        if self.created:
            for path in self.frames or [self.vdb_path]:
                path.unlink(missing_ok=True)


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

    source = Path(path)
    volume = read_volume(source, **options)
    if source.suffix.lower() == ".vdb" and volume.info.get("grid_class", "fog volume") != "level set":
        grid = str(volume.info.get("grid", "density"))
        return ImportPlan(volume=volume, vdb_path=source.resolve(), grid=grid, created=False, source=source,
                          notes=["the .vdb file is referenced directly"])
    return _converted([volume], source, cache_dir, options)


def prepare_imports(path: str | Path, cache_dir: str | Path, progress=None, **options) -> list[ImportPlan]:
    """:func:`prepare_import` for any file, and for a TIFF of several channels or time points one plan per
    channel (each its own object, with its own ramp), a time series' plan holding a VDB file per frame
    (a Blender volume sequence).

    ``progress(done, total)`` is told after each file written. All or nothing: when one channel fails, the
    files the others wrote are removed.
    """
    from .readers import detect_format

    source = Path(path)
    if options.get("format", None) not in (None, "tiff") or "channel" in options or "frame" in options \
            or detect_format(source) != "tiff":
        return [prepare_import(source, cache_dir, **options)]
    from .readers.tiff import channel_volume, read_tiff_stack

    stack = read_tiff_stack(source)
    reader = {k: v for k, v in options.items() if k in ("spacing", "origin", "name")}
    several = len(stack.channels) > 1
    total, done, plans = len(stack.channels) * stack.frames, 0, []
    try:
        for k, channel in enumerate(stack.channels):
            label = reader.get("name") or (f"{file_stem(str(source))} {channel}" if several else None)
            frames = [channel_volume(stack, k, f, source, reader.get("spacing"), reader.get("origin", (0, 0, 0)),
                                     label) for f in range(stack.frames)]
            plans.append(_converted(frames, source, cache_dir, {**options, "channel": k} if several else options))
            done += len(frames)
            if progress is not None:
                progress(done, total)
    except Exception:
        for plan in plans:
            plan.discard()
        raise
    return plans


def _converted(frames: list[Volume], source: Path, cache_dir, options: dict) -> ImportPlan:
    """The plan of volumes read from ``source``: one VDB file in the cache folder, or one per frame of a
    time series (``name-KEY_0001.vdb``...), named after their content (an existing one is reused)."""
    from .vdb_io import write_vdb

    cache = Path(cache_dir)
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReaderError(f"cannot create the cache folder {cache}: {exc.strerror}; choose another in the "
                          "preferences") from None
    volume = frames[0]
    key = content_hash(volume, options) if len(frames) == 1 else _frames_hash(frames, options)
    stem = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in volume.name)[:40] or "volume"
    targets = [cache / f"{stem}-{key}.vdb"] if len(frames) == 1 else \
        [cache / f"{stem}-{key}_{f + 1:04d}.vdb" for f in range(len(frames))]
    sequence = targets if len(frames) > 1 else []
    if all(t.exists() for t in targets):
        return ImportPlan(volume=volume, vdb_path=targets[0], grid="density", created=False, source=source,
                          notes=["reused the cached VDB with the same content"], frames=sequence)
    metadata = {"volray_source": str(source), "volray_options": json.dumps(options, default=str),
                "volray_source_format": str(volume.info.get("format", ""))}
    for key in ("map_mean", "map_rms"):  # a density map's statistics: its first look in a later session
        if volume.info.get(key) is not None:
            metadata[f"volray_{key}"] = float(volume.info[key])
    written = []
    try:
        for frame, target in zip(frames, targets):
            write_vdb(frame, target, {**metadata, "volray_value_min": float(frame.value_range[0]),
                                      "volray_value_max": float(frame.value_range[1])})
            written.append(target)
    except Exception:
        for target in written:
            target.unlink(missing_ok=True)
        raise
    notes = [f"a time series of {len(frames)} frames: a volume sequence from frame 1"] if sequence else []
    return ImportPlan(volume=volume, vdb_path=targets[0], grid="density", created=True, source=source, notes=notes,
                      frames=sequence)


def _frames_hash(frames: list[Volume], options: dict) -> str:
    """One key for every frame of a time series (each frame's content hash, in order)."""
    h = hashlib.blake2b(digest_size=10)
    for frame in frames:
        h.update(content_hash(frame, options).encode())
    return h.hexdigest()
