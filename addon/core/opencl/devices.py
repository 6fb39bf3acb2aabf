"""OpenCL platforms and devices: discovery, the user's choice, the sequential baseline.

pyopencl is imported inside the functions, so the core imports where OpenCL is
missing and the Blender layer can report that as one clear message.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass, field

from ..errors import DeviceError

log = logging.getLogger(__name__)

NO_PLATFORM_HELP = (
    "no OpenCL platform found: install your GPU vendor's OpenCL driver, or the CPU device "
    "with 'pip install pocl-binary-distribution'"
)


def import_pyopencl():
    """The pyopencl module, or :class:`DeviceError` saying how to get it."""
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
    choice = cpus[0] if cpus else devices[0][1]
    return DeviceChoice(choice, "no GPU found: CPU device", ["no OpenCL GPU: the parallel device is the CPU"])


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
        return found[0]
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
