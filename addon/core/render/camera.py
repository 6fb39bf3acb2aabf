"""Cameras: perspective and orthographic, explicit or orbiting a volume.

Every renderer (OpenCL kernels and the float64 reference) builds its rays from
the same :class:`RayBasis`, so the two agree on where each pixel looks:

* pixel ``(px, py)`` (``py = 0`` is the *top* row) has normalised device
  coordinates ``u = 2 (px + 1/2) / W - 1`` and ``v = 1 - 2 (py + 1/2) / H``;
* perspective: origin ``eye``, direction ``normalize(forward + u right + v up)``;
* orthographic: origin ``eye + u right + v up``, direction ``forward``;

where ``right`` and ``up`` are already scaled by the field of view (or the
orthographic half extents) and the aspect ratio.  Coordinates are the volume's
world frame (see :mod:`volume`); a Blender object's matrix is applied by
:meth:`Camera.transformed` before the basis is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import CameraError


@dataclass(frozen=True)
class RayBasis:
    """What a kernel needs to generate rays for a ``width`` x ``height`` image."""

    eye: np.ndarray
    forward: np.ndarray
    right: np.ndarray
    up: np.ndarray
    orthographic: bool
    width: int
    height: int

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Origins and unit directions, float64 arrays of shape ``(H, W, 3)``."""
        px = (np.arange(self.width) + 0.5) / self.width * 2.0 - 1.0
        py = 1.0 - (np.arange(self.height) + 0.5) / self.height * 2.0
        u, v = np.meshgrid(px, py)
        offset = u[..., None] * self.right + v[..., None] * self.up
        if self.orthographic:
            origins = self.eye + offset
            dirs = np.broadcast_to(self.forward, origins.shape).copy()
        else:
            dirs = self.forward + offset
            dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
            origins = np.broadcast_to(self.eye, dirs.shape).copy()
        return origins, dirs


@dataclass(frozen=True)
class Camera:
    """A pinhole or parallel camera.

    Parameters
    ----------
    position, target, up : sequence of float
        Eye position, the point looked at, and the approximate up direction.
    fov_deg : float
        Vertical field of view of a perspective camera, in degrees (0, 180).
    projection : {"perspective", "orthographic"}
        Kind of projection.
    ortho_height : float
        Height of the view in world units for an orthographic camera.
    """

    position: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = 30.0
    projection: str = "perspective"
    ortho_height: float = 1.0

    def __post_init__(self) -> None:
        for label in ("position", "target", "up"):
            vec = np.asarray(getattr(self, label), dtype=np.float64)
            if vec.shape != (3,) or not np.isfinite(vec).all():
                raise CameraError(f"camera {label} must be three finite numbers; got {getattr(self, label)}")
            object.__setattr__(self, label, tuple(float(x) for x in vec))
        if self.projection not in ("perspective", "orthographic"):
            raise CameraError(f"camera projection must be 'perspective' or 'orthographic', not {self.projection!r}")
        if self.projection == "perspective" and not (0.0 < self.fov_deg < 180.0):
            raise CameraError(f"field of view must lie strictly between 0 and 180 degrees; got {self.fov_deg}")
        if self.projection == "orthographic" and not (math.isfinite(self.ortho_height) and self.ortho_height > 0):
            raise CameraError(f"orthographic height must be positive; got {self.ortho_height}")

    @classmethod
    def orbit(cls, center, radius: float, azimuth_deg: float = 30.0, elevation_deg: float = 20.0,
              distance: float = 2.5, fov_deg: float = 30.0, projection: str = "perspective") -> Camera:
        """A camera on a sphere around ``center`` looking at it, z up.

        Parameters
        ----------
        center : sequence of float
            Point looked at (a volume's centre).
        radius : float
            Radius of the object (half the box diagonal); ``distance`` is in
            these units, so ``distance = 1 / sin(fov / 2)`` just fits the sphere.
        azimuth_deg, elevation_deg : float
            Angles of the eye around z (from +x towards +y) and above the xy plane.
        """
        if not (math.isfinite(radius) and radius > 0) or not (math.isfinite(distance) and distance > 0):
            raise CameraError("orbit radius and distance must be positive")
        az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
        direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        eye = np.asarray(center, dtype=np.float64) + direction * radius * distance
        up = (0.0, 0.0, 1.0) if abs(math.sin(el)) < 0.999 else (0.0, 1.0, 0.0)
        return cls(position=tuple(eye), target=tuple(center), up=up, fov_deg=fov_deg, projection=projection,
                   ortho_height=2.0 * radius * 1.05)

    @classmethod
    def orbit_volume(cls, volume, azimuth_deg: float = 30.0, elevation_deg: float = 20.0,
                     distance: float | None = None, **kwargs) -> Camera:
        """An orbit camera framing a :class:`~volume.Volume`'s box."""
        radius = 0.5 * float(np.linalg.norm(volume.extent))
        fov = kwargs.get("fov_deg", 30.0)
        if distance is None:
            distance = 1.05 / math.sin(math.radians(fov) / 2.0)
        return cls.orbit(volume.center, radius, azimuth_deg, elevation_deg, distance, **kwargs)

    def transformed(self, matrix: np.ndarray) -> Camera:
        """This camera expressed in another frame by a 4x4 affine ``matrix``.

        Used to bring a Blender camera into a volume object's local frame:
        pass the inverse of the object's world matrix.  The field of view is
        kept, so a non-uniform scale in ``matrix`` is not supported.
        """
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise CameraError("transform must be a finite 4x4 matrix")

        def point(p):
            return tuple(m[:3, :3] @ np.asarray(p) + m[:3, 3])

        scale = float(np.cbrt(abs(np.linalg.det(m[:3, :3]))))
        up = m[:3, :3] @ np.asarray(self.up)
        return replace(self, position=point(self.position), target=point(self.target), up=tuple(up),
                       ortho_height=self.ortho_height * (scale if scale > 0 else 1.0))

    def basis(self, width: int, height: int) -> RayBasis:
        """The ray basis for an image of ``width`` x ``height`` pixels."""
        if width < 1 or height < 1:
            raise CameraError(f"image size must be at least 1x1; got {width}x{height}")
        eye = np.asarray(self.position, dtype=np.float64)
        forward = np.asarray(self.target, dtype=np.float64) - eye
        norm = np.linalg.norm(forward)
        if norm == 0.0:
            raise CameraError("camera position and target coincide: no view direction")
        forward /= norm
        right = np.cross(forward, np.asarray(self.up, dtype=np.float64))
        if np.linalg.norm(right) < 1e-9:
            # Looking along 'up': pick any perpendicular so the view still exists.
            right = np.cross(forward, np.array([1.0, 0.0, 0.0]) if abs(forward[0]) < 0.9 else np.array([0.0, 1.0, 0.0]))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        aspect = width / height
        if self.projection == "perspective":
            half_h = math.tan(math.radians(self.fov_deg) / 2.0)
        else:
            half_h = 0.5 * self.ortho_height
        return RayBasis(eye=eye, forward=forward, right=right * half_h * aspect, up=up * half_h,
                        orthographic=self.projection == "orthographic", width=int(width), height=int(height))

    def to_dict(self) -> dict:
        """JSON-ready description for results."""
        return {"position": list(self.position), "target": list(self.target), "up": list(self.up),
                "fov_deg": self.fov_deg, "projection": self.projection, "ortho_height": self.ortho_height}


@dataclass(frozen=True)
class ViewCamera:
    """A view given by matrices, as Blender's viewport and cameras describe it: any frustum.

    ``view_to_world`` is the inverse of the view matrix (the camera looks down its
    local -z, +y up); ``projection`` maps view space to clip space (OpenGL
    conventions, NDC -1..1).  Off-centre frusta (a lens shift, a camera view
    panned in the viewport) come out as a ``forward`` that is not perpendicular
    to ``right`` and ``up``: the kernels and the reference normalise
    ``forward + u right + v up`` per ray, so they need nothing else.
    """

    view_to_world: tuple
    projection: tuple
    orthographic: bool

    def __post_init__(self) -> None:
        for label in ("view_to_world", "projection"):
            m = np.asarray(getattr(self, label), dtype=np.float64)
            if m.shape != (4, 4) or not np.isfinite(m).all():
                raise CameraError(f"view camera {label} must be a finite 4x4 matrix")
            object.__setattr__(self, label, tuple(tuple(float(v) for v in row) for row in m))
        try:
            np.linalg.inv(np.asarray(self.projection))
        except np.linalg.LinAlgError:
            raise CameraError("view camera projection is singular: no view") from None

    def transformed(self, matrix: np.ndarray) -> ViewCamera:
        """This view in another frame (a 4x4 affine ``matrix``, e.g. world to a volume's local frame)."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise CameraError("transform must be a finite 4x4 matrix")
        return replace(self, view_to_world=tuple(map(tuple, m @ np.asarray(self.view_to_world))))

    def basis(self, width: int, height: int) -> RayBasis:
        """The ray basis for ``width`` x ``height`` pixels spanning NDC -1..1 (the matrix's frame)."""
        if width < 1 or height < 1:
            raise CameraError(f"image size must be at least 1x1; got {width}x{height}")
        to_world = np.asarray(self.view_to_world)
        unproject = np.linalg.inv(np.asarray(self.projection))

        def view_point(x: float, y: float, z: float) -> np.ndarray:
            p = unproject @ np.array([x, y, z, 1.0])
            return p[:3] / p[3]

        if self.orthographic:
            near = [view_point(x, y, -1.0) for x, y in ((0, 0), (1, 0), (0, 1))]
            origin = to_world @ np.append(near[0], 1.0)
            eye = origin[:3] / origin[3]
            axis = to_world[:3, :3] @ (view_point(0, 0, 1.0) - near[0])
            norm = np.linalg.norm(axis)
            if norm == 0.0:
                raise CameraError("orthographic view has no depth: no view direction")
            return RayBasis(eye=eye, forward=axis / norm, right=to_world[:3, :3] @ (near[1] - near[0]),
                            up=to_world[:3, :3] @ (near[2] - near[0]), orthographic=True, width=int(width),
                            height=int(height))
        far = [view_point(x, y, 1.0) for x, y in ((0, 0), (1, 0), (0, 1))]  # the eye is the view-space origin
        rotate = to_world[:3, :3]
        return RayBasis(eye=to_world[:3, 3].copy(), forward=rotate @ far[0], right=rotate @ (far[1] - far[0]),
                        up=rotate @ (far[2] - far[0]), orthographic=False, width=int(width), height=int(height))

    def to_dict(self) -> dict:
        """JSON-ready description for results."""
        return {"view_to_world": [list(r) for r in self.view_to_world], "projection": [list(r) for r in self.projection],
                "orthographic": self.orthographic}


def project(basis: RayBasis, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(u, v, depth)`` of world ``points`` (..., 3) in the rays' own coordinates.

    Solves ``p - eye = depth (forward + u right + v up)`` (perspective) or
    ``p - eye = depth forward + u right + v up`` (orthographic), which holds for
    skewed bases too (off-centre frusta).
    """
    frame = np.stack([basis.forward, basis.right, basis.up], axis=1)  # columns
    coeff = np.linalg.solve(frame, (np.asarray(points, dtype=np.float64) - basis.eye).reshape(-1, 3).T).T
    coeff = coeff.reshape(np.shape(points))
    depth, a, b = coeff[..., 0], coeff[..., 1], coeff[..., 2]
    if basis.orthographic:
        return a, b, depth
    with np.errstate(divide="ignore", invalid="ignore"):
        return a / depth, b / depth, depth


def box_footprint(basis: RayBasis, box_min, box_max, margin: int = 1) -> tuple[int, int, int, int]:
    """Pixel rectangle ``(x0, y0, w, h)`` holding every pixel whose ray can hit the box.

    The box's eight corners are projected with the same basis the rays use;
    pixels outside their bounding rectangle see only background, so no ray is
    launched there.  A box that reaches behind a perspective eye covers the
    whole image.  ``w`` or ``h`` is 0 when the box is entirely off screen.
    """
    corners = np.array([[x, y, z] for x in (box_min[0], box_max[0]) for y in (box_min[1], box_max[1])
                        for z in (box_min[2], box_max[2])], dtype=np.float64)
    u, v, depth = project(basis, corners)
    if not basis.orthographic:
        scale = max(1.0, float(np.abs(corners - basis.eye).max())) / float(np.linalg.norm(basis.forward))
        if (depth <= 1e-9 * scale).any():
            return 0, 0, basis.width, basis.height
    # Pixel centre px sits at u = 2 (px + 1/2) / W - 1, and row py at v = 1 - 2 (py + 1/2) / H.
    px = (u + 1.0) * basis.width / 2.0 - 0.5
    py = (1.0 - v) * basis.height / 2.0 - 0.5
    x0 = max(0, int(np.floor(px.min())) - margin)
    x1 = min(basis.width - 1, int(np.ceil(px.max())) + margin)
    y0 = max(0, int(np.floor(py.min())) - margin)
    y1 = min(basis.height - 1, int(np.ceil(py.max())) + margin)
    if x1 < x0 or y1 < y0:
        return 0, 0, 0, 0
    return x0, y0, x1 - x0 + 1, y1 - y0 + 1
