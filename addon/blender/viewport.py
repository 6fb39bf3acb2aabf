"""The Rendered viewport: a worker thread ray-casts, ``view_draw`` shows its newest frame.

``view_update`` (main thread, after a depsgraph change) takes a :class:`~.frame.Source` snapshot
of the scene: plain data, no bpy.  ``view_draw`` (main thread, every redraw) reads the view's
matrices and region size; when they or the scene changed it posts a job with a new generation.
The worker (no bpy, its own OpenCL renderer, so F12 on another thread never shares a queue with
it) reads voxels off the main thread, renders a *coarse* frame at a quarter of the region's
resolution and twice the step, publishes it, waits for the view to rest, then renders the
*refined* frame at full resolution; a newer generation makes it drop the stale work.  pyopencl
releases the GIL while the kernel runs, so Blender's UI keeps drawing.  Frames go through host
memory (no OpenCL-OpenGL interop from Python) into a half-float texture, drawn premultiplied
with Blender's display transform applied (the values are scene-linear).
"""

from __future__ import annotations

import logging
import threading
import time
import weakref
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

#: Resolution divider and step factor of the coarse frame shown while the view moves.
COARSE_DIVIDER = 4
COARSE_STEP = 2.0
#: The view must rest this long before the refined frame is rendered.
REST_S = 0.12
#: Largest value a half-float texture holds (beyond it Blender shows black).
HALF_MAX = 65000.0


@dataclass
class Job:
    """What to render: a scene snapshot, a view, a generation number."""

    generation: int
    sources: list
    left_out: list
    settings: object  # core RenderSettings without the size
    variant: str
    camera: object  # ViewCamera in world coordinates
    width: int
    height: int
    device: str | None
    lighting: object = None  # the material model's lights and world (core Lighting), read on the main thread
    back: object = None  # the world's colour behind material volumes, None with a transparent film


@dataclass
class Published:
    """A finished frame."""

    generation: int
    level: str  # "coarse" or "refined"
    image: np.ndarray  # (h, w, 4) float32, bottom row first, premultiplied, clamped
    seconds: float
    text: str


def coarse_size(width: int, height: int) -> tuple[int, int]:
    """The coarse frame's size: the region divided by :data:`COARSE_DIVIDER`, at least one pixel."""
    return max(1, -(-width // COARSE_DIVIDER)), max(1, -(-height // COARSE_DIVIDER))


def render_job(renderer, cache, job: Job, level: str):
    """Render one level of ``job`` (worker thread, no bpy): ``(Rendered or None, Frame)``.

    Material volumes are shown over the world's colour (what F12 renders), transfer-function volumes
    over the viewport's own background, as before."""
    from .frame import load, over_world, render_frame

    width, height = (job.width, job.height) if level == "refined" else coarse_size(job.width, job.height)
    settings = job.settings.with_(width=width, height=height,
                                  step=job.settings.step * (1.0 if level == "refined" else COARSE_STEP))
    frame = load(job.sources, cache, job.left_out)
    if frame.empty:
        return None, frame
    rendered = render_frame(renderer, frame, job.lighting, job.camera, settings, job.variant)
    if rendered is not None and rendered.transmittance is not None and job.back is not None:
        image = rendered.image.copy()
        over_world(image, rendered.transmittance, job.back)
        rendered.image = image
    return rendered, frame


class Viewport:
    """The viewport state of one render engine instance (see the module docstring)."""

    def __init__(self, engine) -> None:
        # Weak: the engine holds this object, and a strong reference back (with the worker thread
        # holding it too) would keep both alive past the viewport, and its GPU texture past Blender's
        # exit, which reports it as unfreed memory.
        self._engine = weakref.ref(engine)
        self._cond = threading.Condition()
        self._job: Job | None = None
        self._published: Published | None = None
        self._generation = 0
        self._scene = None  # (sources, left_out, key)
        self._view_key = None
        self._texture = None  # (generation, level, GPUTexture)
        self._alive = True
        self._thread = threading.Thread(target=self._run, name="Volray viewport", daemon=True)
        self._thread.start()
        self.renders = 0  # frames published, for tests and the status text

    # ------------------------------------------------------------ main thread
    def update_scene(self, context, depsgraph) -> None:
        """Snapshot the scene (``view_update``); a change restarts the progression at the coarse frame."""
        from .frame import background, frame_lighting, scene_sources

        sources, left_out = scene_sources(depsgraph)
        lighting = back = None
        if any(s.model == "MATERIAL" for s in sources):
            lighting, notes = frame_lighting(depsgraph)
            left_out = left_out + notes
            back = background(depsgraph.scene)
        key = (tuple(s.key() for s in sources), tuple(left_out), self._settings_key(depsgraph.scene),
               repr(lighting), None if back is None else tuple(back))
        if self._scene is None or self._scene[2] != key:
            self._scene = (sources, left_out, key, lighting, back)
            self._view_key = None  # post a new job at the next draw

    @staticmethod
    def _settings_key(scene) -> tuple:
        p = scene.volray
        return p.step, p.ert_threshold, p.brick, p.engine_variant, p.layout_choice, p.device

    def draw(self, engine, context, depsgraph) -> None:
        """``view_draw`` of ``engine``: post a job when the view moved, then draw the newest frame."""
        region, r3d = context.region, context.region_data
        width, height = int(region.width), int(region.height)
        view = (tuple(map(tuple, r3d.view_matrix)), tuple(map(tuple, r3d.window_matrix)), r3d.is_perspective,
                width, height)
        if view != self._view_key and self._scene is not None:
            self._view_key = view
            self._post(context, depsgraph.scene, r3d, width, height)
        with self._cond:
            published = self._published
        if published is None:
            return
        engine.update_stats("", published.text)
        self._draw_frame(engine, depsgraph.scene, published, width, height)

    def _post(self, context, scene, r3d, width: int, height: int) -> None:
        from .camera_bridge import viewport_camera
        from .frame import engine_settings
        from .ops.common import device_spec

        sources, left_out, _key, lighting, back = self._scene
        props = scene.volray
        with self._cond:
            self._generation += 1
            self._job = Job(self._generation, sources, left_out, engine_settings(props, width, height),
                            props.engine_variant, viewport_camera(r3d), width, height,
                            device_spec(context, props), lighting, back)
            self._cond.notify()

    def _draw_frame(self, engine, scene, published: Published, width: int, height: int) -> None:
        import gpu
        from gpu_extras.presets import draw_texture_2d

        cached = self._texture
        if cached is None or cached[:2] != (published.generation, published.level):
            h, w = published.image.shape[:2]
            buffer = gpu.types.Buffer("FLOAT", w * h * 4, published.image.reshape(-1))
            texture = gpu.types.GPUTexture((w, h), format="RGBA16F", data=buffer)
            self._texture = cached = (published.generation, published.level, texture)
        gpu.state.blend_set("ALPHA_PREMULT")
        engine.bind_display_space_shader(scene)
        draw_texture_2d(cached[2], (0, 0), width, height)
        engine.unbind_display_space_shader()
        gpu.state.blend_set("NONE")

    def stop(self) -> None:
        """End the worker (the engine is going away)."""
        with self._cond:
            self._alive = False
            self._cond.notify()
        if threading.current_thread() is threading.main_thread():
            self._texture = None  # GPU memory goes back here, on the thread that drew with it

    # ------------------------------------------------------------ worker thread
    def _run(self) -> None:
        from ..core.errors import VolrayError
        from ..core.opencl import choose_device
        from ..core.render import Renderer
        from .volume_objects import VOXELS

        renderers: dict = {}
        while True:
            with self._cond:
                while self._alive and self._job is None:
                    self._cond.wait()
                if not self._alive:
                    return
                job, self._job = self._job, None
            try:
                renderer = renderers.get(job.device)
                if renderer is None:
                    renderer = renderers[job.device] = Renderer(choose_device(job.device).device)
                for level in ("coarse", "refined"):
                    if level == "refined" and not self._rest(job.generation):
                        break  # the view moved on: its own job is waiting
                    t0 = time.perf_counter()
                    result, frame = render_job(renderer, VOXELS, job, level)
                    self._publish(job, level, result, frame, time.perf_counter() - t0)
            except VolrayError as exc:
                self._publish(job, "refined", None, None, 0.0, error=str(exc).splitlines()[0])
            except Exception:  # a worker must not die silently: log it and wait for the next job
                log.exception("Volray viewport render failed")

    def _rest(self, generation: int) -> bool:
        """Wait :data:`REST_S` for the view to rest; False when a newer job came (or we are stopping)."""
        with self._cond:
            self._cond.wait_for(lambda: self._job is not None or not self._alive, timeout=REST_S)
            return self._alive and self._job is None and self._generation == generation

    def _publish(self, job: Job, level: str, result, frame, seconds: float, error: str | None = None) -> None:
        if result is None:
            w, h = (job.width, job.height) if level == "refined" else coarse_size(job.width, job.height)
            image = np.zeros((h, w, 4), np.float32)
            text = f"Volray: {error}" if error else "Volray: no volume to render"
        else:
            image = np.clip(result.image[::-1], 0.0, HALF_MAX)  # bottom row first, as textures are
            first = result.results[0]
            variant = (first.auto or {}).get("variant", first.variant)
            count = len(frame.names) if frame is not None else 1
            text = (f"Volray {level}: {image.shape[1]}x{image.shape[0]} {variant}, {seconds * 1e3:.0f} ms"
                    + (f" ({count} volumes)" if count > 1 else ""))
        with self._cond:
            if job.generation != self._generation and self._published is not None:
                return  # stale: a newer view is already being rendered
            self._published = Published(job.generation, level, np.ascontiguousarray(image, np.float32), seconds,
                                        text)
            self.renders += 1
        engine = self._engine()
        try:
            if engine is None:
                raise ReferenceError("the engine is gone")
            engine.tag_redraw()  # only sets a flag the window manager reads: safe from this thread
        except ReferenceError:  # the engine was freed while this frame rendered
            self.stop()
