"""Part "leaveout": before/after numbers for "leave out what a scene does not need".

* Screen rectangle: ``Renderer(footprint=False)`` launches a ray for every pixel;
  the default launches only the rectangle the volume's box projects to.
* Compact storage: ``Renderer(compact_storage=False)`` uploads normalised float32;
  the default keeps integer volumes in their smallest exact type.
* Gradient volume: ``Renderer(gradient_volume=False)`` shades from six trilinear reads; the
  default reads each shaded sample's gradient from a per-voxel gradient volume (its bytes are shown).
* Macrocells: ``Renderer(macrocells=False)`` tests bricks only; the default tests 4^3-brick
  macrocells first (the jumps are counted).
* Table span: ``Renderer(table_span=False)`` looks every sample up in the transfer function's
  table; the default skips the lookup for packets outside the table's visible span (the same image).
* Visible bricks' box: ``Renderer(visible_box=False)`` walks ESS's and FAST's rays through the whole
  box; the default cuts them to the box the visible bricks fill and launches only the rays of its
  screen rectangle (the same samples and image; TVS marches the whole box either way).
* Buffer reuse: a fresh renderer's first render (volume upload, brick tables,
  kernel build) against its second (nothing uploaded).
* Transfer-function change: deriving brick visibility from the cached min/max
  table (``visible_bricks``) against rebuilding that table (``brick_ranges``).
"""

from __future__ import annotations

import statistics
import time

from addon.core.look.first_look import preset_for
from addon.core.render.camera import Camera
from addon.core.render.renderer import Renderer
from addon.core.render.settings import RenderSettings
from addon.core.volumes.bricks import brick_ranges, visible_bricks
from addon.core.volumes.volume import Volume

from .scaling import onset_ramp


def _kernel(renderer, volume, tf, camera, settings, variant, repeats):
    first = renderer.render(volume, tf, camera, settings, variant)
    times = [renderer.render(volume, tf, camera, settings, variant).kernel_s for _ in range(repeats)]
    return statistics.median(times), first


#: The renderer switches :func:`switches` turns on and off.
SWITCHES: tuple[str, ...] = ("footprint", "compact_storage", "gradient_volume", "macrocells", "table_span",
                             "visible_box")


def switches(device, volume: Volume, settings: RenderSettings, variants=("FAST", "TVS"), repeats: int = 3) -> dict:
    """Each of :data:`SWITCHES` on and off, for each variant (on and off alternate per variant)."""
    tf, cam = preset_for(volume), Camera.orbit_volume(volume)
    out = {"volume": volume.name, **{option: [] for option in SWITCHES}}
    for option in SWITCHES:
        for on in (True, False):
            renderer = Renderer(device, **{option: on})
            for variant in variants:
                seconds, result = _kernel(renderer, volume, tf, cam, settings, variant, repeats)
                gradient = result.storage.get("gradient") or {}
                out[option].append({"on": on, "variant": variant, "parallel_s": seconds,
                                    "rays_launched": result.counters["rays_launched"],
                                    "bricks_skipped": result.counters["bricks_skipped"],
                                    "pixels": settings.width * settings.height,
                                    "device_bytes": result.storage["bytes"] + gradient.get("bytes", 0),
                                    "storage": result.storage["type"] + (f" + {gradient['type']} gradients"
                                                                         if gradient.get("type") else "")})
            renderer.release()
    return out


def reuse(device, volume: Volume, settings: RenderSettings, variant: str = "FAST") -> dict:
    """A fresh renderer's first and second render: wall seconds and what was uploaded or built."""
    renderer = Renderer(device)
    tf, cam = preset_for(volume), Camera.orbit_volume(volume)
    rows = []
    for label in ("first", "second"):
        before = (renderer.uploads, renderer.range_builds, renderer.visibility_builds)
        result = renderer.render(volume, tf, cam, settings, variant)
        rows.append({"render": label, "wall_s": result.wall_s, "kernel_s": result.kernel_s,
                     "uploads": renderer.uploads - before[0], "range_builds": renderer.range_builds - before[1],
                     "visibility_builds": renderer.visibility_builds - before[2]})
    renderer.release()
    return {"volume": volume.name, "variant": variant, "renders": rows,
            "note": "the first render's wall time also includes building the kernel unless another renderer "
                    "in this process built it already (programs are cached per context)"}


def tf_change(device, volume: Volume, settings: RenderSettings, variant: str = "FAST", bricks=(8, 16),
              repeats: int = 3) -> dict:
    """What a transfer-function edit costs: derive visibility against rebuild min/max, and the render after it."""
    rows = []
    for brick in bricks:
        t_ranges = statistics.median(_seconds(lambda b=brick: brick_ranges(volume, b)) for _ in range(repeats))
        ranges = brick_ranges(volume, brick)
        table = onset_ramp(0.3).step_table(volume.value_range, settings.step)
        t_visible = statistics.median(_seconds(lambda r=ranges, t=table: visible_bricks(r, t)) for _ in range(repeats))
        rows.append({"brick": brick, "brick_ranges_s": t_ranges, "visible_bricks_s": t_visible,
                     "bricks": int(ranges.shape[0] * ranges.shape[1] * ranges.shape[2]),
                     "ratio": t_ranges / t_visible if t_visible > 0 else None})
    renderer = Renderer(device)
    cam = Camera.orbit_volume(volume)
    renderer.render(volume, preset_for(volume), cam, settings, variant)
    builds = renderer.range_builds
    edited = renderer.render(volume, onset_ramp(0.3), cam, settings, variant)
    after = {"wall_s": edited.wall_s, "kernel_s": edited.kernel_s, "range_builds": renderer.range_builds - builds,
             "visibility_builds": renderer.visibility_builds}
    renderer.release()
    return {"volume": volume.name, "variant": variant, "bricks": rows, "render_after_edit": after}


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0
