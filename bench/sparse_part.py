"""Part "sparse": the brick atlas against the dense box on a generated smoke grid, side by side.

A grid of about 20 million active voxels (Gaussian puffs with blocky noise, like a smoke
simulation's density) is generated in a 1024^3 box and written as a ``.vdb``.  Each layout then
runs in a fresh child process (peak resident memory is per process), timed the way a user meets
it: read the file, create the OpenCL renderer, render the first FAST image at 512x512 (wall:
upload, tables, kernel build, kernel), then the later renders (kernel time, median).  The
sparse layout runs twice, a first start (an empty PoCL kernel cache, so PoCL compiles) and a
second (the user's kernel cache, warm as in every later Blender session), and its read is also timed with
the other copy method (``read_vdb(method="leaves")``).  A 4096^3 box with a few puffs shows
what the dense layout cannot hold at all, and the engine CT measures what the sparse index
lookups cost where there is little to skip (AUTO's layout rule).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: The project root (``addon/`` lives in it): the child processes import the core from here.
ROOT = Path(__file__).resolve().parents[1]


def puff_pieces(edge: int, target_voxels: float, seed: int, sigma: float = 15.5):
    """``(ijk, values)`` pieces of Gaussian puffs until about ``target_voxels`` are active.

    Each puff is a Gaussian of ``sigma`` voxels times a blocky noise (4^3 blocks in 0.7..1),
    cut below 0.01 so its edge is a clean inactive boundary, placed at random inside the box.
    """
    rng = np.random.default_rng(seed)
    r = int(3.1 * sigma)
    n = 2 * r + 1
    axis = np.arange(n, dtype=np.float32) - r
    shape = np.exp(-(axis[:, None, None] ** 2 + axis[None, :, None] ** 2 + axis[None, None, :] ** 2)
                   / np.float32(2 * sigma * sigma)).astype(np.float32)
    per_puff = int(np.count_nonzero(shape >= 0.01))
    for _ in range(max(1, round(target_voxels / per_puff))):
        noise = rng.uniform(0.7, 1.0, size=(n // 4 + 2,) * 3).astype(np.float32)
        noise = np.kron(noise, np.ones((4, 4, 4), np.float32))[:n, :n, :n]
        values = shape * noise
        values[values < 0.01] = 0
        yield tuple(int(v) for v in rng.integers(0, max(1, edge - n), size=3)), values


def generate(path: Path, edge: int, target_voxels: float, seed: int = 11) -> dict:
    """Write the puff grid to ``path``; what was written and how long it took."""
    from addon.core.volumes.vdb_io import write_fog_pieces

    t0 = time.perf_counter()
    info = write_fog_pieces(path, puff_pieces(edge, target_voxels, seed))
    return {**info, "edge": edge, "seconds": time.perf_counter() - t0, "file_bytes": os.path.getsize(path)}


def corner_pieces(edge: int, seed: int = 5):
    """Two puffs at opposite corners of the box and a few in between (the 4096^3 case)."""
    first = True
    for ijk, values in puff_pieces(edge, 5e6, seed, sigma=12.0):
        if first:
            yield (0, 0, 0), values
            yield (edge - values.shape[0],) * 3, values
            first = False
        else:
            yield ijk, values


def measure(path: str, layout: str, method: str, size: int, repeats: int, device: str | None) -> dict:
    """Run in a child process: read, first render, later renders and peak memory of one layout."""
    import resource

    from addon.core.look.first_look import preset_for
    from addon.core.opencl.devices import choose_device, import_pyopencl
    from addon.core.render.camera import Camera
    from addon.core.render.renderer import Renderer
    from addon.core.render.settings import RenderSettings
    from addon.core.volumes.vdb_io import openvdb_module, read_vdb

    # pyopencl first: once bpy is imported, a Blender user folder where Volray is installed puts its
    # bundled pyopencl (without PoCL beside it) ahead of this environment's on sys.path.
    import_pyopencl()
    openvdb_module()  # import bpy/OpenVDB before the clock: Blender has them loaded already
    baseline = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    t0 = time.perf_counter()
    volume = read_vdb(path, layout="dense" if layout == "dense" else "sparse", method=method)
    t_read = time.perf_counter()
    out = {"layout": layout, "method": method, "read_s": t_read - t0, "baseline_rss_bytes": baseline,
           "box_voxels": int(volume.voxel_count), "read_info": volume.info.get("read")}
    if layout == "read-only":
        from addon.core.volumes.vdb_io import value_iteration_rate

        out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        out["value_iterator"] = value_iteration_rate(path)
        return out
    renderer = Renderer(choose_device(device).device)
    t_renderer = time.perf_counter()
    settings = RenderSettings(width=size, height=size, step=0.5)
    tf, camera = preset_for(volume), Camera.orbit_volume(volume)
    first = renderer.render(volume, tf, camera, settings, "FAST")
    t_first = time.perf_counter()
    out.update(renderer_s=t_renderer - t_read, first_render_s=t_first - t_renderer, first_wall_s=t_first - t0,
               first_kernel_s=first.kernel_s, counters=first.counters, storage=first.storage,
               build_options=first.build_options, image_alpha_mean=float(first.image[..., 3].mean()))
    kernels, walls = [], []
    for _ in range(repeats):
        result = renderer.render(volume, tf, camera, settings, "FAST")
        kernels.append(result.kernel_s)
        walls.append(result.wall_s)
    auto = renderer.render(volume, tf, camera, settings, "AUTO")
    out.update(later_kernel_s=statistics.median(kernels), later_kernel_all_s=kernels,
               later_wall_s=statistics.median(walls), auto_kernel_s=auto.kernel_s, auto=auto.auto,
               auto_layout=auto.layout)
    if layout == "sparse":
        from addon.core.measure.evic_cl import evic_on_device

        t = time.perf_counter()
        ev = evic_on_device(volume, device)
        out["evic"] = {"value": float(ev.value), "seconds": time.perf_counter() - t, "backend": ev.options["backend"]}
        out["stored_bricks"] = volume.stored_bricks
        out["box_bricks"] = volume.box_bricks
        out["sparse_bytes"] = volume.nbytes
        np.save(Path(path).with_suffix(".sparse.npy"), first.image)
    else:
        np.save(Path(path).with_suffix(".dense.npy"), first.image)
    out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return out


def _child(path: Path, layout: str, method: str, size: int, repeats: int, device: str | None, log,
           env: dict | None = None) -> dict:
    """:func:`measure` in a fresh process, so its peak memory is its own."""
    cmd = [sys.executable, "-m", "bench.sparse_part", str(path), layout, method, str(size), str(repeats),
           device or ""]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False, env={**os.environ, **(env or {})})
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f"sparse child {layout}/{method} failed ({done.returncode}): {done.stderr[-2000:]}")
    result = json.loads(lines[-1])
    result["process_s"] = time.perf_counter() - t0
    log(f"  sparse: {layout} ({method}) read {result['read_s']:.2f} s, first FAST "
        f"{result.get('first_wall_s', float('nan')):.2f} s wall, later kernel "
        f"{result.get('later_kernel_s', float('nan')):.3f} s, peak {result['peak_rss_bytes'] / 2**30:.2f} GiB")
    return result


def layout_cost(volume, size: int, rounds: int, device: str | None) -> dict:
    """FAST dense against FAST sparse on one volume, alternating, median kernel seconds and their ratio."""
    from addon.core.look.first_look import preset_for
    from addon.core.render.camera import Camera
    from addon.core.render.pool import parallel_renderer
    from addon.core.render.settings import RenderSettings
    from addon.core.volumes.sparse import from_dense

    renderer = parallel_renderer(device)[0]
    bricks = from_dense(volume)
    settings = RenderSettings(width=size, height=size, step=0.5)
    tf, camera = preset_for(volume), Camera.orbit_volume(volume)
    times: dict[str, list[float]] = {"dense": [], "sparse": []}
    for _ in range(rounds + 1):
        for name, vol in (("dense", volume), ("sparse", bricks)):
            times[name].append(renderer.render(vol, tf, camera, settings, "FAST").kernel_s)
    dense, sparse = (statistics.median(times[k][1:]) for k in ("dense", "sparse"))  # the first round warms up
    return {"volume": volume.name, "shape": list(volume.data.shape), "occupancy": bricks.occupancy,
            "dense_kernel_s": dense, "sparse_kernel_s": sparse, "ratio": sparse / dense, "rounds": rounds}


def run(plan, out: Path, device: str | None, log) -> dict:
    """The whole part; files are generated in a temporary folder and removed."""
    from addon.core.render.pool import parallel_renderer

    from .volumes import load_real, make_sample

    with tempfile.TemporaryDirectory(prefix="volray-sparse-") as tmp:
        grid = Path(tmp) / "puffs.vdb"
        made = generate(grid, plan.sparse_edge, plan.sparse_voxels)
        log(f"  sparse: generated {made['active_voxels']} active voxels in {made['leaves']} leaves "
            f"({made['file_bytes'] / 2**20:.0f} MiB) in {made['seconds']:.1f} s")
        size, repeats = plan.sparse_size, plan.sparse_repeats
        # an empty kernel cache: PoCL compiles as on the very first start (later starts find the cache)
        cold = _child(grid, "sparse", "cells", size, repeats, device, log, env={"POCL_CACHE_DIR": tmp + "/pocl"})
        sparse = _child(grid, "sparse", "cells", size, repeats, device, log)
        leaves = _child(grid, "read-only", "leaves", size, repeats, device, log)
        dense = _child(grid, "dense", "cells", size, repeats, device, log)
        a, b = np.load(grid.with_suffix(".sparse.npy")), np.load(grid.with_suffix(".dense.npy"))
        image_diff = float(np.abs(a - b).max())
        far = Path(tmp) / "far.vdb"
        from addon.core.volumes.vdb_io import write_fog_pieces

        far_made = write_fog_pieces(far, corner_pieces(plan.sparse_far_edge))
        far_made["edge"] = plan.sparse_far_edge
        far_run = _child(far, "sparse", "cells", size, repeats, device, log)
    real = load_real("engine_ct")
    engine = real.volume if real else make_sample("engine_like", plan.sample_n).volume
    cost = layout_cost(engine, size, plan.sparse_rounds, device)
    log(f"  sparse: layout cost on {cost['volume']}: sparse/dense FAST kernel x{cost['ratio']:.2f}")
    return {"device": parallel_renderer(device)[1], "grid": made, "runs": {"sparse_first_start": cold, "sparse": sparse, "sparse_read_by_leaf": leaves,
                                   "dense": dense},
            "sparse_vs_dense_max_abs": image_diff, "far": {"grid": far_made, "run": far_run},
            "layout_cost": cost, "settings": {"size": size, "step": 0.5, "variant": "FAST", "repeats": repeats}}


if __name__ == "__main__":  # a child of _child(): python -m bench.sparse_part PATH LAYOUT METHOD SIZE R DEV
    path_arg, layout_arg, method_arg, size_arg, repeats_arg, device_arg = sys.argv[1:7]
    print(json.dumps(measure(path_arg, layout_arg, method_arg, int(size_arg), int(repeats_arg), device_arg or None),
                     default=str))
