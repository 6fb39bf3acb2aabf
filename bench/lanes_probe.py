"""Render every variant once at a lane count on one CPU driver, in a child process.

    python -m bench.lanes_probe PLATFORM LANES

:mod:`.drivers` runs this before it measures a lane count that a driver may not survive: PoCL 3.0
once crashed the process at 16 rays per work-item (an AMD EPYC, AVX2), and a crash inside a kernel
takes the whole benchmark with it.  Exit status 0: every variant rendered, dense and sparse, and
every image is finite; 2: a domain error or a non-finite image (one line on stderr); anything
else (a signal): the driver did not survive, and the parent leaves that lane count out.
"""

from __future__ import annotations

import sys

import numpy as np


def main(argv: list[str]) -> int:
    from addon.core.errors import VolrayError
    from addon.core.look.first_look import preset_for
    from addon.core.opencl import intel_cpu
    from addon.core.render.camera import Camera
    from addon.core.render.renderer import Renderer
    from addon.core.render.settings import CHOICES, RenderSettings
    from addon.core.volumes import phantoms

    from .drivers import cpu_devices

    platform, lanes = argv[0], int(argv[1])
    intel_cpu.enable_once()
    device = dict(cpu_devices()).get(platform)
    if device is None:
        print(f"no CPU device on {platform!r}", file=sys.stderr)
        return 2
    volume = phantoms.abdomen_like(32)  # 16-bit values: fused records where the driver fuses them
    tf, camera = preset_for(volume), Camera.orbit_volume(volume)
    try:
        renderer = Renderer(device, lanes=lanes)
        for layout in ("dense", "sparse"):
            settings = RenderSettings(width=40, height=36, step=0.5, layout=layout)
            for variant in CHOICES:
                if not np.isfinite(renderer.render(volume, tf, camera, settings, variant).image).all():
                    print(f"{variant} ({layout}) at {lanes} lanes: a non-finite pixel", file=sys.stderr)
                    return 2
        renderer.release()
    except VolrayError as exc:
        print(str(exc).strip().splitlines()[0], file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
