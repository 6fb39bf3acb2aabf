"""The dense layout's gradient volume: each voxel's central differences, built on the device once per volume.

Shading needs the gradient at every shaded sample.  Six trilinear reads (48 voxel fetches) give it
exactly; so does one trilinear read of the voxels' own central differences, because trilinear
interpolation commutes with a shift by one voxel (``kernels/dense.h``, ``docs/model.md``).  The
second costs eight fetches of a 4-vector, and the image stays the same to float rounding.

The volume is compact where that is exact: ``short4`` (8 bytes a voxel) holds the raw differences
of any integer volume whose value span fits 15 bits (every 8-bit and 12-bit CT), ``float4`` (16
bytes) the differences of 0..1 values otherwise.  When it would not fit the device (or the share of
its memory it may take), the kernels fall back to six reads and the render says so.

A ``short4`` record has a spare ``w``.  *Fused* records keep the voxel's raw 16-bit value there,
so a sample reads its eight corners' records instead of eight values and its shading reuses them
(``-DGRADIENT_FUSED=1``; the image is the same).  That trades a 2-byte load for an 8-byte one on
every sample, transparent ones included, for no second load on shaded ones.  An 8-bit volume's
``uint`` records (three 10-bit fields) have no room left, so fusing widens them to ``short4``
(8 bytes a voxel instead of 4 + 1), and only where the wider records fit.  Which wins depends on
the driver and the records, so the renderer follows what ``bench/drivers.py`` measured per
separate records' type (:func:`~..opencl.devices.preferred_records`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace

import numpy as np

from ..opencl.programs import launch

log = logging.getLogger(__name__)

#: Largest share of the device's global memory the gradient volume may take.
MEMORY_SHARE = 0.25


@dataclass(frozen=True)
class GradientPlan:
    """How a volume's gradient volume is stored, or why there is none.

    Attributes
    ----------
    cl_type : str or None
        ``"short4"`` or ``"float4"``; ``None`` when the kernels read six samples instead.
    raw : bool
        The differences are of the raw integers (the shading scales them by the value scale).
    nbytes : int
        Device bytes it takes (0 when there is none).
    reason : str
        Why this storage, or why none.
    fused : bool
        Each ``short4`` record's ``w`` holds the voxel's raw value, and the kernels sample from the
        records (``-DGRADIENT_FUSED=1``).
    """

    cl_type: str | None
    raw: bool
    nbytes: int
    reason: str
    fused: bool = False

    def unit_scale(self, scale: float) -> float:
        """Factor from the stored differences to differences of 0..1 values (``scale``: the value scale)."""
        return scale if self.raw else 1.0


#: Bytes of each OpenCL value type the values are stored as.
VOXEL_BYTES = {"uchar": 1, "short": 2, "ushort": 2, "float": 4}
#: Value types whose raw bits a fused ``short4`` record's ``w`` holds (an 8-bit value widened to 16 bits).
FUSABLE_VALUES = ("uchar", "short", "ushort")


def plan_gradient(storage: dict, voxels: int, limit_bytes: int, global_mem_bytes: int,
                  fuse: bool = False) -> GradientPlan:
    """Choose the gradient volume's storage for an uploaded dense volume.

    Parameters
    ----------
    storage : dict
        The renderer's storage record: ``type`` (OpenCL type of the values), ``windowed`` and
        ``raw_span`` (largest minus smallest raw value, integer storage only).
    voxels : int
        Voxels of the box.
    limit_bytes, global_mem_bytes : int
        The device's largest buffer and its whole memory.
    fuse : bool
        Fuse the values into the records where they fit: ``short4`` records of a ``short`` or
        ``ushort`` volume, and of a ``uchar`` volume, whose three 10-bit fields (``uint``) leave
        no room for its value, so fusing widens its records to ``short4`` (8 bytes a voxel
        instead of 4 + 1); the caller decides whether fusing pays on its device.
    """
    if fuse and storage["type"] in FUSABLE_VALUES:
        fused = _plan(storage, voxels, limit_bytes, global_mem_bytes, widen=True)
        if fused.cl_type == "short4":
            return replace(fused, fused=True, reason=fused.reason + "; fused: each record also holds its voxel's "
                           "value, which the samples read")
        separate = _plan(storage, voxels, limit_bytes, global_mem_bytes)
        if fused.cl_type is None and separate.cl_type is not None:  # widened, the records would not fit
            return replace(separate, reason=f"{separate.reason}; not fused: {fused.reason.split(':', 1)[0]}")
        return separate
    return _plan(storage, voxels, limit_bytes, global_mem_bytes)


def _plan(storage: dict, voxels: int, limit_bytes: int, global_mem_bytes: int, widen: bool = False) -> GradientPlan:
    """:func:`plan_gradient` without fusing; ``widen`` gives 8-bit values ``short4`` records instead of ``uint``."""
    integer = storage["type"] != "float"
    windowed = storage["windowed"]
    span = storage.get("raw_span", 1 << 16)
    if integer and not windowed and span <= 511 and not widen:
        cl_type, raw, why = "uint", True, "raw integer differences fit three 10-bit fields (exact)"
    elif integer and not windowed and span <= 32767:
        cl_type, raw, why = "short4", True, "raw integer differences fit 16 bits (exact)"
    elif integer and not windowed:
        cl_type, raw, why = "float4", True, "raw differences exceed 16 bits"
    else:
        cl_type, raw = "float4", False
        why = "a window clamps each voxel" if windowed else "float32 values"
    nbytes = voxels * {"uint": 4, "short4": 8, "float4": 16}[cl_type]
    budget = min(limit_bytes, int(global_mem_bytes * MEMORY_SHARE))
    if nbytes > budget:
        return GradientPlan(None, False, 0,
                            f"gradient volume ({nbytes / 2**20:.0f} MiB of {cl_type}) exceeds {budget / 2**20:.0f} MiB "
                            f"(the device's largest buffer, or {MEMORY_SHARE:.0%} of its memory): six reads per "
                            "shaded sample")
    return GradientPlan(cl_type, raw, nbytes, f"{cl_type}: {why}")


def build_gradient(cl, context, queue, programs, vol_buf, storage: dict, shape_xyz, scale: float, offset: float,
                   plan: GradientPlan, params_dtype) -> tuple[object, float]:
    """Build the gradient volume on the device with ``kernels/gradient.cl``.

    Returns
    -------
    (pyopencl.Buffer, float)
        The buffer and the seconds the kernel took.
    """
    params = np.zeros((), dtype=params_dtype)
    params["dims"] = (*shape_xyz, 0)
    params["misc"] = (0.0, 0.0, scale, offset)
    defines = {"VOXEL_T": storage["type"], "VOXEL_FLOAT": int(storage["type"] == "float"),
               "VOXEL_WINDOWED": int(storage["windowed"]), "GRAD_T": plan.cl_type, "GRAD_RAW": int(plan.raw),
               "GRAD_PACKED": int(plan.cl_type == "uint"), "GRADIENT_FUSED": int(plan.fused),
               "VOXEL_BYTES": VOXEL_BYTES[storage["type"]]}
    built = programs.get(context, "gradient.cl", defines, kernel_name="gradient")
    buf = cl.Buffer(context, cl.mem_flags.READ_WRITE, size=max(plan.nbytes, 16))
    t0 = time.perf_counter()
    built.kernel.set_args(vol_buf, params, buf)
    seconds = launch(cl, queue, built.kernel, [int(n) for n in shape_xyz])
    log.info("gradient volume %s of %s: %.1f MiB in %.3f s (%.3f s wall)", plan.cl_type,
             "x".join(map(str, shape_xyz)), plan.nbytes / 2**20, seconds, time.perf_counter() - t0)
    return buf, seconds
