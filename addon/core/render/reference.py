"""The float64 reference renderer: ``docs/model.md`` in numpy, written apart from the kernels.

It shares only the ray basis (:mod:`camera`) and the baked step table (:mod:`transfer`) with the
OpenCL kernels; box clipping, sampling, classification, shading and compositing are written again
here in float64 so the kernels' error can be measured against it.  It renders BVR (every sample
shaded) and, with ``ert=True``, early ray termination, which is enough to bound ERT's change.

All rays march in lockstep over the sample index ``i``; the rays that still have a sample ``i``
are compacted into an index array each step, so the cost is proportional to the samples taken.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SettingsError, TransferFunctionError
from ..volumes.volume import Volume
from .camera import RayBasis
from .settings import RenderSettings


@dataclass
class ReferenceResult:
    """A reference image and its counters (named as in ``docs/model.md``).

    Attributes
    ----------
    image : numpy.ndarray
        ``(H, W, 4)`` float64 premultiplied RGBA, row 0 at the top.
    samples_per_pixel : numpy.ndarray
        ``(H, W)`` int64 samples taken by each pixel's ray.
    samples_taken, samples_shaded : int
        Samples read, and those shaded (every finite sample: BVR shades all of them).
    rays_with_samples : int
        Rays whose clipped segment holds at least one sample.
    rays_terminated : int
        Rays stopped by ERT while samples were left (always 0 without ``ert``).
    max_samples : int
        The largest sample count ``N`` of any ray (before termination).
    """

    image: np.ndarray
    samples_per_pixel: np.ndarray
    samples_taken: int
    samples_shaded: int
    rays_with_samples: int
    rays_terminated: int
    max_samples: int

    def counters(self) -> dict:
        """The counters as a JSON-ready dict (``bricks_skipped`` is 0: the reference never skips)."""
        return {"samples_taken": self.samples_taken, "samples_shaded": self.samples_shaded,
                "bricks_skipped": 0, "rays_terminated": self.rays_terminated,
                "rays_with_samples": self.rays_with_samples, "max_samples": self.max_samples}


class _Trilinear:
    """Clamp-to-edge trilinear reads of a ``(z, y, x)`` grid at index coordinates ``(x, y, z)``.

    The grid stays float32 (``Volume.normalized``); each gathered voxel is widened to float64
    exactly, so this equals interpolating a float64 copy without holding one.  A NaN among the
    eight voxels makes the sample NaN, because ``0 * NaN`` is NaN: the "eight voxels" are
    ``floor(p)`` and ``min(floor(p) + 1, n - 1)`` on each axis after clamping.
    """

    def __init__(self, values: np.ndarray) -> None:
        nz, ny, nx = values.shape
        self.flat = values.reshape(-1)
        self.last = np.array([nx - 1, ny - 1, nz - 1], dtype=np.float64)
        self.stride = np.array([1, nx, nx * ny], dtype=np.int64)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        pc = np.clip(p, 0.0, self.last)
        base = np.floor(pc)
        w = pc - base
        i0 = base.astype(np.int64)
        i1 = np.minimum(i0 + 1, self.last.astype(np.int64))
        lo, hi = i0 * self.stride, i1 * self.stride
        out = np.zeros(len(p))
        for cz in (0, 1):
            wz = w[:, 2] if cz else 1.0 - w[:, 2]
            oz = (hi if cz else lo)[:, 2]
            for cy in (0, 1):
                wy = wz * (w[:, 1] if cy else 1.0 - w[:, 1])
                oy = oz + (hi if cy else lo)[:, 1]
                for cx in (0, 1):
                    wx = wy * (w[:, 0] if cx else 1.0 - w[:, 0])
                    out += wx * self.flat[oy + (hi if cx else lo)[:, 0]].astype(np.float64)
        return out


def clip_rays(origins: np.ndarray, dirs: np.ndarray, box_min, box_max) -> tuple[np.ndarray, np.ndarray]:
    """Slab test: ``t0 = max(t_near, 0)`` and ``t1 = t_far`` per ray; a miss has ``t1 <= t0``.

    A direction component of exactly 0 keeps the ray inside that slab for every ``t`` when its
    origin lies in it (ends included), and outside for every ``t`` otherwise.
    """
    lo, hi = np.asarray(box_min, dtype=np.float64), np.asarray(box_max, dtype=np.float64)
    zero = dirs == 0.0
    safe = np.where(zero, 1.0, dirs)
    ta, tb = (lo - origins) / safe, (hi - origins) / safe
    inside = (origins >= lo) & (origins <= hi)
    near = np.where(zero, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
    far = np.where(zero, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
    return np.maximum(near.max(axis=-1), 0.0), far.min(axis=-1)


def ray_steps(o: np.ndarray, d: np.ndarray, volume, settings: RenderSettings) -> tuple[np.ndarray, np.ndarray, float]:
    """Where each ray enters the box, how many samples it takes there, and the step in world units.

    A ray takes ``round((t1 - t0) / dt)`` samples (none where it misses), the count the kernels'
    ``cast_ray`` takes too; more than ``settings.max_steps`` anywhere is a :class:`SettingsError`.
    """
    dt = settings.step * volume.min_spacing
    t0, t1 = clip_rays(o, d, volume.box_min, volume.box_max)
    with np.errstate(invalid="ignore"):
        n = np.where(t1 > t0, np.maximum(0.0, np.ceil((t1 - t0) / dt - 0.5)), 0.0).astype(np.int64)
    max_n = int(n.max(initial=0))
    if max_n > settings.max_steps:
        raise SettingsError(f"a ray needs {max_n} samples of '{volume.name}', more than max_steps = "
                            f"{settings.max_steps}; increase the step ({settings.step} voxels) or max_steps")
    return t0, n, dt


def _check_table(table) -> np.ndarray:
    t = np.asarray(table, dtype=np.float64)
    if t.ndim != 2 or t.shape[1] != 4 or t.shape[0] < 2:
        raise TransferFunctionError(f"step table must have shape (L, 4) with L >= 2; got {t.shape}")
    if not np.isfinite(t).all() or (t[:, 3] < 0).any():
        raise TransferFunctionError("step table must be finite with non-negative optical depths")
    return t


def classify(lut: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Table entries at normalised values ``s`` (not NaN) by linear interpolation: ``(n, 4)``."""
    last_entry = len(lut) - 1
    f = s * last_entry
    k = np.clip(np.floor(f), 0, last_entry - 1).astype(np.int64)
    w = (f - k)[:, None]
    return (1.0 - w) * lut[k] + w * lut[k + 1]


def shade_samples(sampler, lut: np.ndarray, p: np.ndarray, s: np.ndarray, ray_dir: np.ndarray, spacing: np.ndarray,
                  h: float, sh) -> tuple[np.ndarray, np.ndarray]:
    """Premultiplied shaded colour ``alpha' * shaded`` ``(n, 3)`` and optical depth ``tau`` ``(n,)`` of samples.

    ``p``: index coordinates, ``s``: their (finite) values, ``ray_dir``: unit ray directions in
    the volume's frame (the headlight is ``-ray_dir``), ``h``: the smallest spacing.
    """
    entry = classify(lut, s)
    rgb, tau = entry[:, :3], entry[:, 3]
    # Gradient: central differences one voxel along each axis, per smallest voxel.
    g = np.empty((len(p), 3))
    for a in range(3):
        offset = np.eye(3)[a]
        g[:, a] = (sampler(p + offset) - sampler(p - offset)) / (2.0 * spacing[a]) * h
    g[np.isnan(g).any(axis=1)] = 0.0
    g2 = np.einsum("ij,ij->i", g, g)
    gl = np.abs(np.einsum("ij,ij->i", g, -ray_dir))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(g2 > 0.0, gl / np.sqrt(g2), 0.0)
    lit = rgb * (sh.ambient + sh.diffuse * c)[:, None] + (sh.specular * c ** sh.shininess)[:, None]
    m = (g2 / (g2 + sh.gradient_epsilon ** 2))[:, None]
    shaded = (1.0 - m) * rgb + m * lit
    return -np.expm1(-tau)[:, None] * shaded, tau


def render_reference(volume: Volume, table: np.ndarray, basis: RayBasis, settings: RenderSettings, *,
                     ert: bool = False) -> ReferenceResult:
    """Render ``volume`` by the rendering model in float64.

    Parameters
    ----------
    volume : Volume or SparseVolume
        The scalar grid; normalised with its value range, non-finite voxels NaN.  A sparse
        volume is made dense first (see :meth:`~..volumes.sparse.SparseVolume.to_dense` for the limit).
    table : numpy.ndarray
        ``(L, 4)`` step table ``(r, g, b, tau)`` from ``TransferFunction.step_table`` for
        ``settings.step``.
    basis : RayBasis
        Rays; the image is ``basis.height x basis.width``.
    settings : RenderSettings
        Step, shading constants, ``max_steps`` and the ERT threshold.
    ert : bool
        Stop each ray after the sample that makes ``1 - T > settings.ert_threshold``.

    Returns
    -------
    ReferenceResult

    Raises
    ------
    SettingsError
        When some ray needs more than ``settings.max_steps`` samples.
    """
    lut = _check_table(table)
    if volume.layout == "sparse":
        volume = volume.to_dense()  # the reference reads a dense box: small volumes only (tests, sweeps)
    sampler = _Trilinear(volume.normalized())
    spacing = np.asarray(volume.spacing, dtype=np.float64)
    origin = np.asarray(volume.origin, dtype=np.float64)
    h = volume.min_spacing
    sh = settings.shading

    o, d = (a.reshape(-1, 3) for a in basis.rays())
    t0, n, dt = ray_steps(o, d, volume, settings)
    max_n = int(n.max(initial=0))

    rays = len(o)
    colour, depth = np.zeros((rays, 3)), np.zeros(rays)
    taken = np.zeros(rays, dtype=np.int64)
    shaded_count, terminated = 0, 0
    active = np.flatnonzero(n > 0)
    for i in range(max_n):
        active = active[n[active] > i]
        if active.size == 0:
            break
        taken[active] += 1
        p = (o[active] + (t0[active] + (i + 0.5) * dt)[:, None] * d[active] - origin) / spacing
        s = sampler(p)
        ok = ~np.isnan(s)  # a NaN sample is transparent and never shaded
        idx, p, s, ray_dir = active[ok], p[ok], s[ok], d[active[ok]]
        shaded_count += idx.size
        weight, tau = shade_samples(sampler, lut, p, s, ray_dir, spacing, h, sh)

        # Front-to-back compositing with accumulated optical depth.
        colour[idx] += np.exp(-depth[idx])[:, None] * weight
        depth[idx] += tau

        if ert:
            stop = -np.expm1(-depth[active]) > settings.ert_threshold
            terminated += int(np.count_nonzero(stop & (n[active] > i + 1)))
            active = active[~stop]

    image = np.concatenate([colour, -np.expm1(-depth)[:, None]], axis=1)
    return ReferenceResult(image=image.reshape(basis.height, basis.width, 4),
                           samples_per_pixel=taken.reshape(basis.height, basis.width),
                           samples_taken=int(taken.sum()), samples_shaded=shaded_count,
                           rays_with_samples=int(np.count_nonzero(n)), rays_terminated=terminated,
                           max_samples=max_n)
