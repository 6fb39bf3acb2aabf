"""One renderer per (device, mode) for the whole process.

Blender operators and scripts call these instead of building contexts, so 200
renders in a row reuse one context, its programs and its buffers.
"""

from __future__ import annotations

import threading

from ..opencl.devices import DeviceChoice, choose_device, lanes_reason, sequential_device
from .renderer import Renderer

_lock = threading.Lock()
_renderers: dict[tuple, tuple[Renderer | None, dict]] = {}


def parallel_renderer(spec: str | None = None) -> tuple[Renderer, dict]:
    """The renderer for the user's parallel device and a description of the choice."""
    key = ("parallel", spec)
    with _lock:
        if key not in _renderers:
            choice: DeviceChoice = choose_device(spec)
            renderer = Renderer(choice.device)
            info = dict(renderer.info, role="parallel", chosen_by=choice.reason, notes=list(choice.notes),
                        lanes=renderer.lanes, lanes_reason=lanes_reason(choice.device, renderer.lanes))
            _renderers[key] = (renderer, info)
        return _renderers[key]  # type: ignore[return-value]


def sequential_renderer(spec: str | None = None) -> tuple[Renderer | None, dict]:
    """The one-compute-unit renderer beside :func:`parallel_renderer`, or ``None`` and why not."""
    key = ("sequential", spec)
    with _lock:
        if key not in _renderers:
            choice = choose_device(spec)
            sub, note = sequential_device(choice.device)
            if sub is None:
                _renderers[key] = (None, {"role": "sequential", "available": False, "notes": [note]})
            else:
                renderer = Renderer(sub, sequential=True)
                info = dict(renderer.info, role="sequential", available=True, notes=[note],
                            parent=choice.device.name.strip(), lanes=renderer.lanes)
                _renderers[key] = (renderer, info)
        return _renderers[key]


def release_all() -> None:
    """Drop every renderer (on unregister, or to free device memory)."""
    with _lock:
        for renderer, _ in _renderers.values():
            if renderer is not None:
                renderer.release()
        _renderers.clear()
