"""The fire scene of ``make match-cycles`` at 1920x1080: F12 and a viewport orbit, with and without shadows.

Run by ``make match-cycles`` after the comparison (``python -m bench.fire_engine --out DIR``).  The scene is
``match_cycles.scene_fire`` (a 48^3 fire VDB imported with Blender's own importer: density, flame and
temperature grids, a Principled Volume with blackbody and a ColorRamp on flame, a sun and a dark world),
rendered by the Volray engine with its defaults (AUTO, step 0.5 voxel, ERT 0.98) and with the comparison's
finer settings (step 0.25, ERT 0.999):

* F12 (``bpy.ops.render.render``, wall): the first render, with PoCL's kernel cache emptied first (the
  worst case: every kernel is compiled), and the later ones (median);
* the viewport: the worker thread's own path (:func:`addon.blender.viewport.render_job`; the ``bpy`` module
  cannot draw) at 1920x1080 while the view orbits the fire in 10-degree steps: the coarse frame (a quarter
  of the resolution, twice the step) and the refined one, medians over the orbit, with the sun's shadow and
  with *Cast Shadow* off (the unshadowed frame), so their ratio is what the cached shadow volumes leave.

Writes ``fire-engine.json`` and ``fire-engine.md``.  Machine-dependent: the numbers are this machine's.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SIZE = (1920, 1080)
ORBIT_DEG = 10.0
ORBIT_STEPS = 7
REPEATS = 8
SETTINGS = {"defaults": {"engine_variant": "AUTO", "step": 0.5, "ert_threshold": 0.98},
            "match-cycles": {"engine_variant": "AUTO", "step": 0.25, "ert_threshold": 0.999}}


def _view_camera(camera_mod, cam, depsgraph, width: int, height: int, angle_deg: float, target):
    """The scene camera turned by ``angle_deg`` about the vertical through ``target``, as a viewport's
    matrices."""
    from mathutils import Matrix, Vector

    turn = (Matrix.Translation(Vector(target)) @ Matrix.Rotation(np.radians(angle_deg), 4, "Z")
            @ Matrix.Translation(-Vector(target)))
    view_to_world = np.array(turn @ cam.matrix_world)
    projection = np.array(cam.calc_matrix_camera(depsgraph, x=width, y=height))
    return camera_mod.ViewCamera(view_to_world, projection, False)


def f12(bpy, scene, repeats: int) -> dict:
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        bpy.ops.render.render()
        times.append(time.perf_counter() - t0)
    return {"first_s": times[0], "later_s": statistics.median(times[1:]), "later_all_s": times[1:]}


def orbit(bpy, scene, module, shadows: bool) -> dict:
    """Median coarse and refined viewport frames over an orbit (the first frame of each level is a warm-up)."""
    frame = module("blender.frame")
    viewport = module("blender.viewport")
    camera_mod = module("core.render.camera")
    renderer_mod = module("core.render.renderer")
    devices = module("core.opencl.devices")
    cache_mod = module("core.volumes.voxel_cache")
    for light in bpy.data.lights:
        light.use_shadow = shadows
    depsgraph = bpy.context.evaluated_depsgraph_get()
    sources, left_out = frame.scene_sources(depsgraph)
    lighting, notes = frame.frame_lighting(depsgraph)
    props = scene.volray
    settings = frame.engine_settings(props, *SIZE)
    renderer = renderer_mod.Renderer(devices.choose_device(None).device)
    cache = cache_mod.VoxelCache(1 << 31)
    out = {"shadows": shadows, "notes": list(left_out) + list(notes)}
    for level in ("coarse", "refined"):
        times = []
        for step in range(ORBIT_STEPS + 1):
            camera = _view_camera(camera_mod, scene.camera, depsgraph, *SIZE, ORBIT_DEG * step, (0.0, 0.0, 0.0))
            job = viewport.Job(step, sources, left_out, settings, props.engine_variant, camera, *SIZE, None, lighting,
                               frame.background(scene))
            t0 = time.perf_counter()
            rendered, _frame = viewport.render_job(renderer, cache, job, level)
            seconds = time.perf_counter() - t0
            if step:  # the first is the warm-up: voxels read, uploaded, shadow volumes and kernels built
                times.append(seconds)
        out[f"{level}_s"] = statistics.median(times)
        out[f"{level}_all_s"] = times
        out[f"{level}_size"] = list(viewport.coarse_size(*SIZE) if level == "coarse" else SIZE)
        out[f"{level}_variant"] = (rendered.results[0].auto or {}).get("variant", rendered.results[0].variant)
    return out


def report(data: dict) -> str:
    host = data["host"]
    lines = [f"# The fire scene at {data['size'][0]}x{data['size'][1]}: F12 and a viewport orbit", "",
             (f"Written by `make match-cycles` (`bench/fire_engine.py`) on {host.get('cpu', '?')} "
             f"({host.get('cores', '?')} cores), OpenCL device {data['device']['name']} ({data['device']['platform']}, "
             f"{data['device']['version']}). The scene is match-cycles' fire "
             "(48^3 voxels, three grids, a Principled Volume with blackbody and a ColorRamp on flame, a sun with its "
             "shadow, a dark world). F12 is `bpy.ops.render.render()`, wall time. The first row's first render starts "
             "with PoCL's kernel cache empty (every kernel compiled: the first render ever on a machine); in a new "
             f"Blender session afterwards, with the cache warm, the first render took {data['first_warm_cache_s']:.2f} s "
             "(the defaults). The second row runs in the same process after the first (its kernels built). The viewport frames are the worker's own path (`viewport.render_job`) while "
             f"the view orbits in {ORBIT_DEG:.0f}-degree steps, medians of {ORBIT_STEPS}; *unshadowed* is the same "
             "orbit with the sun's Cast Shadow off."), "",
             ("| settings | F12 first s | F12 later s | coarse ms (size) | refined ms | refined unshadowed ms | "
             "shadowed / unshadowed | targets: later < 1 s, first < 3 s, ratio < 2, coarse < 50 ms |"),
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for name, row in data["settings"].items():
        still, lit, dark = row["f12"], row["viewport_shadowed"], row["viewport_unshadowed"]
        ratio = lit["refined_s"] / dark["refined_s"]
        verdicts = [("later", still["later_s"] < 1.0), ("first", still["first_s"] < 3.0), ("ratio", ratio < 2.0),
                    ("coarse", lit["coarse_s"] < 0.05)]
        judged = ", ".join(f"{k} {'met' if ok else 'missed'}" for k, ok in verdicts)
        lines.append(f"| {name} (step {row['step']}, ERT {row['ert_threshold']}) | {still['first_s']:.2f} | "
                     f"{still['later_s']:.2f} | {lit['coarse_s'] * 1e3:.0f} ({lit['coarse_size'][0]}x"
                     f"{lit['coarse_size'][1]}) | {lit['refined_s'] * 1e3:.0f} | {dark['refined_s'] * 1e3:.0f} | "
                     f"{ratio:.2f} | {judged} |")
    lines += ["", "The variant AUTO chose: " + ", ".join(
        f"{name}: {row['viewport_shadowed']['refined_variant']}" for name, row in data["settings"].items()) + ".", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    global SIZE
    parser = argparse.ArgumentParser(prog="fire-engine", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/results")
    parser.add_argument("--size", type=int, nargs=2, default=list(SIZE), metavar=("W", "H"),
                        help="another size (a quick check); the targets are for 1920x1080")
    parser.add_argument("--first-only", action="store_true", help=argparse.SUPPRESS)  # the warm-cache child
    args = parser.parse_args(argv)
    SIZE = tuple(args.size)
    if not args.first_only:
        # Before bpy and pyopencl: the first render compiles every kernel, as on a machine that never ran Volray.
        os.environ["POCL_CACHE_DIR"] = tempfile.mkdtemp(prefix="volray-fire-pocl-")
    from .machine import machine
    from .match_cycles import _common, _module, scene_fire
    from .peers_cycles import scratch, start_blender

    bpy = start_blender()
    scene = bpy.context.scene
    scene_fire(bpy, scene, scratch("volray-fire-"))
    _common(scene)
    scene.render.resolution_x, scene.render.resolution_y = SIZE
    scene.render.engine = "VOLRAY"
    if args.first_only:
        for key, value in SETTINGS["defaults"].items():
            setattr(scene.volray, key, value)
        t0 = time.perf_counter()
        bpy.ops.render.render()
        print("FIRST", time.perf_counter() - t0, flush=True)
        return 0
    data = {"host": machine(), "size": list(SIZE), "settings": {}}
    for name, values in SETTINGS.items():
        for key, value in values.items():
            setattr(scene.volray, key, value)
        for light in bpy.data.lights:
            light.use_shadow = True
        row = {"step": values["step"], "ert_threshold": values["ert_threshold"], "f12": f12(bpy, scene, REPEATS)}
        row["viewport_shadowed"] = orbit(bpy, scene, _module, True)
        row["viewport_unshadowed"] = orbit(bpy, scene, _module, False)
        data["settings"][name] = row
        print(f"fire-engine: {name}: F12 first {row['f12']['first_s']:.2f} s, later {row['f12']['later_s']:.2f} s; "
              f"viewport coarse {row['viewport_shadowed']['coarse_s'] * 1e3:.0f} ms, refined "
              f"{row['viewport_shadowed']['refined_s'] * 1e3:.0f} ms (unshadowed "
              f"{row['viewport_unshadowed']['refined_s'] * 1e3:.0f} ms)", flush=True)
    # a new Blender session on the same machine: PoCL's kernel cache now holds every kernel
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}  # its own fresh preferences
    done = subprocess.run([sys.executable, "-m", "bench.fire_engine", "--first-only", "--size", *map(str, SIZE)],
                          capture_output=True, text=True, check=False, cwd=Path(__file__).resolve().parents[1], env=env)
    if done.returncode != 0:
        raise RuntimeError(f"the warm-cache render failed:\n{done.stderr[-2000:]}")
    data["first_warm_cache_s"] = float(next(x for x in done.stdout.splitlines() if x.startswith("FIRST")).split()[1])
    device = _module("core.render.pool").parallel_renderer(None)[1]
    data["device"] = {k: device.get(k) for k in ("name", "platform", "version", "compute_units")}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fire-engine.json").write_text(json.dumps(data, indent=2), encoding="utf-8")
    (out / "fire-engine.md").write_text(report(data), encoding="utf-8")
    print(f"fire-engine: wrote {out / 'fire-engine.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
