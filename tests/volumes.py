"""Small structured volumes and a transfer function for kernel tests.

Uniform noise makes every brick look alike; these have structure that the
skipping variants must get right: empty space, thin features, hard edges.
"""

from __future__ import annotations

import numpy as np

from addon.core.look.transfer import TransferFunction
from addon.core.volumes.volume import Volume

#: Transparent below 0.1, so empty space really is empty; a colour ramp above.
TF = TransferFunction(points=((0.0, 0, 0, 0, 0), (0.1, 0, 0, 0, 0), (0.5, 1.0, 0.6, 0.3, 0.5),
                              (1.0, 1.0, 1.0, 1.0, 0.9)), name="test-ramp")


def shell(n: int = 40, radius: float = 0.3, thickness: float = 1.5) -> Volume:
    """A thin smooth-edged spherical shell in empty space."""
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32)
    c = (n - 1) / 2
    r = np.sqrt((x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2)
    data = np.clip(1.0 - np.abs(r - radius * n) / thickness, 0.0, 1.0).astype(np.float32)
    return Volume(data, name="shell")


def slab(n: int = 32) -> Volume:
    """A slab of constant value crossing the volume, with empty space around it."""
    data = np.zeros((n, n, n), np.float32)
    data[:, :, n // 2 - 2:n // 2 + 2] = 0.8
    return Volume(data, name="slab", value_range=(0.0, 1.0))


def single_voxel(n: int = 17) -> Volume:
    """One bright voxel in the middle of an empty cube."""
    data = np.zeros((n, n, n), np.float32)
    data[n // 2, n // 2, n // 2] = 1.0
    return Volume(data, name="voxel")


def anisotropic(n: int = 24) -> Volume:
    """A ball sampled on strongly anisotropic voxels (0.5 x 1 x 3)."""
    spacing = (0.5, 1.0, 3.0)
    nz, ny, nx = n // 2, n, 2 * n
    z, y, x = np.mgrid[:nz, :ny, :nx].astype(np.float32)
    wx, wy, wz = x * spacing[0], y * spacing[1], z * spacing[2]
    c = np.array([(nx - 1) * spacing[0], (ny - 1) * spacing[1], (nz - 1) * spacing[2]]) / 2
    r = np.sqrt((wx - c[0]) ** 2 + (wy - c[1]) ** 2 + (wz - c[2]) ** 2)
    data = np.clip(1.2 - r / (0.4 * ny), 0.0, 1.0).astype(np.float32)
    return Volume(data, spacing=spacing, origin=(-3.0, 2.0, 1.0), name="aniso", value_range=(0.0, 1.0))


STRUCTURED = {"shell": shell, "slab": slab, "voxel": single_voxel, "aniso": anisotropic}
