"""OpenCL platforms and devices: discovery, the user's choice, the sequential baseline.

pyopencl is imported inside the functions, so the core imports where OpenCL is
missing and the Blender layer can report that as one clear message.

Where several CPU drivers are installed (PoCL and Intel's runtime, :mod:`.intel_cpu`), the
default CPU device and the rays per work-item (lanes) follow what ``bench/drivers.py`` measured on
the same CPU model, kept in ``cpu_drivers.json`` beside this file with the numbers that decided them.
"""

from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from ..errors import DeviceError
from . import intel_cpu

log = logging.getLogger(__name__)

NO_PLATFORM_HELP = (
    "no OpenCL platform found: install your GPU vendor's OpenCL driver, or the CPU device "
    "with 'pip install pocl-binary-distribution'"
)


def import_pyopencl():
    """The pyopencl module, or :class:`DeviceError` saying how to get it.

    The first call makes an Intel CPU runtime installed in this Python environment visible to the
    ICD loader (:func:`.intel_cpu.enable_once`), which must happen before platforms are listed.
    """
    intel_cpu.enable_once()
    try:
        import pyopencl as cl
    except ImportError as exc:  # the wheel is missing or its ICD loader failed
        raise DeviceError(f"pyopencl is not importable ({exc}); reinstall the Volray extension for this platform") from None
    return cl


@dataclass
class DeviceChoice:
    """A device picked for parallel work, with how it was picked.

    Attributes
    ----------
    device : pyopencl.Device
        The device.
    reason : str
        Why this one (user spec, ``PYOPENCL_CTX``, first GPU, CPU fallback).
    """

    device: object
    reason: str
    notes: list[str] = field(default_factory=list)


def list_devices() -> list[dict]:
    """Every OpenCL device as a JSON-ready dict; empty if there is no platform."""
    cl = import_pyopencl()
    try:
        platforms = cl.get_platforms()
    except cl.Error:
        return []
    out = []
    for p_index, platform in enumerate(platforms):
        try:
            devices = platform.get_devices()
        except cl.Error:
            continue
        for d_index, device in enumerate(devices):
            info = describe(device)
            info["id"] = f"{p_index}:{d_index}"
            out.append(info)
    return out


#: Words in device names that take room and say nothing to a user choosing between devices.
_NAME_NOISE = re.compile(r"\((?:R|TM|tm|r)\)|\bCorporation\b")


def short_device_name(name: str) -> str:
    """A device name that fits a narrow sidebar: no trademark marks, no PoCL prefix, no clock speed.

    ``pthread-Intel(R) Xeon(R) CPU @ 2.20GHz`` becomes ``Intel Xeon CPU``; a GPU's marketing name
    (``NVIDIA GeForce RTX 4090``) is already short and stays as it is.
    """
    text = name.strip()
    text = re.sub(r"^(?:pthread|basic|cpu)(?:-[a-z0-9_]+)*-(?=[A-Z])", "", text)  # PoCL's driver and CPU prefix
    text = _NAME_NOISE.sub("", text)
    text = re.sub(r"\s*@\s*[\d.]+\s*[GM]Hz", "", text)
    text = re.sub(r"\s+", " ", text).strip()
    return text or name.strip()


def device_menu_entries(devices: list[dict]) -> list[dict]:
    """What a device dropdown offers: ``spec`` (what to store), ``label`` (short), ``description`` (full).

    A device is stored by its name, so a saved file picks the same card on another machine with the
    same cards in another order (:func:`choose_device` matches a whole name before a part of one);
    where two devices share a name it is stored as ``P:D``.  Labels that would read the same (one
    CPU under two drivers) name their platform.
    """
    names = [d["name"].strip() for d in devices]
    labels = [short_device_name(name) for name in names]
    out = []
    for d, name, label in zip(devices, names, labels):
        # by name where the name finds this device alone (choose_device tries whole names first)
        spec = name if names.count(name) == 1 else d["id"]
        if labels.count(label) > 1:  # e.g. one CPU under two drivers: say which
            label = f"{label} ({d['platform']})" if spec == name else f"{label} ({d['id']})"
        out.append({"spec": spec, "label": label,
                    "description": f"{d['name']} ({d['platform']}, {d['type']}, {d['compute_units']} compute "
                                   f"units, {d['global_mem_bytes'] / 2**30:.1f} GiB)"})
    return out


def describe(device) -> dict:
    """What results record about a device."""
    cl = import_pyopencl()
    return {
        "name": device.name.strip(),
        "platform": device.platform.name.strip(),
        "type": cl.device_type.to_string(device.type),
        "version": device.version.strip(),
        "driver": device.driver_version.strip(),
        "compute_units": int(device.max_compute_units),
        "native_vector_width_float": int(device.native_vector_width_float),
        "max_work_group_size": int(device.max_work_group_size),
        "max_alloc_bytes": int(device.max_mem_alloc_size),
        "global_mem_bytes": int(device.global_mem_size),
    }


def choose_device(spec: str | None = None) -> DeviceChoice:
    """The parallel device: ``spec`` if given, else ``PYOPENCL_CTX``, else a GPU, else a CPU.

    Parameters
    ----------
    spec : str, optional
        ``"gpu"``, ``"cpu"``, ``"P:D"`` (platform and device index) or a
        case-insensitive substring of the device name.
    """
    cl = import_pyopencl()
    try:
        platforms = cl.get_platforms()
    except cl.Error:
        platforms = []
    devices = [(p, d) for p in platforms for d in _safe_devices(cl, p)]
    if not devices:
        raise DeviceError(NO_PLATFORM_HELP)
    source = "argument"
    if not spec and os.environ.get("PYOPENCL_CTX"):
        spec, source = os.environ["PYOPENCL_CTX"], "PYOPENCL_CTX"
    if spec:
        return DeviceChoice(_match(cl, platforms, devices, spec), f"{source} {spec!r}")
    gpus = [d for _, d in devices if d.type & cl.device_type.GPU]
    if gpus:
        return DeviceChoice(gpus[0], "first GPU")
    cpus = [d for _, d in devices if d.type & cl.device_type.CPU]
    notes = ["no OpenCL GPU: the parallel device is the CPU"]
    if intel_cpu.STATUS.library:  # installed: say whether it is listed, and if not why
        notes.append(f"Intel CPU OpenCL runtime: {intel_cpu.STATUS.how}")
    if not cpus:
        return DeviceChoice(devices[0][1], "no GPU found: first device", notes)
    choice, why = preferred_cpu(cpus)
    return DeviceChoice(choice, "no GPU found: CPU device" + (f" ({why})" if why else ""), notes)


def _safe_devices(cl, platform) -> list:
    try:
        return platform.get_devices()
    except cl.Error:
        return []


def _match(cl, platforms, devices, spec: str):
    text = spec.strip().lower()
    if text in ("gpu", "cpu"):
        kind = cl.device_type.GPU if text == "gpu" else cl.device_type.CPU
        found = [d for _, d in devices if d.type & kind]
        if not found:
            raise DeviceError(f"no OpenCL {text.upper()} device; available: {_names(devices)}")
        return preferred_cpu(found)[0] if text == "cpu" else found[0]
    parts = text.split(":")
    if all(part.isdigit() for part in parts if part) and parts[0]:
        p_index = int(parts[0])
        d_index = int(parts[1]) if len(parts) > 1 and parts[1] else 0
        try:
            return _safe_devices(cl, platforms[p_index])[d_index]
        except IndexError:
            raise DeviceError(f"no OpenCL device {spec!r}; available: {_names(devices)}") from None
    for _, device in devices:  # a whole name first: "RTX 3080" must not pick a "RTX 3080 Ti" listed before it
        if text == device.name.strip().lower():
            return device
    for _, device in devices:
        if text in device.name.lower():
            return device
    raise DeviceError(f"no OpenCL device matches {spec!r}; available: {_names(devices)}")


def _names(devices) -> str:
    return ", ".join(f"{d.name.strip()} ({p.name.strip()})" for p, d in devices)


def sequential_device(device) -> tuple[object | None, str]:
    """A sub-device of one compute unit for the sequential baseline.

    Returns
    -------
    (device or None, note)
        ``None`` with the reason when the device cannot be partitioned; the
        caller then reports the sequential time as not measured rather than
        substituting another device.
    """
    cl = import_pyopencl()
    if int(device.max_compute_units) == 1:
        return device, "device has one compute unit"
    try:
        subs = device.create_sub_devices([cl.device_partition_property.EQUALLY, 1])
    except (cl.Error, cl.LogicError, cl.RuntimeError) as exc:
        note = f"device {device.name.strip()!r} cannot be partitioned into one compute unit ({exc}); sequential time not measured"
        log.warning(note)
        return None, note
    return subs[0], ("sub-device of 1 compute unit running the 1-lane build of the kernels (one ray per "
                     "work-item), one work-item per work-group")


# ------------------------------------------------------------------ what bench/drivers.py measured

#: The CPU drivers' measurements the defaults follow, written by ``python -m bench.drivers --save-choice``.
MEASURED_PATH = Path(__file__).with_name("cpu_drivers.json")

_measured: dict | None = None

#: PoCL's platform name: the driver that needs a fixed work-group shape (``renderer.default_local_size``)
#: and reads unaligned host memory in place (``evic_cl._Runner._host_parts``).
POCL_PLATFORM = "Portable Computing Language"

#: What PoCL puts before the CPU's own name in its device name (``pthread-AMD EPYC``; newer releases ``cpu-``).
_POCL_PREFIXES = ("pthread-", "cpu-", "basic-")


def cpu_model(device) -> str:
    """The CPU a CPU device runs on, as its driver names it, with PoCL's prefix taken off: the key of
    a machine's entry in ``cpu_drivers.json`` (``AMD EPYC`` for both Intel's ``AMD EPYC`` and PoCL's
    ``pthread-AMD EPYC``)."""
    return cpu_model_name(str(device.name))


def cpu_model_name(name: str) -> str:
    """A CPU device's name without PoCL's prefix (see :func:`cpu_model`)."""
    name = name.strip()
    for prefix in _POCL_PREFIXES:
        if name.startswith(prefix):
            return name[len(prefix):].strip()
    return name


def measured_cpu_drivers(path: Path | None = None, device=None) -> dict:
    """The measured choice (``cpu_drivers.json``) for ``device``'s CPU, or ``{}`` when it is missing or unreadable.

    The file holds one entry per CPU model it was measured on (``machines``), because the choices differ
    between them: for the 8-bit engine CT on Intel's driver (FAST and AUTO), the Intel Xeon (AVX-512)
    measured float32 storage x6.8 slower than compact, where one run on the AMD EPYC (AVX2) measured it
    x1.26 faster (the README has each machine's latest).  The entry whose
    ``cpu`` is ``device``'s (:func:`cpu_model`) is returned; on a CPU none was measured on, the first
    entry, marked ``matched: False`` with the ``asked_cpu`` (the reasons then say so).  A file of one
    machine's choice without ``machines`` is that choice.

    Keys: ``drivers`` (platform name -> ``lanes``, ``geomean_s`` per lanes, ``fast_s`` per lanes, and the
    storage, records and packet choices), ``order`` (platform names, fastest first), ``cpu``, ``machine``,
    ``date``, ``settings``, ``source``, ``matched``.
    """
    global _measured
    if path is not None:
        data = _read_measured(path)
    else:
        if _measured is None:
            _measured = _read_measured(MEASURED_PATH)
        data = _measured
    return choice_for_cpu(data, cpu_model(device) if device is not None else None)


def choice_for_cpu(data: dict, cpu: str | None) -> dict:
    """The entry of ``data`` (``cpu_drivers.json``) measured on ``cpu``, else its first (see
    :func:`measured_cpu_drivers`); ``data`` itself when it is one machine's choice."""
    machines = data.get("machines")
    if not isinstance(machines, list):
        return data
    usable = [m for m in machines if isinstance(m, dict) and isinstance(m.get("drivers"), dict)]
    if not usable:
        return {}
    for entry in usable:
        if cpu is not None and entry.get("cpu") == cpu:
            return {**entry, "matched": True}
    return {**usable[0], "matched": cpu is None, "asked_cpu": cpu}


def _read_measured(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        log.warning("cannot read the measured CPU drivers %s (%s): the defaults are the unmeasured ones", path, exc)
        return {}
    if not isinstance(data, dict):
        return {}
    return data if isinstance(data.get("drivers"), dict) or isinstance(data.get("machines"), list) else {}


def _where(measured: dict) -> str:
    where = f"{measured.get('source', 'bench/drivers.py')} on {measured.get('machine', '?')}, {measured.get('date', '?')}"
    if measured.get("matched", True):
        return where
    return f"{where}; this CPU ({measured.get('asked_cpu')}) was not measured, so the file's first machine's choice"


def preferred_cpu(cpus: list, measured: dict | None = None) -> tuple[object, str]:
    """The CPU device to use by default among ``cpus``, and why (``""`` when there was no choice).

    Of CPU devices on several drivers the one whose driver ``bench/drivers.py`` measured fastest
    (lowest geometric mean of kernel times at its best lanes) wins; drivers it did not measure come
    after the measured ones, in the order the ICD loader listed them.
    """
    if len(cpus) == 1:
        return cpus[0], ""
    measured = measured_cpu_drivers(device=cpus[0]) if measured is None else measured
    order = list(measured.get("order") or [])
    rank = {name: i for i, name in enumerate(order)}
    ranked = sorted(range(len(cpus)), key=lambda i: (rank.get(cpus[i].platform.name.strip(), len(rank)), i))
    best = cpus[ranked[0]]
    name = best.platform.name.strip()
    if name not in rank:
        return best, "first CPU listed; no CPU driver here was measured by bench/drivers.py"
    others = [cpus[i].platform.name.strip() for i in ranked[1:]]
    drivers = measured["drivers"]
    beaten = [o for o in others if o in drivers and o != name]
    if not beaten:
        return best, f"{name}: the only CPU driver here that bench/drivers.py measured"
    mine = drivers[name]
    versus = ", ".join(f"{o} {_best_geomean(drivers[o]):.3f} s" for o in beaten)
    return best, (f"{name} measured fastest: geometric mean of kernel times {_best_geomean(mine):.3f} s against "
                  f"{versus} ({_where(measured)})")


def _best_geomean(entry: dict) -> float:
    return float(entry["geomean_s"][str(entry["lanes"])])


class LanesChoice(NamedTuple):
    """Rays per work-item for a device, and why."""

    lanes: int
    reason: str


def preferred_lanes(device, measured: dict | None = None) -> LanesChoice:
    """Rays per work-item for ``device``: what ``bench/drivers.py`` measured best for its driver.

    GPUs get 1 (their hardware already runs work-items in warps); a CPU driver that was measured
    gets the lanes with the lowest geometric mean of kernel times; an unmeasured CPU driver gets 8
    (one AVX register of floats, what PoCL measured best here).

    Parameters
    ----------
    device : pyopencl.Device
        The device the renderer will run on.
    measured : dict, optional
        The measurements; default ``cpu_drivers.json`` beside this module.

    Returns
    -------
    LanesChoice
        ``(lanes, reason)``; the reason names the numbers it follows, for the results.
    """
    cl = import_pyopencl()
    if not int(device.type) & int(cl.device_type.CPU):
        return LanesChoice(1, "not a CPU: 1 ray per work-item, the hardware already runs work-items in warps")
    measured = measured_cpu_drivers(device=device) if measured is None else measured
    name = device.platform.name.strip()
    entry = (measured.get("drivers") or {}).get(name)
    if not entry:
        return LanesChoice(8, f"{name} not measured by bench/drivers.py: 8 rays per work-item, the CPU default "
                              "(one AVX register of floats)")
    try:
        lanes = int(entry["lanes"])
        times = {int(k): float(v) for k, v in entry["geomean_s"].items()}
        fast = {int(k): float(v) for k, v in (entry.get("fast_s") or {}).items()}
    except (KeyError, TypeError, ValueError) as exc:
        log.warning("measured CPU drivers: entry for %s unreadable (%s); using 8 lanes", name, exc)
        return LanesChoice(8, f"{name}: measurement unreadable, 8 rays per work-item (the CPU default)")
    others = ", ".join(f"{n} lane{'s' if n > 1 else ''} {t:.3f} s" for n, t in sorted(times.items()) if n != lanes)
    text = f"{name}: {lanes} lane{'s' if lanes > 1 else ''}, measured geometric mean {times[lanes]:.3f} s vs {others}"
    if any(t < times[lanes] for t in times.values()):  # the standing 8 held against a lead within the noise
        text += f", kept since no other lane count was faster by the margin x{float(measured.get('margin', 1.0)):.2f}"
    if fast.get(lanes) is not None and len(fast) > 1:
        text += " (FAST on the engine CT " + " vs ".join(f"{fast[n]:.3f} s" for n in [lanes, *sorted(set(fast) - {lanes})]) + ")"
    return LanesChoice(lanes, f"{text}; {_where(measured)}")


class StorageChoice(NamedTuple):
    """Whether a dense integer volume keeps its compact storage on a device, and why."""

    compact: bool
    reason: str


def preferred_storage(device, gradient_type: str | None, measured: dict | None = None) -> StorageChoice:
    """Compact integer storage or float32 for a dense volume on ``device``: what ``bench/drivers.py`` measured.

    Compact storage (the smallest exact integer type, its gradient volume in ``gradient_type``: packed
    ``uint``, ``short4`` or ``float4``) is the default.  float32 values with a ``float4`` gradient
    volume take 2 to 4 times the memory, and are chosen only where the driver's measurements of
    volumes with the same compact gradient type found them faster (``storage`` of its entry in
    ``cpu_drivers.json``: gradient type -> ``"float"`` or ``"compact"``).

    Parameters
    ----------
    device : pyopencl.Device
        The device the volume goes to.
    gradient_type : str or None
        The gradient volume's type under compact storage (``gradients.plan_gradient``), ``None`` for
        a volume that is float32 anyway.
    measured : dict, optional
        The measurements; default ``cpu_drivers.json`` beside this module.
    """
    if gradient_type is None:
        return StorageChoice(True, "float32 values: no integer type holds them")
    cl = import_pyopencl()
    if not int(device.type) & int(cl.device_type.CPU):
        return StorageChoice(True, "compact: not a CPU (bench/drivers.py measures CPU drivers only)")
    measured = measured_cpu_drivers(device=device) if measured is None else measured
    name = device.platform.name.strip()
    entry = (measured.get("drivers") or {}).get(name) or {}
    rule = entry.get("storage") or {}
    if gradient_type not in rule:
        return StorageChoice(True, f"compact: {name} with {gradient_type} gradients not measured against float32 "
                                   "by bench/drivers.py")
    times = (entry.get("storage_s") or {}).get(gradient_type) or {}
    numbers = ""
    try:
        if isinstance(times, dict) and {"compact", "float"} <= set(times):
            numbers = (f" (geometric mean of FAST/AUTO: compact {float(times['compact']):.3f} s, float32 "
                       f"{float(times['float']):.3f} s)")
    except (TypeError, ValueError) as exc:  # the choice still stands; only its numbers are unreadable
        log.warning("measured CPU drivers: storage times for %s unreadable (%s)", name, exc)
    compact = rule[gradient_type] != "float"
    what = "compact" if compact else "float32"
    return StorageChoice(compact, f"{what}: measured on {name} for volumes with {gradient_type} gradients{numbers}; "
                                  f"{_where(measured)}")


def preferred_records(device, gradient_type: str, measured: dict | None = None) -> tuple[bool, str]:
    """Whether a dense volume's ``gradient_type`` records on ``device`` also hold its values (fused): what
    ``bench/drivers.py`` measured.

    Fused records (``gradients.py``) make every sample an 8-byte load per corner instead of a 1- or
    2-byte one, and save the shaded samples their second load (of a 4-byte ``uint`` or 8-byte
    ``short4`` record); separate records are the default, fused ones are chosen only where the
    driver's measurement found them faster, per ``gradient_type``, the separate records' type
    (``records`` of its entry in ``cpu_drivers.json``: ``uint`` or ``short4`` -> ``"fused"`` or
    ``"separate"``).

    Returns
    -------
    (bool, str)
        Fused or not, and why.
    """
    cl = import_pyopencl()
    if not int(device.type) & int(cl.device_type.CPU):
        return False, "separate: not a CPU (bench/drivers.py measures CPU drivers only)"
    measured = measured_cpu_drivers(device=device) if measured is None else measured
    name = device.platform.name.strip()
    entry = (measured.get("drivers") or {}).get(name) or {}
    rule = entry.get("records") or {}
    if gradient_type not in rule:
        return False, f"separate: {name}'s fused {gradient_type} records not measured by bench/drivers.py"
    times = (entry.get("records_s") or {}).get(gradient_type) or {}
    numbers = ""
    try:
        if isinstance(times, dict) and {"separate", "fused"} <= set(times):
            numbers = (f" (geometric mean of FAST/AUTO: separate {float(times['separate']):.3f} s, fused "
                       f"{float(times['fused']):.3f} s)")
    except (TypeError, ValueError) as exc:  # the choice still stands; only its numbers are unreadable
        log.warning("measured CPU drivers: record times for %s unreadable (%s)", name, exc)
    fused = rule[gradient_type] == "fused"
    return fused, (f"{'fused' if fused else 'separate'}: measured on {name} for {gradient_type} records{numbers}; "
                   f"{_where(measured)}")


def lanes_reason(device, lanes: int) -> str:
    """Why a renderer on ``device`` runs ``lanes`` rays per work-item, for the results."""
    choice = preferred_lanes(device)
    if choice.lanes == lanes:
        return choice.reason
    return f"{lanes} lanes as asked (the measured default would be {choice.lanes}: {choice.reason})"


class PacketChoice(NamedTuple):
    """How a packet's lanes lie on the image: ``rows`` rows of ``lanes // rows`` pixels, and why."""

    rows: int
    reason: str


def preferred_packet(device, lanes: int, measured: dict | None = None) -> PacketChoice:
    """The packet shape for ``lanes`` rays per work-item on ``device``: what ``bench/drivers.py`` measured.

    A packet marches until its busiest lane is done, so pixels whose rays are alike waste fewer lane
    trips: a packet of 4 x 2 pixels lies closer together than one row of 8, and its rays' lengths
    and skip decisions differ less.  The shape changes no pixel (every lane casts the same ray).  The
    default is one row (the standing shape); a driver's entry in ``cpu_drivers.json`` replaces it
    where its ``packet_rows`` was measured faster at the same lanes (``packet_s`` per rows,
    ``packet_lane_use`` the share of lane trips that did work).

    Parameters
    ----------
    device : pyopencl.Device
        The device the renderer runs on.
    lanes : int
        Its rays per work-item; one ray per work-item has no packet to shape.
    measured : dict, optional
        The measurements; default ``cpu_drivers.json`` beside this module.
    """
    if lanes <= 1:
        return PacketChoice(1, "one ray per work-item: no packet")
    cl = import_pyopencl()
    if not int(device.type) & int(cl.device_type.CPU):
        return PacketChoice(1, f"one row of {lanes}: not a CPU (bench/drivers.py measures CPU drivers only)")
    measured = measured_cpu_drivers(device=device) if measured is None else measured
    name = device.platform.name.strip()
    entry = (measured.get("drivers") or {}).get(name) or {}
    if "packet_rows" not in entry:
        return PacketChoice(1, f"one row of {lanes}: {name}'s packet shapes not measured by bench/drivers.py")
    try:
        rows = int(entry["packet_rows"])
        at = int(entry.get("packet_lanes", entry.get("lanes")))
        times = {int(k): float(v) for k, v in (entry.get("packet_s") or {}).items()}
        use = {int(k): float(v) for k, v in (entry.get("packet_lane_use") or {}).items()}
    except (TypeError, ValueError) as exc:
        log.warning("measured CPU drivers: packet shape for %s unreadable (%s); one row", name, exc)
        return PacketChoice(1, f"one row of {lanes}: {name}'s packet measurement unreadable")
    if at != lanes or rows < 1 or lanes % rows:
        return PacketChoice(1, f"one row of {lanes}: {name}'s packet shapes were measured at {at} lanes")

    def shape(r: int) -> str:
        return f"{lanes // r}x{r}"

    numbers = ", ".join(f"{shape(r)} {t:.3f} s" + (f" (lane use {use[r]:.2f})" if r in use else "")
                        for r, t in sorted(times.items()))
    return PacketChoice(rows, f"{shape(rows)} pixels per packet, measured on {name} (geometric mean of kernel "
                              f"times: {numbers}); {_where(measured)}")
