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

import logging

import bpy
import numpy as np

from ..core.errors import VolrayError

log = logging.getLogger(__name__)


def render_image(depsgraph, width: int, height: int, window=None, camera=None, step_scale: float = 1.0):
    """Render the frame of ``depsgraph``: ``(RenderResult or None, Frame)``.

    ``window``: a pixel rectangle ``(x0, y0, w, h)``, row 0 at the top; ``camera``: a world-space
    camera (default: the scene camera); ``step_scale`` coarsens the step (the viewport while moving).
    """
    from ..core.render import parallel_renderer, render_scene
    from .camera_bridge import scene_camera
    from .frame import engine_settings, scene_volumes
    from .ops.common import device_spec

    scene = depsgraph.scene
    props = scene.volray
    frame = scene_volumes(depsgraph)
    if not frame.items:
        return None, frame
    settings = engine_settings(props, width, height)
    if step_scale != 1.0:
        settings = settings.with_(step=settings.step * step_scale)
    if camera is None:
        cam = scene.camera
        camera = scene_camera(cam.evaluated_get(depsgraph) if cam is not None else None, width, height, depsgraph)
    renderer = parallel_renderer(device_spec(bpy.context, props))[0]
    if len(frame.items) == 1:
        item = frame.items[0]
        result = renderer.render(item.volume, item.tf, item.local_camera(camera), settings, props.engine_variant,
                                 window=window)
    else:
        result = render_scene(renderer, frame.items, camera, settings, window=window)
    return result, frame


def stats_text(result, frame) -> str:
    """One line for Blender's status bar: what was rendered, how, how long."""
    if result is None:
        return "Volray: no volume to render" + (f" ({'; '.join(frame.left_out)})" if frame.left_out else "")
    what = frame.names[0] if len(frame.items) == 1 else f"{len(frame.items)} volumes jointly"
    variant = (result.auto or {}).get("variant", result.variant)
    text = f"Volray: {what}, {variant} on the {result.layout} layout, kernel {result.kernel_s * 1e3:.0f} ms"
    if frame.left_out:
        text += f"; left out: {'; '.join(frame.left_out)}"
    return text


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
        from .frame import background, border, frame_size, to_result

        scene = depsgraph.scene
        width, height = frame_size(self)
        window = border(scene.render, width, height)
        x0, y0, x1, y1 = window or (0, 0, width, height)
        pixels = np.zeros((y1 - y0) * (x1 - x0) * 4, dtype=np.float32)
        try:
            top = (x0, height - y1, x1 - x0, y1 - y0)  # the core counts rows from the top
            result, frame = render_image(depsgraph, width, height, window=top)
            image = result.image if result is not None else np.zeros((height, width, 4), np.float32)
            pixels = to_result(image, window, background(scene))
            self.update_stats("", stats_text(result, frame))
            for line in frame.left_out:
                self.report({"WARNING"}, line)
        except VolrayError as exc:
            self.report({"ERROR"}, str(exc).splitlines()[0])
            back = background(scene)
            if back is not None:
                pixels = to_result(np.zeros((height, width, 4), np.float32), window, back)
        out = self.begin_result(0, 0, x1 - x0, y1 - y0)
        out.layers[0].passes["Combined"].rect.foreach_set(pixels)
        self.end_result(out)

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


#: Blender panels that also show for Volray: output, dimensions, frame range, colour management,
#: the camera's and the volume's own data, visibility and the view layer.
_SHARED_PANELS = ("properties_output", "properties_data_camera", "properties_data_volume", "properties_object",
                  "properties_view_layer")
_SHARED_RENDER = ("RENDER_PT_color_management",)


def _shared_panels():
    for name in dir(bpy.types):
        cls = getattr(bpy.types, name, None)
        engines = getattr(cls, "COMPAT_ENGINES", None)
        if not isinstance(engines, set) or not isinstance(cls, type) or not issubclass(cls, bpy.types.Panel):
            continue
        module = cls.__module__.rsplit(".", 1)[-1]
        if module in _SHARED_PANELS or name.startswith(_SHARED_RENDER):
            yield cls


def register_engine() -> None:
    """Add Volray to the Blender panels it shares (they filter on ``COMPAT_ENGINES``)."""
    for cls in _shared_panels():
        cls.COMPAT_ENGINES.add(VolrayRenderEngine.bl_idname)


def unregister_engine() -> None:
    for cls in _shared_panels():
        cls.COMPAT_ENGINES.discard(VolrayRenderEngine.bl_idname)
