"""Scenes: several volumes in one image, each with its own transform and transfer function.

Where two boxes overlap, compositing separately rendered images in depth order is wrong (a
smoke plume inside a CT's box would be drawn wholly in front of it or wholly behind), so the
volumes are *marched jointly*: every volume takes its own samples along the ray, at its own step
(``step`` times its smallest world-space voxel), and all samples are composited front to back in
the order of their world distance along the ray (ties: the first volume first).  With one volume
this is exactly the single-volume model of ``docs/model.md``.

Each volume's frame is its local one (the VDB's index-to-world transform, which Blender uses as
the object's local space); ``world_to_local`` carries the camera there, as for one volume.  Only
similarity transforms (rotation, uniform scale, translation) are accepted: under them distances
along a ray scale by one factor, so the samples of different volumes can be ordered, and the
headlight shading is the same in either frame.

:func:`render_reference_scene` is the float64 reference of this model; the OpenCL scene kernel
(``kernels/scene.cl``, :func:`~.scene_renderer.render_scene`) is measured against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CameraError
from ..look.transfer import TransferFunction
from .reference import _check_table, _Trilinear, ray_steps, shade_samples
from .settings import RenderSettings


def similarity_scale(matrix, what: str) -> float:
    """The uniform scale of a 4x4 similarity ``matrix``; :class:`CameraError` for anything else.

    Rotation, translation and *uniform* scale keep angles, so a camera carried through the matrix
    keeps its field of view; a mirror would flip the image, a shear or non-uniform scale distort it.
    """
    m3 = np.asarray(matrix, dtype=np.float64)[:3, :3]
    det = float(np.linalg.det(m3))
    if not np.isfinite(det) or abs(det) < 1e-30:
        raise CameraError(f"{what} has a degenerate transform (zero scale): fix its scale")
    if det < 0:
        raise CameraError(f"{what} is mirrored (negative scale): use positive scale to render it")
    s2 = det ** (2.0 / 3.0)
    if not np.allclose(m3.T @ m3, s2 * np.eye(3), rtol=1e-5, atol=1e-5 * s2):
        raise CameraError(f"{what} has a non-uniform scale or shear: apply it or use the same scale on "
                          "every axis to render it")
    return float(np.sqrt(s2))


def local_frame(world_to_local, name: str) -> tuple[np.ndarray, float]:
    """The world-to-local matrix of the volume ``name`` as float64, and the world units per local unit;
    :class:`CameraError` unless it is a finite 4x4 similarity."""
    world_to_local = np.asarray(world_to_local, dtype=np.float64)
    if world_to_local.shape != (4, 4) or not np.isfinite(world_to_local).all():
        raise CameraError(f"volume '{name}': its transform must be a finite 4x4 matrix")
    # local = world_to_local @ world: one local unit is 1 / scale world units
    return world_to_local, 1.0 / similarity_scale(world_to_local, f"the volume '{name}'")


@dataclass
class SceneItem:
    """One volume of a scene.

    Attributes
    ----------
    volume : Volume or SparseVolume
        The voxels, in their own (local) frame.
    tf : TransferFunction
        Its transfer function.
    world_to_local : numpy.ndarray
        4x4 similarity from world to the volume's local frame (the inverse of its world matrix).
    name : str
        A label for results.
    """

    volume: object
    tf: TransferFunction
    world_to_local: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        self.world_to_local, self.world_per_local = local_frame(self.world_to_local, self.name or self.volume.name)

    def local_camera(self, camera):
        """The scene camera in this volume's frame."""
        return camera.transformed(self.world_to_local)

    def table(self, settings: RenderSettings) -> np.ndarray:
        """The step table of this volume's transfer function for ``settings.step``."""
        return self.tf.step_table(self.volume.value_range, settings.step / self.tf.unit_step)


def _samples(item: SceneItem, camera, settings: RenderSettings):
    """Every sample of one volume along every ray: world distance, premultiplied colour, optical depth.

    Returns ``(t_world, weight, tau)`` of shapes ``(R, n)``, ``(R, n, 3)``, ``(R, n)``; missing
    samples have ``t = inf`` and nothing to add.
    """
    volume = item.volume.to_dense() if item.volume.layout == "sparse" else item.volume
    lut = _check_table(item.table(settings))
    basis = item.local_camera(camera).basis(settings.width, settings.height)
    sampler = _Trilinear(volume.normalized())
    spacing = np.asarray(volume.spacing, dtype=np.float64)
    origin = np.asarray(volume.origin, dtype=np.float64)
    h = volume.min_spacing
    o, d = (a.reshape(-1, 3) for a in basis.rays())
    t0, n, dt = ray_steps(o, d, volume, settings)
    max_n = int(n.max(initial=0))
    rays = len(o)
    t_world = np.full((rays, max_n), np.inf)
    weight = np.zeros((rays, max_n, 3))
    tau = np.zeros((rays, max_n))
    for i in range(max_n):
        active = np.flatnonzero(n > i)
        t_local = t0[active] + (i + 0.5) * dt
        t_world[active, i] = t_local * item.world_per_local
        p = (o[active] + t_local[:, None] * d[active] - origin) / spacing
        s = sampler(p)
        ok = ~np.isnan(s)  # a NaN sample is transparent and never shaded
        if ok.any():
            w, t = shade_samples(sampler, lut, p[ok], s[ok], d[active[ok]], spacing, h, settings.shading)
            weight[active[ok], i] = w
            tau[active[ok], i] = t
    return t_world, weight, tau


def render_reference_scene(items: list[SceneItem], camera, settings: RenderSettings, *,
                           ert: bool = False) -> np.ndarray:
    """The scene by the joint-marching model in float64: ``(H, W, 4)`` premultiplied RGBA.

    ``ert``: stop each ray after the sample that makes ``1 - T > settings.ert_threshold``.
    """
    if not items:
        return np.zeros((settings.height, settings.width, 4))
    parts = [_samples(item, camera, settings) for item in items]
    t = np.concatenate([p[0] for p in parts], axis=1)
    weight = np.concatenate([p[1] for p in parts], axis=1)
    tau = np.concatenate([p[2] for p in parts], axis=1)
    order = np.argsort(t, axis=1, kind="stable")  # stable: on a tie the earlier volume comes first
    tau = np.take_along_axis(tau, order, axis=1)
    weight = np.take_along_axis(weight, order[:, :, None], axis=1)
    depth = np.cumsum(tau, axis=1)
    before = depth - tau  # optical depth in front of each sample
    keep = np.ones_like(tau, dtype=bool)
    if ert and settings.ert_threshold < 1.0:
        stop = -np.log1p(-settings.ert_threshold)
        # the sample that crosses the threshold is composited; the ones after it are not
        keep = before <= stop
    colour = (np.exp(-before)[:, :, None] * weight * keep[:, :, None]).sum(axis=1)
    alpha = -np.expm1(-(tau * keep).sum(axis=1))
    image = np.concatenate([colour, alpha[:, None]], axis=1)
    return image.reshape(settings.height, settings.width, 4)
