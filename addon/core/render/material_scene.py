"""The material model on the device: a frame's volumes with their materials, Blender's lights and world.

:func:`render_material` renders :class:`MaterialItem` s through a camera with one OpenCL renderer:

* one volume with a variant (BVR to FAST, AUTO) runs that variant's kernel, built with
  ``-DSHADING_MATERIAL=1`` (``kernels/material.h``), in the volume's layout, dense or sparse;
* several volumes (or ``variant="SCENE"``) run ``kernels/scene.cl``, marched jointly, every volume held
  as bricks in one atlas.

What varies per material is compiled, not interpreted: each material's coefficients become OpenCL C
(:class:`~..look.expressions.ClProgram`), prepended to the kernel source as ``MATERIAL_EVAL`` and
built once per (device, materials' shapes, options) by the one loader.  Constants are folded on the
host first; the numbers left (the inputs' values, a ramp's stops) are read from the material table, so
editing one reuses the built kernels.  Empty space skipping tests each brick's grid ranges against the
material by interval arithmetic: a brick is empty when its extinction and its emission are zero
everywhere in it.

Shadows are transmittance volumes: per (light, volume) a coarse grid over the volume's box of the
transmittance towards the light through every volume (``kernels/shadow.cl``), and per volume one for
the world's ambient term, and, where a volume scatters in a frame whose volumes emit, one of the
emitted light arriving there (the glow a fire casts on its own smoke).  They are cached on the renderer by what moves a shadow (the volumes, their
materials, the lights, the step) and rebuilt only when that changes: a new camera reuses them.

Everything here is bpy-free; the Blender layer hands in plain descriptions (``blender/material_nodes.py``,
``blender/lights.py``).
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import DeviceError, SettingsError
from ..look.expressions import ClProgram, bounds, fold
from ..look.material import VolumeMaterial
from ..look.per_voxel import split_per_voxel
from ..opencl.programs import launch
from ..volumes.bricks import macrocell_visible, visible_box
from ..volumes.grids import GridStack
from .lighting import Lighting
from .renderer import (
    CLIPPED_VARIANTS,
    MACROCELL_LOG2,
    PARAMS_DTYPE,
    SOURCES,
    RenderResult,
    clip_footprint,
    cut_box,
    enclose,
    intersect,
    make_params,
)
from .scene import local_frame
from .settings import AUTO, RenderSettings, check_variant

#: Points of a shadow volume along the box's longest edge (fewer where the volume has fewer voxels).
SHADOW_POINTS = 64
#: The step of the shadow volumes' marches, in voxels of each volume's smallest spacing: fixed, not the
#: camera's, so a coarse viewport frame (twice the step) reuses the refined frame's shadows.
SHADOW_STEP = 0.5
#: The shadow kernel's work-group: 8 x 8 points of one slab.
SHADOW_GROUP = (8, 8, 1)
#: Points of the world's ambient occlusion volume along the longest edge: 14 marches each.
AMBIENT_POINTS = 32
#: Volumes one kernel marches together (scene.cl, shadow.cl).
MAX_VOLUMES = 8
#: Lights a volume is lit by (the table's block per volume grows with them).
MAX_LIGHTS = 16
#: ``MAT_HEADER`` and ``MAT_PER_LIGHT`` of ``kernels/material.h``.
HEADER, PER_LIGHT = 6, 5
#: Where every shadow's and occlusion's three colours of optical depth agree to this (relative, at every
#: point), they are stored as one colour and the camera's kernels built for one (``LIGHT_COLOURS=1``):
#: a third of the reads and exps (a grey extinction, what most volume materials have).  The
#: transmittance then errs by at most this times the optical depth.
GREY_TOLERANCE = 1e-5
KIND_CODES = {"SUN": 0, "POINT": 1, "SPOT": 2, "AREA": 3}


@dataclass
class MaterialItem:
    """One volume of a frame under the material model.

    Attributes
    ----------
    grids : GridStack
        Its grids, in its local frame.
    material : VolumeMaterial
        What its material computes.
    world_to_local : numpy.ndarray
        4x4 similarity from the world to its local frame.
    name : str
    """

    grids: GridStack
    material: VolumeMaterial
    world_to_local: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        self.world_to_local, self.world_per_local = local_frame(self.world_to_local, self.name)
        # the terms Cycles averages per voxel become grids here, so kernels and reference read the same
        self.material, self.grids = split_per_voxel(self.material, self.grids)

    def local_camera(self, camera):
        return camera.transformed(self.world_to_local)

    def channel_names(self) -> list[str]:
        """The channels its material reads, in device order (a vector grid's three together)."""
        out = []
        for name in sorted(self.material.grids):
            out += list(self.grids.channels_of(name))
        return out or [next(iter(self.grids.grids))]  # a material that reads no grid still needs a box

    def channel_map(self, names: list[str]) -> dict[str, tuple[int, int]]:
        """Grid name to (first channel, width) for the code generator."""
        out = {}
        for grid in self.material.grids:
            chans = self.grids.channels_of(grid)
            if chans:
                out[grid] = (names.index(chans[0]), len(chans))
        return out

    @property
    def space_factor(self) -> float:
        """Coefficients per local unit: per object unit as they are, per world unit times the scale."""
        return self.world_per_local if self.material.space == "WORLD" else 1.0


# ---------------------------------------------------------------- code generation
def _macro(name: str, cases: list[tuple[int, list[str]]]) -> str:
    body = ["do {", "    switch (id) {"]
    for case, lines in cases:
        body.append(f"    case {case}: {{")
        body += [f"        {line}" for line in lines]
        body.append("    } break;")
    body += ["    }", "} while (0)"]
    return f"#define {name}(id, k, s, o) " + " \\\n".join(body) + "\n"


def generate(items: list[MaterialItem], maps: list[dict]) -> tuple[str, list[np.ndarray]]:
    """The prelude of the kernel source: the channel count and each material's MATERIAL_EVAL and
    MATERIAL_EXTINCTION (its coefficients as OpenCL C, one case per volume, reading its numbers from
    ``k``); and each volume's numbers (float32), for its block of the material table."""
    full, extinction, numbers = [], [], []
    for v, (item, chmap) in enumerate(zip(items, maps)):
        mat = item.material
        constants: list[float] = []
        for target, parts in ((full, ("scatter", "absorb", "emission")), (extinction, ("scatter", "absorb"))):
            prog = ClProgram(chmap, constants)
            outs = []
            for part, fields in zip(parts, (("sr", "sg", "sb"), ("ar", "ag", "ab"), ("er", "eg", "eb"))):
                node = fold(getattr(mat, part))
                outs += [f"(o)->{f} = {prog.value(node, k)};" for k, f in enumerate(fields)]
            target.append((v, prog.lines + outs))
        numbers.append(np.asarray(constants, np.float32))
    channels = max(1, max((len({c for c, _ in m.values()}) and max(c + w for c, w in m.values()) for m in maps
                           if m), default=1))
    return (f"#define SHADING_MATERIAL 1\n#define MATERIAL_CHANNELS {channels}\n"
            + _macro("MATERIAL_EVAL", full) + _macro("MATERIAL_EXTINCTION", extinction)), numbers


# ---------------------------------------------------------------- visibility
def visibility(item: MaterialItem, channels, brick: int) -> np.ndarray:
    """Per unit (dense: brick, ``(bz, by, bx)``; sparse: slot) whether the material can be nonzero there:
    extinction or emission, by interval arithmetic over the unit's grid ranges."""
    lo, hi = channels.ranges(brick)
    shape = lo.shape[1:]
    count = int(np.prod(shape))
    ranges = {}
    for grid in item.material.grids:
        chans = item.grids.channels_of(grid)
        if not chans:
            continue
        idx = [channels.names.index(c) for c in chans]
        if len(idx) == 1:
            ranges[grid] = (lo[idx[0]].reshape(-1), hi[idx[0]].reshape(-1))
        else:
            ranges[grid] = (np.stack([lo[i].reshape(-1) for i in idx], 1), np.stack([hi[i].reshape(-1) for i in idx], 1))
    _tlo, thi = bounds(item.material.extinction, ranges, count)
    elo, ehi = bounds(fold(item.material.emission), ranges, count)
    with np.errstate(invalid="ignore"):
        seen = (np.nan_to_num(thi, nan=np.inf) > 0).any(axis=1) | (np.nan_to_num(ehi, nan=np.inf) > 0).any(axis=1) \
            | (np.nan_to_num(elo, nan=-np.inf) < 0).any(axis=1)
    return seen.reshape(shape)


# ---------------------------------------------------------------- the table
def _bits(value: int) -> float:
    return float(np.array([value], dtype=np.int32).view(np.float32)[0])


def volume_block(item: MaterialItem, lighting: Lighting, material_id: int, stride: int, shadows: dict,
                 ambient: dict | None, numbers: np.ndarray | None = None, number_rows: int = 0) -> np.ndarray:
    """The volume's block of the material table (``kernels/material.h``'s layout); ``shadows`` holds each
    light's shadow volume (its base and points) and the shadows' cell, ``ambient`` the world's occlusion
    volume and the volumes' glow (bases, -1 for none; whether they share records) and their points and
    cells; ``numbers`` the material's numbers (:func:`generate`), in ``number_rows`` rows at the end."""
    lights = _lights(lighting)
    numbers = np.zeros(0, np.float32) if numbers is None else numbers
    number_rows = max(number_rows, -(-numbers.size // 4))
    block = np.zeros((HEADER + PER_LIGHT * len(lights) + number_rows, 4), dtype=np.float32)
    block.reshape(-1)[4 * (HEADER + PER_LIGHT * len(lights)):][:numbers.size] = numbers  # the material's numbers
    w2l = item.world_to_local
    lin = w2l[:3, :3]
    ambient = {**_NO_AMBIENT, **(ambient or {})}
    ambient_dims, ambient_cell = ambient["dims"], ambient["cell"]
    block[0] = (_bits(len(lights)), _bits(ambient["ambient"]), _bits(stride), _bits(material_id))
    block[1] = (*lighting.world.radiance, item.material.anisotropy)
    cell = shadows.get("cell", (1.0, 1.0, 1.0))
    block[2] = (item.space_factor, item.world_per_local, 1.0 / cell[0], 1.0 / cell[1])
    block[3] = (_bits(ambient_dims[0]), _bits(ambient_dims[1]), _bits(ambient_dims[2]), _bits(ambient["glow"]))
    block[4] = (1.0 / cell[2], 1.0 / ambient_cell[0], 1.0 / ambient_cell[1], 1.0 / ambient_cell[2])
    block[5] = (_bits(int(ambient["shared"])), _bits(0), _bits(0), _bits(0))
    for i, light in enumerate(lights):
        row = HEADER + PER_LIGHT * i
        shine = lin @ np.asarray(light.direction)
        shine /= np.linalg.norm(shine)
        if light.kind == "SUN":
            at = -shine
            scale = 1.0
        else:
            at = (w2l @ np.append(light.position, 1.0))[:3]
            scale = 1.0 / (4.0 * math.pi) if light.kind in ("POINT", "SPOT") else 1.0 / math.pi
        block[row] = (*at, KIND_CODES[light.kind])
        block[row + 1] = (*(np.asarray(light.strength) * scale), float(light.shadow))
        cos_half = math.cos(0.5 * light.spot_size)
        block[row + 2] = (*shine, cos_half)
        blend = light.spot_blend
        block[row + 3] = (1.0 / ((1.0 - cos_half) * blend) if blend > 0 and cos_half < 1 else 0.0, 0.0, 0.0, 0.0)
        base, dims = shadows.get(i, (-1, (1, 1, 1)))
        block[row + 4] = (_bits(base), _bits(dims[0]), _bits(dims[1]), _bits(dims[2]))
    return block


#: A volume without the world's occlusion or the glow (their records are unused then).
_NO_AMBIENT = {"ambient": -1, "glow": -1, "dims": (1, 1, 1), "cell": (1.0, 1.0, 1.0), "shared": False}


def _frames(items: list[MaterialItem]) -> np.ndarray:
    rows = []
    for item in items:
        rows.append(item.world_to_local[:3].astype(np.float32))
        rows.append(np.linalg.inv(item.world_to_local)[:3].astype(np.float32))
    return np.ascontiguousarray(np.concatenate(rows))


def grid_points(shape_xyz, points: int) -> tuple[tuple[int, int, int], tuple[float, float, float]]:
    """A shadow volume's points per axis and their spacing in index voxels (the corners included)."""
    longest = max(shape_xyz)
    step = max(1.0, (longest - 1) / max(1, points - 1))
    dims = tuple(max(2, math.ceil((n - 1) / step) + 1) if n > 1 else 1 for n in shape_xyz)
    cell = tuple((n - 1) / (d - 1) if d > 1 else 1.0 for n, d in zip(shape_xyz, dims))
    return dims, cell


# ---------------------------------------------------------------- the device's copy of a frame
class _Packed:
    """A frame's volumes on the device in one layout, with their tables and shadow volumes."""

    def __init__(self, renderer, items: list[MaterialItem], layout: str, brick: int) -> None:
        self.items, self.layout, self.brick = items, layout, brick
        cl = renderer.cl
        mf = cl.mem_flags
        self.names = [item.channel_names() for item in items]
        self.channels = [item.grids.to_channels(layout, names) for item, names in zip(items, self.names)]
        self.maps = [item.channel_map(names) for item, names in zip(items, self.names)]
        count = max(c.count for c in self.channels)
        self.visible, self.boxes = [], []
        macro = 1 << MACROCELL_LOG2
        if layout == "dense":
            ch = self.channels[0]
            values = ch.device_values()
            self.stride = ch.channel_stride()
            seen = visibility(items[0], ch, brick)
            flags = np.concatenate([seen.astype(np.uint8).reshape(-1),
                                    macrocell_visible(seen, macro).reshape(-1)])
            self.visible = [seen]
            self.boxes = [visible_box(seen, brick, ch.shape_xyz)]
            self.brick_dims = seen.shape
            index = np.zeros(1, np.int32)
            self.offsets = [0]
            atlas = values
        else:
            slot_base = index_base = 0
            sections, offsets, parts = [], [], []
            for item, ch in zip(items, self.channels):
                vol = ch.device_values()                       # (c, slots, 9, 9, 9)
                if vol.shape[0] < count:
                    vol = np.concatenate([vol, np.zeros((count - vol.shape[0],) + vol.shape[1:], np.float32)])
                parts.append(vol)
                top = ch.top.reshape(-1).astype(np.int64)
                top = np.where(top < 0, top - slot_base, top)
                blocks = ch.blocks.reshape(-1).astype(np.int64) + slot_base
                sections.append(np.concatenate([top, blocks]))
                offsets.append(index_base)
                seen = visibility(item, ch, brick)
                self.visible.append(seen)
                self.boxes.append(ch.index_volume().visible_box(seen))
                slot_base += vol.shape[1]
                index_base += len(sections[-1])
            atlas = np.concatenate(parts, axis=1)
            self.stride = int(np.prod(atlas.shape[1:]))
            index = np.concatenate(sections).astype(np.int32)
            flags = np.concatenate([s.astype(np.uint8) for s in self.visible])
            self.offsets = offsets
            self.brick_dims = None
        self.bytes = int(atlas.nbytes + index.nbytes)
        # what each grid of each volume takes on the device: one channel's values
        self.grid_bytes = {item.name: {name: 4 * ch.channel_stride() for name in names}
                           for item, names, ch in zip(items, self.names, self.channels)}
        limit = renderer.max_alloc_bytes
        if atlas.nbytes > limit:
            raise DeviceError(f"the volumes' {count} grid(s) need {atlas.nbytes / 2**20:.1f} MiB on the device but "
                              f"{renderer.info['name']} allows {limit / 2**20:.1f} MiB per buffer: read fewer grids "
                              "or pick another device")
        try:
            self.buffers = {name: cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR,
                                            hostbuf=np.ascontiguousarray(array))
                            for name, array in (("vol", atlas), ("index", index), ("visible", flags),
                                                ("frames", _frames(items)))}
        except cl.Error as exc:
            raise DeviceError(f"out of device memory uploading the volumes ({exc}): render fewer volumes") from None
        self.prelude, self.numbers = generate(items, self.maps)
        # every volume's block has room for the most numbers a material of the frame has
        self.number_rows = max(-(-len(n) // 4) for n in self.numbers)
        self.prelude_hash = hashlib.blake2b(self.prelude.encode(), digest_size=8).hexdigest()
        self.count = count
        self.shadow_cache: dict = {}


def _key(items, layout: str, brick: int) -> tuple:
    return (layout, brick) + tuple((item.grids.content_key(), item.material.key(), item.world_to_local.tobytes(),
                                    tuple(item.channel_names())) for item in items)


def _packed(renderer, items, layout: str, brick: int) -> _Packed:
    cache = renderer.__dict__.setdefault("_material", {})
    key = _key(items, layout, brick)
    found = cache.get(key)
    if found is None:
        cache.clear()  # one frame at a time: a new frame of a sequence replaces the last
        found = cache[key] = _Packed(renderer, items, layout, brick)
        renderer.uploads += 1
    return found


def _defines(packed: _Packed, lanes: int, layout: str, extra: dict | None = None) -> dict:
    defines = {"VOXEL_T": "float", "VOXEL_FLOAT": 1, "VOXEL_WINDOWED": 0, "LAYOUT_SPARSE": int(layout == "sparse"),
               "LUT_SIZE": 1024, "TVS_TEST_VALUE": 0, "LANES": lanes, "GRADIENT_VOLUME": 0, "GRAD_T": "float4",
               "LUT_SPAN": 0, "MATERIAL_HASH": packed.prelude_hash}
    defines.update(extra or {})
    return defines


def _params(packed: _Packed, bases, settings: RenderSettings, rect, clips) -> np.ndarray:
    params = np.zeros(len(packed.items), dtype=PARAMS_DTYPE)
    table = np.zeros((1024, 4), np.float32)
    for v, (item, ch) in enumerate(zip(packed.items, packed.channels)):
        dt = settings.step * ch.min_spacing
        diagonal = float(np.linalg.norm(ch.extent))
        if diagonal / dt > settings.max_steps:
            raise SettingsError(f"step {settings.step} voxel needs up to {diagonal / dt:.0f} samples per ray in "
                                f"'{item.name}', above the limit of {settings.max_steps}: use a larger step")
        view = ch.index_volume() if packed.layout == "sparse" else ch
        params[v] = make_params(view, bases[v], settings, 1.0, 0.0, rect, packed.brick_dims,
                                macrocell_log2=MACROCELL_LOG2 if packed.layout == "dense" else 0, table=table,
                                clip=clips[v])
        params[v]["forward"][3] = item.world_per_local
        if packed.layout == "sparse":
            params[v]["bricks"][0] = packed.offsets[v]
    return params


# ---------------------------------------------------------------- shadow volumes
def _shadow_volumes(renderer, packed: _Packed, lighting: Lighting, settings: RenderSettings, progress=None,
                    stop=None) -> tuple[object, list, dict]:
    """The shadow and ambient volumes of the frame (built on the device, or reused: they depend on the
    volumes, their materials and the lights, not on the camera), and their table entries per volume;
    ``progress(done, total)`` after each grid; ``stop()`` true cancels (None)."""
    lights = _lights(lighting)
    key = (lighting.key(), tuple(light.strength for light in lights))
    cached = packed.shadow_cache.get(key)
    if cached is not None:
        cached[2]["reused"] = True
        return cached
    packed.shadow_cache.clear()
    cl = renderer.cl
    mf = cl.mem_flags
    plan, total = [], 0
    emitting = any(item.material.emits for item in packed.items)
    for v, ch in enumerate(packed.channels):
        for i, light in enumerate(lights):
            if light.shadow:
                dims, cell = grid_points(ch.shape_xyz, SHADOW_POINTS)
                plan.append((v, i, light, dims, cell, total, 1))
                total += int(np.prod(dims))
        # the world's occlusion (-1) and the glow (-2: own light, scattered once) share their points; where
        # both exist one launch marches for both (-3: the glow's marches measure the occlusion's depth too)
        world, glows = lighting.world.lights, emitting and packed.items[v].material.scatters
        if world or glows:
            dims, cell = grid_points(ch.shape_xyz, AMBIENT_POINTS)
            both = world and glows
            plan.append((v, -3 if both else -1 if world else -2, None, dims, cell, total, 2 if both else 1))
            total += (2 if both else 1) * int(np.prod(dims))
    info = {"volumes": sum(2 if step[1] == -3 else 1 for step in plan), "points": total, "build_s": 0.0, "reused": False,
            "shadow_points": SHADOW_POINTS, "ambient_points": AMBIENT_POINTS, "bytes": total * 16, "colours": 3}
    entries = [{"cell": grid_points(ch.shape_xyz, SHADOW_POINTS)[1]} for ch in packed.channels]
    ambient = [{**_NO_AMBIENT, "dims": grid_points(ch.shape_xyz, AMBIENT_POINTS)[0],
                "cell": grid_points(ch.shape_xyz, AMBIENT_POINTS)[1]} for ch in packed.channels]
    out = cl.Buffer(renderer.context, mf.READ_WRITE, size=max(16, total * 16))
    if plan:
        t0 = time.perf_counter()
        tables = _table(packed, lighting, entries, ambient)
        table_buf = cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=tables)
        params = _shadow_params(packed, lighting, settings)
        params_buf = cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=params)
        built = renderer.programs.get(renderer.context, "shadow.cl", _defines(packed, 1, packed.layout,
                                      {"MAX_VOLUMES": MAX_VOLUMES}), kernel_name="shadow",
                                      prelude=packed.prelude)
        b = packed.buffers
        for n, (v, i, light, dims, cell, offset, stride) in enumerate(plan):
            if stop is not None and stop():
                return None
            if light is None:
                code = np.array([0, 0, 0, i], np.float32)  # -1 the world's occlusion, -2 the glow, -3 both
            elif light.kind == "SUN":
                code = np.array([*(-np.asarray(light.direction)), 0], np.float32)
            else:
                code = np.array([*light.position, KIND_CODES[light.kind]], np.float32)
            built.kernel.set_args(b["vol"], b["index"], table_buf, params_buf, np.int32(len(packed.items)),
                                  b["visible"], b["frames"], np.int32(v), code,
                                  np.array([*dims, 0], np.int32), np.array([*cell, 0], np.float32), out,
                                  np.int32(offset), np.int32(stride))
            # an explicit work-group (PoCL 3.0's own choice crashed on some 3-D shapes), whole groups
            local = SHADOW_GROUP
            size = tuple(-(-d // g) * g for d, g in zip(dims, local))
            try:
                launch(cl, renderer.queue, built.kernel, size, local)
            except cl.Error as exc:
                raise DeviceError(f"the OpenCL device failed building shadow volumes ({exc})") from None
            if progress is not None:
                progress(n + 1, len(plan))
        out, info["bytes"], info["colours"] = _compact(renderer, out, plan, total, entries, ambient)
        info["build_s"] = time.perf_counter() - t0
        renderer.__dict__["shadow_builds"] = renderer.__dict__.get("shadow_builds", 0) + info["volumes"]
    result = (out, [(entries[v], ambient[v]) for v in range(len(packed.channels))], info)
    packed.shadow_cache[key] = result
    return result


def _grey(rgb: np.ndarray) -> bool:
    """Whether a volume's three colours of optical depth agree at every point (:data:`GREY_TOLERANCE`)."""
    first = rgb[:, :1]
    return bool(np.all(np.abs(rgb[:, 1:] - first) <= GREY_TOLERANCE * np.maximum(1.0, np.abs(first))))


def _compact(renderer, built, plan: list, total: int, entries: list, ambient: list) -> tuple[object, int, int]:
    """The lighting volumes as the camera's kernels read them, from the builds' float4 records in ``built``:
    the shadows and the world's occlusions in one colour (one float a point) where all are grey (see
    :func:`_grey`), else three (a float4); a volume's occlusion and glow in one record a point (4 floats when
    grey, else 8).  Fills each volume's table entries (bases as float indices) in ``entries`` and
    ``ambient``; returns the buffer, its bytes and the colours (1 or 3)."""
    cl = renderer.cl
    raw = np.empty((max(1, total), 4), np.float32)
    cl.enqueue_copy(renderer.queue, raw, built)
    renderer.queue.finish()
    depths = [raw[offset:offset + stride * int(np.prod(dims)):stride, :3]
              for _v, i, _light, dims, _cell, offset, stride in plan if i != -2]  # the glow is radiance
    colours = 1 if depths and all(_grey(d) for d in depths) else 3
    parts, size = [], 0

    def put(values: np.ndarray) -> int:  # appended at a float4 boundary; its base as a float index
        nonlocal size
        flat = np.ascontiguousarray(values, np.float32).reshape(-1)
        base, pad = size, -flat.size % 4
        parts.extend([flat, np.zeros(pad, np.float32)])
        size += flat.size + pad
        return base

    def depth(records: np.ndarray) -> np.ndarray:
        return records[:, :3].mean(axis=1, keepdims=True) if colours == 1 else records

    for v, i, _light, dims, _cell, offset, stride in plan:
        n = int(np.prod(dims))
        records = raw[offset:offset + stride * n:stride]
        if i >= 0:  # a light's shadow
            entries[v][i] = (put(depth(records)), dims)
        elif i == -3:  # the world's occlusion with the glow in the next record: one record
            glow = raw[offset + 1:offset + 1 + 2 * n:2, :3 if colours == 1 else 4]
            base = put(np.concatenate([depth(records), glow], axis=1))
            ambient[v].update(ambient=base, glow=base, shared=True)
        elif i == -1:
            ambient[v].update(ambient=put(depth(records)))
        else:  # the glow alone (no world light)
            ambient[v].update(glow=put(records))
    lit = np.concatenate(parts) if parts else np.zeros(4, np.float32)
    mf = cl.mem_flags
    try:
        buffer = cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=lit)
    except cl.Error as exc:
        raise DeviceError(f"out of device memory for the shadow volumes ({exc}): render fewer volumes") from None
    return buffer, int(lit.nbytes), colours


def _shadow_params(packed: _Packed, lighting: Lighting, settings: RenderSettings) -> np.ndarray:
    """Params for the shadow marches: each volume's box, step and index, no camera."""
    from .camera import Camera

    params = np.zeros(len(packed.items), dtype=PARAMS_DTYPE)
    table = np.zeros((1024, 4), np.float32)
    for v, ch in enumerate(packed.channels):
        view = ch.index_volume() if packed.layout == "sparse" else ch
        basis = Camera.orbit_volume(ch).basis(2, 2)
        params[v] = make_params(view, basis, settings.with_(width=2, height=2, step=SHADOW_STEP), 1.0, 0.0, (0, 0, 1, 1),
                                packed.brick_dims, macrocell_log2=MACROCELL_LOG2 if packed.layout == "dense" else 0,
                                table=table)
        if packed.layout == "sparse":
            params[v]["bricks"][0] = packed.offsets[v]
    for v, offset in enumerate(_block_offsets(packed, lighting)):
        params[v]["lead"][3] = offset
    return params


def _lights(lighting: Lighting) -> list:
    """The lights the table holds: every one that gives light, at most :data:`MAX_LIGHTS`."""
    return [light for light in lighting.lights if not light.dark][:MAX_LIGHTS]


def _block_offsets(packed: _Packed, lighting: Lighting) -> list[int]:
    """Where each volume's block starts in the table: every block has the same lights."""
    size = HEADER + PER_LIGHT * len(_lights(lighting)) + packed.number_rows
    return [v * size for v in range(len(packed.items))]


def _table(packed: _Packed, lighting: Lighting, entries: list, ambient: list) -> np.ndarray:
    blocks = [volume_block(item, lighting, v, packed.stride, entries[v], ambient[v], packed.numbers[v],
                           packed.number_rows)
              for v, item in enumerate(packed.items)]
    return np.ascontiguousarray(np.concatenate(blocks))


# ---------------------------------------------------------------- the render
def choose_layout(items: list[MaterialItem], settings: RenderSettings, variant: str) -> str:
    """Dense or sparse: what the settings ask; else sparse for a scene (one atlas) and for volumes read
    as bricks, dense for volumes read whole."""
    if len(items) > 1 or variant == "SCENE":
        return "sparse"
    if settings.layout in ("dense", "sparse"):
        return settings.layout
    return "sparse" if any(g.layout == "sparse" for g in items[0].grids.grids.values()) else "dense"


def _render_program(renderer, packed: _Packed, variant: str, layout: str,
                    colours: int) -> tuple[str, dict, str, tuple | None]:
    """The camera's kernel of ``variant`` for ``packed`` reading lighting volumes of ``colours`` colours:
    its file, defines, name and work-group shape."""
    if variant == "SCENE":
        return "scene.cl", _defines(packed, 1, layout, {"MAX_VOLUMES": MAX_VOLUMES, "LIGHT_COLOURS": colours}), \
            "render_scene", renderer.local_size
    extra = {"PACKET_ROWS": renderer.packet_rows, "LIGHT_COLOURS": colours}
    source, local = SOURCES[variant], renderer.local_size
    if variant == "DELAY":
        extra["DELAY_LANES"] = renderer.delay_lanes
        if renderer.group_vote:
            source, local = "delay_group.cl", renderer.delay_shape
    return source, _defines(packed, renderer.lanes, layout, extra), "render", local


def render_material(renderer, items: list[MaterialItem], lighting: Lighting, camera, settings: RenderSettings,
                    variant: str = "FAST", window: tuple[int, int, int, int] | None = None, progress=None,
                    stop=None) -> RenderResult | None:
    """Render ``items`` under the material model with ``renderer``'s device.

    ``camera`` is in the world frame.  ``variant``: one of the variants or AUTO for one volume (AUTO
    picks FAST under this model), ``"SCENE"`` for the joint march (always used for several volumes).
    ``progress(stage, done, total)`` is told of the shadow volumes as they are built; ``stop()`` true
    cancels before the next stage (the result is then ``None``).

    Returns
    -------
    RenderResult
        Premultiplied RGBA float32 ``(H, W, 4)``, row 0 at the top (alpha 1 - the mean transmittance),
        and ``transmittance`` ``(H, W, 3)``, what the world behind is seen through.
    """
    if not items:
        raise SettingsError("the frame has no volume to render")
    if len(items) > MAX_VOLUMES:
        raise SettingsError(f"the frame has {len(items)} volumes; Volray marches at most {MAX_VOLUMES} together: "
                            "hide some")
    requested = variant
    variant = "SCENE" if len(items) > 1 or variant == "SCENE" else check_variant(variant)
    auto_note = None
    if variant == AUTO:
        variant = "FAST"
        auto_note = ("material model: AUTO runs FAST (early termination, empty space skipping and branch "
                     "distribution; the transfer function's measurements do not apply)")
    cl = renderer.cl
    t_start = time.perf_counter()
    layout = choose_layout(items, settings, variant)
    brick = settings.brick if layout == "dense" else 8
    packed = _packed(renderer, items, layout, brick)
    stage = (lambda done, total: progress("shadows", done, total)) if progress is not None else None
    shadows = _shadow_volumes(renderer, packed, lighting, settings, stage, stop)
    if shadows is None:
        return None
    shadow_buf, light_entries, shadow_info = shadows
    source, defines, kernel_name, local = _render_program(renderer, packed, variant, layout, shadow_info["colours"])
    table = _table(packed, lighting, [e for e, _ in light_entries], [a for _, a in light_entries])
    offsets = _block_offsets(packed, lighting)
    bases = [item.local_camera(camera).basis(settings.width, settings.height) for item in items]
    cut = variant in CLIPPED_VARIANTS or variant == "SCENE"
    clips = [cut_box(box, renderer.visible_box and cut) for box in packed.boxes]
    views = [ch.index_volume() if layout == "sparse" else ch for ch in packed.channels]
    rects = [clip_footprint(b, v, clip) for b, v, clip in zip(bases, views, clips)] if renderer.footprint else \
        [(0, 0, settings.width, settings.height)]
    rect = enclose(rects)
    if window is not None:
        rect = intersect(rect, window)
    params = _params(packed, bases, settings, rect, clips)
    for v in range(len(items)):
        params[v]["lead"][3] = offsets[v]
    mf = cl.mem_flags
    table_buf = cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=table)
    width, height = settings.width, settings.height
    _x0, _y0, rw, rh = rect
    out_buf = cl.Buffer(renderer.context, mf.WRITE_ONLY, size=2 * max(1, rh) * width * 16)  # the rect's rows
    count_buf = cl.Buffer(renderer.context, mf.WRITE_ONLY, size=max(1, rw * rh) * 16)
    b = packed.buffers
    built = renderer.programs.get(renderer.context, source, defines, kernel_name, packed.prelude)
    if variant == "SCENE":
        params_buf = cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=params)
        args = (b["vol"], b["index"], table_buf, params_buf, np.int32(len(items)), b["visible"], out_buf, count_buf,
                shadow_buf)
        global_size = (rw, rh) if local is None else (-(-rw // local[0]) * local[0], -(-rh // local[1]) * local[1])
    else:
        args = (b["vol"], b["index"], table_buf, params[0], b["visible"], out_buf, count_buf, shadow_buf)
        global_size = renderer._global_size(rw, rh, local)
    # the image (premultiplied, clear) and the transmittance (1); the kernel writes only the rect's rows, so
    # only they are cleared on the device and read back (an F12 band is part of the frame)
    image = np.zeros((height, width, 4), dtype=np.float32)  # untouched pages cost nothing: bands stay cheap
    # the transmittance plane is read straight into its rows: (H, W, 4), the fourth unused, seen as (H, W, 3);
    # the rows outside the rect are 1, the rect's are all read back
    through = np.empty((height, width, 4), dtype=np.float32)
    read = rh if rw and rh else 0
    through[:_y0] = 1.0
    through[_y0 + read:] = 1.0
    counts = np.empty((max(1, rh), max(1, rw), 4), dtype=np.int32)
    plane = rh * width * 16
    try:
        kernel_s = 0.0
        if rw and rh:
            for k, value in enumerate(((0, 0, 0, 0), (1, 1, 1, 0))):
                cl.enqueue_fill_buffer(renderer.queue, out_buf, np.array(value, np.float32), k * plane, plane)
            built.kernel.set_args(*args)
            kernel_s = launch(cl, renderer.queue, built.kernel, global_size, local)
            cl.enqueue_copy(renderer.queue, counts, count_buf)
            cl.enqueue_copy(renderer.queue, image[_y0:_y0 + rh], out_buf)
            cl.enqueue_copy(renderer.queue, through[_y0:_y0 + rh], out_buf, src_offset=plane)
        renderer.queue.finish()
    except cl.Error as exc:
        raise DeviceError(f"the OpenCL device failed while rendering ({exc}); pick another device") from None
    totals = counts.reshape(-1, 4).sum(axis=0, dtype=np.int64) if rw and rh else np.zeros(4, np.int64)
    counters = {"samples_taken": int(totals[0]), "samples_shaded": int(totals[1]), "bricks_skipped": int(totals[2]),
                "rays_terminated": int(totals[3]), "rays_launched": int(rw * rh), "volumes": len(items),
                "bricks_visible": int(sum(int(np.count_nonzero(s)) for s in packed.visible)),
                "bricks_total": int(sum(s.size for s in packed.visible))}
    storage = {"type": "float", "bytes": packed.bytes, "layout": layout, "windowed": False,
               "grids": packed.grid_bytes, "channels": packed.count, "shadow_bytes": shadow_info["bytes"]}
    notes = [(f"material model: {len(items)} volume(s), {packed.count} grid channel(s), "
             f"{shadow_info['volumes']} shadow/ambient volume(s) {'reused' if shadow_info['reused'] else 'built'}")]
    if auto_note:
        notes.append(auto_note)
    for item in items:
        notes += [f"{item.name}: {n}" for n in item.material.notes]
    return RenderResult(image=image, variant=requested if requested != AUTO else AUTO, counters=counters,
                        kernel_s=kernel_s, wall_s=time.perf_counter() - t_start, device=renderer.info["name"],
                        build_options=list(built.options), storage=storage, rect=rect, layout=layout, notes=notes,
                        auto={"variant": variant, "reasons": [auto_note]} if auto_note else None,
                        transmittance=through[..., :3],
                        material={"model": "material", "materials": [item.material.describe() for item in items],
                       "lighting": lighting.describe(), "shadows": shadow_info, "code_hash": packed.prelude_hash,
                                  "channels": {item.name: names for item, names in zip(items, packed.names)}})
