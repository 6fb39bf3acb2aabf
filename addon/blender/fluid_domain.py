"""Blender's smoke and fire domains (Mantaflow), rendered from their OpenVDB cache for the current frame.

A domain is a mesh with a Fluid modifier of type Domain (gas).  Mantaflow writes, per frame, one
``<cache>/data/fluid_data_####.vdb`` holding every low-resolution grid: ``density``, ``flame``,
``color_r``/``color_g``/``color_b`` (density times colour), ``temperature`` (Mantaflow's *heat*, not a
temperature), ``velocity`` and ``shadow``, in index space with a uniform voxel size; and
``<cache>/config/config_####.uni``, a gzipped record of the domain (its ``p0``, cell counts,
``res_min``...).  A cached voxel ``(i, j, k)`` sits at ``p0 + cell * (res_min + (i, j, k) + 1/2)`` in the
domain's local space, ``cell`` the domain's box over its base resolution; ``res_min`` is 0 and ``p0``
the box's corner for a fixed domain, and both move frame by frame for an adaptive one (read from the
config).  What the material names is what Cycles gives a domain's shader
(``intern/cycles/blender/volume.cpp``, ``rna_fluid.cc``):

* ``density``, ``flame`` as cached; ``color`` the colour grids over the density;
* ``temperature`` from the **flame**: ``flame > 0.01 ? ignition + flame (max - ignition) : 0`` (1 = 1000 K
  with Principled Volume's default Temperature), per voxel as Cycles and EEVEE compute it (a grid made on
  loading, :func:`derived_grids`);
* ``heat`` the cached heat halved.

The high-resolution noise grids are not read (Quick Smoke never turns noise on); the base resolution
renders, and the status line says so when a domain has noise.  Grids baked in memory
(``FluidDomainSettings.density_grid``) are not used: they exist only after a bake in this session.
"""

from __future__ import annotations

import gzip
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core.errors import VolrayError
from ..core.look import expressions as ex

#: The config record's layout (``MANTA::writeConfiguration``): native-endian, 204 bytes.
CONFIG_FORMAT = "<i3iff3f3f3f3i3f16f3i3i3i3ff4s"
CONFIG_FIELDS = ("active_fields", "res", "dx", "dt", "p0", "p1", "dp0", "shift", "obj_shift_f", "obmat",
                 "base_res", "res_min", "res_max", "active_color", "time_total", "cache_id")
#: Grids of the data file the material's attributes map to.
CACHE_GRIDS = ("density", "flame", "color_r", "color_g", "color_b", "temperature")


def fluid_modifier(obj):
    """The object's Fluid modifier of type Domain, or None."""
    for mod in getattr(obj, "modifiers", ()):
        if mod.type == "FLUID" and getattr(mod, "fluid_type", "") == "DOMAIN":
            return mod
    return None


def is_domain(obj) -> bool:
    mod = fluid_modifier(obj)
    return mod is not None and getattr(mod.domain_settings, "domain_type", "GAS") == "GAS" and mod.show_render


def frame_file(cache_dir: Path, folder: str, name: str, frame: int, ext: str) -> Path:
    """A cache file of ``frame``: four digits, zero-padded (five for negative frames), as Mantaflow writes."""
    number = str(frame).zfill(4) if frame >= 0 else str(frame).zfill(5)
    return cache_dir / folder / f"{name}_{number}{ext}"


def read_config(path: Path) -> dict:
    """The domain record of a ``config_####.uni`` file (gzipped), or refuse with one line."""
    try:
        with gzip.open(path, "rb") as f:
            raw = f.read()
    except OSError as exc:
        raise VolrayError(f"the fluid cache's config {path} cannot be read ({exc})") from None
    size = struct.calcsize(CONFIG_FORMAT)
    if len(raw) < size:
        raise VolrayError(f"the fluid cache's config {path} is {len(raw)} bytes, not {size}: re-bake the domain")
    values = struct.unpack(CONFIG_FORMAT, raw[:size])
    out, i = {}, 0
    widths = (1, 3, 1, 1, 3, 3, 3, 3, 3, 16, 3, 3, 3, 3, 1, 1)
    for name, w in zip(CONFIG_FIELDS, widths):
        out[name] = values[i] if w == 1 else tuple(values[i:i + w])
        i += w
    return out


def domain_placement(settings, mesh_min, mesh_max, config: dict | None) -> dict:
    """Where a cached voxel sits in the domain's local space: ``origin + cell * (i, j, k)``."""
    lo, hi = np.asarray(mesh_min, dtype=np.float64), np.asarray(mesh_max, dtype=np.float64)
    if config is not None:
        base = np.asarray(config["base_res"], dtype=np.float64)
        p0 = np.asarray(config["p0"], dtype=np.float64)
        res_min = np.asarray(config["res_min"], dtype=np.float64)
    else:  # no config: a fixed domain, its resolution from its settings
        size = hi - lo
        longest = float(size.max())
        maxres = int(getattr(settings, "resolution_max", 32))
        base = np.array([maxres if s == longest else max(int(s / longest * maxres + 0.5), 4) for s in size], float)
        p0, res_min = lo, np.zeros(3)
    cell = (hi - lo) / np.maximum(base, 1.0)
    origin = p0 + cell * (res_min + 0.5)
    return {"origin": tuple(float(v) for v in origin), "cell": tuple(float(v) for v in cell)}


def place_grids(grids: dict, placement: dict) -> dict:
    """Each cached grid moved from Mantaflow's index space (uniform voxels from 0) into the domain's
    local space: voxel ``(i, j, k)`` of the file at ``origin + cell * (i, j, k)``; the same placed grid for
    the same read grid and placement (so the device's caches keep it across renders)."""
    cell = np.asarray(placement["cell"])
    origin = np.asarray(placement["origin"])
    out = {}
    for name, volume in grids.items():
        key = (volume.content_key(), tuple(cell), tuple(origin))
        placed = _PLACED.get(key)
        if placed is None:
            start = np.round(np.asarray(volume.origin) / np.asarray(volume.spacing))  # the box's first index
            placed = replace(volume, spacing=tuple(cell), origin=tuple(origin + cell * start))
            if len(_PLACED) > 32:
                _PLACED.clear()
            _PLACED[key] = placed
        out[name] = placed
    return out


_PLACED: dict = {}

#: The grid that :func:`derived_grids` makes from the flame: Cycles' ``temperature`` of a domain.
TEMPERATURE = "temperature (from flame)"


def flame_temperature(settings) -> tuple[float, float]:
    """The domain's (ignition, maximum) temperatures, 1 = 1000 K."""
    return float(getattr(settings, "flame_ignition", 1.5)), float(getattr(settings, "flame_max_temp", 3.0))


def derived_grids(grids: dict, derive: dict, mapped) -> dict:
    """``grids`` with the grids ``derive`` names made per voxel: ``{TEMPERATURE: ("flame", ignition,
    maximum)}`` gives ``flame > 0.01 ? ignition + flame (maximum - ignition) : 0`` (``rna_fluid.cc``);
    ``mapped(volume, fn)`` applies a voxel-wise ``fn`` with ``fn(0) == 0`` to a dense or sparse grid."""
    out = dict(grids)
    for name, (source, ign, top) in derive.items():
        if source in grids:
            out[name] = mapped(grids[source], lambda a, ign=ign, top=top: np.where(
                a > 0.01, ign + a * (top - ign), 0.0).astype(np.float32))
    return out


def domain_material(material, settings, grid_names: set[str]):
    """The material with the attributes Cycles gives a domain: temperature from the flame, colour over
    the density, heat halved (see the module docstring)."""
    # per voxel, as Cycles computes it (then interpolated): from the flame at the sample, the jump at
    # 0.01 would be a hard edge where Cycles' is a voxel wide
    names = {"temperature": ex.Grid(TEMPERATURE)}
    if {"color_r", "color_g", "color_b"} <= grid_names:
        density = ex.Grid("density")
        names["color"] = ex.Op("COMBINE", tuple(ex.op("DIVIDE", ex.Grid(f"color_{c}"), density) for c in "rgb"), 3)
    if "temperature" in grid_names:
        names["heat"] = ex.op("MULTIPLY", ex.Grid("temperature"), ex.const(0.5))
    from ..core.look import VolumeMaterial

    return VolumeMaterial(ex.fold(ex.rename_grids(material.scatter, names)),
                          ex.fold(ex.rename_grids(material.absorb, names)),
                          ex.fold(ex.rename_grids(material.emission, names)), material.anisotropy, material.name,
                          material.notes, "WORLD")


def domain_source(obj, depsgraph) -> dict:
    """What a :class:`~.frame.Source` of a smoke or fire domain at the depsgraph's frame holds: its cache
    file, its material (with the domain's attributes), the grids it reads and their placement."""
    import bpy

    from ..core.volumes import list_vdb_grids
    from .material_nodes import translate
    from .shading import object_material

    mod = fluid_modifier(obj)
    settings = mod.domain_settings
    if getattr(settings, "cache_data_format", "OPENVDB") != "OPENVDB":
        raise VolrayError(f"fluid domain '{obj.name}' caches as {settings.cache_data_format}: set its cache "
                          "format to OpenVDB and bake again")
    cache = Path(bpy.path.abspath(settings.cache_directory))
    frame = int(depsgraph.scene.frame_current) - int(getattr(settings, "cache_frame_offset", 0))
    path = frame_file(cache, "data", "fluid_data", frame, ".vdb")
    if not path.exists():
        raise VolrayError(f"fluid domain '{obj.name}' has no cache for frame {frame} ({path}): bake it")
    config_path = frame_file(cache, "config", "config", frame, ".uni")
    config = read_config(config_path) if config_path.exists() else None
    corners = np.array([list(c) for c in obj.bound_box])
    placement = domain_placement(settings, corners.min(axis=0), corners.max(axis=0), config)
    names = {e["name"] for e in list_vdb_grids(str(path))}
    material_obj = object_material(obj)
    if material_obj is None:
        raise VolrayError(f"fluid domain '{obj.name}' has no material: give it one (Quick Smoke makes a "
                          "Principled Volume)")
    translated = translate(material_obj, names | {"color", "heat"}, "WORLD")
    material = domain_material(translated, settings, names)
    notes = list(material.notes)
    if getattr(settings, "use_noise", False):
        notes.append("the domain's noise (high-resolution) grids are not read: its base resolution renders")
    if getattr(settings, "use_adaptive_domain", False) and config is None:
        notes.append("adaptive domain without its config file: placed as a fixed domain")
    material = replace(material, notes=tuple(notes))
    derive = {TEMPERATURE: ("flame", *flame_temperature(settings))} if TEMPERATURE in material.grids else {}
    read = {g for g in material.grids if g in names} | {source for source, *_ in derive.values() if source in names}
    grids = tuple(sorted((g, 1) for g in read))
    return {"path": str(path), "grid": "density", "index": -1, "transfer": "auto", "model": "MATERIAL",
            "reason": "a fluid domain: its material", "material": material, "grids": grids,
            "domain": {"placement": placement, "derive": derive}}
