"""Deterministic sample volumes, built from shapes in numpy (no files).

Each generator returns a :class:`~volume.Volume` with a name, a spacing and the dtype its kind of
scan would have.  Shapes are signed-distance primitives painted in order into a float32 grid
(later paint covers earlier, so a cavity is an air primitive painted over a solid one), with a
one-voxel soft edge so surfaces carry partial-volume voxels like a real scan.  Coordinates are
normalised to ``-1 .. 1`` over each axis's voxel centres, so a phantom looks the same at any ``n``.
Generation runs in z chunks and each primitive touches only its bounding box, which keeps
``n = 512`` within a few seconds and a few hundred MB beyond the output.

The industrial and medical phantoms stand in for the thesis's volumes and keep its EVIC order,
engine block > abdomen > metal plate (``docs/samples.md`` lists measured values).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..errors import VolumeError
from .volume import Volume

#: Voxels generated per chunk: bounds the float32 working set to about 16 MB.
_CHUNK_VOXELS = 1 << 22


# ---------------------------------------------------------------------------------------- shapes
def _box(c, h, r=0.0):
    """Rounded box: centre ``c`` (x, y, z), half sizes ``h``, edge radius ``r``."""
    def sdf(x, y, z):
        qx, qy, qz = (np.abs(v - ci) - (hi - r) for v, ci, hi in zip((x, y, z), c, h, strict=True))
        outside = np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2 + np.maximum(qz, 0) ** 2)
        return outside + np.minimum(np.maximum(np.maximum(qx, qy), qz), 0) - r
    return sdf, (np.subtract(c, h), np.add(c, h))


def _cylinder(c, radius, half, axis):
    """Cylinder of ``radius`` along ``axis`` (0 = x, 1 = y, 2 = z), ``half`` its half length."""
    def sdf(x, y, z):
        p = (x - c[0], y - c[1], z - c[2])
        a, b = (p[i] for i in range(3) if i != axis)
        radial = np.sqrt(a * a + b * b) - radius
        along = np.abs(p[axis]) - half
        outside = np.sqrt(np.maximum(radial, 0) ** 2 + np.maximum(along, 0) ** 2)
        return outside + np.minimum(np.maximum(radial, along), 0)
    h = np.full(3, radius, dtype=np.float64)
    h[axis] = half
    return sdf, (np.subtract(c, h), np.add(c, h))


def _ellipsoid(c, r):
    """Ellipsoid with semi axes ``r``; the distance is approximate (scaled by the smallest axis)."""
    def sdf(x, y, z):
        k = np.sqrt(((x - c[0]) / r[0]) ** 2 + ((y - c[1]) / r[1]) ** 2 + ((z - c[2]) / r[2]) ** 2)
        return (k - 1.0) * min(r)
    return sdf, (np.subtract(c, r), np.add(c, r))


def _shell(shape, thickness):
    """The surface of ``shape`` thickened to ``thickness`` (an onion)."""
    sdf, (lo, hi) = shape
    return (lambda x, y, z: np.abs(sdf(x, y, z)) - 0.5 * thickness), (lo - thickness, hi + thickness)


def _render(shape_zyx: tuple[int, int, int], layers: list, background: float,
            post: Callable[[np.ndarray, int], np.ndarray] | None = None, dtype=np.float32) -> np.ndarray:
    """Paint ``layers`` of ``(shape, value)`` into a grid, chunk by chunk along z.

    Each layer blends ``value`` in with weight ``clip(0.5 - d / h, 0, 1)`` where ``d`` is the
    signed distance and ``h`` the voxel size, a one-voxel ramp across the surface.  ``post``
    receives each finished float32 chunk and its first slice (to add seeded noise) before the cast.
    """
    nz, ny, nx = shape_zyx
    axes = [(2.0 * (np.arange(m) + 0.5) / m - 1.0).astype(np.float32) for m in (nx, ny, nz)]
    soft = np.array([2.0 / m for m in (nx, ny, nz)])
    out = np.empty(shape_zyx, dtype=dtype)
    step = max(1, _CHUNK_VOXELS // (nx * ny))
    for z0 in range(0, nz, step):
        z1 = min(nz, z0 + step)
        grid = np.full((z1 - z0, ny, nx), background, dtype=np.float32)
        for (sdf, (lo, hi)), value in layers:
            # Only the primitive's bounding box (plus the soft edge) is evaluated.
            ranges = []
            for a, ax in enumerate(axes):
                sel = np.flatnonzero((ax >= lo[a] - soft[a]) & (ax <= hi[a] + soft[a]))
                if a == 2:
                    sel = sel[(sel >= z0) & (sel < z1)]
                ranges.append(sel)
            if any(r.size == 0 for r in ranges):
                continue
            (x0, x1), (y0, y1), (za, zb) = ((r[0], r[-1] + 1) for r in ranges)
            x, y, z = axes[0][None, None, x0:x1], axes[1][None, y0:y1, None], axes[2][za:zb, None, None]
            weight = np.clip(0.5 - sdf(x, y, z) / np.float32(min(soft)), 0.0, 1.0).astype(np.float32)
            region = grid[za - z0:zb - z0, y0:y1, x0:x1]
            region += weight * (np.float32(value) - region)
        if post is not None:
            grid = post(grid, z0)
        if np.issubdtype(dtype, np.integer):
            info = np.iinfo(dtype)
            grid = np.clip(np.rint(grid), info.min, info.max)
        out[z0:z1] = grid
    return out


def _noise(sigma: float, seed: int) -> Callable[[np.ndarray, int], np.ndarray]:
    """Seeded Gaussian noise per chunk (the chunking depends only on the shape, so it is deterministic)."""
    def post(grid: np.ndarray, z0: int) -> np.ndarray:
        rng = np.random.default_rng([seed, z0])
        return grid + rng.standard_normal(grid.shape, dtype=np.float32) * np.float32(sigma)
    return post


def _check_n(n, smallest: int = 2) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not smallest <= n <= 2048:
        raise VolumeError(f"sample size n must be an integer from {smallest} to 2048; got {n!r}")
    return int(n)


# ------------------------------------------------------------------------------------ industrial
def engine_like(n: int = 128) -> Volume:
    """An engine block (uint8 industrial CT): bores, liners, water jacket, crank tunnel, fins, bolts.

    Many thin walls and cavities in every x-row make it the most complex sample (highest EVIC).
    """
    n = _check_n(n, 8)
    alu, steel = 170.0, 250.0
    bores = [(-0.5625 + 0.375 * k, 0.0) for k in range(4)]
    layers = [(_box((0, 0, 0), (0.72, 0.46, 0.55), 0.04), alu)]
    layers += [(_box((-0.66 + 0.11 * k, 0.0, 0.0), (0.015, 0.58, 0.42)), alu) for k in range(13)]  # fins
    for bx, by in bores:
        layers.append((_shell(_cylinder((bx, by, 0.2), 0.205, 0.3, 2), 0.03), 0.0))   # water jacket
        layers.append((_cylinder((bx, by, 0.25), 0.165, 0.35, 2), steel))            # liner
        layers.append((_cylinder((bx, by, 0.25), 0.145, 0.36, 2), 0.0))              # bore
    layers.append((_cylinder((0, 0, -0.33), 0.2, 0.73, 0), 0.0))                     # crank tunnel
    for k in range(5):
        wx = -0.6 + 0.3 * k
        layers.append((_cylinder((wx, 0, -0.33), 0.2, 0.03, 0), alu))                # bearing webs
    layers.append((_cylinder((0, 0, -0.33), 0.07, 0.8, 0), steel))                   # crankshaft
    for k in range(5):
        for by in (-0.3, 0.3):
            bx = -0.75 + 0.375 * k
            layers.append((_cylinder((bx, by, 0.1), 0.03, 0.45, 2), 0.0))            # bolt holes
            layers.append((_cylinder((bx, by, 0.1), 0.018, 0.45, 2), steel))         # bolts
    layers.append((_cylinder((0, -0.33, 0.12), 0.03, 0.7, 0), 0.0))                  # oil gallery
    data = _render((n, n, n), layers, 0.0, _noise(2.0, 11), np.uint8)
    s = 256.0 / n
    return Volume(data, spacing=(s, s, s), name="engine_like", info={"phantom": "engine_like", "n": n})


def metal_plate(n: int = 128) -> Volume:
    """A flat plate with a grid of drilled through holes (uint8 industrial CT): low complexity."""
    n = _check_n(n, 8)
    layers = [(_box((0, 0, 0), (0.85, 0.85, 0.08), 0.02), 200.0)]
    for hx in (-0.5, 0.0, 0.5):
        for hy in (-0.5, 0.0, 0.5):
            layers.append((_cylinder((hx, hy, 0), 0.08, 0.15, 2), 0.0))
    data = _render((n, n, n), layers, 0.0, _noise(2.0, 12), np.uint8)
    s = 256.0 / n
    return Volume(data, spacing=(s, s, s), name="metal_plate", info={"phantom": "metal_plate", "n": n})


# --------------------------------------------------------------------------------------- medical
def abdomen_like(n: int = 128) -> Volume:
    """An abdominal CT phantom in Hounsfield units (int16), ``n x n`` slices, ``86 / 512 n`` of them.

    Air -1000, subcutaneous fat -100, muscle and soft tissue 40, liver 60, spleen 45, kidneys 150
    (contrast), aorta 180, vertebral bodies 700 inside a 1200 cortex with 80 HU discs, bowel gas
    pockets -900, and 12 HU Gaussian noise.  Slices are thicker than the in-plane pixels.
    """
    n = _check_n(n, 8)
    nz = max(4, round(n * 86 / 512))
    layers = [(_ellipsoid((0, -0.05, 0), (0.86, 0.62, 4.0)), -100.0),     # body, fat
              (_ellipsoid((0, -0.05, 0), (0.78, 0.55, 4.0)), 40.0),       # muscle wall, viscera
              (_ellipsoid((-0.4, -0.12, 0.5), (0.34, 0.3, 0.9)), 60.0),   # liver
              (_ellipsoid((0.5, 0.15, 0.4), (0.16, 0.14, 0.5)), 45.0),    # spleen
              (_cylinder((0.08, 0.12, 0), 0.055, 1.2, 2), 180.0)]         # aorta
    layers += [(_ellipsoid((sx * 0.33, 0.3, -0.1), (0.1, 0.12, 0.45)), 150.0) for sx in (-1, 1)]  # kidneys
    layers += [(_cylinder((0, 0.36, 0), 0.13, 1.2, 2), 1200.0), (_cylinder((0, 0.36, 0), 0.11, 1.2, 2), 700.0),
               (_box((0, 0.5, 0), (0.03, 0.06, 1.2)), 1000.0)]            # vertebrae, spinous process
    layers += [(_cylinder((0, 0.36, -0.9 + 0.45 * k), 0.135, 0.04, 2), 80.0) for k in range(5)]  # discs
    rng = np.random.default_rng(7)
    for _ in range(14):
        c = (rng.uniform(-0.45, 0.45), rng.uniform(-0.5, -0.05), rng.uniform(-0.9, 0.9))
        layers.append((_ellipsoid(c, tuple(rng.uniform(0.03, 0.08, 3))), -900.0))  # bowel gas
    data = _render((nz, n, n), layers, -1000.0, _noise(12.0, 13), np.int16)
    np.clip(data, -1024, 3071, out=data)
    sxy = 380.0 / n
    return Volume(data, spacing=(sxy, sxy, 215.0 / nz), name="abdomen_like",
                  info={"phantom": "abdomen_like", "n": n, "units": "HU"})


# ------------------------------------------------------------------------------------ analytic
def thin_shell(n: int = 64, radius: float | None = None, thickness: float = 2.0) -> Volume:
    """A thin spherical shell (value 1) in empty space, float32: tests skipping and termination.

    ``radius`` (default ``0.35 n``) and ``thickness`` are in voxels.
    """
    n = _check_n(n, 4)
    radius = 0.35 * n if radius is None else float(radius)
    if not (0 < thickness and 0 < radius < n):
        raise VolumeError(f"thin_shell needs 0 < radius < n and a positive thickness; got {radius}, {thickness}")
    r = 2.0 * radius / n
    data = _render((n, n, n), [(_shell(_ellipsoid((0, 0, 0), (r, r, r)), 2.0 * thickness / n), 1.0)], 0.0)
    return Volume(data, name="thin_shell", value_range=(0.0, 1.0),
                  info={"phantom": "thin_shell", "n": n, "radius": radius, "thickness": thickness})


def slab(n: int = 32, axis: int = 2, thickness: float = 8.0, value: float = 1.0) -> Volume:
    """A sharp slab of ``thickness`` whole voxels across ``axis`` (0 = x, 1 = y, 2 = z), float32."""
    n = _check_n(n, 2)
    if axis not in (0, 1, 2) or not 1 <= thickness <= n:
        raise VolumeError(f"slab needs axis 0, 1 or 2 and 1 <= thickness <= n; got {axis}, {thickness}")
    data = np.zeros((n, n, n), dtype=np.float32)
    lo = (n - int(thickness)) // 2
    index = [slice(None)] * 3
    index[2 - axis] = slice(lo, lo + int(thickness))
    data[tuple(index)] = value
    return Volume(data, name="slab", value_range=(0.0, max(float(value), 1e-30)),
                  info={"phantom": "slab", "axis": axis, "first": lo, "thickness": int(thickness)})


def single_voxel(n: int = 9) -> Volume:
    """Zeros with one voxel of 255 at ``(n // 2, n // 2, n // 2)``, uint8: analytic renders."""
    n = _check_n(n, 1)
    data = np.zeros((n, n, n), dtype=np.uint8)
    data[n // 2, n // 2, n // 2] = 255
    return Volume(data, name="single_voxel", info={"phantom": "single_voxel", "n": n})


def marschner_lobb_exact(x, y, z, f_m: float = 6.0, alpha: float = 0.25):
    """The Marschner-Lobb function on ``[-1, 1]^3`` (values in 0..1), float64."""
    x, y, z = (np.asarray(v, dtype=np.float64) for v in (x, y, z))
    rho_r = np.cos(2.0 * math.pi * f_m * np.cos(0.5 * math.pi * np.sqrt(x * x + y * y)))
    return (1.0 - np.sin(0.5 * math.pi * z) + alpha * (1.0 + rho_r)) / (2.0 * (1.0 + alpha))


def marschner_lobb(n: int = 41) -> Volume:
    """Marschner-Lobb sampled at ``n^3`` points spanning ``[-1, 1]^3``, float32.

    Spacing ``2 / (n - 1)`` and origin ``(-1, -1, -1)`` make world coordinates the function's own,
    and the value range is fixed to ``(0, 1)``, so normalised samples compare directly with
    :func:`marschner_lobb_exact`.
    """
    n = _check_n(n, 2)
    g = np.linspace(-1.0, 1.0, n)
    data = marschner_lobb_exact(g[None, None, :], g[None, :, None], g[:, None, None]).astype(np.float32)
    s = 2.0 / (n - 1)
    return Volume(data, spacing=(s, s, s), origin=(-1.0, -1.0, -1.0), name="marschner_lobb", value_range=(0.0, 1.0),
                  info={"phantom": "marschner_lobb", "n": n})


def anisotropic(n: int = 64, spacing: tuple[float, float, float] = (1.0, 1.0, 3.0)) -> Volume:
    """A sphere and a tilted rod in a grid with unequal spacing (uint16), a cube in world units.

    The voxel counts are ``n / spacing`` per axis relative to the smallest spacing, so gradients
    and steps must use the spacing to look round.
    """
    n = _check_n(n, 4)
    sp = np.asarray(spacing, dtype=np.float64)
    if sp.shape != (3,) or not np.all(sp > 0):
        raise VolumeError(f"anisotropic needs three positive spacings; got {spacing}")
    nx, ny, nz = (max(2, round(n * sp.min() / s)) for s in sp)
    rod_x = _cylinder((0, 0, 0), 0.12, 0.8, 0)[0]

    def tilted(x, y, z):
        c, s = math.cos(0.5), math.sin(0.5)  # rotate about y so the rod crosses the slices
        return rod_x(c * x + s * z, y, -s * x + c * z)

    ball = _ellipsoid((0, 0, 0), (0.7, 0.7, 0.7))
    layers = [(ball, 30000.0), (_shell(ball, 0.1), 50000.0), ((tilted, (np.full(3, -1.0), np.full(3, 1.0))), 65535.0)]
    data = _render((nz, ny, nx), layers, 1000.0, dtype=np.uint16)
    return Volume(data, spacing=tuple(float(s) for s in sp), name="anisotropic",
                  info={"phantom": "anisotropic", "n": n})


#: Sample volumes by name, for the UI, the scripts and the benchmarks.
SAMPLES: dict[str, Callable[..., Volume]] = {
    "engine": engine_like, "metal_plate": metal_plate, "abdomen": abdomen_like, "thin_shell": thin_shell,
    "slab": slab, "single_voxel": single_voxel, "marschner_lobb": marschner_lobb, "anisotropic": anisotropic,
}


def make_sample(name: str, n: int | None = None) -> Volume:
    """The sample volume ``name`` at size ``n`` (its own default when ``None``)."""
    try:
        make = SAMPLES[name]
    except KeyError:
        raise VolumeError(f"unknown sample volume {name!r}; choose one of {', '.join(sorted(SAMPLES))}") from None
    return make() if n is None else make(n)
