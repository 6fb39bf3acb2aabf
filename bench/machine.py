"""What every benchmark table states: the machine, the device, the date and the settings.

Kept free of pyopencl and bpy so the report step (run in ``.venv-bench``) can
use it: device descriptions are passed in as the dicts the measurements
recorded (:func:`addon.core.opencl.devices.describe`).
"""

from __future__ import annotations

import datetime
import os
import platform
import statistics
import time
from collections.abc import Callable


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine() -> dict:
    """The host: CPU model, logical cores, memory, OS and Python, and the date measured."""
    mem = None
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "memory_bytes": mem,
            "os": platform.platform(), "python": platform.python_version(),
            "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "load_average": list(load) if load else None, **source_state()}


def source_state() -> dict:
    """The commit measured and whether the kernels or the core (the host code of every kernel) differed from it."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, check=False,
                                timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "kernels", "addon/core"], cwd=root, check=False,
                               capture_output=True, text=True, timeout=10).stdout.split("\n")
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "modified_sources": None}
    return {"commit": commit or None, "modified_sources": [line[3:] for line in dirty if line.strip()]}


def device_text(device: dict | None) -> str:
    """One phrase naming an OpenCL device and what kind it is."""
    if not device:
        return "no OpenCL device"
    kind = "CPU" if "CPU" in str(device.get("type", "")) else str(device.get("type", "?"))
    return (f"{device.get('name', '?')} ({device.get('platform', '?')}, {kind}, {device.get('compute_units')} "
            f"compute units, native float vector width {device.get('native_vector_width_float')})")


def header(title: str, host: dict, device: dict | None, settings: str, extra: list[str] | None = None) -> str:
    """The Markdown heading block every table carries: what was measured, where, when, how."""
    lines = [f"### {title}", "",
             f"- Machine: {host.get('cpu')}, {host.get('cores')} logical cores ({host.get('os')}); "
             f"measured {host.get('date')}" + (f", load average {host['load_average'][0]:.1f} at the start"
                                                if host.get("load_average") else ""),
             f"- Device: {device_text(device)}",
             f"- Settings: {settings}"]
    lines += [f"- {item}" for item in extra or []]
    return "\n".join(lines) + "\n"


def median_time(fn: Callable[[], object], repeats: int, warmup: int = 1) -> tuple[float, list[float], object]:
    """Median wall seconds of ``fn()`` over ``repeats`` calls after ``warmup`` untimed ones.

    Returns
    -------
    (median, all times, last result)
    """
    result = None
    for _ in range(warmup):
        result = fn()
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times, result


class Stopwatch:
    """Wall seconds of each part of the run, for the total the bench prints."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.parts: dict[str, float] = {}

    def part(self, name: str, seconds: float) -> None:
        self.parts[name] = self.parts.get(name, 0.0) + seconds

    def total(self) -> float:
        return time.perf_counter() - self.start
