"""Blender's views as core cameras, in the volume object's local frame.

The kernels work in the volume's own coordinates (the VDB's index-to-world
transform, which Blender uses as the object's local frame), so a Blender
camera is carried into that frame by the inverse of the object's world
matrix.  The frame follows Blender's own rules
(``BKE_camera_params_compute_viewplane``):

* the sensor (perspective) or ``ortho_scale`` (orthographic) spans the
  *fitted* image edge: the wider one under ``AUTO``, else the one named;
* ``AUTO`` and ``HORIZONTAL`` measure the sensor with ``sensor_width``,
  ``VERTICAL`` with ``sensor_height``;
* lens shift moves the frame by ``shift`` times the fitted edge.

An orthographic shift is a plain sideways move of the eye; a perspective
shift is an off-axis frustum, which comes from Blender's own projection
matrix (``calc_matrix_camera``) as a :class:`~..core.render.camera.ViewCamera`.  The
viewport's view does too (its window and view matrices), whatever it is:
perspective, orthographic or looking through the camera, zoomed and panned.
Images have square pixels: the frame's aspect ratio is the image's.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import CameraError
from ..core.render import Camera, ViewCamera, similarity_scale

#: The 3D Viewport frames its view as a 36 mm sensor at twice the zoom (Blender's
#: ``CAMERA_PARAM_ZOOM_INIT_PERSP``): 72 mm across the wider edge.
VIEWPORT_SENSOR_MM = 72.0


def _matrix(m) -> np.ndarray:
    return np.array([list(row) for row in m], dtype=np.float64)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def sensor_fit(cam_data, width: int, height: int) -> str:
    """``"HORIZONTAL"`` or ``"VERTICAL"``: which image edge the sensor spans, as Blender decides."""
    fit = cam_data.sensor_fit
    if fit == "AUTO":
        return "HORIZONTAL" if width >= height else "VERTICAL"
    return fit


def frame_half_extents(cam_data, width: int, height: int) -> tuple[float, float]:
    """Half width and half height of Blender's frame for a ``width`` x ``height`` image.

    Returns
    -------
    tuple of float
        At unit distance for a perspective camera (the tangents of the half
        angles), in world units for an orthographic one.
    """
    if width < 1 or height < 1:
        raise CameraError(f"image size must be at least 1x1; got {width}x{height}")
    if cam_data.type == "ORTHO":
        size = cam_data.ortho_scale
    else:
        sensor = cam_data.sensor_height if cam_data.sensor_fit == "VERTICAL" else cam_data.sensor_width
        size = sensor / cam_data.lens
    if sensor_fit(cam_data, width, height) == "HORIZONTAL":
        half_w = 0.5 * size
        return half_w, half_w * height / width
    half_h = 0.5 * size
    return half_h * width / height, half_h


def vertical_fov(cam_data, width: int, height: int) -> float:
    """Vertical field of view in degrees for an image of ``width`` x ``height``, as Blender frames it."""
    return math.degrees(2.0 * math.atan(frame_half_extents(cam_data, width, height)[1]))


def check_similarity(matrix: np.ndarray, what: str) -> None:
    """Refuse a world matrix the core camera cannot be carried through.

    :meth:`Camera.transformed` keeps the field of view, which holds for
    rotation, translation and *uniform* scale only; a mirror would flip the
    image.
    """
    similarity_scale(matrix, what)


def _to_local(cam: Camera, volume_obj) -> Camera:
    world = _matrix(volume_obj.matrix_world)
    check_similarity(world, f"the volume object '{volume_obj.name}'")
    return cam.transformed(np.linalg.inv(world))


def from_blender_camera(cam_obj, volume_obj, width: int, height: int, depsgraph=None):
    """The scene camera ``cam_obj`` as seen from ``volume_obj``'s local frame.

    Parameters
    ----------
    cam_obj : bpy.types.Object or None
        A camera object (``scene.camera``).
    volume_obj : bpy.types.Object
        The volume object rendered.
    width, height : int
        The image size; its aspect ratio decides the frame as Blender's
        render resolution would.

    Raises
    ------
    CameraError
        No camera, a panoramic camera, or a volume object with non-uniform or
        mirrored scale.
    """
    return _to_local(scene_camera(cam_obj, width, height, depsgraph), volume_obj)


def _rigid(matrix: np.ndarray) -> np.ndarray:
    """``matrix`` without its scale: unit axes, same position (a camera object's scale is not part of the view)."""
    out = matrix.copy()
    for a in range(3):
        out[:3, a] = _unit(matrix[:3, a])
    return out


def scene_camera(cam_obj, width: int, height: int, depsgraph=None):
    """The camera object ``cam_obj`` in world coordinates, framing a ``width`` x ``height`` image.

    A perspective lens shift gives a :class:`ViewCamera` from Blender's own projection matrix,
    anything else a :class:`Camera` (the two agree where both apply).
    """
    if cam_obj is None or cam_obj.type != "CAMERA":
        raise CameraError("the scene has no camera: add one, or choose Orbit or Current View")
    data = cam_obj.data
    if data.type not in ("PERSP", "ORTHO"):
        raise CameraError(f"{data.type.lower()} cameras are not supported: use a perspective or orthographic one")
    world = _matrix(cam_obj.matrix_world)
    eye = world[:3, 3]
    # Blender cameras look down their local -Z, with +Y up; the object's own scale is not part of the view.
    forward, up, right = _unit(-world[:3, 2]), _unit(world[:3, 1]), _unit(world[:3, 0])
    half_h = frame_half_extents(data, width, height)[1]
    if data.type == "ORTHO":
        if data.shift_x or data.shift_y:
            # dx = shift * (fitted edge): in world units that is shift * ortho_scale for either fit.
            eye = eye + (data.shift_x * right + data.shift_y * up) * data.ortho_scale
        cam = Camera(tuple(eye), tuple(eye + forward), tuple(up), projection="orthographic",
                     ortho_height=2.0 * half_h)
    elif data.shift_x or data.shift_y:
        import bpy

        graph = depsgraph or bpy.context.evaluated_depsgraph_get()
        projection = _matrix(cam_obj.calc_matrix_camera(graph, x=width, y=height))
        cam = ViewCamera(_rigid(world), projection, orthographic=False)
    else:
        cam = Camera(tuple(eye), tuple(eye + forward), tuple(up), fov_deg=math.degrees(2.0 * math.atan(half_h)))
    return cam


def viewport_camera(region_3d) -> ViewCamera:
    """The 3D Viewport's view (``region_3d``) in world coordinates, from its own matrices.

    Its window matrix already holds the lens, zoom, offset and, in camera view, the camera's
    frame and shift; the region's size is the image's.
    """
    return ViewCamera(np.linalg.inv(_matrix(region_3d.view_matrix)), _matrix(region_3d.window_matrix),
                      orthographic=not region_3d.is_perspective)


def from_view(region_3d, volume_obj, width: int, height: int, lens: float = 50.0, scene=None) -> Camera:
    """The 3D Viewport's current view (``region_3d``) as a camera.

    Parameters
    ----------
    region_3d : bpy.types.RegionView3D
        The viewport's view.
    lens : float
        The viewport's focal length (``SpaceView3D.lens``).
    scene : bpy.types.Scene, optional
        Used when the viewport looks through the scene camera.
    """
    if region_3d.view_perspective == "CAMERA" and scene is not None and scene.camera is not None:
        return from_blender_camera(scene.camera, volume_obj, width, height)
    view = np.linalg.inv(_matrix(region_3d.view_matrix))
    eye, forward, up = view[:3, 3], _unit(-view[:3, 2]), _unit(view[:3, 1])
    wider = VIEWPORT_SENSOR_MM / (2.0 * lens)  # half the wider edge at unit distance (AUTO fit)
    half_h = wider * min(1.0, height / width)
    if region_3d.is_perspective:
        cam = Camera(tuple(eye), tuple(eye + forward), tuple(up), fov_deg=math.degrees(2.0 * math.atan(half_h)))
    else:
        # The orthographic viewport sees behind its eye (clip start is negative there), but rays start at
        # the eye: move it back past the object's bounds so nothing in view is cut off.
        corners = _matrix(volume_obj.matrix_world) @ np.c_[np.array(volume_obj.bound_box), np.ones(8)].T
        center = corners[:3].mean(axis=1)
        radius = float(np.linalg.norm(corners[:3] - center[:, None], axis=0).max())
        eye = eye - forward * (radius + float(np.linalg.norm(eye - center)))
        cam = Camera(tuple(eye), tuple(eye + forward), tuple(up), projection="orthographic",
                     ortho_height=2.0 * half_h * region_3d.view_distance)
    return _to_local(cam, volume_obj)
