"""Part ``drivers``: every variant on every CPU OpenCL driver found, at 1, 8 and 16 rays per work-item.

Two CPU drivers install from PyPI: PoCL (``pocl-binary-distribution``) and Intel's CPU runtime
(``requirements-intel.txt``, made visible by :mod:`addon.core.opencl.intel_cpu`).  Their compilers
differ: Intel's vectorises one ray per work-item across work-items, PoCL needs the 8-ray packets of
``kernels/lanes.h`` to fill the vector lanes (8 floats: one AVX register; 16: one AVX-512
register).  This part renders BVR ... AUTO on the real CTs at each driver and lane count (compact
storage, the gradient records each driver's committed choice gives), the drivers alternating within
each round so that a load change on the shared machine hits both, and
keeps the median of the kernel times.  A lane count of :data:`PROBED_LANES` is first rendered in a
child process (:mod:`.lanes_probe`), and a driver that does not survive it is measured without it,
with the reason in the notes and in ``probes``; PoCL, which once crashed at 16, is not measured
there at all (:data:`UNMEASURED_LANES`).

:func:`choose` turns the table into the defaults the core follows (``cpu_drivers.json`` beside
``addon/core/opencl/devices.py``): per driver the lanes with the lowest geometric mean of kernel
times, and the drivers ordered by that mean; the standing defaults (PoCL, 8 lanes) stay unless
beaten by :data:`MARGIN` (another lane count: :data:`LANES_MARGIN`).  Each lane count renders at
its squarest packet (:func:`square_rows`: 4 x 2 at 8, 4 x 4 at 16).  The geometric mean weighs
every (volume, variant) alike, so BVR's seconds do not drown FAST's tenths.

Then, per driver at its chosen lanes, every variant renders each volume with packets of one, two
and four rows of pixels (8 x 1, 4 x 2, 2 x 4 at 8 lanes; 16 x 1, 8 x 2, 4 x 4 at 16), rotating
render by render;
:func:`choose_packet` keeps the shape with the lowest geometric mean of kernel times where it beats
one row by :data:`PACKET_MARGIN`, and the renderer follows it
(:func:`addon.core.opencl.devices.preferred_packet`).  Every shape casts the same rays, so the
images must be identical; the rows record the largest difference, and each render's lane use (the
share of the packets' lane trips that did work).

Last, per driver at its chosen lanes and packet shape (how the packets walk the volume decides which
storage reads faster), FAST and AUTO render each volume with compact integer storage and with
float32 values (their gradient volume ``float4``), alternating; :func:`choose_storage` keeps float32
for a driver and a compact gradient type (packed ``uint``, ``short4``) only where it was faster by
:data:`STORAGE_MARGIN` on every such volume, and the renderer follows that rule
(:func:`addon.core.opencl.devices.preferred_storage`).  Before that, on the volumes whose
gradient records can also hold their values (8- and 16-bit values), FAST and AUTO render with
separate and with fused records, alternating; :func:`choose_records` keeps fused records per
separate records' type (``uint``, ``short4``) where they were faster by :data:`RECORDS_MARGIN`
(:func:`addon.core.opencl.devices.preferred_records`), and the storage comparison's compact side
uses them, so float32 must beat the fastest compact form.

On a CPU that ``cpu_drivers.json`` already has an entry for, each of these choices stands against
that entry's instead of the fixed standing defaults (:func:`committed_choice`): a run changes a
committed choice only where it measures another one faster by that choice's margin, so the
defaults do not flip with the noise of each run.

Standalone: ``python -m bench.drivers [--quick] [--out DIR] [--save-choice]`` from the project root.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

from addon.core.look.first_look import preset_for
from addon.core.render.camera import Camera
from addon.core.render.settings import CHOICES, RenderSettings

from .config import Plan
from .machine import header
from .volumes import table_volumes

#: Rays per work-item measured: the GPU-style build and the CPU packets (AVX, AVX-512).
LANES: tuple[int, ...] = (1, 8, 16)

#: Lane counts rendered in a child process before they are measured (see :func:`probe_lanes`).
PROBED_LANES: tuple[int, ...] = (16,)

#: Lane counts not measured on a driver, so never chosen for it.  PoCL 3.0 crashed the process at 16
#: lanes on an AMD EPYC (AVX2), and on the Intel Xeon (AVX-512) ran FAST x0.70 as fast at 16 as at 8
#: (paired renders, 15 rounds, the abdomen-like sample), yet a drivers run there with three repeats
#: chose 16 for it on noise.  ``cpu_drivers.json`` is shared by every machine that installs the
#: project, so a 16 chosen on one would crash PoCL on the others.
UNMEASURED_LANES: dict[str, tuple[int, ...]] = {"Portable Computing Language": (16,)}

#: Seconds a probe may take (it builds every variant twice, dense and sparse) before it counts as failed.
PROBE_TIMEOUT_S = 900

#: The volumes of the full run (the thesis's Engine Block and Abdomen).
VOLUMES: tuple[str, ...] = ("engine_ct", "abdomen_ct")

#: The volume whose FAST times the lanes reason quotes.
QUOTED_VOLUME = "engine_ct"

#: How much faster another choice must be to replace the standing one (PoCL, 8 lanes on CPUs): the
#: kernel times of one case moved by more than this between rounds on the shared 2-core machine,
#: so a smaller lead is not a measured difference.
MARGIN = 1.10

#: How much faster float32 storage must be to replace compact storage for a gradient type: as for
#: the drivers.  Two runs of this part on the AMD EPYC, each alternating the storages render by
#: render, put float32 / compact for the abdomen CT (short4) on Intel at x1.06 and x0.96, and on
#: PoCL at x0.98 and x1.06; the engine CT (packed uint) came out x0.71 to x0.75 both times.
STORAGE_MARGIN = 1.10

#: The variants the storage is chosen for (the defaults that users render with).
STORAGE_VARIANTS: tuple[str, ...] = ("FAST", "AUTO")

#: How much faster fused gradient records (``short4`` records that also hold the values) must be to
#: replace separate ones.  Smaller than :data:`STORAGE_MARGIN`: fusing changes no pixel, and memory only
#: on 8-bit volumes (8 bytes a voxel instead of 5, and never past the device's share), so a wrong pick
#: costs only time.  Two alternating runs on the AMD EPYC (abdomen CT, FAST / AUTO)
#: put fused over separate at x1.09 / x1.11 and x1.11 / x1.10 on Intel's driver, and at x0.96 / x1.07
#: and x0.94 / x0.97 on PoCL.
RECORDS_MARGIN = 1.05

#: Rows of pixels per packet measured at a driver's lanes (those that divide them).
PACKET_ROWS: tuple[int, ...] = (1, 2, 4)

#: How much faster (geometric mean over every variant and volume) a packet shape must be to replace
#: one row.  Smaller than :data:`MARGIN`: the shape changes no pixel, so a wrong pick costs only
#: time, and a mean over 16 cases moves less than one case does.  Two alternating runs of 35 cases
#: each on the AMD EPYC (PoCL) put 4 x 2 at x1.025 and x1.046 over 8 x 1, and 2 x 4 at x1.041 and x1.052.
PACKET_MARGIN = 1.02

#: How much faster (geometric mean of FAST and AUTO over the volumes) another lane count must be to
#: replace the standing 8.  Smaller than :data:`MARGIN`, like :data:`PACKET_MARGIN`: every lane count
#: casts the same rays (the tests compare images and counters), so a wrong pick costs only time, and
#: a mean over four cases moves less than one case does.  Alternating runs of FAST and AUTO on the
#: Intel Xeon (Intel's driver, 16 lanes at 4 x 4 against 8 at 2 x 4, 512^2) put 16 at x1.03 (engine
#: CT), x1.12 to x1.13 (abdomen CT) and x1.14 to x1.17 (the abdomen-like sample).
LANES_MARGIN = 1.05

#: The variants the defaults are chosen for: what the panel, the CLI and the render engine's users run.
CHOSEN_FOR: tuple[str, ...] = ("FAST", "AUTO")

#: Lane counts measured on the variants of :data:`CHOSEN_FOR` only, not on every variant: no CPU driver has
#: chosen one ray per work-item (on the Intel Xeon, FAST and AUTO ran x1.86 slower at 1 lane than at 16 on
#: Intel's driver, x2.39 than at 8 on PoCL), and its renders of the other six variants took about 170 s of
#: the part's 729, which put ``make bench`` over its time budget.  :func:`choose` compares FAST and AUTO
#: only, so the choice is the same.
CHOSEN_ONLY_LANES: tuple[int, ...] = (1,)

#: The standing defaults, kept unless a measurement beats them by :data:`MARGIN` (lanes: :data:`LANES_MARGIN`),
#: on a CPU that ``cpu_drivers.json`` has no entry for; on one it has, that entry's choices stand instead
#: (:func:`committed_choice`).
STANDING_DRIVER = "Portable Computing Language"
STANDING_LANES = 8
STANDING_STORAGE = "compact"
STANDING_RECORDS = "separate"
STANDING_PACKET_ROWS = 1


def committed_choice(found, path: Path | None = None) -> dict:
    """The choice ``cpu_drivers.json`` holds for the CPU of the devices ``found``, as each choice's standing.

    A measurement replaces a standing choice only where it beats it by that choice's margin, so a
    committed choice stays until a run measures something clearly faster, instead of flipping with
    every run's noise: three runs within six hours on the AMD EPYC put PoCL's 4 x 2 and 2 x 4 packets
    within x1.03 of each other, in both orders, and Intel's fused records for 8-bit volumes at x1.26,
    x1.10 and x1.03 over separate ones.  Without an entry for this CPU (another CPU's entry is not
    this machine's measurement) the fixed standing defaults above stand.

    Returns
    -------
    dict
        ``{}``, or ``cpu``, ``date``, ``order`` and ``drivers`` (platform -> its committed lanes, storage,
        records and packet choices) of the entry.  ``found``: (platform, device) pairs; ``path``: the
        choice file (default the core's, read afresh).
    """
    from addon.core.opencl.devices import MEASURED_PATH, measured_cpu_drivers

    if not found:
        return {}
    entry = measured_cpu_drivers(Path(path or MEASURED_PATH), device=found[0][1])
    if not entry.get("matched"):
        return {}
    return {"cpu": entry.get("cpu"), "date": entry.get("date"), "order": list(entry.get("order") or []),
            "drivers": {p: d for p, d in entry["drivers"].items() if isinstance(d, dict)}}


def _standing(committed: dict | None, platform: str, field: str, kind: str | None, default, allowed):
    """The standing value of one choice (``field`` of ``platform``, per gradient ``kind`` where given) and
    where it comes from: the committed entry's where it holds an ``allowed`` value, else ``default``."""
    got = ((committed or {}).get("drivers") or {}).get(platform, {}).get(field)
    if kind is not None:
        got = got.get(kind) if isinstance(got, dict) else None
    if got in allowed:
        return got, "committed"
    return default, "standing"


def _log(text: str) -> None:
    print(text, flush=True)


def cpu_devices() -> list[tuple[str, object]]:
    """``(platform name, device)`` of the first CPU device of each OpenCL platform."""
    from addon.core.opencl.devices import import_pyopencl

    cl = import_pyopencl()
    try:
        platforms = cl.get_platforms()
    except cl.Error:
        return []
    found = []
    for platform in platforms:
        try:
            cpus = platform.get_devices(device_type=cl.device_type.CPU)
        except cl.Error:  # a platform without CPU devices raises DEVICE_NOT_FOUND
            continue
        if cpus:
            found.append((platform.name.strip(), cpus[0]))
    return found


def square_rows(lanes: int) -> int:
    """Rows of the squarest packet of ``lanes`` pixels, no taller than wide (8: 4 x 2, 16: 4 x 4)."""
    rows = 1
    while lanes % (rows * 2) == 0 and (rows * 2) ** 2 <= lanes:
        rows *= 2
    return rows


def probe_lanes(platform: str, lanes: int, run=subprocess.run) -> str | None:
    """Render every variant at ``lanes`` on ``platform`` in a child process (:mod:`.lanes_probe`).

    Parameters
    ----------
    platform : str
        The OpenCL platform's name, as :func:`cpu_devices` lists it.
    lanes : int
        Rays per work-item.
    run : callable
        :func:`subprocess.run` (tests pass a stand-in).

    Returns
    -------
    str or None
        ``None`` when the child rendered everything; else why not (its exit status or signal and
        its last line on stderr), for the notes.
    """
    root = Path(__file__).resolve().parents[1]
    try:
        done = run([sys.executable, "-m", "bench.lanes_probe", platform, str(lanes)], cwd=root,
                   capture_output=True, text=True, timeout=PROBE_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        return f"the probe did not finish in {PROBE_TIMEOUT_S} s"
    if done.returncode == 0:
        return None
    last = (done.stderr or "").strip().splitlines()[-1:] or ["no message"]
    how = f"killed by signal {-done.returncode}" if done.returncode < 0 else f"exit status {done.returncode}"
    return f"the probe ({sys.executable} -m bench.lanes_probe) was {how}: {last[0]}"


def drivers(plan: Plan, out: Path, device) -> dict:
    """Kernel medians of every variant on every CPU driver at each of :data:`LANES`.

    Parameters
    ----------
    plan : Plan
        ``size``, ``step`` and ``repeats_real`` (median of that many runs); ``quick`` renders the
        generated engine-like sample once instead of the real CTs.
    out : Path
        Unused (the orchestration writes ``drivers.json``); kept for the parts' signature.
    device : str or None
        Ignored: this part measures every CPU device found, and says so in its notes.

    Returns
    -------
    dict
        ``devices`` (what each driver is), ``rows`` (one per volume, variant, driver and lanes:
        ``kernel_s`` median, ``times``, ``max_abs_diff`` against the first driver's image),
        ``choice`` (:func:`choose`), ``settings``, ``notes``.
    """
    from addon.core.errors import VolrayError
    from addon.core.opencl import intel_cpu
    from addon.core.opencl.devices import describe
    from addon.core.render.renderer import Renderer

    found = cpu_devices()
    notes = [f"Intel CPU runtime: {intel_cpu.STATUS.how}"]
    if device:
        notes.append(f"device {device!r} ignored: this part measures every CPU OpenCL device found")
    names = ("engine_like",) if plan.quick else VOLUMES
    vols, missing = table_volumes(list(names), plan.sample_n)
    notes += missing
    repeats = 1 if plan.quick else plan.repeats_real
    settings = RenderSettings(width=plan.size, height=plan.size, step=plan.step)
    platforms = [name for name, _ in found]
    # (driver, lanes) measured below: every lane count but a driver's unmeasured ones and the probes it failed
    runs = {(name, lanes) for name in platforms for lanes in LANES if lanes not in UNMEASURED_LANES.get(name, ())}
    probes: dict[str, dict[str, str]] = {}
    for name in platforms:
        for lanes in UNMEASURED_LANES.get(name, ()):
            notes.append(f"{name}: {lanes} lanes not measured (bench.drivers.UNMEASURED_LANES: it crashed there once, "
                         "and the choice file is shared by every machine)")
        for lanes in PROBED_LANES:
            if (name, lanes) not in runs:
                probes.setdefault(name, {})[str(lanes)] = "not measured on this driver"
                continue
            why = probe_lanes(name, lanes)
            probes.setdefault(name, {})[str(lanes)] = why or "rendered every variant"
            if why:
                runs.discard((name, lanes))
                notes.append(f"{name}: {lanes} lanes left out: {why}")
                _log(f"  drivers: {name} at {lanes} lanes left out: {why}")
    # Compact storage as asked, so the drivers are compared on one storage whatever the rules say, and
    # the gradient records the driver renders with (the committed choice, fused or separate per type):
    # lanes are measured on the work users render.  A first run with separate records everywhere put
    # Intel's 16 lanes at x0.85 on the engine CT's FAST, where its fused records (the default there)
    # measured x1.03.  Every lane count renders at its squarest packet (square_rows), not at the shape a
    # committed measurement chose for one of them: the shape is measured next, at the lanes chosen here.
    renderers = {(name, lanes): Renderer(dev, lanes=lanes, compact_storage=True, packet_rows=square_rows(lanes))
                 for name, dev in found for lanes in LANES if (name, lanes) in runs}
    rows = []
    for bv in vols:
        tf, cam = preset_for(bv.volume), Camera.orbit_volume(bv.volume)
        for variant in CHOICES:
            for lanes in LANES:
                keys = [(name, lanes) for name in platforms if (name, lanes) in runs]
                if not keys or (lanes in CHOSEN_ONLY_LANES and variant not in CHOSEN_FOR):
                    continue
                images, errors, results = {}, {}, {}
                for key in keys:  # warm-up: builds the program, uploads the volume and the tables
                    try:
                        results[key] = renderers[key].render(bv.volume, tf, cam, settings, variant)
                        images[key] = results[key].image
                    except VolrayError as exc:  # a kernel that does not build or run on one driver: recorded
                        errors[key] = str(exc)
                        _log(f"  drivers: {bv.name} {variant} {lanes} lanes on {key[0]} failed: {exc}")
                times: dict[tuple, list[float]] = {key: [] for key in images}
                for r in range(repeats):
                    for key in (keys if r % 2 == 0 else keys[::-1]):  # alternate who goes first
                        if key in images:
                            times[key].append(renderers[key].render(bv.volume, tf, cam, settings, variant).kernel_s)
                first = next((images[k] for k in keys if k in images), None)
                for key in keys:
                    row = {"volume": bv.name, "variant": variant, "platform": key[0], "lanes": lanes}
                    if key in errors:
                        rows.append({**row, "kernel_s": None, "error": errors[key]})
                        continue
                    res = results[key]
                    rows.append({**row, "kernel_s": statistics.median(times[key]), "times": times[key],
                                 "max_abs_diff": float(abs(images[key] - first).max()),
                                 "compared_with": next(k[0] for k in keys if k in images),
                                 "samples_taken": res.counters["samples_taken"], "layout": res.layout,
                                 "storage": res.storage["type"],
                                 "fused": bool((res.storage.get("gradient") or {}).get("fused")),
                                 "auto_variant": (res.auto or {}).get("variant") if variant == "AUTO" else None})
                _log(f"  drivers: {bv.name} {variant:4} {lanes} lane(s): " + ", ".join(
                    f"{k[0]} {statistics.median(times[k]):.4f} s" for k in keys if k in times))
    for renderer in renderers.values():
        renderer.release()
    # each choice stands against this CPU's committed one: it changes where a measurement clearly beats it
    committed = {} if plan.quick else committed_choice(found)
    partial = {"rows": rows, "committed": committed}
    lanes_for = {p: d["lanes"] for p, d in choose(partial)["drivers"].items()}
    # the packet shape before the storage: which storage reads faster depends on how the packets walk it
    packet_rows = _packet_shape_rows(found, lanes_for, vols, settings, max(repeats, 5) if not plan.quick else 1)
    rows_for = {p: e["packet_rows"] for p, e in choose_packet(packet_rows, committed).items()
                if e["packet_lanes"] == lanes_for.get(p)}
    # fused records before the storage: float32 must beat the fastest compact form to replace it
    records_rows = _records_rows(found, lanes_for, rows_for, vols, settings, max(repeats, 5) if not plan.quick else 1)
    fused_for = {p: frozenset(kind for kind, c in e["records"].items() if c == "fused")
                 for p, e in choose_records(records_rows, committed).items()}
    storage_rows = _storage_rows(found, lanes_for, rows_for, fused_for, vols, settings,
                                 max(repeats, 5) if not plan.quick else 1)
    results = {"devices": {name: describe(dev) for name, dev in found}, "lanes": list(LANES),
               "volumes": [bv.name for bv in vols], "variants": list(CHOICES), "rows": rows,
               "settings": {**settings.to_dict(), "repeats": repeats, "camera": "Camera.orbit_volume",
                            "transfer_function": "preset_for",
                            "timing": "median kernel time from OpenCL profiling events, after one warm-up render; "
                                      "the drivers alternate which goes first in each round"},
               "intel_runtime": intel_cpu.STATUS.to_dict(), "probes": probes, "notes": notes}
    results["storage_rows"] = storage_rows
    results["records_rows"] = records_rows
    results["packet_rows"] = packet_rows
    results["committed"] = committed
    if committed:
        notes.append(f"each choice stands against the committed one of {committed['cpu']} ({committed['date']}, "
                     "cpu_drivers.json) and changes only where a measurement beats it by its margin")
    results["choice"] = choose(results)
    return results


def _storage_rows(found, lanes_for: dict, rows_for: dict, fused_for: dict, vols, settings: RenderSettings,
                  repeats: int) -> list[dict]:
    """FAST and AUTO with compact and with float32 storage, per driver at its lanes and packet shape (compact with
    the records ``fused_for`` chose: platform -> the gradient types it fuses), alternating render by render."""
    from addon.core.errors import VolrayError
    from addon.core.render.renderer import Renderer

    rows = []
    for name, dev in found:
        if name not in lanes_for:
            continue
        pair = {compact: Renderer(dev, lanes=lanes_for[name], compact_storage=compact, packet_rows=rows_for.get(name, 1),
                                  fused_records=fused_for.get(name, frozenset()))
                for compact in (True, False)}
        try:
            for bv in vols:
                tf, cam = preset_for(bv.volume), Camera.orbit_volume(bv.volume)
                for variant in STORAGE_VARIANTS:
                    try:
                        first = {c: r.render(bv.volume, tf, cam, settings, variant) for c, r in pair.items()}
                        times: dict[bool, list[float]] = {True: [], False: []}
                        for k in range(repeats):
                            for c in ((True, False) if k % 2 == 0 else (False, True)):
                                times[c].append(pair[c].render(bv.volume, tf, cam, settings, variant).kernel_s)
                    except VolrayError as exc:
                        _log(f"  drivers: storage {bv.name} {variant} on {name} failed: {exc}")
                        continue
                    gradient = first[True].storage.get("gradient") or {}
                    row = {"volume": bv.name, "variant": variant, "platform": name, "lanes": lanes_for[name],
                           "packet_rows": rows_for.get(name, 1), "compact_type": first[True].storage["type"],
                           "gradient_type": gradient.get("separate_type"),
                           "compact_fused": bool(gradient.get("fused")),
                           "compact_s": statistics.median(times[True]), "float_s": statistics.median(times[False]),
                           "compact_times": times[True], "float_times": times[False],
                           "max_abs_diff": float(abs(first[True].image - first[False].image).max())}
                    rows.append(row)
                    _log(f"  drivers: storage {bv.name} {variant:4} on {_short(name)}: compact "
                         f"{_compact_text(row)} {row['compact_s']:.4f} s, float32 "
                         f"{row['float_s']:.4f} s")
        finally:
            for r in pair.values():
                r.release()
    return rows


def _records_rows(found, lanes_for: dict, rows_for: dict, vols, settings: RenderSettings, repeats: int) -> list[dict]:
    """FAST and AUTO with separate and with fused gradient records, per driver at its lanes and packet shape, on
    the volumes whose records can fuse (8- and 16-bit values), alternating render by render.  Each row is
    filed under its separate records' type (``uint`` for 8-bit values, ``short4`` for 16-bit ones): the
    choice is made per type, since fusing widens the 8-bit volumes' records and not the others'."""
    from addon.core.errors import VolrayError
    from addon.core.render.renderer import Renderer

    rows = []
    for name, dev in found:
        if name not in lanes_for:
            continue
        pair = {fused: Renderer(dev, lanes=lanes_for[name], compact_storage=True, packet_rows=rows_for.get(name, 1),
                                fused_records=fused) for fused in (False, True)}
        try:
            for bv in vols:
                tf, cam = preset_for(bv.volume), Camera.orbit_volume(bv.volume)
                for variant in STORAGE_VARIANTS:
                    try:
                        first = {f: r.render(bv.volume, tf, cam, settings, variant) for f, r in pair.items()}
                        if not (first[True].storage.get("gradient") or {}).get("fused"):
                            break  # these records do not fuse: nothing to choose for this volume
                        times: dict[bool, list[float]] = {False: [], True: []}
                        for k in range(repeats):
                            for f in ((False, True) if k % 2 == 0 else (True, False)):
                                times[f].append(pair[f].render(bv.volume, tf, cam, settings, variant).kernel_s)
                    except VolrayError as exc:
                        _log(f"  drivers: records {bv.name} {variant} on {name} failed: {exc}")
                        continue
                    row = {"volume": bv.name, "variant": variant, "platform": name, "lanes": lanes_for[name],
                           "packet_rows": rows_for.get(name, 1), "values": first[True].storage["type"],
                           "gradient_type": first[True].storage["gradient"]["separate_type"],
                           "separate_s": statistics.median(times[False]), "fused_s": statistics.median(times[True]),
                           "separate_times": times[False], "fused_times": times[True],
                           "max_abs_diff": float(abs(first[True].image - first[False].image).max())}
                    rows.append(row)
                    _log(f"  drivers: records {bv.name} {variant:4} on {_short(name)}: separate "
                         f"{row['separate_s']:.4f} s, fused {row['fused_s']:.4f} s")
        finally:
            for r in pair.values():
                r.release()
    return rows


def _packet_shape_rows(found, lanes_for: dict, vols, settings: RenderSettings, repeats: int) -> list[dict]:
    """Every variant at each packet shape of :data:`PACKET_ROWS`, per driver at its lanes, the shapes
    alternating (rotated) render by render."""
    from addon.core.errors import VolrayError
    from addon.core.render.renderer import Renderer

    rows = []
    for name, dev in found:
        lanes = lanes_for.get(name, 1)
        shapes = [r for r in PACKET_ROWS if lanes > 1 and lanes % r == 0]
        if len(shapes) < 2:
            continue
        renderers = {r: Renderer(dev, lanes=lanes, compact_storage=True, packet_rows=r, fused_records=False)
                     for r in shapes}
        try:
            for bv in vols:
                tf, cam = preset_for(bv.volume), Camera.orbit_volume(bv.volume)
                for variant in CHOICES:
                    try:
                        first = {r: renderers[r].render(bv.volume, tf, cam, settings, variant) for r in shapes}
                        times: dict[int, list[float]] = {r: [] for r in shapes}
                        for k in range(repeats):
                            for r in shapes[k % len(shapes):] + shapes[:k % len(shapes)]:
                                times[r].append(renderers[r].render(bv.volume, tf, cam, settings, variant).kernel_s)
                    except VolrayError as exc:
                        _log(f"  drivers: packets {bv.name} {variant} on {name} failed: {exc}")
                        continue
                    base = first[shapes[0]].image
                    for r in shapes:
                        rows.append({"volume": bv.name, "variant": variant, "platform": name, "lanes": lanes,
                                     "packet_rows": r, "kernel_s": statistics.median(times[r]), "times": times[r],
                                     "lane_use": first[r].counters.get("lane_use"),
                                     "max_abs_diff": float(abs(first[r].image - base).max())})
                    _log(f"  drivers: packets {bv.name} {variant:5} on {_short(name)}: " + ", ".join(
                        f"{lanes // r}x{r} {statistics.median(times[r]):.4f} s" for r in shapes))
        finally:
            for renderer in renderers.values():
                renderer.release()
    return rows


def choose_packet(packet_rows: list[dict], committed: dict | None = None) -> dict:
    """Per driver: the packet rows with the lowest geometric mean of kernel times over the cases that
    every shape rendered, where it beats the standing shape by :data:`PACKET_MARGIN`; else the standing
    shape: the committed one (``committed``: :func:`committed_choice`) where it was chosen at the lanes
    measured and was rendered here, else one row.

    Returns
    -------
    dict
        platform -> ``{"packet_rows", "packet_lanes", "packet_s": {rows: s}, "packet_lane_use": {rows:
        geometric mean of the renders' lane use}, "packet_cases", "packet_standing": rows,
        "packet_standing_from": "committed" or "standing"}``.
    """
    groups: dict[str, dict[tuple, dict[int, dict]]] = {}
    for r in packet_rows:
        if r.get("kernel_s"):
            groups.setdefault(r["platform"], {}).setdefault((r["volume"], r["variant"]), {})[r["packet_rows"]] = r
    out: dict[str, dict] = {}
    for platform, by_case in sorted(groups.items()):
        shapes = sorted({n for got in by_case.values() for n in got})
        cases = [c for c, got in by_case.items() if all(n in got for n in shapes)]
        if not cases or 1 not in shapes:
            continue
        geo = {n: _geomean([by_case[c][n]["kernel_s"] for c in cases]) for n in shapes}
        use = {n: _geomean(u) for n in shapes
               if (u := [by_case[c][n]["lane_use"] for c in cases if by_case[c][n].get("lane_use")])}
        lanes = by_case[cases[0]][1]["lanes"]
        at_lanes = ((committed or {}).get("drivers") or {}).get(platform, {}).get("packet_lanes") == lanes
        standing, source = _standing(committed if at_lanes else None, platform, "packet_rows", None,
                                     STANDING_PACKET_ROWS, shapes)
        best = min(shapes, key=lambda n: geo[n])
        if geo[standing] < PACKET_MARGIN * geo[best]:
            best = standing  # not clearly beaten
        out[platform] = {"packet_rows": best, "packet_lanes": lanes,
                         "packet_s": {str(n): geo[n] for n in shapes},
                         "packet_lane_use": {str(n): use[n] for n in use}, "packet_cases": len(cases),
                         "packet_standing": standing, "packet_standing_from": source}
    return out


def choose_storage(storage_rows: list[dict], committed: dict | None = None) -> dict:
    """Per driver, per compact gradient type: the storage that beat the standing one by
    :data:`STORAGE_MARGIN` in geometric mean on every volume of that type, else the standing one: the
    committed choice (``committed``: :func:`committed_choice`), else ``"compact"``.

    Returns
    -------
    dict
        platform -> ``{"storage": {type: choice}, "storage_s": {type: {"compact": s, "float": s, "volumes":
        [...], "standing": choice, "standing_from": "committed" or "standing"}}}``; volumes without a
        gradient volume (float32 data, six reads) decide nothing.
    """
    rows = [r for r in storage_rows
            if r.get("gradient_type") and r["compact_type"] != "float" and r["compact_s"] and r["float_s"]]
    return _choose_between(rows, (STANDING_STORAGE, "float"), STORAGE_MARGIN, "storage", committed)


def choose_records(records_rows: list[dict], committed: dict | None = None) -> dict:
    """Per driver, per gradient type: the records that beat the standing ones by :data:`RECORDS_MARGIN` in
    geometric mean on every volume measured, else the standing ones: the committed choice
    (``committed``: :func:`committed_choice`), else ``"separate"``.

    Returns
    -------
    dict
        platform -> ``{"records": {type: choice}, "records_s": {type: {"separate": s, "fused": s, "volumes": [...],
        "standing": choice, "standing_from": ...}}}``.
    """
    rows = [r for r in records_rows if r.get("separate_s") and r.get("fused_s")]
    return _choose_between(rows, (STANDING_RECORDS, "fused"), RECORDS_MARGIN, "records", committed)


def _choose_between(rows: list[dict], options: tuple[str, str], margin: float, field: str,
                    committed: dict | None) -> dict:
    """Per (platform, gradient type), of the two ``options`` (the fixed standing one first): the other one
    where its ``<option>_s`` beat the standing one's by ``margin`` in geometric mean on every volume, else
    the standing one, which is the committed choice where there is one; ``field`` names the choice and
    ``field + "_s"`` its times."""
    groups: dict[tuple, dict[str, list[dict]]] = {}
    for r in rows:
        groups.setdefault((r["platform"], r["gradient_type"]), {}).setdefault(r["volume"], []).append(r)
    out: dict[str, dict] = {}
    for (platform, kind), by_volume in sorted(groups.items()):
        standing, source = _standing(committed, platform, field, kind, options[0], options)
        rival = options[1] if standing == options[0] else options[0]
        wins = all(_geomean([r[f"{standing}_s"] for r in rs]) > margin * _geomean([r[f"{rival}_s"] for r in rs])
                   for rs in by_volume.values())
        every = [r for rs in by_volume.values() for r in rs]
        entry = out.setdefault(platform, {field: {}, f"{field}_s": {}})
        entry[field][kind] = rival if wins else standing
        entry[f"{field}_s"][kind] = {**{o: _geomean([r[f"{o}_s"] for r in every]) for o in options},
                                     "volumes": sorted(by_volume), "standing": standing, "standing_from": source}
    return out


def _geomean(values: list[float]) -> float:
    return math.exp(sum(math.log(max(v, 1e-9)) for v in values) / len(values))


def choose(results: dict) -> dict:
    """The defaults the measurements support: per driver its best lanes, the drivers fastest first.

    Only (volume, variant) cases of :data:`CHOSEN_FOR` that every driver and lane count rendered are
    compared, so a failure on one driver does not make it look fast, and BVR's 1-lane speed (which
    nobody renders for speed) does not decide the default.  Each choice stands against the committed
    one in ``results["committed"]`` (:func:`committed_choice`) where there is one, else against the
    fixed standing defaults, and changes only where a measurement beats it by its margin.

    Returns
    -------
    dict
        ``drivers``: platform -> ``lanes`` (best), ``geomean_s`` and ``fast_s`` (FAST on
        :data:`QUOTED_VOLUME`) per lanes; ``order``: platforms by geometric mean at their best
        lanes; ``cases``: how many (volume, variant) cases the means cover; ``reasons``: one line each.
    """
    rows = results["rows"]
    combos = {(r["platform"], r["lanes"]) for r in rows}
    by_case: dict[tuple, dict] = {}
    for r in rows:
        by_case.setdefault((r["volume"], r["variant"]), {})[(r["platform"], r["lanes"])] = r["kernel_s"]
    cases = [c for c, got in by_case.items()
             if c[1] in CHOSEN_FOR and all(got.get(k) is not None for k in combos)]
    drivers: dict[str, dict] = {}
    if not cases:
        return {"drivers": {}, "order": [], "cases": 0, "reasons": ["nothing rendered on every driver"]}
    committed = results.get("committed") or None
    quoted = QUOTED_VOLUME if any(c[0] == QUOTED_VOLUME for c in cases) else cases[0][0]
    for platform in sorted({p for p, _ in combos}):
        lanes_list = sorted(n for p, n in combos if p == platform)
        geo = {n: _geomean([by_case[c][(platform, n)] for c in cases]) for n in lanes_list}
        fast = {n: by_case[(quoted, "FAST")][(platform, n)] for n in lanes_list if (quoted, "FAST") in cases}
        standing, source = _standing(committed, platform, "lanes", None, STANDING_LANES, lanes_list)
        best = min(lanes_list, key=lambda n: geo[n])
        if standing in geo and geo[standing] < LANES_MARGIN * geo[best]:
            best = standing  # not clearly beaten
        drivers[platform] = {"lanes": best, "geomean_s": {str(n): geo[n] for n in lanes_list},
                             "fast_s": {str(n): fast[n] for n in fast}, "lanes_standing": standing,
                             "lanes_standing_from": source}
    at_best = {p: d["geomean_s"][str(d["lanes"])] for p, d in drivers.items()}
    order = sorted(drivers, key=lambda p: at_best[p])
    first = ((committed or {}).get("order") or [None])[0]
    standing_driver, driver_from = (first, "committed") if first in at_best else (STANDING_DRIVER, "standing")
    if standing_driver in at_best and order[0] != standing_driver \
            and at_best[standing_driver] < MARGIN * at_best[order[0]]:
        order.remove(standing_driver)
        order.insert(0, standing_driver)
    reasons = []
    for p in order:
        d = drivers[p]
        reasons.append(f"{p}: {d['lanes']} lane{'s' if d['lanes'] > 1 else ''} (geometric mean of "
                       f"{'/'.join(CHOSEN_FOR)} over {len(cases)} cases: " + ", ".join(
            f"{n} lane(s) {t:.3f} s" for n, t in d["geomean_s"].items())
                       + f"; another count than {_said(d['lanes_standing'], d['lanes_standing_from'])} needs "
                         f"x{LANES_MARGIN:.2f})")
    if len(order) > 1:
        a, b = at_best[order[0]], at_best[order[1]]
        lead = (f"x{b / a:.2f} faster than {order[1]}" if a <= b else
                f"{order[1]} is only x{a / b:.2f} faster, within the x{MARGIN:.2f} the times moved by")
        reasons.append(f"default CPU driver {order[0]}: {lead} at their best lanes"
                       + (" (the committed default)" if order[0] == standing_driver and driver_from == "committed"
                          else ""))
    for platform, entry in choose_storage(results.get("storage_rows") or [], committed).items():
        if platform in drivers:
            drivers[platform].update(entry)
            for kind, pick in entry["storage"].items():
                t = entry["storage_s"][kind]
                other = "compact" if t["standing"] == "float" else "float32"
                reasons.append(f"{platform}, volumes with {kind} gradients ({', '.join(t['volumes'])}): {pick} storage "
                               f"(FAST/AUTO compact {t['compact']:.3f} s, float32 {t['float']:.3f} s; {other} needs "
                               f"x{STORAGE_MARGIN:.2f} over {_said(t['standing'], t['standing_from'])})")
    for platform, entry in choose_records(results.get("records_rows") or [], committed).items():
        if platform in drivers:
            drivers[platform].update(entry)
            for kind, pick in entry["records"].items():
                t = entry["records_s"][kind]
                other = "separate" if t["standing"] == "fused" else "fused"
                reasons.append(f"{platform}, {kind} gradient volumes ({', '.join(t['volumes'])}): {pick} records "
                               f"(FAST/AUTO separate {t['separate']:.3f} s, fused {t['fused']:.3f} s; {other} needs "
                               f"x{RECORDS_MARGIN:.2f} over {_said(t['standing'], t['standing_from'])})")
    for platform, entry in choose_packet(results.get("packet_rows") or [], committed).items():
        if platform in drivers and entry["packet_lanes"] == drivers[platform]["lanes"]:
            drivers[platform].update(entry)
            lanes, best, geo = entry["packet_lanes"], entry["packet_rows"], entry["packet_s"]
            rows = entry["packet_standing"]
            standing = _said(f"{lanes // rows}x{rows}", entry["packet_standing_from"]) if rows > 1 else "one row"
            reasons.append(f"{platform}, {lanes} lanes: packets of {lanes // best}x{best} pixels (geometric mean of "
                           f"every variant over {entry['packet_cases']} cases: " + ", ".join(
                               f"{lanes // int(n)}x{n} {t:.3f} s" for n, t in geo.items())
                           + f"; another shape than {standing} needs x{PACKET_MARGIN:.2f})")
    return {"drivers": drivers, "order": order, "cases": len(cases), "quoted_volume": quoted, "margin": MARGIN,
            "lanes_margin": LANES_MARGIN, "storage_margin": STORAGE_MARGIN, "records_margin": RECORDS_MARGIN, "packet_margin": PACKET_MARGIN,
            "reasons": reasons}


def _said(value, source: str) -> str:
    """A standing choice as the reasons name it: ``the committed 4x2``, or the fixed default alone."""
    return f"the committed {value}" if source == "committed" else str(value)


def choice_file(results: dict, host: dict) -> dict:
    """One machine's entry of ``addon/core/opencl/cpu_drivers.json``: the choice, the CPU it was measured on
    (``cpu``: the devices' name without PoCL's prefix, what the core matches a device against) and where."""
    from addon.core.opencl.devices import cpu_model_name

    s = results["settings"]
    cpus = sorted({cpu_model_name(d["name"]) for d in results["devices"].values()})
    return {"cpu": cpus[0] if cpus else host.get("cpu"),
            "source": "bench/drivers.py", "machine": f"{host.get('cpu')}, {host.get('cores')} logical cores",
            "date": host.get("date"), "settings": (f"{', '.join(results['volumes'])} at {s['width']}x{s['height']}, step "
                                                    f"{s['step']}, {', '.join(results['variants'])}, median of "
                                                    f"{s['repeats']}"),
            **{k: results["choice"][k] for k in ("drivers", "order", "cases", "quoted_volume", "margin", "lanes_margin",
                                                 "storage_margin",
                                                 "records_margin", "packet_margin", "reasons") if k in results["choice"]}}


def save_choice(results: dict, host: dict, path: Path | None = None) -> Path:
    """Put this machine's :func:`choice_file` entry where the core reads it (``devices.MEASURED_PATH``).

    The file keeps one entry per CPU model (``machines``): the entry of the same ``cpu`` is replaced in
    place, a new CPU's is appended, and the others stay, so a run on one machine never overwrites what
    another measured.  A file of one machine's choice (without ``machines``) becomes the first entry.
    """
    from addon.core.opencl.devices import MEASURED_PATH, cpu_model_name

    path = Path(path or MEASURED_PATH)
    entry = choice_file(results, host)
    try:
        old = json.loads(path.read_text())
    except FileNotFoundError:
        old = {}
    old = old if isinstance(old, dict) else {}
    if isinstance(old.get("machines"), list):
        machines = [m for m in old["machines"] if isinstance(m, dict)]
    elif isinstance(old.get("drivers"), dict):  # one machine's choice: its CPU from its "machine" text
        machines = [{"cpu": old.get("cpu") or cpu_model_name(str(old.get("machine", "")).split(",")[0]), **old}]
    else:
        machines = []
    at = next((i for i, m in enumerate(machines) if m.get("cpu") == entry["cpu"]), None)
    if at is None:
        machines.append(entry)
    else:
        machines[at] = entry
    data = {"source": "bench/drivers.py", "what": ("per CPU model the drivers part measured on, the defaults it "
                                                     "chose; the core uses the entry whose cpu is its device's, else "
                                                     "the first"),
            "machines": machines}
    path.write_text(json.dumps(data, indent=1) + "\n")
    return path


def _compact_text(row: dict) -> str:
    return f"{row['compact_type']} + {row['gradient_type']}" + (" (fused)" if row.get("compact_fused") else "")


def _packet_text(row: dict) -> str:
    rows = row.get("packet_rows")
    return f", {row['lanes'] // rows}x{rows} packets" if rows and row["lanes"] > 1 else ""


def _short(platform: str) -> str:
    return {"Portable Computing Language": "PoCL", "Intel(R) OpenCL": "Intel"}.get(platform, platform)


def drivers_md(results: dict) -> str:
    """Markdown: the heading block, one row per (volume, variant), one column per (driver, lanes)."""
    rows = results["rows"]
    combos = sorted({(r["platform"], r["lanes"]) for r in rows})
    s = results["settings"]
    devices = list(results["devices"].values())
    settings = (f"{s['width']}x{s['height']}, step {s['step']} voxel, {s['transfer_function']}, {s['camera']}, "
                f"{s['timing']} (median of {s['repeats']})")
    extra = ["Drivers: " + "; ".join(f"{d['platform']} {d['driver']} ({d['version']})" for d in devices),
             *results.get("notes", [])]
    host = results.get("host", {})
    counts = sorted({n for _p, n in combos}) or list(LANES)
    shown = ", ".join(map(str, counts[:-1])) + f" and {counts[-1]}" if len(counts) > 1 else str(counts[0])
    parts = [header(f"CPU OpenCL drivers: kernel seconds at {shown} rays per work-item", host,
                    devices[0] if devices else None, settings, extra), ""]
    head = ["volume", "variant"] + [f"{_short(p)} {n} lane{'s' if n > 1 else ''} s" for p, n in combos] + ["max abs diff"]
    table = {}
    for r in rows:
        table.setdefault((r["volume"], r["variant"]), {})[(r["platform"], r["lanes"])] = r
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(combos) + 1)]
    for (volume, variant), got in table.items():
        cells = []
        for key in combos:
            r = got.get(key)
            cells.append("-" if r is None else ("failed" if r["kernel_s"] is None else f"{r['kernel_s']:.4f}"))
        diff = max((r.get("max_abs_diff") or 0.0) for r in got.values())
        name = variant + (f" ({got[combos[0]].get('auto_variant')})" if variant == "AUTO" and got.get(combos[0])
                          and got[combos[0]].get("auto_variant") else "")
        lines.append(f"| {volume} | {name} | " + " | ".join(cells) + f" | {diff:.1e} |")
    parts += ["\n".join(lines), "", ("max abs diff: the largest difference of any pixel's premultiplied RGBA "
                                      "against the first driver's image at the same lanes."), ""]
    storage = results.get("storage_rows") or []
    if storage:
        parts += [("Storage, per driver at its chosen lanes and packet shape (compact and float32 alternating render "
                   "by render):"), "",
                  "| volume | variant | driver | compact | compact s | float32 s | float32 / compact | max abs diff |",
                  "|---|---|---|---|---:|---:|---:|---:|"]
        parts += [f"| {r['volume']} | {r['variant']} | {_short(r['platform'])} {r['lanes']} lanes"
                  f"{_packet_text(r)} | {_compact_text(r)} | {r['compact_s']:.4f} | {r['float_s']:.4f} | "
                  f"{'x%.2f' % (r['compact_s'] / r['float_s']) if r['float_s'] else '-'} "
                  f"| {r['max_abs_diff']:.1e} |" for r in storage]
        parts += ["", "float32 / compact above 1: float32 was faster.", ""]
    records = results.get("records_rows") or []
    if records:
        parts += [("Gradient records, per driver at its chosen lanes and packet shape (separate and fused alternating "
                   "render by render; fused: each record also holds its voxel's value, which the samples read, in "
                   "short4 records, so 8-bit values' uint records are widened):"), "",
                  "| volume | variant | driver | values + separate records | separate s | fused s | separate / fused | max abs diff |",
                  "|---|---|---|---|---:|---:|---:|---:|"]
        parts += [f"| {r['volume']} | {r['variant']} | {_short(r['platform'])} {r['lanes']} lanes{_packet_text(r)} | "
                  f"{r['values']} + {r['gradient_type']} | {r['separate_s']:.4f} | {r['fused_s']:.4f} | "
                  f"x{r['separate_s'] / r['fused_s']:.2f} | {r['max_abs_diff']:.1e} |" for r in records]
        parts += ["", "separate / fused above 1: fused records were faster.", ""]
    packets = results.get("packet_rows") or []
    if packets:
        shapes = sorted({r["packet_rows"] for r in packets})
        by_case: dict[tuple, dict[int, dict]] = {}
        for r in packets:
            by_case.setdefault((r["volume"], r["variant"], r["platform"], r["lanes"]), {})[r["packet_rows"]] = r
        parts += [("Packet shapes, per driver at its chosen lanes (the shapes alternating render by render; lane use: "
                   "the share of the packets' lane trips that did work):"), "",
                  "| volume | variant | driver | " + " | ".join(f"rows {n} s (lane use)" for n in shapes)
                  + " | max abs diff |", "|---|---|---|" + "---:|" * (len(shapes) + 1)]
        for (volume, variant, platform, lanes), got in by_case.items():
            cells = [("-" if got.get(n) is None else f"{got[n]['kernel_s']:.4f}"
                      + (f" ({got[n]['lane_use']:.3f})" if got[n].get("lane_use") else "")) for n in shapes]
            diff = max(r["max_abs_diff"] for r in got.values())
            parts.append(f"| {volume} | {variant} | {_short(platform)} {lanes} lanes | " + " | ".join(cells)
                         + f" | {diff:.1e} |")
        parts += ["", "rows n: packets of lanes / n by n pixels.", ""]
    choice = results.get("choice") or {}
    parts += [f"Choice (geometric mean over the {choice.get('cases', 0)} cases every driver rendered):", ""]
    parts += [f"- {line}" for line in choice.get("reasons", [])]
    failures = [r for r in rows if r.get("error")]
    if failures:
        parts += ["", "Failures:", ""] + [f"- {r['volume']} {r['variant']} {r['lanes']} lanes on {r['platform']}: "
                                          f"{r['error'].splitlines()[0]}" for r in failures]
    return "\n".join(parts) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the part alone: ``out/drivers/drivers.json`` and ``drivers.md``, optionally the core's choice."""
    import argparse
    import warnings

    from . import config
    from .machine import machine

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, one run: checks the pipeline only")
    parser.add_argument("--out", default="out/drivers", help="folder for drivers.json and drivers.md")
    parser.add_argument("--save-choice", action="store_true",
                        help="write the choice to addon/core/opencl/cpu_drivers.json (the defaults follow it)")
    parser.add_argument("--save-choice-from", metavar="DRIVERS_JSON",
                        help="write the choice of an earlier full run (make bench's docs/results/drivers.json) to "
                             "cpu_drivers.json instead of measuring")
    args = parser.parse_args(argv)
    if args.save_choice_from:
        return _save_choice_from(Path(args.save_choice_from))
    # Intel's compiler always reports its vectoriser's remarks: pyopencl would warn on every build
    warnings.filterwarnings("ignore", message="Non-empty compiler output")
    plan = config.quick() if args.quick else config.full()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    host = machine()
    results = drivers(plan, out, None)
    results["host"] = host
    (out / "drivers.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "drivers.md").write_text(drivers_md(results))
    _log(f"drivers: wrote {out}/drivers.json and drivers.md")
    for line in results["choice"]["reasons"]:
        _log(f"  {line}")
    if args.save_choice:
        if plan.quick:
            _log("drivers: --quick numbers mean nothing; the choice was not saved")
        else:
            _log(f"drivers: saved the choice to {save_choice(results, host)}")
    return 0


def _save_choice_from(path: Path) -> int:
    """``--save-choice-from``: the choice of a full run's ``drivers.json``, saved as :func:`save_choice` does."""
    try:
        results = json.loads(path.read_text())
        host, volumes = results["host"], results["volumes"]
        results["choice"]["drivers"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"drivers: {path} is not a drivers part's drivers.json ({exc})", file=sys.stderr)
        return 2
    if list(volumes) != list(VOLUMES):
        print(f"drivers: {path} measured {', '.join(volumes)}, not the full run's {', '.join(VOLUMES)} "
              "(a --quick run?): the choice was not saved", file=sys.stderr)
        return 2
    _log(f"drivers: saved the choice of {path} ({host.get('cpu')}, {host.get('date')}) to {save_choice(results, host)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
