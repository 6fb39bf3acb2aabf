"""EVIC (thesis Figure 3) as an OpenCL kernel that agrees with the numpy reference.

``kernels/evic.cl`` runs the two passes of Figure 3 over the voxels in storage order: pass 1
sums the values (and finds their range), pass 2 counts the pairs whose difference exceeds the
mean.  Each pass writes one partial per work-group and the host adds them exactly.

Agreement with :func:`addon.core.measure.evic.evic` (voxel order):

* integer data (every dtype up to 64 bits, values below ``2**62``): the kernel works on the
  stored integers, the sums are exact (``long`` partials added as Python integers) and the test
  is ``diff > floor(sum / count)`` as in the reference, so every count is **identical**;
* float data and the rare integer cases the reference also treats as float (a non-integral
  window, values beyond ``2**62``): values are converted, clipped and offset in float64 with the
  reference's operations in its order, so every difference is bit-identical; only the sum's order
  differs, which moves the threshold by a few ulps and can flip only a pair whose difference
  equals the mean to within those ulps (none in the tests).  A device without ``cl_khr_fp64``
  falls back to numpy for these, and says so in ``options["fallback"]`` and a warning.
"""

from __future__ import annotations

import logging
import math
import threading
import warnings

import numpy as np

from ..errors import DeviceError, SettingsError
from ..opencl.devices import POCL_PLATFORM, choose_device, import_pyopencl
from ..opencl.programs import PROGRAMS
from ..volumes.volume import Volume
from .evic import evic
from .evic_counting import INTENSITIES, EvicResult, intensity_units, is_integral

log = logging.getLogger(__name__)

#: storage dtype -> (OpenCL type, its min, its max, difference type, lane-sum type).  Differences
#: are as narrow as the data allows: 16 short lanes of an 8-bit volume fill one AVX2 register.
STORAGE = {
    np.dtype(np.uint8): ("uchar", "0", "UCHAR_MAX", "short", "ushort"),
    np.dtype(np.int8): ("char", "CHAR_MIN", "CHAR_MAX", "short", "short"),
    np.dtype(np.uint16): ("ushort", "0", "USHRT_MAX", "int", "int"),
    np.dtype(np.int16): ("short", "SHRT_MIN", "SHRT_MAX", "int", "int"),
    np.dtype(np.uint32): ("uint", "0", "UINT_MAX", "long", "long"),
    np.dtype(np.int32): ("int", "INT_MIN", "INT_MAX", "long", "long"),
    np.dtype(np.uint64): ("ulong", "0", "ULONG_MAX", "long", "long"),
    np.dtype(np.int64): ("long", "LONG_MIN", "LONG_MAX", "long", "long"),
    np.dtype(np.float32): ("float", "-INFINITY", "INFINITY", "double", "double"),
    np.dtype(np.float64): ("double", "-INFINITY", "INFINITY", "double", "double"),
}
#: Voxels per work-item on a CPU: one long contiguous loop per core streams well (see evic.cl);
#: at most 4096 so a 16-lane int sum of 16-bit data cannot overflow.
RUN_CPU = 4096
#: Shorter runs elsewhere, so a GPU has enough work-items (not measured: no GPU here).
RUN_OTHER = 256
#: Work-group size (a power of two, reduced in local memory).
WORK_GROUP = 64
#: Largest device buffer per chunk; bigger volumes go in chunks that carry one voxel of overlap.
MAX_CHUNK_BYTES = 1 << 30

_SESSIONS: dict[tuple, tuple] = {}
_SESSIONS_LOCK = threading.Lock()
#: (program, kernel name) -> kernel.  pyopencl's first set_args of a new Kernel object looks up its
#: argument handler in an on-disk cache (about 1 ms), so kernels are made once; _LAUNCH_LOCK
#: serialises set_args + enqueue, the one part of a shared kernel object that is not thread-safe.
_KERNELS: dict[tuple, object] = {}
_LAUNCH_LOCK = threading.Lock()


def evic_opencl(volume, *, intensities: str = "normalized", absolute: bool = False, wrap_rows: bool = True,
                order: str = "voxel", slices: int | None = None, device=None, context=None) -> EvicResult:
    """EVIC in voxel order on an OpenCL device; the same result as :func:`addon.core.measure.evic.evic`.

    Parameters
    ----------
    volume : Volume or numpy.ndarray
        The volume (an array is wrapped in a :class:`Volume` with its finite range).
    intensities, absolute, wrap_rows, slices
        As for :func:`addon.core.measure.evic.evic`.
    order : {"voxel"}
        Only voxel order runs here; sample order stays with the numpy reference.
    device : pyopencl.Device or str, optional
        The device, or a :func:`choose_device` spec; default: :func:`choose_device`.
    context : pyopencl.Context, optional
        A context to run in (its first device unless ``device`` is given).

    Returns
    -------
    EvicResult
        ``options`` adds ``backend`` (``"opencl"``, or ``"numpy"`` with ``fallback`` saying why),
        ``device``, ``build_options``, ``arithmetic`` (``"int64-exact"`` or ``"float64"``),
        ``storage`` (the dtype on the device), ``chunks`` and ``host_memory`` (how the device reads
        the voxels: in place, in place after a copy to its alignment, or copied to the device).
    """
    if intensities not in INTENSITIES:
        raise SettingsError(f"EVIC intensities must be one of {', '.join(INTENSITIES)}; got {intensities!r}")
    if order != "voxel":
        raise SettingsError(f"the OpenCL EVIC runs in voxel order only; use addon.core.measure.evic.evic for order={order!r}")
    if slices is not None and (not isinstance(slices, int) or slices < 1):
        raise SettingsError(f"EVIC slices must be a positive integer; got {slices!r}")
    vol = volume if isinstance(volume, Volume) else Volume(volume, name="array")
    ctx, queue, dev = _session(device, context)
    options = {"intensities": intensities, "absolute": bool(absolute), "wrap_rows": bool(wrap_rows),
               "order": "voxel", "backend": "opencl", "device": dev.name.strip()}
    data = vol.data
    if data.dtype not in STORAGE:  # float16 -> float32 is exact; the reference casts others to float64 too
        data = data.astype(np.float32 if data.dtype == np.float16 else np.float64)
    runner = _Runner(ctx, queue, dev, np.ascontiguousarray(data).reshape(-1))
    options.update(storage=str(data.dtype), chunks=len(runner.chunks))
    nz, ny, nx = data.shape
    slices = slices or nz
    total_pairs = data.size - 1 if wrap_rows else nz * ny * (nx - 1)

    if runner.integer_storage:
        total, count, data_lo, data_hi = runner.sums(False, 0.0, None)
        offset, scale, clip = intensity_units(vol, intensities, float(data_lo), float(data_hi))
        exact = max(abs(float(data_lo)), abs(float(data_hi))) < 2.0**62 and is_integral(offset, *(clip or ()))
    else:
        exact = False
        offset, scale, clip = intensity_units(vol, intensities, *vol.value_range)  # a guess at the finite range
    if exact:
        if clip is not None:
            total = runner.sums(False, 0.0, clip)[0]
        total -= count * int(offset)
        cut = total // count  # for integer diffs, diff > total / count <=> diff > floor(total / count)
        changes, _ = runner.pairs(False, 0.0, clip, cut, absolute, wrap_rows, nx)
        threshold = (total / count) * scale
        options.update(arithmetic="int64-exact", build_options=runner.build_options, host_memory=runner.host_memory)
        return EvicResult(changes / slices, threshold, changes, slices, total_pairs, 0, 0, options)

    if not runner.fp64:
        reason = (f"device {options['device']!r} has no cl_khr_fp64: this volume needs float64 sums, so EVIC "
                  f"ran in numpy instead")
        log.warning(reason)
        warnings.warn(reason, RuntimeWarning, stacklevel=2)
        res = evic(vol, intensities=intensities, absolute=absolute, wrap_rows=wrap_rows, slices=slices)
        res.options.update(backend="numpy", fallback=reason, device=options["device"])
        return res
    total, count, data_lo, data_hi = runner.sums(True, offset, clip)
    if not runner.integer_storage and count:
        actual = intensity_units(vol, intensities, data_lo, data_hi)
        if actual != (offset, scale, clip):  # the value range was not the data's own: sum again
            offset, scale, clip = actual
            total, count = runner.sums(True, offset, clip)[:2]
    nan_excluded = data.size - count
    options.update(arithmetic="float64", build_options=runner.build_options, host_memory=runner.host_memory)
    if count == 0:
        return EvicResult(0.0, float("nan"), 0, slices, 0, nan_excluded, 0, options)
    cut = total / count
    changes, valid = runner.pairs(True, offset, clip, cut, absolute, wrap_rows, nx)
    return EvicResult(changes / slices, cut * scale, changes, slices, valid, nan_excluded, total_pairs - valid,
                      options)


def _session(device, context) -> tuple:
    """``(context, queue, device)``, made once per device (or given context) and kept for the process."""
    cl = import_pyopencl()
    if context is None and (device is None or isinstance(device, str)):
        device = choose_device(device).device
    with _SESSIONS_LOCK:
        if context is not None:
            dev = device if device is not None and not isinstance(device, str) else context.devices[0]
            key = ("context", context.int_ptr, dev.int_ptr)
        else:
            dev = device
            key = ("device", dev.int_ptr)
        cached = _SESSIONS.get(key)
        if cached is None:
            try:
                ctx = context if context is not None else cl.Context([dev])
                cached = (ctx, cl.CommandQueue(ctx, dev), dev)
            except cl.Error as exc:
                raise DeviceError(f"cannot open OpenCL device {dev.name.strip()!r} for EVIC: {exc}") from None
            _SESSIONS[key] = cached
        return cached


class _Runner:
    """The two kernels over one flat volume, chunked when it exceeds a device buffer."""

    def __init__(self, ctx, queue, device, flat: np.ndarray) -> None:
        self.cl = import_pyopencl()
        self.ctx, self.queue, self.device, self.flat = ctx, queue, device, flat
        self.integer_storage = bool(np.issubdtype(flat.dtype, np.integer))
        self.fp64 = "cl_khr_fp64" in device.extensions
        self.cpu = bool(device.type & self.cl.device_type.CPU)
        self.run = RUN_CPU if self.cpu else RUN_OTHER
        self.wg = 1 << (min(WORK_GROUP, int(device.max_work_group_size)).bit_length() - 1)
        limit = max(1, min(MAX_CHUNK_BYTES, int(device.max_mem_alloc_size)) // flat.itemsize - 1)
        self.chunks = [(z, min(z + limit, flat.size)) for z in range(0, flat.size, limit)]
        self.build_options: list[str] = []
        self._parts: list[np.ndarray] | None = None
        self.host_memory = "copied to the device" if not self.cpu else "read in place"

    def _kernel(self, float_path: bool, name: str):
        ocl, lo, hi, diff, lane = STORAGE[self.flat.dtype]
        defines = {"VOXEL": ocl, "VOXEL_MIN": lo, "VOXEL_MAX": hi, "FLOAT_PATH": int(float_path),
                   "DIFF": diff if not float_path else "double", "LANE": lane if not float_path else "double",
                   "SPLIT_SUM": int(self.flat.itemsize == 8 and not float_path), "RUN": self.run, "WG": self.wg}
        built = PROGRAMS.get(self.ctx, "evic.cl", defines, "evic_sums")
        self.build_options = list(built.options)
        key = (id(built.program), name)
        with _LAUNCH_LOCK:
            if key not in _KERNELS:
                _KERNELS[key] = built.kernel if name == "evic_sums" else self.cl.Kernel(built.program, name)
            return _KERNELS[key]

    def _host_parts(self) -> list[np.ndarray]:
        """Each chunk's voxels as the device will read them, made once for all passes.

        On a CPU device the kernel reads host memory in place (``USE_HOST_PTR``).  Intel's CPU
        runtime does so only for memory aligned to the device's ``CL_DEVICE_MEM_BASE_ADDR_ALIGN``
        (128 bytes) and copies an unaligned buffer at every launch instead; numpy's large arrays
        start 16 bytes into a page, so a volume read from a file nearly always is unaligned.  There
        EVIC of the 8 MB engine CT took 20 to 24 ms unaligned against 1.7 ms aligned (AMD EPYC, 2
        cores).  PoCL reads either in place at the same speed, and a copy would only cost it time
        (the abdomen CT's EVIC 1.4 ms -> 2.8 ms), so on every CPU driver but PoCL an unaligned chunk
        is copied once, here, into aligned memory.
        """
        if self._parts is None:
            pocl = self.device.platform.name.strip() == POCL_PLATFORM
            align = max(1, int(self.device.mem_base_addr_align) // 8) if self.cpu and not pocl else 1
            parts, copied = [], 0
            for start, stop in self.chunks:
                part = self.flat[max(start - 1, 0):stop]  # a later chunk carries the last voxel before it
                if part.ctypes.data % align:
                    part = aligned_copy(part, align)
                    copied += 1
                parts.append(part)
            self._parts = parts
            if copied:
                self.host_memory = f"read in place after a copy to {align}-byte alignment ({copied} of {len(parts)} chunks)"
                log.debug("EVIC: %s", self.host_memory)
        return self._parts

    def _buffers(self):
        """Per chunk: (device buffer from voxel ``base``, voxels in it, index of its first own voxel)."""
        mf = self.cl.mem_flags
        # On a CPU device the kernel reads the (aligned) host memory in place; elsewhere it is copied over.
        flags = mf.READ_ONLY | (mf.USE_HOST_PTR if self.cpu else mf.COPY_HOST_PTR)
        for (start, _), part in zip(self.chunks, self._host_parts()):
            base = max(start - 1, 0)
            yield self.cl.Buffer(self.ctx, flags, hostbuf=part), base, part.size, start - base

    def _launch(self, kernel, n: int, args: list, outs: list[np.dtype]) -> list[np.ndarray]:
        cl = self.cl
        groups = max(1, -(-n // (self.run * self.wg)))
        bufs = [cl.Buffer(self.ctx, cl.mem_flags.WRITE_ONLY, groups * np.dtype(dt).itemsize) for dt in outs]
        with _LAUNCH_LOCK:
            kernel.set_args(*args, *bufs)
            cl.enqueue_nd_range_kernel(self.queue, kernel, (groups * self.wg,), (self.wg,))
        host = [np.empty(groups, dtype=dt) for dt in outs]
        for h, b in zip(host, bufs):
            cl.enqueue_copy(self.queue, h, b, is_blocking=False)
        self.queue.finish()
        return host

    def _bounds(self, float_path: bool, clip) -> tuple:
        """Clip bounds as kernel scalars: float64 (±inf for none), or clamped to the storage range."""
        if float_path:
            lo, hi = clip if clip is not None else (-math.inf, math.inf)
            return np.float64(lo), np.float64(hi)
        info = np.iinfo(self.flat.dtype)
        lo, hi = clip if clip is not None else (info.min, info.max)
        kind = self.flat.dtype.type
        return kind(min(max(int(lo), info.min), info.max)), kind(min(max(int(hi), info.min), info.max))

    def sums(self, float_path: bool, offset: float, clip) -> tuple:
        """Pass 1: ``(sum of clip(v) - offset, finite count, min, max)``; exact Python ints when integer."""
        kernel = self._kernel(float_path, "evic_sums")
        clo, chi = self._bounds(float_path, clip)
        scalars = [np.float64(offset), clo, chi] if float_path else [clo, chi, np.int32(clip is not None)]
        outs = [np.float64, np.int64, np.float64, np.float64] if float_path else \
            [np.int64, np.int64, self.flat.dtype, self.flat.dtype]
        parts, lows, highs = [], [], []
        count = 0
        for buf, _, n, first in self._buffers():
            s, aux, lo, hi = self._launch(kernel, n, [buf, np.uint64(first), np.uint64(n), *scalars], outs)
            buf.release()
            lows.append(lo.min())
            highs.append(hi.max())
            if float_path:
                parts += s.tolist()
                count += int(aux.sum())
            else:  # 64-bit storage sums v >> 31 and v & 0x7fffffff apart; recombine exactly
                parts.append((sum(s.tolist()) << 31) + sum(aux.tolist()) if self.flat.itemsize == 8
                             else sum(s.tolist()))
        if not float_path:
            total = sum(parts)
            if clip is not None:  # a window beyond the storage range: every voxel clips to one constant
                info = np.iinfo(self.flat.dtype)
                total += self.flat.size * (int(clip[0]) - info.max if clip[0] > info.max else
                                           int(clip[1]) - info.min if clip[1] < info.min else 0)
            return total, self.flat.size, int(min(lows)), int(max(highs))
        lo, hi = float(min(lows)), float(max(highs))
        return math.fsum(parts), count, *((lo, hi) if count else (0.0, 0.0))

    def pairs(self, float_path: bool, offset: float, clip, cut, absolute: bool, wrap: bool, nx: int) -> tuple:
        """Pass 2: ``(region changes, pairs of finite values)`` (the second is 0 on the integer path)."""
        kernel = self._kernel(float_path, "evic_pairs")
        clo, chi = self._bounds(float_path, clip)
        if float_path:
            scalars = [np.float64(offset), clo, chi, np.float64(cut)]
        else:
            diff = np.dtype({"short": np.int16, "int": np.int32, "long": np.int64}[STORAGE[self.flat.dtype][3]])
            info = np.iinfo(diff)  # every difference fits, so clamping the threshold keeps each test
            scalars = [clo, chi, np.int32(clip is not None), diff.type(min(max(cut, info.min), info.max))]
        changes = valid = 0
        for buf, base, n, _ in self._buffers():
            c, v = self._launch(kernel, n, [buf, np.uint64(n), np.uint64(base), np.uint64(nx), *scalars,
                                            np.int32(absolute), np.int32(wrap)], [np.int64, np.int64])
            buf.release()
            changes += int(c.sum())
            valid += int(v.sum())
        return changes, valid


def aligned_copy(array: np.ndarray, align: int) -> np.ndarray:
    """A C-contiguous copy of ``array`` whose data starts at a multiple of ``align`` bytes."""
    raw = np.empty(array.nbytes + align, dtype=np.uint8)
    start = (-raw.ctypes.data) % align
    out = raw[start:start + array.nbytes].view(array.dtype).reshape(array.shape)
    out[...] = array
    return out


def evic_on_device(volume, device_spec: str | None = None, **options) -> EvicResult:
    """EVIC for callers that just want the number: the OpenCL kernel on the parallel device.

    Sample order, or no usable OpenCL device, falls back to the numpy
    reference (the same counts), and ``options["fallback"]`` says why.  A sparse
    volume runs the numpy brick-by-brick path (:mod:`~.evic_sparse`), which
    never makes the box dense; ``options["backend"]`` says so.
    """
    from ..render.pool import parallel_renderer

    if options.get("order", "voxel") != "voxel":
        return evic(volume, **options)
    if getattr(volume, "layout", "dense") == "sparse":
        result = evic(volume, **options)
        result.options.update(fallback="sparse volume: EVIC runs brick by brick in numpy, the box is never "
                                       "made dense")
        return result
    try:
        renderer, _ = parallel_renderer(device_spec)
    except DeviceError as exc:
        result = evic(volume, **options)
        result.options.update(backend="numpy", fallback=f"no OpenCL device: {exc}")
        return result
    return evic_opencl(volume, device=renderer.device, context=renderer.context, **options)
