"""One function per part of ``samples/bench.py``: run the measurement, return its JSON object.

Each takes the :class:`~.config.Plan`, the output folder and the device spec;
the orchestration adds ``host`` and ``plan`` and writes ``<part>.json``.
"""

from __future__ import annotations

from pathlib import Path

from addon.core.look.first_look import preset_for
from addon.core.render.camera import Camera
from addon.core.render.settings import CHOICES, RenderSettings

from .config import Plan
from .volumes import REAL, load_real, make_sample, table_volumes


def _log(text: str) -> None:
    print(text, flush=True)


def _volumes(names, plan: Plan) -> list:
    found, missing = table_volumes(list(names), plan.sample_n)
    for note in missing:
        _log(f"  {note}")
    return found


def _devices(device) -> dict:
    from addon.core.render.pool import parallel_renderer, sequential_renderer

    return {"parallel": parallel_renderer(device)[1], "sequential": sequential_renderer(device)[1]}


def table1(plan: Plan, out: Path, device) -> dict:
    from .tables import auto_paired, auto_vs_best, run_table1, shape

    vols = _volumes(plan.table_volumes, plan)
    settings = RenderSettings(width=plan.size, height=plan.size, step=plan.step)
    results = run_table1(vols, settings, {"real": plan.repeats_real, "sample": plan.repeats_sample},
                         device=device, log=_log)
    results["auto_vs_best"] = auto_vs_best(results)
    by_name = {bv.name: bv.volume for bv in vols}
    for entry in results["auto_vs_best"]:  # the target is judged on an interleaved, paired measurement
        entry["paired"] = auto_paired(by_name[entry["volume"]], settings, entry["best_variant"], device)
        _log(f"  table1: AUTO against {entry['best_variant']} on {entry['volume']}, paired: "
             f"x{entry['paired']['ratio']:.3f}")
    results["shape"] = shape(results)
    results["missing"] = [n for n in plan.table_volumes if n not in {v.name for v in vols}]
    return results


def single_worker(plan: Plan, out: Path, device) -> dict:
    """Run inside ``POCL_MAX_PTHREAD_COUNT=1`` (``samples/bench.py`` starts it): one thread, truly."""
    import os

    from addon.core.render.pool import parallel_renderer, sequential_renderer

    from .limit import sample_only
    from .tables import single_thread_rows

    vols = _volumes(plan.single_volumes, plan)
    settings = RenderSettings(width=plan.size, height=plan.size, step=plan.step)
    rows = single_thread_rows(vols, settings, repeats=1, device=device)
    limits = []
    par, seq = parallel_renderer(device)[0], sequential_renderer(device)[0]
    for bv in vols:
        cam = Camera.orbit_volume(bv.volume)
        for label, renderer, lanes in (("1 thread, 1 ray per work-item", seq, 1),
                                       ("1 thread, packets", par, max(plan.limit_lanes))):
            m = sample_only(renderer, bv.volume, cam, settings, plan.limit_repeats, lanes=lanes)
            limits.append({"volume": bv.name, "mode": label, **m})
    return {"pocl_max_pthread_count": os.environ.get("POCL_MAX_PTHREAD_COUNT"), "rows": rows, "limit": limits,
            "settings": settings.to_dict()}


def single(plan: Plan, out: Path, device) -> dict:  # pragma: no cover - run as a subprocess by bench.py
    raise RuntimeError("part 'single' runs in a subprocess (samples/bench.py)")


def sweep(plan: Plan, out: Path, device) -> dict:
    from addon.core.render.pool import parallel_renderer
    from addon.core.volumes.phantoms import marschner_lobb

    from .sweep import sweep_volume

    renderer = parallel_renderer(device)[0]
    results = []
    for name in plan.sweep_volumes:
        if name == "marschner_lobb":
            vol = marschner_lobb(plan.marschner_n)
        elif name in REAL:
            bv = load_real(name)
            if bv is None:
                _log(f"  sweep: {name} missing, skipped")
                continue
            vol = bv.volume
        else:
            vol = make_sample(name, plan.sample_n).volume
        results.append(sweep_volume(renderer, vol, plan.sweep_size, plan.sweep_repeats, steps=plan.sweep_steps,
                                    thresholds=plan.sweep_thresholds, log=_log))
    return {"device": parallel_renderer(device)[1], "volumes": results}


def scaling(plan: Plan, out: Path, device) -> dict:
    from addon.core.render.pool import parallel_renderer

    from . import scaling as sc

    renderer = parallel_renderer(device)[0]
    base = load_real("engine_ct") if not plan.quick else None
    vol = base.volume if base else make_sample("engine_like", plan.sample_n).volume
    r = plan.scaling_repeats
    return {"device": parallel_renderer(device)[1],
            "volume_size": sc.volume_size(renderer, plan.volume_sizes, plan.volume_image, repeats=r, log=_log),
            "image_size": sc.image_size(renderer, vol, plan.image_sizes, max_size=plan.image_caps, repeats=r,
                                        log=_log),
            "occupancy": sc.occupancy(renderer, vol, image=plan.occupancy_image, variants=("ESS", "FAST"), repeats=r,
                                      log=_log)}


def limit(plan: Plan, out: Path, device) -> dict:
    from addon.core.render.pool import parallel_renderer, sequential_renderer

    from .limit import fractions, sample_only, stage_ladder

    par, par_info = parallel_renderer(device)
    seq, seq_info = sequential_renderer(device)
    settings = RenderSettings(width=plan.size, height=plan.size, step=plan.step)
    vols = _volumes([n for n in plan.table_volumes], plan)
    per_volume = []
    for bv in vols:
        cam = Camera.orbit_volume(bv.volume)
        modes = [sample_only(par, bv.volume, cam, settings, plan.limit_repeats, lanes=n) for n in plan.limit_lanes]
        best = max(modes, key=lambda m: m["samples_per_s"] or 0)
        sequential = sample_only(seq, bv.volume, cam, settings, plan.limit_repeats) if seq else None
        # the variants render in the ladder's rounds, so each fraction divides times of the same minutes; the
        # ladder runs the variants' lanes (a mode of other lanes can win the bare read within the noise, and
        # its shading rungs would then not be the variants' work)
        ladder = stage_ladder(par, bv.volume, preset_for(bv.volume), cam, settings, par.lanes,
                              rounds=plan.limit_repeats, variants=tuple(CHOICES))
        ladder.pop("image")
        ladder["cell_gradient"].pop("image")
        limit_per_s = ladder["samples"] / ladder["limit_s"]  # the fastest bare read of any packet shape
        runs = [{"volume": bv.name, "variant": name, **row} for name, row in ladder["renders"].items()]
        per_volume.append({"volume": bv.name, "modes": modes, "best": best, "sequential": sequential,
                           "speedup": (sequential["kernel_s"] / best["kernel_s"]) if sequential else None,
                           "ladder": ladder, "limit_per_s": limit_per_s,
                           "fractions": fractions(runs, limit_per_s, ladder["costs_ns"])})
        costs = ", ".join(f"{k} {v:.1f}" for k, v in (ladder["costs_ns"] or {}).items())
        _log(f"  limit: {bv.name} {limit_per_s / 1e6:.1f} M samples/s (the fastest bare read); ns per sample: {costs}")
    return {"devices": {"parallel": par_info, "sequential": seq_info}, "volumes": per_volume,
            "evic": [_evic_rate(par, bv.volume, plan.limit_repeats) for bv in vols], "settings": settings.to_dict()}


def _evic_rate(renderer, volume, repeats: int) -> dict:
    """Bytes of voxels per second of the OpenCL EVIC (as benchmark() runs it), median after one warm-up."""
    import statistics
    import time

    from addon.core.measure.evic_cl import evic_opencl

    evic_opencl(volume, device=renderer.device, context=renderer.context)  # builds the kernels
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = evic_opencl(volume, device=renderer.device, context=renderer.context)
        times.append(time.perf_counter() - t0)
    seconds = statistics.median(times)
    nbytes = int(volume.data.nbytes)
    return {"volume": volume.name, "bytes": nbytes, "dtype": str(volume.data.dtype), "voxels": int(volume.data.size),
            "seconds": seconds, "gb_per_s": nbytes / seconds / 1e9, "evic": float(result.value),
            "options": result.options}


def leaveout(plan: Plan, out: Path, device) -> dict:
    from addon.core.render.pool import parallel_renderer

    from . import leaveout as lo

    renderer, info = parallel_renderer(device)
    names = [n for n in plan.table_volumes if n in REAL] or list(plan.table_volumes[:1])
    settings = RenderSettings(width=plan.size, height=plan.size, step=plan.step)
    rows = {"switches": [], "reuse": [], "tf_change": []}
    for bv in _volumes(names, plan):
        rows["switches"].append(lo.switches(renderer.device, bv.volume, settings, plan.leaveout_variants,
                                            plan.leaveout_repeats))
        rows["reuse"].append(lo.reuse(renderer.device, bv.volume, settings))
        rows["tf_change"].append(lo.tf_change(renderer.device, bv.volume, settings, repeats=plan.leaveout_repeats))
        _log(f"  leaveout: {bv.name} done")
    return {"device": info, **rows}


def delay(plan: Plan, out: Path, device) -> dict:
    from .delay import delay as measure

    return measure(plan, out, device)


def drivers(plan: Plan, out: Path, device) -> dict:
    from .drivers import drivers as measure

    return measure(plan, out, device)


def import_(plan: Plan, out: Path, device) -> dict:
    from addon.core.volumes.phantoms import engine_like

    from .peers_cycles import import_timing

    return import_timing(engine_like(plan.import_n), plan.import_repeats)


def cycles(plan: Plan, out: Path, device) -> dict:
    from .peers_cycles import render_cycles

    rows = []
    for bv in _volumes(plan.cycles_volumes, plan):
        source = bv.source
        if bv.kind == "sample":  # the operator imports files: save the generated sample first
            import numpy as np

            from .peers_cycles import scratch

            source = str(scratch("volray-bench-") / f"{bv.name}.npy")
            np.save(source, bv.volume.data)
        png = str(out / f"cycles_{bv.name}.png") if not plan.quick else None
        rows.append(render_cycles(source, bv.volume, preset_for(bv.volume), Camera.orbit_volume(bv.volume),
                                  plan.cycles_size, plan.cycles_size, plan.cycles_samples, plan.cycles_repeats, png))
        _log(f"  cycles: {bv.name} {rows[-1]['render_s']:.1f} s")
    return {"renders": rows}


def sparse(plan: Plan, out: Path, device) -> dict:
    from .sparse_part import run

    return run(plan, out, device, _log)


def engine(plan: Plan, out: Path, device) -> dict:
    from .engine_part import run

    return run(plan, out, device, _log)


def vtk(plan: Plan, out: Path, device) -> dict:
    """VTK and Volray alternated in this process (:func:`.compare.compare_volumes`, the code of ``make compare``)."""
    from .compare import compare_volumes

    settings = RenderSettings(width=plan.size, height=plan.size, step=plan.step)
    found = _volumes(plan.table_volumes, plan)
    result = compare_volumes([(bv.name, bv.volume) for bv in found], settings, rounds=plan.vtk_repeats,
                             out=None if plan.quick else out, device=device, log=_log)
    result["sources"] = {bv.name: bv.source for bv in found}
    return result
