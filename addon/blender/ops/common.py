"""What every Volray operator shares: turning core errors into one report, and gathering settings."""

from __future__ import annotations

import logging

from ...core.errors import DeviceError, KernelBuildError, VolrayError

log = logging.getLogger(__name__)


class NeedsVolume:
    """Mixin for operators that work on the active volume object: greyed out without one."""

    @classmethod
    def poll(cls, context):
        from ..volume_objects import is_volray_volume

        return is_volray_volume(context.active_object)


def report_error(operator, exc: Exception) -> set[str]:
    """Report a domain error as one ERROR line and cancel; log anything unexpected in full."""
    if isinstance(exc, VolrayError):
        message = str(exc)
    elif isinstance(exc, MemoryError):
        message = "out of memory: lower the image size or downsample the volume"
    else:
        log.exception("unexpected error in %s", operator.bl_idname)
        message = f"unexpected {type(exc).__name__}: {exc} (see the system console)"
    if isinstance(exc, DeviceError) and "driver" not in message and "device" not in message:
        message += " (install an OpenCL driver or pick another device)"
    # One line per error, except a kernel build failure: its compiler log is what the user needs to see.
    one_line = isinstance(exc, VolrayError) and not isinstance(exc, KernelBuildError)
    operator.report({"ERROR"}, message.splitlines()[0] if one_line else message)
    if "\n" in message:
        log.error("%s", message)
    return {"CANCELLED"}


def image_size(context, props) -> tuple[int, int]:
    """The image size a render uses: Width x Height, or Width x the scene camera's aspect.

    With the scene camera and *Scene Aspect* on, the height follows the scene's
    output frame (resolution times pixel aspect), so the image frames exactly
    what Blender's camera view shows; Volray's pixels are square.
    """
    render = context.scene.render
    if props.camera_source == "SCENE" and props.match_scene_aspect:
        aspect = (render.resolution_y * render.pixel_aspect_y) / (render.resolution_x * render.pixel_aspect_x)
        return props.width, max(1, round(props.width * aspect))
    return props.width, props.height


def render_settings(props, size: tuple[int, int] | None = None):
    """The core's RenderSettings from the scene's Volray settings (``size`` overrides Width x Height)."""
    from ...core.render import RenderSettings

    width, height = size or (props.width, props.height)
    # FloatProperty stores float32: round so 0.98 is reported as 0.98, not 0.9800000190734863.
    return RenderSettings(width=width, height=height, step=round(props.step, 6),
                          ert_threshold=round(props.ert_threshold, 6), brick=props.brick,
                          layout=props.layout_choice.lower(), tvs_test=props.tvs_test.lower())


def device_spec(context, props) -> str | None:
    """The scene's device, else the preferences' default, else automatic."""
    from ..preferences import preferences

    if props.device:
        return props.device
    prefs = preferences(context)
    return (prefs.device or None) if prefs is not None else None


def camera_for(context, props, obj, width: int, height: int):
    """The core camera the settings ask for, in the object's local frame."""
    from ...core.render import Camera
    from ..camera_bridge import from_blender_camera, from_view
    from ..volume_objects import voxels_of

    if props.camera_source == "SCENE":
        return from_blender_camera(context.scene.camera, obj, width, height)
    if props.camera_source == "VIEW":
        region = getattr(context, "region_data", None)
        if region is None:
            raise VolrayError("no 3D Viewport here: run from the viewport or choose Scene Camera or Orbit")
        space = getattr(context, "space_data", None)
        return from_view(region, obj, width, height, lens=getattr(space, "lens", 50.0), scene=context.scene)
    return Camera.orbit_volume(voxels_of(obj), props.azimuth, props.elevation, props.orbit_distance or None,
                               fov_deg=round(props.fov, 4), projection=props.projection.lower())
