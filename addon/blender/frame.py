"""One frame of the scene as the core sees it: which volumes, where, shaded how, lit by what.

The render engine (F12, animations) and the viewport both start here: the depsgraph's visible
volume objects (Volray imports and Blender's own, instances and parenting included, the current
frame's file of a sequence) and Mantaflow smoke and fire domains, each with its world matrix and
its shading model (:mod:`.shading`): its material (read into the core's model, with the grids it
names) or its transfer function; the scene's lights and world; the camera in world coordinates.
Meshes that are not fluid domains, and every other kind of object, are not rendered.

:func:`scene_sources` and :func:`frame_lighting` read bpy on the main thread into plain data;
:func:`load` and :func:`render_frame` are bpy-free, so the viewport's worker thread runs them.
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
    """Where one volume of a frame comes from: plain data, safe to hand to another thread.

    ``model`` is ``"TRANSFER"`` (``transfer`` says which function) or ``"MATERIAL"``: then
    ``material`` is the core's :class:`~..core.look.material.VolumeMaterial`, ``grids`` the grids it
    reads (name, width), and ``domain`` (a fluid domain) how its cache's grids sit in the object.
    """

    path: str
    grid: str
    index: int
    world: np.ndarray
    name: str
    transfer: object  # a preset name, "auto", or a TransferFunction (a ramp, read on the main thread)
    model: str = "TRANSFER"
    reason: str = ""
    material: object = None
    grids: tuple = ()
    domain: dict | None = None

    def key(self) -> tuple:
        """Identity for change detection: same file, place, shading."""
        if self.model == "MATERIAL":
            return (self.path, self.model, self.world.tobytes(), self.material.key(), self.grids,
                    str(sorted((self.domain or {}).items())))
        tf = self.transfer if isinstance(self.transfer, str) else (self.transfer.points, self.transfer.space)
        return self.path, self.grid, self.index, self.world.tobytes(), str(tf)


@dataclass
class Frame:
    """The volumes of one frame by model, the lights, and what was left out and why."""

    items: list[SceneItem] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)
    material_items: list = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        return [item.name for item in self.items] + [item.name for item in self.material_items]

    @property
    def empty(self) -> bool:
        return not self.items and not self.material_items


def engine_settings(props, width: int, height: int):
    """The core's RenderSettings for the engine: Render Properties' step, threshold, brick, layout and TVS test."""
    from ..core.render import RenderSettings

    return RenderSettings(width=width, height=height, step=round(props.step, 6),
                          ert_threshold=round(props.ert_threshold, 6), brick=props.brick,
                          layout=props.layout_choice.lower(), tvs_test=props.tvs_test.lower())


def scene_sources(depsgraph) -> tuple[list[Source], list[str]]:
    """The visible volume objects and fluid domains of ``depsgraph`` as :class:`Source` s, and those left
    out and why.

    Main thread only (it reads bpy); fast: no voxels are read here (a material's grids are listed from
    the file's metadata).
    """
    from .fluid_domain import domain_source, is_domain
    from .shading import shading_model
    from .transfer_ramp import object_transfer
    from .volume_objects import volume_file

    scene = depsgraph.scene
    sources, left_out = [], []
    for instance in depsgraph.object_instances:
        obj = instance.object
        original = obj.original
        name = original.name if not instance.is_instance else f"{original.name} (instance)"
        try:
            if obj.type == "MESH" and is_domain(original):
                sources.append(Source(world=_matrix(instance.matrix_world), name=name,
                                      **domain_source(original, depsgraph)))
                continue
            if obj.type != "VOLUME":
                continue
            path, grid, index = volume_file(original, depsgraph)
            model, reason = shading_model(original)
            source = Source(path, grid, index, _matrix(instance.matrix_world), name,
                            object_transfer(original, scene.volray), model=model, reason=reason)
            if model == "MATERIAL":
                _material_source(source, original)
            sources.append(source)
        except VolrayError as exc:
            left_out.append(f"{original.name}: {exc}")
    return sources, left_out


def _material_source(source: Source, obj) -> None:
    """Fill a source's material, from the object's material and the grids its file holds."""
    from .material_nodes import translate
    from .shading import file_grids, object_material

    kinds = file_grids(source.path)
    names = set(kinds)
    data = obj.data
    render = getattr(data, "render", None)
    space = getattr(render, "space", "OBJECT") if render is not None else "OBJECT"
    material = translate(object_material(obj), names, space)
    if not material.grids & names:
        raise VolrayError(f"its material '{material.name}' reads none of its grids ({', '.join(sorted(names))}): "
                          "Cycles draws nothing then, and so does Volray (read one with an Attribute node)")
    source.material = material
    source.grids = tuple(sorted((g, 3 if kinds.get(g, "").startswith("vec3") else 1) for g in material.grids
                                if g in names))
    clipping = float(getattr(render, "clipping", 0.0)) if render is not None else 0.0
    source.domain = {"clipping": clipping} if clipping > 0 else None


def load(sources: list[Source], cache, left_out: list[str] | None = None) -> Frame:
    """The frame's volumes from their sources: voxels (through ``cache``), transforms, shading.

    bpy-free, so the viewport's worker thread can read files.  A volume that cannot be read, or whose
    transform is not a similarity, is left out with the reason.
    """
    from ..core.look import TransferFunction, preset_for, resolve

    frame = Frame(left_out=list(left_out or []))
    for source in sources:
        try:
            if source.model == "MATERIAL":
                frame.material_items.append(material_item(source, cache))
                continue
            volume = cache.load(source.path, source.grid, source.index)
            spec = source.transfer
            tf = spec if isinstance(spec, TransferFunction) else (preset_for(volume) if spec == "auto"
                                                                  else resolve(spec))
            frame.items.append(SceneItem(volume, tf, np.linalg.inv(source.world), name=source.name))
        except VolrayError as exc:
            frame.left_out.append(f"{source.name}: {exc}")
    return frame


def material_item(source: Source, cache):
    """The core's :class:`~..core.render.material_scene.MaterialItem` of a material source: its grids
    read (a vector grid as three), placed as the source says."""
    from ..core.render import MaterialItem
    from ..core.volumes import GridStack, vector_channels
    from .fluid_domain import derived_grids, place_grids

    grids, vectors = {}, []
    for name, width in source.grids:
        if width == 3:
            for channel, part in zip(vector_channels(name), cache.load_vector(source.path, name)):
                grids[channel] = part
            vectors.append(name)
        else:
            grids[name] = cache.load(source.path, name, -1)
    if not grids:  # a material that reads no grid still fills the volume's own box
        grids[source.grid] = cache.load(source.path, source.grid, source.index)
    domain = source.domain or {}
    if domain.get("clipping"):
        grids = {name: _clipped(volume, domain["clipping"]) for name, volume in grids.items()}
    if domain.get("derive"):
        grids = derived_grids(grids, domain["derive"], _mapped)
        grids = {n: g for n, g in grids.items() if n in source.material.grids or n == source.grid}
    if domain.get("placement"):
        grids = place_grids(grids, domain["placement"])
    stack = GridStack(grids, tuple(vectors), primary=source.grid, name=source.name)
    return MaterialItem(stack, source.material, np.linalg.inv(source.world), source.name)


def _clipped(volume, clipping: float):
    """A grid with its values at or below ``clipping`` made 0: the volume's *Clipping*, as Cycles
    deactivates those voxels."""
    return _mapped(volume, lambda a: np.where(a > clipping, a, 0).astype(a.dtype))


def _mapped(volume, fn):
    """``volume`` with ``fn`` applied to each voxel (``fn(0) == 0``), once per (grid, fn's code and values)."""
    from ..core.volumes import map_voxels

    key = (fn.__code__, fn.__defaults__, tuple(c.cell_contents for c in fn.__closure__ or ()))
    return map_voxels(volume, fn, key)[0]


def frame_lighting(depsgraph):
    """The frame's lights and world (main thread): :func:`~.lights.scene_lighting`."""
    from .lights import scene_lighting

    return scene_lighting(depsgraph)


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
    """The colour behind the volumes (linear RGB): the world's (its Background node's radiance, else
    ``World.color``), unless *Film > Transparent* is on."""
    from .lights import world_of

    if scene.render.film_transparent:
        return None
    world, _notes = world_of(scene)
    return np.array(world.radiance, dtype=np.float32)


def to_result(image: np.ndarray, window: tuple[int, int, int, int] | None, back: np.ndarray | None,
              transmittance: np.ndarray | None = None) -> np.ndarray:
    """A core image (row 0 at the top, premultiplied) as Combined pass pixels: bottom row first, flat.

    ``window``: the border ``(x0, y0, x1, y1)`` (y up) to cut out; ``back``: a colour to put behind
    (alpha becomes 1), or None for a transparent film; ``transmittance``: ``(H, W, 3)``, what the
    material model's volumes let through per colour (else ``1 - alpha``, grey).
    """
    height = image.shape[0]
    if window is not None:
        x0, y0, x1, y1 = window
        image = image[height - y1:height - y0, x0:x1]
        if transmittance is not None:
            transmittance = transmittance[height - y1:height - y0, x0:x1]
    out = np.empty(image.shape, np.float32)
    out[...] = image[::-1]
    if back is not None:
        over_world(out, transmittance[::-1] if transmittance is not None else None, back)
    return out.reshape(-1)


def over_world(image: np.ndarray, transmittance: np.ndarray | None, back) -> None:
    """Put the world's colour ``back`` behind a premultiplied ``image`` (in place; alpha becomes 1), seen
    through ``transmittance`` (``(..., 3)``; None: ``1 - alpha``, grey).

    One colour at a time: numpy's loops over a last axis of 3 inside 4 are several times slower than
    three plain multiply-adds (a 1080p frame: 85 ms against 24 ms).
    """
    back = np.asarray(back, np.float32)
    grey = None if transmittance is not None else 1.0 - image[..., 3]
    for c in range(3):
        through = grey if grey is not None else transmittance[..., c]
        image[..., c] += through * back[c]
    image[..., 3] = 1.0


@dataclass
class Rendered:
    """A frame's image from both models: premultiplied RGBA, the colour transmittance, the results."""

    image: np.ndarray
    transmittance: np.ndarray | None
    results: list
    text: str


def render_frame(renderer, frame: Frame, lighting, camera, settings, variant: str, window=None, progress=None,
                 stop=None) -> Rendered | None:
    """Render a loaded frame (bpy-free): the transfer-function volumes as before (one with ``variant``,
    several jointly), the material volumes with the lights and the world (one with ``variant``, several
    jointly); a frame with both composites the nearer model's image over the other's (by the distance
    of the volumes' centres from the eye: they are not marched jointly, and the results say so).
    ``None`` when ``stop()`` cancelled it."""
    from ..core.render import render_material, render_scene

    results, layers, parts = [], [], []
    if frame.material_items:
        result = render_material(renderer, frame.material_items, lighting, camera, settings, variant,
                                 window=window, progress=progress, stop=stop)
        if result is None:
            return None
        results.append(result)
        layers.append((_distance(frame.material_items, camera, settings), result.image, result.transmittance))
        parts.append(_text(result, [i.name for i in frame.material_items], "material"))
    if frame.items:
        if stop is not None and stop():
            return None
        if len(frame.items) == 1:
            item = frame.items[0]
            result = renderer.render(item.volume, item.tf, item.local_camera(camera), settings, variant, window=window)
        else:
            result = render_scene(renderer, frame.items, camera, settings, window=window)
        results.append(result)
        layers.append((_distance(frame.items, camera, settings), result.image, None))
        parts.append(_text(result, [i.name for i in frame.items], "transfer function"))
    layers.sort(key=lambda layer: layer[0])
    image, trans = layers[0][1], layers[0][2]
    if len(layers) > 1:  # the nearer over the farther, per colour
        front_t = trans if trans is not None else np.repeat(1.0 - image[..., 3:4], 3, axis=2)
        back_image, back_t = layers[1][1], layers[1][2]
        back_t = back_t if back_t is not None else np.repeat(1.0 - back_image[..., 3:4], 3, axis=2)
        rgb = image[..., :3] + front_t * back_image[..., :3]
        trans = front_t * back_t
        image = np.concatenate([rgb, 1.0 - trans.mean(axis=2, keepdims=True)], axis=2).astype(np.float32)
        parts.append("the two models composited by distance, not marched jointly")
    return Rendered(image, trans, results, "; ".join(parts))


def _distance(items, camera, settings) -> float:
    eye = np.asarray(camera.basis(max(1, settings.width), max(1, settings.height)).eye, dtype=np.float64)
    centres = []
    for item in items:
        grids = item.volume if hasattr(item, "volume") else next(iter(item.grids.grids.values()))
        local = np.append(grids.center, 1.0)
        centres.append((np.linalg.inv(item.world_to_local) @ local)[:3])
    return float(min(np.linalg.norm(c - eye) for c in centres))


def _text(result, names: list[str], model: str) -> str:
    what = names[0] if len(names) == 1 else f"{len(names)} volumes jointly"
    variant = (result.auto or {}).get("variant", result.variant)
    return f"{what} ({model}), {variant} on the {result.layout} layout, kernel {result.kernel_s * 1e3:.0f} ms"
