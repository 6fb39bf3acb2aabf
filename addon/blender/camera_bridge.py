"""Blender's views as core cameras, in the volume object's local frame.

The kernels work in the volume's own coordinates (the VDB's index-to-world
transform), so the Blender camera is carried into that frame by the inverse
of the object's world matrix.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.camera import Camera
from ..core.errors import CameraError


def _matrix(m) -> np.ndarray:
    return np.array([list(row) for row in m], dtype=np.float64)


def vertical_fov(cam_data, width: int, height: int) -> float:
    """Vertical field of view in degrees for an image of ``width`` x ``height``, as Blender frames it."""
    fit = cam_data.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if width >= height else "VERTICAL"
    if fit == "HORIZONTAL":
        half_w = cam_data.sensor_width / (2.0 * cam_data.lens)
        return math.degrees(2.0 * math.atan(half_w * height / width))
    return math.degrees(2.0 * math.atan(cam_data.sensor_height / (2.0 * cam_data.lens)))


def from_blender_camera(cam_obj, volume_obj, width: int, height: int) -> Camera:
    """The scene camera ``cam_obj`` as seen from ``volume_obj``'s local frame."""
    if cam_obj is None or cam_obj.type != "CAMERA":
        raise CameraError("the scene has no camera: add one, or choose Orbit or Current View")
    world = _matrix(cam_obj.matrix_world)
    eye = world[:3, 3]
    forward = -world[:3, 2]  # Blender cameras look down their local -Z, with +Y up
    up = world[:3, 1]
    data = cam_obj.data
    if data.type == "ORTHO":
        scale = data.ortho_scale  # spans the larger image edge under AUTO fit
        fit = data.sensor_fit if data.sensor_fit != "AUTO" else ("HORIZONTAL" if width >= height else "VERTICAL")
        height_world = scale * height / width if fit == "HORIZONTAL" else scale
        cam = Camera(tuple(eye), tuple(eye + forward), tuple(up), projection="orthographic",
                     ortho_height=height_world)
    elif data.type == "PERSP":
        cam = Camera(tuple(eye), tuple(eye + forward), tuple(up), fov_deg=vertical_fov(data, width, height))
    else:
        raise CameraError(f"{data.type.lower()} cameras are not supported: use a perspective or orthographic one")
    return cam.transformed(np.linalg.inv(_matrix(volume_obj.matrix_world)))


def from_view(region_3d, volume_obj, width: int, height: int, lens: float = 50.0) -> Camera:
    """The 3D Viewport's current view (``region_3d``) as a camera."""
    view = np.linalg.inv(_matrix(region_3d.view_matrix))
    eye, forward, up = view[:3, 3], -view[:3, 2], view[:3, 1]
    if region_3d.is_perspective:
        half_w = 72.0 / (2.0 * lens)  # the viewport's 72 mm sensor
        fov = math.degrees(2.0 * math.atan(half_w * min(1.0, height / width)))
        cam = Camera(tuple(eye), tuple(eye + forward), tuple(up), fov_deg=fov)
    else:
        cam = Camera(tuple(eye), tuple(eye + forward), tuple(up), projection="orthographic",
                     ortho_height=region_3d.view_distance * 2.0 * min(1.0, height / width))
    return cam.transformed(np.linalg.inv(_matrix(volume_obj.matrix_world)))
