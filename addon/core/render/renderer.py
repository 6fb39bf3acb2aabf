"""Drives the ray-casting kernels on one OpenCL device.

A :class:`Renderer` owns a context and a profiling queue and keeps what can be
reused between renders: the volume on the device (in its smallest exact type),
the brick min/max table (per volume and brick size), the brick visibility and
the step table (per transfer function and step), and the output buffers.

Two device layouts (``docs/model.md``): *dense*, the whole box, and *sparse*,
an atlas of the non-constant 8^3 bricks with a two-level index.  A
:class:`~..volumes.volume.Volume` renders dense and a :class:`~..volumes.sparse.SparseVolume`
sparse unless the settings ask otherwise; AUTO chooses from what it measures.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..errors import DeviceError, KernelBuildError, SettingsError, VolrayError
from ..look.transfer import LUT_SIZE, TransferFunction, visible_span
from ..opencl.devices import (
    POCL_PLATFORM,
    PacketChoice,
    describe,
    import_pyopencl,
    preferred_lanes,
    preferred_packet,
    preferred_records,
    preferred_storage,
)
from ..opencl.programs import PROGRAMS, ProgramCache, launch
from ..volumes.bricks import (
    brick_ranges,
    device_value_error,
    macrocell_visible,
    slot_ranges,
    visible_box,
    visible_bricks,
)
from ..volumes.sparse import STORED_VOXELS, from_dense
from ..volumes.volume import Volume
from . import auto
from .camera import Camera, box_footprint
from .gradients import FUSABLE_VALUES, GradientPlan, build_gradient, plan_gradient
from .settings import AUTO, RenderSettings, check_variant

log = logging.getLogger(__name__)

_F4 = (np.float32, 4)
_I4 = (np.int32, 4)
#: Mirror of ``Params`` in kernels/volray.h (float4/int4 only: no padding anywhere).
PARAMS_DTYPE = np.dtype([
    ("eye", _F4), ("forward", _F4), ("right", _F4), ("up", _F4), ("box_min", _F4), ("box_max", _F4),
    ("spacing", _F4), ("origin", _F4), ("shading", _F4), ("misc", _F4),
    ("dims", _I4), ("image", _I4), ("rect", _I4), ("bricks", _I4), ("lead", _I4), ("cells", _I4),
    ("grad", _F4), ("span", _F4), ("clip_lo", _F4), ("clip_hi", _F4),
])

#: Largest number of slots the kernels address: slot * 729 + 728 must fit a 32-bit int.
MAX_SLOTS = (2**31 - 1) // STORED_VOXELS

#: Bricks per macrocell edge (as a power of two): the coarse level ESS and FAST test first on the
#: dense layout, 4^3 bricks of 8^3 voxels (32^3 voxels), like OSPRay's and pbrt-v4's coarse grids.
MACROCELL_LOG2 = 2

#: Rays per work-item that ``kernels/lanes.h`` builds: one, or a vector register of them (16: AVX-512).
LANE_COUNTS = (1, 4, 8, 16)

#: The kernels that cut their rays to the box of the visible bricks (``clip_packet``): the ones that
#: skip empty space.  The others march the whole box, as their definitions say.
CLIPPED_VARIANTS = frozenset({"ESS", "FAST"})

#: The cut of a volume with nothing visible: a box outside its own, which every ray misses.
NOTHING_VISIBLE = ((-1.5,) * 3, (-1.5,) * 3)

#: Kernel file of each variant.
SOURCES = {"BVR": "bvr.cl", "ERT": "ert.cl", "ESS": "ess.cl", "TVS": "tvs.cl", "RBDV": "rbdv.cl", "DELAY": "delay.cl",
           "FAST": "fast.cl"}

#: DELAY on one ray per work-item (GPUs): the kernel that votes over the work-group instead of a
#: packet's lanes, and the group it votes over (64 work-items: two warps of 32, one wavefront of 64).
DELAY_GROUP_SOURCE = "delay_group.cl"
DELAY_GROUP_SHAPE = (8, 8)

#: Work-group shape the renderer gives PoCL when the caller names none.  PoCL 3.0's own choice
#: crashed the process (segfault in the kernel) at 8 lanes for some launch shapes: the abdomen CT
#: at 256^2 and 512^2 without the footprint rectangle, on an AMD EPYC (Zen, AVX2); every explicit
#: shape tried, (8, 8), (16, 16), (64, 1) and (1, 64), ran, and (8, 8) measured as fast as PoCL's
#: choice within the noise (FAST and AUTO on both CTs).
POCL_LOCAL_SIZE = (8, 8)

#: Integer dtypes kept as integers on the device, with the OpenCL type that holds them.
_INT_STORAGE = ((np.uint8, "uchar"), (np.uint16, "ushort"), (np.int16, "short"))


@dataclass
class RenderResult:
    """One render: the image, what the kernel counted, and how long it took."""

    image: np.ndarray
    variant: str
    counters: dict
    kernel_s: float
    wall_s: float
    device: str
    build_options: list[str]
    storage: dict
    rect: tuple[int, int, int, int]
    notes: list[str] = field(default_factory=list)
    auto: dict | None = None  # AUTO's choice, measurements and reasons
    layout: str = "dense"  # the device layout that rendered: "dense" or "sparse"
    transmittance: np.ndarray | None = None  # the material model: (H, W, 3) what the world behind is seen through
    material: dict | None = None  # the material model: materials, lights, shadow volumes, the generated code


def default_local_size(device) -> tuple[int, int] | None:
    """The work-group shape of parallel launches when none is asked for: :data:`POCL_LOCAL_SIZE` on
    PoCL (whose own choice could crash), else ``None`` (the driver picks)."""
    if device.platform.name.strip() != POCL_PLATFORM:
        return None
    try:
        sizes = list(device.max_work_item_sizes)
        fits = (POCL_LOCAL_SIZE[0] * POCL_LOCAL_SIZE[1] <= device.max_work_group_size
                and POCL_LOCAL_SIZE[0] <= sizes[0] and POCL_LOCAL_SIZE[1] <= sizes[1])
    except (AttributeError, IndexError, TypeError):  # a device that does not say: let the driver pick
        fits = False
    return POCL_LOCAL_SIZE if fits else None


def lane_use(counts: np.ndarray, lanes: int, rows: int = 1) -> float | None:
    """Share of a render's packet lane-iterations that did work: what a lane refill could win back.

    ``counts`` is the kernel's ``(rows, columns, 4)`` counters of the rect (taken, shaded, jumps,
    stopped per pixel).  A live lane takes a sample or jumps on every trip of its packet's loop, and
    the loop runs until its last lane is done, so a packet of ``lanes`` pixels, ``lanes // rows``
    columns by ``rows`` rows of the rect (the packets over the rect's edges padded with idle lanes),
    makes as many trips as its busiest lane.  ``1 / lane_use`` bounds the speed-up of any scheme
    that hands idle lanes new rays.  ``None`` for one ray per work-item.
    """
    if lanes <= 1 or counts.size == 0:
        return None
    cols = lanes // rows
    height, width = counts.shape[:2]
    busy = np.zeros((-(-height // rows) * rows, -(-width // cols) * cols), dtype=np.int64)
    busy[:height, :width] = counts[..., 0].astype(np.int64) + counts[..., 2]
    packets = busy.reshape(busy.shape[0] // rows, rows, busy.shape[1] // cols, cols)
    trips = packets.max(axis=(1, 3)).sum()
    return float(busy.sum() / (lanes * trips)) if trips else None


def packet_global_size(rw: int, rh: int, lanes: int, rows: int,
                       local_size: tuple[int, int] | None) -> tuple[int, int]:
    """The launch size for a ``rw`` x ``rh`` rect: one work-item per packet (``lanes // rows`` x ``rows``
    pixels), rounded up to whole work-groups (OpenCL 1.2 needs uniform groups; work-items outside the
    rect write nothing)."""
    columns, rows = -(-rw // (lanes // rows)), -(-rh // rows)
    if local_size is None:
        return columns, rows
    lx, ly = local_size
    return -(-columns // lx) * lx, -(-rows // ly) * ly


def shininess_define(shininess: float) -> int:
    """``SHININESS_INT`` for a specular power: the integer when it is one (taken by squaring), else 0 (``pow``)."""
    return int(shininess) if float(shininess).is_integer() and 1 <= shininess <= 1024 else 0


def kernel_defines(storage: dict, gradient: GradientPlan | None, settings: RenderSettings, lanes: int,
                   sparse: bool = False, packet_rows: int = 1, table_span: bool = True) -> dict[str, object]:
    """The build options of ``kernels/volray.h`` for one render (``docs/model.md``; all are recorded).

    ``storage`` is the renderer's record of the uploaded values; ``gradient`` the plan of the gradient
    volume the kernels read, ``None`` for six reads per shaded sample; ``table_span``: packets outside
    the table's visible span skip the lookup (``LUT_SPAN``; off only to measure what it saves).
    """
    kind = gradient.cl_type if gradient is not None else None
    return {"VOXEL_T": storage["type"], "VOXEL_FLOAT": int(storage["type"] == "float"),
            "VOXEL_WINDOWED": int(storage["windowed"]), "LAYOUT_SPARSE": int(sparse),
            "LUT_SIZE": LUT_SIZE, "TVS_TEST_VALUE": int(settings.tvs_test == "value"), "LANES": int(lanes),
            "PACKET_ROWS": int(packet_rows), "GRADIENT_VOLUME": int(kind is not None), "GRAD_T": kind or "float4",
            "GRAD_PACKED": int(kind == "uint"), "GRAD_INT": int(kind == "short4"),
            "GRADIENT_FUSED": int(gradient is not None and gradient.fused),
            "VOXEL_SIGNED": int(storage["type"] == "short"),
            "SHININESS_INT": shininess_define(settings.shading.shininess), "LUT_SPAN": int(table_span)}


class DenseInputs(NamedTuple):
    """What the kernels read of a dense volume on the device, as :meth:`Renderer.render` uploads it."""

    vol: object          # pyopencl.Buffer of the values
    index: object        # the (unused) sparse index argument
    lut: object          # the step table
    grad: object | None  # the gradient volume, None for six reads
    gradient: GradientPlan | None
    storage: dict
    scale: float
    offset: float


def default_lanes(device) -> int:
    """Rays per work-item: what ``bench/drivers.py`` measured best for the device's driver
    (:func:`~..opencl.devices.preferred_lanes`: 1 on GPUs, whose hardware already runs work-items in warps)."""
    return preferred_lanes(device).lanes


def choose_storage(volume: Volume) -> tuple[np.ndarray, str, float, float, bool]:
    """The array the device holds, its OpenCL type, the scale/offset to 0..1, and whether it is windowed.

    Integer volumes stay integers when a 1-, 2-byte type holds every value
    exactly (a 512^3 uint8 CT needs 128 MiB, not 512 MiB); the kernel maps them
    to 0..1.  Anything else is normalised to float32 on the host, NaN kept.
    *Windowed* means some stored values fall outside the value range, so the
    kernel must clamp each voxel before interpolating.
    """
    return storage_for(volume.data, volume.value_range, volume.normalized)


def storage_for(values, value_range, normalized) -> tuple[np.ndarray, str, float, float, bool]:
    """:func:`choose_storage` for any array of raw values (the dense box or the sparse slots).

    ``normalized`` is called for the float32 form when no integer type holds the values.
    ``values`` needs ``dtype``, ``size``, ``min()``, ``max()`` and ``numpy.asarray``.
    """
    lo, hi = value_range
    scale = 1.0 / (hi - lo) if hi > lo else 0.0
    if np.issubdtype(values.dtype, np.integer) and values.size:
        dmin, dmax = int(values.min()), int(values.max())
        for np_type, cl_type in _INT_STORAGE:
            info = np.iinfo(np_type)
            if info.min <= dmin and dmax <= info.max:
                windowed = dmin < lo or dmax > hi
                return np.ascontiguousarray(values, dtype=np_type), cl_type, scale, -lo * scale, windowed
    return normalized(), "float", 1.0, 0.0, False


class _LazySlots:
    """A sparse volume's slots as :func:`storage_for` sees them, made into one array only when needed."""

    def __init__(self, volume) -> None:
        self.volume = volume
        self.dtype = volume.atlas.dtype
        self.size = volume.atlas.size + volume.constants.size

    def min(self):
        return self.volume.raw_extremes()[0]

    def max(self):
        return self.volume.raw_extremes()[1]

    def __array__(self, dtype=None, copy=None):
        slots = self.volume.slot_bricks()
        return slots if dtype is None else slots.astype(dtype, copy=False)


def _content_key(volume) -> tuple:
    """Identity of a volume's content for the device caches (volumes are treated as immutable)."""
    return volume.content_key()


def _table_key(table: np.ndarray) -> str:
    return hashlib.blake2b(table.tobytes(), digest_size=16).hexdigest()


def intersect(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """The overlap of two pixel rectangles ``(x0, y0, w, h)``; ``(0, 0, 0, 0)`` when they miss."""
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    return (x0, y0, x1 - x0, y1 - y0) if x1 > x0 and y1 > y0 else (0, 0, 0, 0)


def enclose(rects) -> tuple[int, int, int, int]:
    """The smallest pixel rectangle ``(x0, y0, w, h)`` holding every non-empty one of ``rects``;
    ``(0, 0, 0, 0)`` when there is none (every volume off screen)."""
    rects = [r for r in rects if r[2] and r[3]]
    if not rects:
        return (0, 0, 0, 0)
    x0, y0 = min(r[0] for r in rects), min(r[1] for r in rects)
    x1, y1 = max(r[0] + r[2] for r in rects), max(r[1] + r[3] for r in rects)
    return (x0, y0, x1 - x0, y1 - y0)


def cut_box(box, enabled: bool):
    """The box rays are cut to (index coordinates): ``None`` for the whole box when the cut is off,
    :data:`NOTHING_VISIBLE` when ``box`` (:func:`~..volumes.bricks.visible_box`) is ``None``, else ``box``."""
    if not enabled:
        return None
    return NOTHING_VISIBLE if box is None else box


def clip_footprint(basis, volume, clip) -> tuple[int, int, int, int]:
    """The pixel rectangle of the rays that can reach the cut box (of the whole box when ``clip`` is ``None``)."""
    if clip is None:
        return box_footprint(basis, volume.box_min, volume.box_max)
    if clip == NOTHING_VISIBLE:
        return 0, 0, 0, 0
    spacing, origin = np.asarray(volume.spacing), np.asarray(volume.origin)
    return box_footprint(basis, origin + np.asarray(clip[0]) * spacing, origin + np.asarray(clip[1]) * spacing)


def make_params(volume, basis, settings: RenderSettings, scale: float, offset: float, rect, brick_dims=None,
                gradient_units: float = 1.0, macrocell_log2: int = 0, *, table: np.ndarray,
                clip=None) -> np.ndarray:
    """The kernels' ``Params`` for one volume seen through ``basis`` (see ``kernels/volray.h``).

    ``gradient_units`` turns the gradient's raw differences into differences of 0..1 values: 1 for six
    trilinear reads (already 0..1), the value scale for a gradient volume of raw integer differences.
    ``macrocell_log2``: bricks per macrocell edge as a power of two (0: the macrocell is the brick).
    ``table``: the step table the kernels classify with, whose visible span they test first.
    ``clip``: ``(lo_xyz, hi_xyz)`` in index coordinates, the box empty space skipping rays are cut to
    (:func:`~..volumes.bricks.visible_box`); default the volume's whole box, which cuts nothing.
    """
    x0, y0, rw, rh = rect
    params = np.zeros((), dtype=PARAMS_DTYPE)
    params["eye"][:3], params["eye"][3] = basis.eye, float(basis.orthographic)
    params["forward"][:3], params["right"][:3], params["up"][:3] = basis.forward, basis.right, basis.up
    params["box_min"][:3], params["box_max"][:3] = volume.box_min, volume.box_max
    params["spacing"][:3], params["spacing"][3] = volume.spacing, volume.min_spacing
    params["origin"][:3], params["origin"][3] = volume.origin, settings.step * volume.min_spacing
    sh = settings.shading
    params["shading"] = (sh.ambient, sh.diffuse, sh.specular, sh.shininess)
    stop = np.inf if settings.ert_threshold >= 1.0 else -np.log1p(-settings.ert_threshold)
    params["misc"] = (sh.gradient_epsilon ** 2, stop, scale, offset)
    params["dims"] = (*volume.shape_xyz, settings.max_steps)
    # Central differences over two voxels, per smallest voxel, in float32 as the kernels multiply.
    spacing = np.asarray(volume.spacing, np.float32)
    params["grad"][:3] = np.float32(volume.min_spacing) / (np.float32(2.0) * spacing) * np.float32(gradient_units)
    params["image"] = (settings.width, settings.height, x0, y0)
    params["span"][:2] = visible_span(table)
    if clip is None:
        clip = ((-0.5,) * 3, tuple(float(n) - 0.5 for n in volume.shape_xyz))
    params["clip_lo"][:3], params["clip_hi"][:3] = clip
    if volume.layout == "sparse":
        params["rect"] = (rw, rh, 8, 0)
        params["lead"] = (*volume.lead, 0)
        params["cells"] = (*volume.cells_xyz, volume.top.size)
    else:
        params["rect"] = (rw, rh, settings.brick, 0)
        params["bricks"] = (brick_dims[2], brick_dims[1], brick_dims[0], macrocell_log2)
    return params


class Renderer:
    """Ray-casts volumes on one OpenCL device.

    Parameters
    ----------
    device : pyopencl.Device
        Where the kernels run.
    sequential : bool
        Launch one work-item per work-group (the sequential baseline on a
        one-compute-unit sub-device).
    local_size : tuple of int, optional
        Work-group shape for parallel launches; ``None``: :func:`default_local_size` (the driver
        picks, except on PoCL).
    footprint : bool
        Launch rays only over the screen rectangle of the volume's box (off:
        every pixel, to measure what the rectangle saves).
    compact_storage : bool, optional
        Keep integer volumes in their smallest exact type (``False``: normalised float32).  The default,
        ``None``, follows what ``bench/drivers.py`` measured on the device's driver for dense volumes
        of the same gradient type (:func:`~..opencl.devices.preferred_storage`): compact unless float32 was
        measured faster and fits; sparse volumes stay compact.
    lanes : int, optional
        Rays per work-item, one of :data:`LANE_COUNTS`; default :func:`default_lanes`, and 1 when
        sequential.
    max_alloc_bytes : int, optional
        Largest device buffer to allocate; default the device's ``CL_DEVICE_MAX_MEM_ALLOC_SIZE``
        (tests lower it to see the refusal).
    gradient_volume : bool
        Shade dense volumes from a precomputed gradient volume (``gradients.py``; off: six trilinear
        reads per shaded sample, to measure what it saves).  Sparse volumes always read six.
    macrocells : bool
        Test macrocells of 4^3 bricks before bricks on the dense layout (off: bricks only, to measure
        what the coarse level saves).
    delay_lanes : int, optional
        DELAY's threshold: lanes of a packet that must hold a visible sample before it shades;
        default half the lanes.  With one ray per work-item (GPUs, ``lanes=1`` in parallel) DELAY
        votes over the work-group instead (``kernels/delay_group.cl``, groups of
        :data:`DELAY_GROUP_SHAPE` unless ``local_size`` says otherwise): the threshold counts its
        work-items, default half the group.  The sequential baseline has groups of one, so there
        it shades at once (RBDV's rule).
    fused_records : bool or collection of str, optional
        Sample the integer gradient volume's records, which then also hold each voxel's value, and
        reuse them for the shading (``gradients.py``; the same image): ``short4`` records of 16-bit
        values, and 8-bit values' ``uint`` records, widened to ``short4`` to make room.  ``True``
        fuses both, ``False`` neither, a collection of those two type names the ones it names.  The
        default, ``None``, follows what ``bench/drivers.py`` measured on the device's driver per
        type (:func:`~..opencl.devices.preferred_records`): separate records unless fused ones were measured
        faster.  Needs a little-endian device; ``float4`` records are never fused.
    packet_rows : int, optional
        Rows of the image a packet's lanes cover (``lanes // packet_rows`` pixels each; a divisor of
        ``lanes``); default what ``bench/drivers.py`` measured for the driver
        (:func:`~..opencl.devices.preferred_packet`), one row where it measured nothing.  Every shape gives
        the same image; ignored with one ray per work-item.
    table_span : bool
        Classify a packet from the table only when one of its lanes lies inside the table's visible
        span (:func:`~..look.transfer.visible_span`; the same image).  Off: every sample reads the table,
        to measure what the test saves.
    visible_box : bool
        ESS and FAST (and AUTO, which runs one of them) cut each ray to the box of the visible bricks
        (:func:`~..volumes.bricks.visible_box`, :meth:`~..volumes.sparse.SparseVolume.visible_box`) and launch rays
        only over that box's screen rectangle; the same samples, the same image.  Scenes
        (:func:`~.scene_renderer.render_scene`) cut each volume's rays the same way.  Off: they
        walk the whole box, jumping its empty margin brick by brick, to measure what the cut saves.
    """

    def __init__(self, device, *, sequential: bool = False, local_size: tuple[int, int] | None = None,
                 programs: ProgramCache = PROGRAMS, footprint: bool = True, compact_storage: bool | None = None,
                 lanes: int | None = None, max_alloc_bytes: int | None = None,
                 gradient_volume: bool = True, macrocells: bool = True, delay_lanes: int | None = None,
                 packet_rows: int | None = None, fused_records: bool | Collection[str] | None = None,
                 table_span: bool = True, visible_box: bool = True) -> None:
        cl = import_pyopencl()
        self.cl = cl
        self.device = device
        self.sequential = sequential
        self.local_size = (1, 1) if sequential else (local_size or default_local_size(device))
        # The sequential baseline marches one ray per work-item; the parallel
        # build packs LANES rays into the CPU's (or a GPU warp's) vector lanes.
        self.lanes = 1 if sequential else (lanes or default_lanes(device))
        if self.lanes not in LANE_COUNTS:
            raise SettingsError(f"lanes {self.lanes}: a packet holds one of {', '.join(map(str, LANE_COUNTS))} rays")
        packet = preferred_packet(device, self.lanes)
        if packet_rows and self.lanes > 1 and packet_rows != packet.rows:
            packet = PacketChoice(packet_rows, f"{self.lanes // packet_rows}x{packet_rows} as asked (the measured "
                                               f"default would be {packet.rows} row(s): {packet.reason})")
        if self.lanes % packet.rows:
            raise SettingsError(f"packet_rows {packet.rows} does not divide the packet's {self.lanes} lanes")
        self.packet_rows = packet.rows
        self.footprint = footprint
        self.compact_storage = compact_storage
        self.gradient_volume = gradient_volume
        self.fused_records = fused_records
        self.macrocell_log2 = MACROCELL_LOG2 if macrocells else 0
        self.table_span = table_span
        self.visible_box = visible_box
        # One ray per work-item has no packet to delay within: the work-group votes (delay_group.cl)
        self.group_vote = self.lanes == 1 and not sequential
        if self.group_vote:
            shape = self.local_size or DELAY_GROUP_SHAPE
            items = int(np.prod(shape))
            if items > device.max_work_group_size:
                shape = (int(device.max_work_group_size), 1)
                items = shape[0]
            self.delay_shape: tuple[int, int] = (int(shape[0]), int(shape[1]))
            self.delay_lanes = max(1, min(items, delay_lanes or items // 2))
        else:
            self.delay_shape = self.local_size or (1, 1)
            self.delay_lanes = max(1, min(self.lanes, delay_lanes or self.lanes // 2))
        self.programs = programs
        try:
            self.context = cl.Context([device])
            self.queue = cl.CommandQueue(self.context, properties=cl.command_queue_properties.PROFILING_ENABLE)
        except cl.Error as exc:
            raise DeviceError(f"cannot open OpenCL device {device.name.strip()!r}: {exc}; pick another device") from None
        self.info = dict(describe(device), local_size=list(self.local_size) if self.local_size else None,
                         packet=[self.lanes // self.packet_rows, self.packet_rows], packet_reason=packet.reason)
        self.max_alloc_bytes = int(max_alloc_bytes or device.max_mem_alloc_size)
        self._volume: tuple | None = None
        self._table: dict[str, object] = {}
        self._ranges: dict[tuple, np.ndarray] = {}
        self._visible: dict[tuple, object] = {}
        self._outputs: dict[tuple, tuple] = {}
        self._converted: dict[tuple, object] = {}
        self._layouts: dict[tuple, object] = {}
        self._gradient: tuple | None = None  # (volume key, buffer or None, plan, build seconds)
        self._no_gradient = cl.Buffer(self.context, cl.mem_flags.READ_ONLY, size=16)  # the unused argument
        self.gradient_builds = 0  # gradient volumes built, so tests can assert reuse
        self.uploads = 0  # volume uploads, so tests can assert reuse
        self.range_builds = 0  # brick min/max tables built
        self.visibility_builds = 0  # brick visibility tables derived from a transfer function
        self.conversions = 0  # volumes bricked or densified for the other layout

    # ------------------------------------------------------------ layouts
    def in_layout(self, volume, layout: str):
        """``volume`` in the device layout ``layout`` ("dense" or "sparse"), converted once and kept.

        Raises
        ------
        VolrayError
            When a sparse volume's box is too large to densify.
        """
        if volume.layout == layout:
            return volume
        key = (_content_key(volume), layout)
        converted = self._converted.get(key)
        if converted is None:
            if len(self._converted) >= 4:
                self._converted.clear()
            converted = from_dense(volume) if layout == "sparse" else volume.to_dense()
            self._converted[key] = converted
            self.conversions += 1
        return converted

    def _choose_layout(self, volume, settings: RenderSettings, variant: str, table, basis):
        """(volume in its device layout, AUTO's layout decision or None)."""
        if settings.layout in ("dense", "sparse"):
            return self.in_layout(volume, settings.layout), None
        if variant != AUTO:
            return volume, None
        key = _content_key(volume)
        decision = self._layouts.get(key)
        if decision is None:  # measured once per volume: the occupancy does not depend on the view
            if len(self._layouts) >= 16:
                self._layouts.clear()
            decision = self._layouts[key] = auto.choose_layout(volume, self.max_alloc_bytes)
        return self.in_layout(volume, decision.layout), decision

    # ------------------------------------------------------------ device data
    def _volume_buffer(self, volume):
        key = _content_key(volume)
        if self._volume is not None and self._volume[0] == key:
            return self._volume[1:]
        cl = self.cl
        if volume.layout == "sparse":
            slots = len(volume.atlas) + len(volume.constants)
            if slots > MAX_SLOTS:
                raise DeviceError(f"sparse volume '{volume.name}' has {slots} bricks; the kernels address at most "
                                  f"{MAX_SLOTS}: downsample it or crop it to the region of interest")
            raw = _LazySlots(volume)
            normalized = volume.normalized_slots
            what = f"{volume.stored_bricks} stored bricks of 9^3 values"
        else:
            if volume.data.size >= 2**31:
                raise DeviceError(f"volume '{volume.name}' has {volume.data.size} voxels; the kernels index at most "
                                  "2^31-1: use the sparse layout, downsample or crop it on import")
            raw, normalized = volume.data, volume.normalized
            what = f"a box of {'x'.join(map(str, volume.shape_xyz))} voxels"
        if self.compact_storage is False:
            array, cl_type, scale, offset, windowed = normalized(), "float", 1.0, 0.0, False
            choice = "float32: asked for (compact_storage=False)"
        else:
            array, cl_type, scale, offset, windowed = storage_for(raw, volume.value_range, normalized)
            choice = "compact: asked for (compact_storage=True)" if self.compact_storage else ""
        raw_lo, raw_hi = (0.0, 1.0) if cl_type == "float" else (float(raw.min()), float(raw.max()))
        if self.compact_storage is None:
            compact, choice = self._measured_storage(volume, cl_type, windowed, int(raw_hi - raw_lo))
            if not compact:
                array, cl_type, scale, offset, windowed = normalized(), "float", 1.0, 0.0, False
                raw_lo, raw_hi = 0.0, 1.0
        index = volume.device_index() if volume.layout == "sparse" else np.zeros(1, np.int32)
        if index.size >= 2**31:
            raise DeviceError(f"volume '{volume.name}' needs {index.size} index entries; the kernels address at "
                              "most 2^31 - 1: crop it to the region of interest")
        limit = self.max_alloc_bytes
        for label, nbytes in (("its values", array.nbytes), ("its brick index", index.nbytes)):
            if nbytes > limit:
                raise DeviceError(
                    f"volume '{volume.name}' ({what}) needs {nbytes / 2**20:.1f} MiB on the device for {label} but "
                    f"{self.info['name']} allows {limit / 2**20:.1f} MiB per buffer: downsample on import, crop, "
                    "or pick another device")
        self._volume = self._gradient = None  # release the old buffers before allocating the new ones
        mf = cl.mem_flags
        try:
            buf = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=array)
            index_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=index)
        except cl.Error as exc:
            raise DeviceError(f"out of device memory uploading '{volume.name}' ({exc}): lower the size or pick "
                              "another device") from None
        raw_max = max(abs(raw_lo), abs(raw_hi))
        storage = {"type": cl_type, "bytes": int(array.nbytes), "dtype": str(raw.dtype),
                   "windowed": bool(windowed), "layout": volume.layout, "index_bytes": int(index.nbytes),
                   "value_error": device_value_error(cl_type, scale, offset, raw_max), "choice": choice}
        if cl_type != "float":
            storage["raw_span"] = int(raw_hi - raw_lo)
        del array
        self._volume = (key, buf, index_buf, storage, scale, offset)
        self._gradient = None
        self._ranges.clear()
        self._visible.clear()
        self.uploads += 1
        return self._volume[1:]

    def _measured_storage(self, volume, cl_type: str, windowed: bool, span: int) -> tuple[bool, str]:
        """Whether a volume's compact storage (``cl_type``, raw values spanning ``span``) stays compact on
        this device, and why (the measured rule)."""
        if volume.layout != "dense":
            return True, "compact: sparse slots (no gradient volume, whose type the measured rule follows)"
        if not self.gradient_volume:
            return True, "compact: no gradient volume (six reads), and the rule was measured with one"
        if cl_type == "float":
            return True, "float32 values: no integer type holds them"
        unlimited = 1 << 62  # the type only: whether it fits is asked of the storage actually chosen
        kind = plan_gradient({"type": cl_type, "windowed": windowed, "raw_span": span}, int(volume.data.size),
                             unlimited, unlimited).cl_type
        compact, reason = preferred_storage(self.device, kind)
        if compact:
            return True, reason
        # float32 only where it fits as the measurement ran it: values and a float4 gradient volume
        floats = plan_gradient({"type": "float", "windowed": False}, int(volume.data.size), self.max_alloc_bytes,
                               int(self.device.global_mem_size))
        if floats.cl_type is None or 4 * volume.data.size > self.max_alloc_bytes:
            return True, f"compact: float32 would not fit ({floats.reason}), though {reason}"
        return False, reason

    def _gradient_buffer(self, volume, vol_buf, storage: dict, scale: float, offset: float):
        """(buffer or None, plan) of the uploaded dense volume's gradient volume, built on first use."""
        key = _content_key(volume)
        if self._gradient is not None and self._gradient[0] == key:
            return self._gradient[1], self._gradient[2]
        plan = plan_gradient(storage, int(volume.data.size), self.max_alloc_bytes, int(self.device.global_mem_size))
        separate_type = plan.cl_type  # what the measured choices are filed under (devices.py)
        fuse, records = self._records_choice(plan, storage)
        if fuse:
            plan = plan_gradient(storage, int(volume.data.size), self.max_alloc_bytes,
                                 int(self.device.global_mem_size), fuse=True)
            if not plan.fused:  # widened, an 8-bit volume's records would not fit: its plan says so
                records = f"separate, though {records}: the fused records would not fit"
        buf, seconds = None, 0.0
        if plan.cl_type is not None:
            try:
                buf, seconds = build_gradient(self.cl, self.context, self.queue, self.programs, vol_buf, storage,
                                              volume.shape_xyz, scale, offset, plan, PARAMS_DTYPE)
                self.gradient_builds += 1
            except (self.cl.Error, KernelBuildError) as exc:  # out of memory, or a compiler that refuses it
                plan = GradientPlan(None, False, 0, f"building the gradient volume failed ({str(exc)[:300]}): six "
                                    "reads per shaded sample")
        if plan.cl_type is None:
            log.info("%s: %s", volume.name, plan.reason)
        storage["gradient"] = {"type": plan.cl_type, "bytes": plan.nbytes, "build_s": seconds, "reason": plan.reason,
                               "fused": plan.fused, "records": records, "separate_type": separate_type}
        self._gradient = (key, buf, plan, seconds)
        return buf, plan

    def _records_choice(self, plan: GradientPlan, storage: dict) -> tuple[bool, str]:
        """Whether the gradient volume of ``plan`` gets fused records on this renderer, and why."""
        if plan.cl_type is None:
            return False, "none: no gradient volume"
        if plan.cl_type not in ("short4", "uint") or storage["type"] not in FUSABLE_VALUES:
            return False, (f"separate: only the integer records of 8- and 16-bit values fuse ({plan.cl_type} of "
                           f"{storage['type']})")
        if not self.device.endian_little:
            return False, "separate: fused records are unpacked little-endian"
        if self.fused_records is not None:
            asked = (self.fused_records if isinstance(self.fused_records, bool)
                     else plan.cl_type in self.fused_records)
            return asked, f"{'fused' if asked else 'separate'}: asked for"
        return preferred_records(self.device, plan.cl_type)

    def dense_inputs(self, volume: Volume, table: np.ndarray) -> DenseInputs:
        """The device buffers a render of the dense ``volume`` with step table ``table`` reads: the
        uploaded values, the table and the gradient volume (built on first use), the same ones
        :meth:`render` uses and caches; for kernels other than the variants (``bench/limit.py``)."""
        if volume.layout != "dense":
            raise SettingsError(f"'{volume.name}' is not a dense volume")
        vol_buf, index_buf, storage, scale, offset = self._volume_buffer(volume)
        grad_buf, plan = None, None
        if self.gradient_volume:
            grad_buf, plan = self._gradient_buffer(volume, vol_buf, storage, scale, offset)
        return DenseInputs(vol_buf, index_buf, self._table_buffer(table)[0], grad_buf,
                           plan if grad_buf is not None else None, storage, scale, offset)

    def _table_buffer(self, table: np.ndarray):
        key = _table_key(table)
        buf = self._table.get(key)
        if buf is None:
            if len(self._table) > 16:
                self._table.clear()
            buf = self.cl.Buffer(self.context, self.cl.mem_flags.READ_ONLY | self.cl.mem_flags.COPY_HOST_PTR,
                                 hostbuf=table)
            self._table[key] = buf
        return buf, key

    def brick_ranges(self, volume, brick: int) -> np.ndarray:
        """The min/max table of the uploaded volume: per brick (dense, built once per brick size)
        or per slot (sparse; ``brick`` is ignored, the layout's bricks are 8^3)."""
        rkey = (_content_key(volume), brick if volume.layout == "dense" else "slots")
        ranges = self._ranges.get(rkey)
        if ranges is None:
            ranges = brick_ranges(volume, brick) if volume.layout == "dense" else slot_ranges(volume)
            self._ranges[rkey] = ranges
            self.range_builds += 1
        return ranges

    def _brick_buffer(self, volume, brick: int, table: np.ndarray, table_key: str, storage: dict):
        ranges = self.brick_ranges(volume, brick)
        vkey = (_content_key(volume), brick, table_key, self.macrocell_log2)
        entry = self._visible.get(vkey)
        if entry is None:
            if len(self._visible) > 32:  # a ramp being edited makes a new table per change: keep the cache small
                self._visible.clear()
            visible = visible_bricks(ranges, table, storage["type"] == "float", storage["value_error"])
            self.visibility_builds += 1
            flags = np.ascontiguousarray(visible).reshape(-1)
            if volume.layout == "dense":  # the macrocells' flags follow the bricks' (kernels/dense.h)
                flags = np.concatenate([flags, macrocell_visible(visible, 1 << self.macrocell_log2).reshape(-1)])
            buf = self.cl.Buffer(self.context, self.cl.mem_flags.READ_ONLY | self.cl.mem_flags.COPY_HOST_PTR,
                                 hostbuf=flags)
            # the box the visible bricks fill, once per visibility table (on the sparse layout it walks
            # the index wherever a constant is visible: not a cost for every frame of a viewport)
            box = volume.visible_box(visible) if volume.layout == "sparse" else visible_box(visible, brick,
                                                                                              volume.shape_xyz)
            entry = (buf, visible, box)
            self._visible[vkey] = entry
        return entry, ranges.shape[:3]

    def _output_buffers(self, width: int, height: int, rect_w: int, rect_h: int):
        key = (width, height, rect_w, rect_h)
        bufs = self._outputs.get(key)
        if bufs is None:
            self._outputs.clear()
            mf = self.cl.mem_flags
            bufs = (self.cl.Buffer(self.context, mf.WRITE_ONLY, size=width * height * 16),
                    self.cl.Buffer(self.context, mf.WRITE_ONLY, size=max(1, rect_w * rect_h) * 16))
            self._outputs[key] = bufs
        return bufs

    # ---------------------------------------------------------------- render
    def render(self, volume, tf: TransferFunction, camera: Camera, settings: RenderSettings,
               variant: str = "BVR", window: tuple[int, int, int, int] | None = None) -> RenderResult:
        """Render one image with one variant.

        Parameters
        ----------
        volume : Volume or SparseVolume
            What to render; its device layout follows ``settings.layout`` (see :class:`RenderSettings`).
        camera : Camera or ViewCamera
            The view, in the volume's frame.
        window : tuple of int, optional
            ``(x0, y0, w, h)`` (row 0 at the top): only these pixels are rendered (a render border);
            the rest of the image is transparent.

        Returns
        -------
        RenderResult
            Premultiplied RGBA float32 image ``(H, W, 4)`` with row 0 at the top.
        """
        cl = self.cl
        variant = check_variant(variant)
        t_start = time.perf_counter()
        table = tf.step_table(volume.value_range, settings.step / tf.unit_step)
        basis = camera.basis(settings.width, settings.height)
        try:
            volume, layout_choice = self._choose_layout(volume, settings, variant, table, basis)
        except DeviceError:
            raise
        except VolrayError as exc:
            raise SettingsError(f"cannot render '{volume.name}' in the {settings.layout} layout: {exc}") from None
        sparse = volume.layout == "sparse"
        choice = None
        if variant == AUTO:
            storage = self._volume_buffer(volume)[2]  # AUTO's brick tables belong to the uploaded volume
            choice = auto.choose(volume, table, basis, lambda brick: self.brick_ranges(volume, brick),
                                 exact=storage["type"] == "float", value_error=storage["value_error"])
            if layout_choice is not None:
                choice.absorb_layout(layout_choice)
            settings = settings.with_(brick=choice.brick)
        dt = settings.step * volume.min_spacing
        diagonal = float(np.linalg.norm(volume.extent))
        if diagonal / dt > settings.max_steps:
            raise SettingsError(f"step {settings.step} voxel needs up to {diagonal / dt:.0f} samples per ray, above "
                                f"the limit of {settings.max_steps}: use a larger step")
        vol_buf, index_buf, storage, scale, offset = self._volume_buffer(volume)
        lut_buf, table_key = self._table_buffer(table)
        (vis_buf, visible, box), brick_dims = self._brick_buffer(volume, settings.brick, table, table_key, storage)
        kernel_variant = choice.variant if choice else variant
        clip = cut_box(box, self.visible_box and kernel_variant in CLIPPED_VARIANTS)
        x0, y0, rw, rh = (clip_footprint(basis, volume, clip) if self.footprint
                          else (0, 0, settings.width, settings.height))
        if window is not None:
            x0, y0, rw, rh = intersect((x0, y0, rw, rh), window)
        out_buf, count_buf = self._output_buffers(settings.width, settings.height, rw, rh)

        grad_buf, grad_plan, notes = None, None, []
        if not sparse and self.gradient_volume:
            grad_buf, grad_plan = self._gradient_buffer(volume, vol_buf, storage, scale, offset)
            if grad_buf is None:
                notes.append(grad_plan.reason)
        params = make_params(volume, basis, settings, scale, offset, (x0, y0, rw, rh), brick_dims,
                             gradient_units=grad_plan.unit_scale(scale) if grad_buf is not None else 1.0,
                             macrocell_log2=self.macrocell_log2, table=table, clip=clip)

        defines = kernel_defines(storage, grad_plan if grad_buf is not None else None, settings, self.lanes, sparse,
                                 self.packet_rows, self.table_span)
        source, local_size = SOURCES[kernel_variant], self.local_size
        if kernel_variant == "DELAY":
            defines["DELAY_LANES"] = self.delay_lanes
            if self.group_vote:  # the vote needs whole groups of the shape the threshold counts
                source, local_size = DELAY_GROUP_SOURCE, self.delay_shape

        built = self.programs.get(self.context, source, defines)
        kernel = built.kernel
        image = np.empty((settings.height, settings.width, 4), dtype=np.float32)
        counts = np.zeros((max(1, rh), max(1, rw), 4), dtype=np.int32)
        try:
            cl.enqueue_fill_buffer(self.queue, out_buf, np.float32(0), 0, image.nbytes)
            kernel_s = 0.0
            if rw and rh:
                kernel.set_args(vol_buf, index_buf, lut_buf, params, vis_buf, out_buf, count_buf,
                                grad_buf if grad_buf is not None else self._no_gradient)
                kernel_s = launch(cl, self.queue, kernel, self._global_size(rw, rh, local_size), local_size)
                cl.enqueue_copy(self.queue, counts, count_buf)
            cl.enqueue_copy(self.queue, image, out_buf)
            self.queue.finish()
        except cl.MemoryError as exc:
            raise DeviceError(f"out of device memory rendering {settings.width}x{settings.height} ({exc}): lower the "
                              "image size or pick another device") from None
        except cl.Error as exc:
            raise DeviceError(f"the OpenCL device failed while rendering ({exc}); pick another device") from None
        wall_s = time.perf_counter() - t_start
        totals = counts.reshape(-1, 4).astype(np.int64).sum(axis=0) if rw and rh else np.zeros(4, np.int64)
        counters = {"samples_taken": int(totals[0]), "samples_shaded": int(totals[1]),
                    "bricks_skipped": int(totals[2]), "rays_terminated": int(totals[3]),
                    "rays_launched": int(rw * rh),
                    # DELAY's held lanes make trips without taking a sample: their packets' trips are not known here
                    "lane_use": (None if kernel_variant == "DELAY" or not (rw and rh)
                                 else lane_use(counts, self.lanes, self.packet_rows))}
        if sparse:
            stored = volume.stored_bricks
            counters.update(bricks_visible=int(visible[:stored].sum()), bricks_total=volume.box_bricks,
                            bricks_stored=stored)
        else:
            counters.update(bricks_visible=int(visible.sum()), bricks_total=int(visible.size),
                            macrocell_bricks=1 << self.macrocell_log2)  # bricks per macrocell edge (1: none)
        return RenderResult(image=image, variant=variant, counters=counters, kernel_s=kernel_s, wall_s=wall_s,
                            device=self.info["name"], build_options=list(built.options), storage=storage,
                            rect=(x0, y0, rw, rh), auto=choice.to_dict() if choice else None,
                            layout=volume.layout, notes=notes)

    def _global_size(self, rw: int, rh: int, local_size: tuple[int, int] | None) -> tuple[int, int]:
        return packet_global_size(rw, rh, self.lanes, self.packet_rows, local_size)

    def release(self) -> None:
        """Drop every device buffer now instead of waiting for garbage collection."""
        self._volume = None
        self._gradient = None
        self._table.clear()
        self._visible.clear()
        self._outputs.clear()
        self._converted.clear()
        self._layouts.clear()
