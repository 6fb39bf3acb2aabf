"""Volray as a Blender render engine: F12, animations and the viewport's Rendered mode.

``render()`` (F12, ``bpy.ops.render.render``, ``blender -b file.blend -f N / -a``) renders what
the scene camera sees: every visible volume object (:func:`~.frame.scene_volumes`), one with the
variant of Render Properties (AUTO by default), several marched jointly
(``kernels/scene.cl``).  The Render Result holds linear, premultiplied light in its Combined
pass; Blender's view transform applies on display and on save.  Resolution, percentage, the
render border (with or without crop) and *Film > Transparent* (else the world colour behind)
are honoured.  There is no Depth pass: the kernels do not keep a depth, and a volume has no
single one.

``view_update()`` and ``view_draw()`` draw the Rendered viewport progressively from a worker
thread (:mod:`.viewport`), so the UI never waits for a frame.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import bpy
import numpy as np

from ..core.errors import VolrayError

log = logging.getLogger(__name__)


@dataclass
class Job:
    """A frame ready to render: loaded once, then rendered in bands or whole."""

    frame: object
    lighting: object
    settings: object
    camera: object
    renderer: object
    variant: str


def prepare(depsgraph, width: int, height: int, camera=None, step_scale: float = 1.0) -> Job:
    """Read the frame of ``depsgraph`` (voxels, materials, lights) and what renders it (main thread).

    ``camera``: a world-space camera (default: the scene camera); ``step_scale`` coarsens the step.
    """
    from ..core.render import parallel_renderer
    from .camera_bridge import scene_camera
    from .frame import engine_settings, frame_lighting, scene_volumes
    from .ops.common import device_spec

    scene = depsgraph.scene
    props = scene.volray
    frame = scene_volumes(depsgraph)
    lighting, notes = frame_lighting(depsgraph) if frame.material_items else (None, [])
    frame.notes += notes
    settings = engine_settings(props, width, height)
    if step_scale != 1.0:
        settings = settings.with_(step=settings.step * step_scale)
    if camera is None and not frame.empty:
        cam = scene.camera
        camera = scene_camera(cam.evaluated_get(depsgraph) if cam is not None else None, width, height, depsgraph)
    renderer = parallel_renderer(device_spec(bpy.context, props))[0] if not frame.empty else None
    return Job(frame, lighting, settings, camera, renderer, props.engine_variant)


def render_image(depsgraph, width: int, height: int, window=None, camera=None, step_scale: float = 1.0):
    """Render the frame of ``depsgraph``: ``(Rendered or None, Frame)``; ``window`` a pixel rectangle
    ``(x0, y0, w, h)``, row 0 at the top (see :func:`prepare`)."""
    from .frame import render_frame

    job = prepare(depsgraph, width, height, camera, step_scale)
    if job.frame.empty:
        return None, job.frame
    return render_frame(job.renderer, job.frame, job.lighting, job.camera, job.settings, job.variant,
                        window=window), job.frame


def stats_text(rendered, frame) -> str:
    """One line for Blender's status bar: what was rendered, how, how long, what was left out."""
    if rendered is None:
        return "Volray: no volume to render" + (f" ({'; '.join(frame.left_out)})" if frame.left_out else "")
    text = f"Volray: {rendered.text}"
    notes = frame.notes + _notes(rendered)
    if notes:
        text += f"; {len(notes)} note(s) in the Info editor: {notes[0]}"
    if frame.left_out:
        text += f"; left out: {'; '.join(frame.left_out)}"
    return text


#: F12 renders in up to this many horizontal bands, so Esc stops between them and the image fills in;
#: an image of fewer than BAND_PIXELS pixels per band renders in fewer (a band has a fixed cost).
BANDS = 4
BAND_PIXELS = 1_000_000


class VolrayRenderEngine(bpy.types.RenderEngine):
    """Volume ray casting with OpenCL: volume objects only (meshes are not rendered)."""

    bl_idname = "VOLRAY"
    bl_label = "Volray"
    bl_use_preview = False
    bl_use_postprocess = True

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)  # required from Blender 4.4
        self.viewport = None

    def __del__(self) -> None:
        try:
            viewport = self.viewport
        except (ReferenceError, AttributeError):  # the struct may be gone already
            return
        if viewport is not None:
            viewport.stop()

    # --------------------------------------------------------------- F12
    def render(self, depsgraph) -> None:
        """F12: the frame in :data:`BANDS` bands, each shown as it finishes; Esc stops between stages
        (the shadow volumes) and bands, and what was rendered stays."""
        from .frame import background, border, frame_size, render_frame, to_result

        scene = depsgraph.scene
        width, height = frame_size(self)
        window = border(scene.render, width, height)
        x0, y0, x1, y1 = window or (0, 0, width, height)
        back = background(scene)
        out = self.begin_result(0, 0, x1 - x0, y1 - y0)
        pixels = np.empty(((y1 - y0) * (x1 - x0), 4), np.float32)  # the world's colour until a band lands
        pixels[:] = (*back, 1.0) if back is not None else 0.0  # one whole-pixel fill (not a strided one per part)
        pixels = pixels.reshape(-1)
        out.layers[0].passes["Combined"].rect.foreach_set(pixels)
        rendered, frame = None, None
        try:
            self.update_stats("", "Volray: reading the volumes")
            shown = [0.0]

            def progress(stage, done, total):
                self.update_stats("", f"Volray: {stage} {done} of {total}")
                self._progress(0.3 * done / max(1, total))
                shown[0] = 0.3

            job = prepare(depsgraph, width, height)
            frame = job.frame
            count = max(1, min(BANDS, (x1 - x0) * (y1 - y0) // BAND_PIXELS))
            bands = _bands(x0, height - y1, x1 - x0, y1 - y0, count) if not frame.empty else []
            for n, band in enumerate(bands):
                if self._stopped():
                    break
                self.update_stats("", f"Volray: rendering band {n + 1} of {len(bands)}")
                rendered = render_frame(job.renderer, frame, job.lighting, job.camera, job.settings, job.variant,
                                        window=band, progress=progress, stop=self._stopped)
                if rendered is None:
                    break
                bx, by, bw, bh = band
                # only the band's rows are converted (the result is bottom row first, cut to the border)
                rows = to_result(rendered.image[by:by + bh, bx:bx + bw], None, back,
                                 None if rendered.transmittance is None else
                                 rendered.transmittance[by:by + bh, bx:bx + bw])
                first = height - by - bh - y0
                pixels[first * bw * 4:(first + bh) * bw * 4] = rows
                out.layers[0].passes["Combined"].rect.foreach_set(pixels)
                self.update_result(out)
                self._progress(shown[0] + (1.0 - shown[0]) * (n + 1) / len(bands))
            if frame is not None:
                self.update_stats("", stats_text(rendered, frame))
                for line in frame.left_out + frame.notes + _notes(rendered):
                    self.report({"WARNING"}, line)
                if self._stopped():
                    self.report({"INFO"}, "Volray: stopped; the bands rendered so far are kept")
        except VolrayError as exc:
            self.report({"ERROR"}, str(exc).splitlines()[0])
            if back is not None:
                pixels = to_result(np.zeros((height, width, 4), np.float32), window, back)
                out.layers[0].passes["Combined"].rect.foreach_set(pixels)
        self.end_result(out)

    # F12's two questions to Blender, in one place each (Python methods: RNA's own can't be replaced in tests)
    def _stopped(self) -> bool:
        """Whether the user pressed Esc."""
        return bool(self.test_break())

    def _progress(self, value: float) -> None:
        self.update_progress(value)

    # --------------------------------------------------------------- viewport
    def view_update(self, context, depsgraph) -> None:
        from .viewport import Viewport

        if self.viewport is None:
            self.viewport = Viewport(self)
        self.viewport.update_scene(context, depsgraph)

    def view_draw(self, context, depsgraph) -> None:
        from .viewport import Viewport

        if self.viewport is None:
            self.viewport = Viewport(self)
            self.viewport.update_scene(context, depsgraph)
        self.viewport.draw(self, context, depsgraph)


def _bands(x: int, y: int, w: int, h: int, count: int) -> list[tuple[int, int, int, int]]:
    """``count`` horizontal bands ``(x0, y0, w, h)`` (row 0 at the top) covering the rectangle."""
    if w <= 0 or h <= 0:
        return []
    edges = [y + (h * i) // count for i in range(count + 1)]
    return [(x, a, w, b - a) for a, b in itertools.pairwise(edges) if b > a]


def _notes(rendered) -> list[str]:
    """What the material translation folded, approximated or left out, once each."""
    if rendered is None:
        return []
    out = []
    for result in rendered.results:
        for note in result.notes or []:
            if not note.startswith("material model:") and note not in out:
                out.append(note)
    return out


#: Blender panels that also show for Volray: output, dimensions, frame range, colour management,
#: the camera's and the volume's own data, visibility and the view layer.
_SHARED_PANELS = ("properties_output", "properties_data_camera", "properties_data_volume", "properties_object",
                  "properties_view_layer")
_SHARED_RENDER = ("RENDER_PT_color_management",)
#: ...and what the material model reads, to be edited where Cycles' and EEVEE's users edit it: the material's
#: slots and its Volume input, a light's colour, power, size and spot cone, the World's Surface (its
#: Background node).  EEVEE's own settings panels (shadow resolution, blend modes) stay EEVEE's.
_SHARED_NAMED = ("EEVEE_MATERIAL_PT_context_material", "EEVEE_MATERIAL_PT_volume", "DATA_PT_context_light",
                 "DATA_PT_EEVEE_light", "DATA_PT_spot", "EEVEE_WORLD_PT_surface")


def _shared_panels():
    for name in dir(bpy.types):
        cls = getattr(bpy.types, name, None)
        engines = getattr(cls, "COMPAT_ENGINES", None)
        if not isinstance(engines, set) or not isinstance(cls, type) or not issubclass(cls, bpy.types.Panel):
            continue
        module = cls.__module__.rsplit(".", 1)[-1]
        if module in _SHARED_PANELS or name.startswith(_SHARED_RENDER) or name in _SHARED_NAMED:
            yield cls


def register_engine() -> None:
    """Add Volray to the Blender panels it shares (they filter on ``COMPAT_ENGINES``)."""
    for cls in _shared_panels():
        cls.COMPAT_ENGINES.add(VolrayRenderEngine.bl_idname)


def unregister_engine() -> None:
    for cls in _shared_panels():
        cls.COMPAT_ENGINES.discard(VolrayRenderEngine.bl_idname)
