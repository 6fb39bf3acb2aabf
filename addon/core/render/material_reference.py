"""The float64 reference of the material model: what ``kernels/material.h`` approximates, computed exactly.

Independent of the kernels but for the camera's rays and the sample positions they share with every
renderer (``reference.ray_steps``), it integrates, per ray, front to back over the samples of every
volume in the order of their world distance (as ``scene.py``'s joint march):

* the coefficients at the sample: the material's expressions (:func:`~..look.expressions.evaluate`)
  of the grids read trilinearly, per local unit (times the space factor);
* single scattering: per light, its irradiance (:mod:`.lighting`), the phase of the angle between
  its way and the ray's, and the transmittance towards it **marched from the sample itself** through
  every volume (where the kernels read a coarse shadow volume); the world's ambient term, the
  transmittance out of the scene averaged over :data:`~.lighting.AMBIENT_DIRECTIONS`, marched the same
  way; and the volumes' own emission arriving along those directions (:func:`glow`), scattered once;
* the step's contribution ``T (E + sigma_s L) (1 - exp(-sigma_t dt)) / sigma_t`` and ``T *= exp(-sigma_t dt)``
  per colour.

So the kernels' error against it is what their float32 arithmetic, their shadow volumes and their
skipping cost.  Numpy, so meant for small images (tests, the error sweep).
"""

from __future__ import annotations

import numpy as np

from ..look.expressions import evaluate, fold
from .lighting import AMBIENT_DIRECTIONS, Lighting, phase_hg
from .reference import ray_steps
from .settings import RenderSettings

#: Transmittance marches step this many voxels of each volume's smallest spacing (half the kernels'
#: shadow volumes' step, :data:`~.material_scene.SHADOW_STEP`).
SHADOW_STEP = 0.25


def _coefficients(item, points_index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sigma_s, sigma_t and emission ``(N, 3)`` per local unit at index coordinates ``(N, 3)``."""
    names = item.channel_names()
    channels = item.grids.to_channels("dense", names)
    values = channels.sample(points_index)
    grids = {}
    for grid in item.material.grids:
        chans = item.grids.channels_of(grid)
        if chans:
            idx = [names.index(c) for c in chans]
            grids[grid] = values[idx[0]] if len(idx) == 1 else np.stack([values[i] for i in idx], axis=1)
    shape = (len(points_index),)
    f = item.space_factor
    scatter = _finite(evaluate(fold(item.material.scatter), grids, shape)) * f
    absorb = _finite(evaluate(fold(item.material.absorb), grids, shape)) * f
    emission = _finite(evaluate(fold(item.material.emission), grids, shape)) * f
    return _wide(scatter, shape), _wide(scatter + absorb, shape), _wide(emission, shape)


def _finite(a):
    a = np.asarray(a, dtype=np.float64)
    return np.where(np.isfinite(a), a, 0.0)


def _wide(a, shape):
    a = np.broadcast_to(a, shape + (3,)) if np.ndim(a) and np.shape(a)[-1:] == (3,) else \
        np.broadcast_to(np.asarray(a)[..., None], shape + (3,))
    return np.array(a, dtype=np.float64)


def optical_depth(items, points_world: np.ndarray, directions: np.ndarray, far: np.ndarray,
                  step: float = SHADOW_STEP) -> np.ndarray:
    """``(N, 3)`` optical depth from world points along unit directions (``(N, 3)``) for at most ``far``
    world units, through every volume, each at ``step`` voxels of its smallest spacing, the last segment
    cut at the end."""
    depth = np.zeros((len(points_world), 3))
    for item in items:
        channels = item.grids.to_channels("dense", item.channel_names())
        m = item.world_to_local
        o = points_world @ m[:3, :3].T + m[:3, 3]
        d = directions @ m[:3, :3].T
        scale = np.linalg.norm(d, axis=1)
        d = d / scale[:, None]
        lo, hi = channels.box_min, channels.box_max
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            a, b = (lo - o) * inv, (hi - o) * inv
        tmin = np.where(d == 0, np.where((o >= lo) & (o <= hi), -np.inf, np.inf), np.minimum(a, b))
        tmax = np.where(d == 0, np.where((o >= lo) & (o <= hi), np.inf, -np.inf), np.maximum(a, b))
        tnear = np.maximum(tmin.max(axis=1), 0.0)
        tfar = np.minimum(tmax.min(axis=1), far * scale)
        dt = step * channels.min_spacing
        length = np.where(tfar > tnear, tfar - tnear, 0.0)
        n = np.ceil(length / dt).astype(np.int64)
        spacing, origin = np.asarray(channels.spacing), np.asarray(channels.origin)
        for i in range(int(n.max(initial=0))):
            active = np.flatnonzero(n > i)
            t = tnear[active] + (i + 0.5) * dt
            seg = np.minimum(dt, tfar[active] - (tnear[active] + i * dt))
            p = (o[active] + t[:, None] * d[active] - origin) / spacing
            _, sigma_t, _ = _coefficients(item, p)
            depth[active] += sigma_t * seg[:, None]
    return depth


def glow(items, points_world: np.ndarray, directions: np.ndarray, step: float = SHADOW_STEP) -> np.ndarray:
    """``(N, 3)`` emitted radiance reaching world points from unit directions, every volume marched on its own
    (its emission through its own extinction; one volume's glow is not dimmed by another)."""
    total = np.zeros((len(points_world), 3))
    for item in items:
        if not item.material.emits:
            continue
        channels = item.grids.to_channels("dense", item.channel_names())
        m = item.world_to_local
        o = points_world @ m[:3, :3].T + m[:3, 3]
        d = directions @ m[:3, :3].T
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        lo, hi = channels.box_min, channels.box_max
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = (lo - o) / d, (hi - o) / d
        tmin = np.where(d == 0, np.where((o >= lo) & (o <= hi), -np.inf, np.inf), np.minimum(a, b))
        tmax = np.where(d == 0, np.where((o >= lo) & (o <= hi), np.inf, -np.inf), np.maximum(a, b))
        tnear, tfar = np.maximum(tmin.max(axis=1), 0.0), tmax.min(axis=1)
        dt = step * channels.min_spacing
        n = np.ceil(np.where(tfar > tnear, tfar - tnear, 0.0) / dt).astype(np.int64)
        spacing, origin = np.asarray(channels.spacing), np.asarray(channels.origin)
        depth = np.zeros((len(o), 3))
        for i in range(int(n.max(initial=0))):
            act = np.flatnonzero(n > i)
            t = tnear[act] + (i + 0.5) * dt
            seg = np.minimum(dt, tfar[act] - (tnear[act] + i * dt))
            _, sigma_t, emission = _coefficients(item, (o[act] + t[:, None] * d[act] - origin) / spacing)
            tau = sigma_t * seg[:, None]
            with np.errstate(divide="ignore", invalid="ignore"):
                w = np.where(tau > 1e-12, -np.expm1(-tau) / np.where(sigma_t > 0, sigma_t, 1.0), seg[:, None])
            total[act] += np.exp(-depth[act]) * emission * w
            depth[act] += tau
    return total


def _inscatter(items, lighting: Lighting, item, p_world: np.ndarray, ray_world: np.ndarray) -> np.ndarray:
    """In-scattered radiance ``(N, 3)`` at world points, before the scattering coefficient."""
    total = np.zeros((len(p_world), 3))
    for light in lighting.lights:
        if light.dark:
            continue
        irradiance, towards, distance = light.incoming(p_world)
        trans = np.exp(-optical_depth(items, p_world, towards, distance)) if light.shadow else 1.0
        cos = np.einsum("ij,ij->i", towards, ray_world)
        total += irradiance * trans * phase_hg(cos, item.material.anisotropy)[:, None]
    world = lighting.world
    if world.lights:
        occlusion = np.zeros((len(p_world), 3))
        for direction in AMBIENT_DIRECTIONS:
            dirs = np.broadcast_to(direction, p_world.shape)
            occlusion += np.exp(-optical_depth(items, p_world, dirs, np.full(len(p_world), np.inf)))
        total += np.asarray(world.radiance) * occlusion / len(AMBIENT_DIRECTIONS)
    if any(other.material.emits for other in items):  # the volumes' own light, scattered once, isotropically
        light = np.zeros((len(p_world), 3))
        for direction in AMBIENT_DIRECTIONS:
            light += glow(items, p_world, np.broadcast_to(direction, p_world.shape))
        total += light / len(AMBIENT_DIRECTIONS)
    return total


def _samples(items, index: int, lighting: Lighting, camera, settings: RenderSettings):
    """Every sample of one volume along every ray: world distance, sigma_t dt, the step's radiance."""
    item = items[index]
    channels = item.grids.to_channels("dense", item.channel_names())
    basis = item.local_camera(camera).basis(settings.width, settings.height)
    o, d = (a.reshape(-1, 3) for a in basis.rays())
    t0, n, dt = ray_steps(o, d, channels, settings)
    local_to_world = np.linalg.inv(item.world_to_local)
    max_n = int(n.max(initial=0))
    rays = len(o)
    t_world = np.full((rays, max_n), np.inf)
    tau = np.zeros((rays, max_n, 3))
    radiance = np.zeros((rays, max_n, 3))
    spacing, origin = np.asarray(channels.spacing), np.asarray(channels.origin)
    for i in range(max_n):
        active = np.flatnonzero(n > i)
        t_local = t0[active] + (i + 0.5) * dt
        t_world[active, i] = t_local * item.world_per_local
        p_local = o[active] + t_local[:, None] * d[active]
        sigma_s, sigma_t, emission = _coefficients(item, (p_local - origin) / spacing)
        t = sigma_t * dt
        with np.errstate(divide="ignore", invalid="ignore"):
            weight = np.where(t > 1e-12, -np.expm1(-t) / np.where(sigma_t > 0, sigma_t, 1.0), dt)
        source = emission.copy()
        lit = np.flatnonzero(sigma_s.max(axis=1) > 0)
        if len(lit):
            p_world = p_local[lit] @ local_to_world[:3, :3].T + local_to_world[:3, 3]
            ray_world = d[active[lit]] @ local_to_world[:3, :3].T
            ray_world /= np.linalg.norm(ray_world, axis=1, keepdims=True)
            source[lit] += sigma_s[lit] * _inscatter(items, lighting, item, p_world, ray_world)
        tau[active, i] = t
        radiance[active, i] = source * weight
    return t_world, tau, radiance


def render_material_reference(items, lighting: Lighting, camera, settings: RenderSettings, *,
                              ert: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The frame by the material model in float64: ``(image (H, W, 4), transmittance (H, W, 3))``, the
    image premultiplied with alpha ``1 - mean(transmittance)``.  ``ert``: stop each ray after the sample
    whose every colour's optical depth passes ``-ln(1 - settings.ert_threshold)``."""
    h, w = settings.height, settings.width
    if not items:
        return np.zeros((h, w, 4)), np.ones((h, w, 3))
    parts = [_samples(items, v, lighting, camera, settings) for v in range(len(items))]
    t = np.concatenate([p[0] for p in parts], axis=1)
    tau = np.concatenate([p[1] for p in parts], axis=1)
    radiance = np.concatenate([p[2] for p in parts], axis=1)
    order = np.argsort(t, axis=1, kind="stable")
    tau = np.take_along_axis(tau, order[:, :, None], axis=1)
    radiance = np.take_along_axis(radiance, order[:, :, None], axis=1)
    depth = np.cumsum(tau, axis=1)
    before = depth - tau
    keep = np.ones(tau.shape[:2], dtype=bool)
    if ert and settings.ert_threshold < 1.0:
        stop = -np.log1p(-settings.ert_threshold)
        keep = before.min(axis=2) <= stop
    colour = (np.exp(-before) * radiance * keep[:, :, None]).sum(axis=1)
    trans = np.exp(-(tau * keep[:, :, None]).sum(axis=1))
    image = np.concatenate([colour, 1.0 - trans.mean(axis=1, keepdims=True)], axis=1)
    return image.reshape(h, w, 4), trans.reshape(h, w, 3)
