"""The one kernel loader: builds each (device, kernel file, options) once and caches it.

Sources live in ``kernels/`` at the extension's root, with the shared header
``volray.h`` reached through ``-I``.  Every build's options are logged and
returned so results can say exactly what ran.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path

from ..errors import KernelBuildError
from .devices import import_pyopencl

log = logging.getLogger(__name__)

#: ``kernels/`` beside ``addon/``: the same in the source tree and in the installed zip.
KERNEL_DIR = Path(__file__).resolve().parents[3] / "kernels"


@dataclass(frozen=True)
class BuiltKernel:
    """A built kernel and what it was built from."""

    kernel: object
    program: object
    source: str
    options: tuple[str, ...]
    build_log: str


class ProgramCache:
    """Builds OpenCL programs on first use and keeps them per (context, file, options).

    One instance serves the whole process; the lock keeps two callers from
    building the same program twice.
    """

    def __init__(self) -> None:
        self._built: dict[tuple, BuiltKernel] = {}
        self._lock = threading.Lock()
        self.builds = 0  # how many programs were compiled (tests assert reuse)

    def get(self, context, source_name: str, defines: dict[str, object], kernel_name: str = "render",
            prelude: str = "") -> BuiltKernel:
        """The kernel ``kernel_name`` of ``kernels/<source_name>`` built with ``defines``.

        ``prelude`` is source put before the file's own: generated code (the material model's
        ``MATERIAL_EVAL``); it is part of the cache key, and the build options say its hash.

        Raises
        ------
        KernelBuildError
            With the compiler's log when the build fails.
        """
        # No -cl-fast-relaxed-math: it implies finite-math-only, and the kernels
        # rely on isnan() to keep NaN voxels transparent.
        options = tuple(f"-D{k}={v}" for k, v in sorted(defines.items())) + ("-I", str(KERNEL_DIR))
        key = (id(context), source_name, options, kernel_name, prelude)
        with self._lock:
            cached = self._built.get(key)
            if cached is not None:
                return cached
            built = self._build(context, source_name, options, kernel_name, prelude)
            self._built[key] = built
            return built

    def _build(self, context, source_name: str, options: tuple[str, ...], kernel_name: str,
               prelude: str = "") -> BuiltKernel:
        cl = import_pyopencl()
        path = KERNEL_DIR / source_name
        try:
            source = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise KernelBuildError(f"kernel source {path} is missing ({exc.strerror}); reinstall the extension") from None
        if prelude:
            source = prelude + "\n#line 1\n" + source
        program = cl.Program(context, source)
        try:
            program.build(options=list(options))
        except cl.RuntimeError as exc:
            raise KernelBuildError(f"building {source_name} with {' '.join(options)} failed:\n{exc}") from None
        logs = []
        for device in context.devices:
            text = program.get_build_info(device, cl.program_build_info.LOG).strip()
            if text:
                logs.append(text)
        self.builds += 1
        log.info("built %s for %s with %s", source_name, [d.name.strip() for d in context.devices], " ".join(options))
        return BuiltKernel(cl.Kernel(program, kernel_name), program, source_name, options, "\n".join(logs))

    def clear(self) -> None:
        """Forget every program (their device memory goes with them)."""
        with self._lock:
            self._built.clear()


def launch(cl, queue, kernel, global_size, local_size=None) -> float:
    """Run ``kernel`` (its arguments already set) to completion; its device seconds from the profiling
    event, which leave out the host's enqueue and the wait (``queue`` needs ``PROFILING_ENABLE``)."""
    event = cl.enqueue_nd_range_kernel(queue, kernel, tuple(global_size), local_size)
    event.wait()
    return (event.profile.end - event.profile.start) * 1e-9


#: The process-wide cache.
PROGRAMS = ProgramCache()
