"""One frame of the scene as the core sees it: which volumes, where, with what transfer function.

The render engine (F12, animations) and the viewport both start here: the depsgraph's visible
volume objects (Volray imports and Blender's own, instances and parenting included, the current
frame's file of a sequence), each with its world matrix and its own transfer function, and the
camera in world coordinates.  Meshes and every other kind of object are not rendered.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.errors import VolrayError
from ..core.render import SceneItem


def _matrix(m) -> np.ndarray:
    return np.array([list(row) for row in m], dtype=np.float64)


@dataclass
class Source:
    """Where one volume of a frame comes from: plain data, safe to hand to another thread."""

    path: str
    grid: str
    index: int
    world: np.ndarray
    name: str
    transfer: object  # a preset name, "auto", or a TransferFunction (a ramp, read on the main thread)

    def key(self) -> tuple:
        """Identity for change detection: same file, place and transfer function."""
        tf = self.transfer if isinstance(self.transfer, str) else (self.transfer.points, self.transfer.space)
        return self.path, self.grid, self.index, self.world.tobytes(), str(tf)


@dataclass
class Frame:
    """The volumes of one frame, and what was left out and why."""

    items: list[SceneItem] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        return [item.name for item in self.items]


def engine_settings(props, width: int, height: int):
    """The core's RenderSettings for the engine: Render Properties' step, threshold, brick, layout and TVS test."""
    from ..core.render import RenderSettings

    return RenderSettings(width=width, height=height, step=round(props.step, 6),
                          ert_threshold=round(props.ert_threshold, 6), brick=props.brick,
                          layout=props.layout_choice.lower(), tvs_test=props.tvs_test.lower())


def scene_sources(depsgraph) -> tuple[list[Source], list[str]]:
    """The visible volume objects of ``depsgraph`` as :class:`Source` s, and those left out and why.

    Main thread only (it reads bpy); fast: no voxels are read here.
    """
    from .transfer_ramp import object_transfer
    from .volume_objects import volume_file

    scene = depsgraph.scene
    sources, left_out = [], []
    for instance in depsgraph.object_instances:
        obj = instance.object
        if obj.type != "VOLUME":
            continue
        original = obj.original
        try:
            path, grid, index = volume_file(original, depsgraph)
            name = original.name if not instance.is_instance else f"{original.name} (instance)"
            sources.append(Source(path, grid, index, _matrix(instance.matrix_world), name,
                                  object_transfer(original, scene.volray)))
        except VolrayError as exc:
            left_out.append(f"{original.name}: {exc}")
    return sources, left_out


def load(sources: list[Source], cache, left_out: list[str] | None = None) -> Frame:
    """The frame's volumes from their sources: voxels (through ``cache``), transforms and transfer functions.

    bpy-free, so the viewport's worker thread can read files.  A volume that cannot be read, or whose
    transform is not a similarity, is left out with the reason.
    """
    from ..core.look import TransferFunction, preset_for, resolve

    frame = Frame(left_out=list(left_out or []))
    for source in sources:
        try:
            volume = cache.load(source.path, source.grid, source.index)
            spec = source.transfer
            tf = spec if isinstance(spec, TransferFunction) else (preset_for(volume) if spec == "auto"
                                                                  else resolve(spec))
            frame.items.append(SceneItem(volume, tf, np.linalg.inv(source.world), name=source.name))
        except VolrayError as exc:
            frame.left_out.append(f"{source.name}: {exc}")
    return frame


def scene_volumes(depsgraph) -> Frame:
    """:func:`scene_sources` then :func:`load` on the session's voxel cache (the main thread's way)."""
    from .volume_objects import VOXELS, _budget

    VOXELS.budget = _budget()
    sources, left_out = scene_sources(depsgraph)
    return load(sources, VOXELS, left_out)


def frame_size(engine) -> tuple[int, int]:
    """The image size a render engine produces: resolution times percentage (``engine.resolution_x/y``)."""
    return int(engine.resolution_x), int(engine.resolution_y)


def border(render, width: int, height: int) -> tuple[int, int, int, int] | None:
    """The render border in pixels ``(x0, y0, x1, y1)``, y up from the bottom, as Blender rounds it; or None.

    Blender truncates ``border * size`` in float32 (``RE_InitState``); a result is then that
    rectangle (with *Crop to Render Region*, the saved image too).
    """
    if not render.use_border:
        return None
    f = np.float32
    x0, x1 = (int(f(v) * f(width)) for v in (render.border_min_x, render.border_max_x))
    y0, y1 = (int(f(v) * f(height)) for v in (render.border_min_y, render.border_max_y))
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def background(scene) -> np.ndarray | None:
    """The colour behind the volumes (linear RGB): the world's, unless *Film > Transparent* is on."""
    if scene.render.film_transparent:
        return None
    world = scene.world
    return np.array(world.color[:3], dtype=np.float32) if world is not None else np.zeros(3, np.float32)


def to_result(image: np.ndarray, window: tuple[int, int, int, int] | None, back: np.ndarray | None) -> np.ndarray:
    """A core image (row 0 at the top, premultiplied) as Combined pass pixels: bottom row first, flat.

    ``window``: the border ``(x0, y0, x1, y1)`` (y up) to cut out; ``back``: a colour to put behind
    (alpha becomes 1), or None for a transparent film.
    """
    height = image.shape[0]
    if window is not None:
        x0, y0, x1, y1 = window
        image = image[height - y1:height - y0, x0:x1]
    out = image[::-1].astype(np.float32, copy=True)
    if back is not None:
        out[..., :3] += (1.0 - out[..., 3:4]) * back
        out[..., 3] = 1.0
    return np.ascontiguousarray(out).reshape(-1)
