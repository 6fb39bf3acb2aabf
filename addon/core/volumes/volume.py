"""The core's volume model: a dense scalar grid with its geometry.

:class:`Volume` holds every voxel of its box; :class:`~sparse.SparseVolume` holds
only the bricks that are not constant.  Both share :class:`BoxGeometry`, so the
camera, the renderer and the Blender layer place either the same way.

Conventions used everywhere in Volray (kernels, reference renderer, readers):

* ``data`` is indexed ``(z, y, x)``: x varies fastest in memory.
* ``spacing`` and ``origin`` are given in ``(x, y, z)`` order, in world units
  (millimetres for CT).  Voxel ``(i, j, k)`` (x, y, z indices) has its centre at
  ``origin + (i, j, k) * spacing``.
* The volume's box covers whole voxels: from ``origin - spacing / 2`` to
  ``origin + (shape_xyz - 1/2) * spacing``.  Reads outside the voxel centres
  clamp to the edge, so a 1x1x1 volume is a constant box, not a point.
* Values are mapped to ``0..1`` for the transfer function by
  ``(v - lo) / (hi - lo)`` over ``value_range``; a constant volume maps to 0.
  The original range is kept so presets written in data units (Hounsfield
  units for CT) can be placed on the normalised axis.
* NaN and Inf voxels are *transparent*: they are excluded from the value range
  and counted in :attr:`Volume.nonfinite_count`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from ..errors import VolumeError

#: One number per volume ever made: device caches key on it, because ``id()`` and data addresses are
#: reused once a volume is freed (the frames of a sequence come and go).
_TOKENS = itertools.count()


def new_token() -> int:
    """A number no other volume of this process has."""
    return next(_TOKENS)


class BoxGeometry:
    """The world box of a voxel grid, from ``shape_xyz``, ``spacing`` and ``origin``.

    A mixin: the class using it provides those three attributes.
    """

    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]
    value_range: tuple[float, float] | None

    @property
    def shape_xyz(self) -> tuple[int, int, int]:  # pragma: no cover - provided by the subclass
        raise NotImplementedError

    @property
    def voxel_count(self) -> int:
        """Voxels in the box (active or not)."""
        nx, ny, nz = self.shape_xyz
        return nx * ny * nz

    @property
    def box_min(self) -> np.ndarray:
        """World corner of the box with the smallest coordinates."""
        return np.asarray(self.origin) - 0.5 * np.asarray(self.spacing)

    @property
    def box_max(self) -> np.ndarray:
        """World corner of the box with the largest coordinates."""
        return np.asarray(self.origin) + (np.asarray(self.shape_xyz) - 0.5) * np.asarray(self.spacing)

    @property
    def center(self) -> np.ndarray:
        """Centre of the box in world units."""
        return 0.5 * (self.box_min + self.box_max)

    @property
    def extent(self) -> np.ndarray:
        """Box size ``(x, y, z)`` in world units."""
        return self.box_max - self.box_min

    @property
    def min_spacing(self) -> float:
        """Smallest voxel edge: the unit of ``step`` (in voxels) and of gradients."""
        return float(min(self.spacing))

    def normalize_value(self, value: float) -> float:
        """Map one value in data units to the normalised axis (unclipped)."""
        lo, hi = self.value_range  # type: ignore[misc]
        return 0.0 if hi <= lo else (float(value) - lo) / (hi - lo)


def check_geometry(name: str, spacing, origin) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Spacing and origin as float triples, or :class:`VolumeError` naming what is wrong."""
    spacing_f = tuple(float(s) for s in spacing)
    origin_f = tuple(float(o) for o in origin)
    if len(spacing_f) != 3 or not all(np.isfinite(s) and s > 0 for s in spacing_f):
        raise VolumeError(f"volume '{name}' needs three positive finite spacings; got {spacing}")
    if len(origin_f) != 3 or not all(np.isfinite(o) for o in origin_f):
        raise VolumeError(f"volume '{name}' needs a finite 3-D origin; got {origin}")
    return spacing_f, origin_f


def check_value_range(name: str, value_range) -> tuple[float, float]:
    """A given ``(lo, hi)`` as floats, or :class:`VolumeError`."""
    lo, hi = (float(v) for v in value_range)
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
        raise VolumeError(f"volume '{name}': bad value range {value_range}")
    return lo, hi


@dataclass
class Volume(BoxGeometry):
    """A dense scalar volume with spacing, origin and its value range.

    Parameters
    ----------
    data : numpy.ndarray
        3-D array indexed ``(z, y, x)``; any real dtype.  Kept as given (the
        smallest exact type is what the device stores where possible).
    spacing : tuple of float
        Voxel size ``(sx, sy, sz)`` in world units; each must be positive.
    origin : tuple of float
        World position ``(x, y, z)`` of the centre of voxel ``(0, 0, 0)``.
    name : str
        A label used in results and image names.
    value_range : tuple of float, optional
        ``(lo, hi)`` used for normalisation; defaults to the finite min/max.
    info : dict
        What the reader did (grid chosen, dtype, orientation...), reported as is.
    """

    data: np.ndarray
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "volume"
    value_range: tuple[float, float] | None = None
    info: dict = field(default_factory=dict)
    nonfinite_count: int = 0

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.ndim != 3:
            raise VolumeError(f"volume '{self.name}' must be 3-D (z, y, x); got shape {data.shape}")
        if min(data.shape) < 1:
            raise VolumeError(f"volume '{self.name}' is empty: shape {data.shape}")
        if not (np.issubdtype(data.dtype, np.number) or data.dtype == np.bool_):
            raise VolumeError(f"volume '{self.name}' has non-numeric dtype {data.dtype}")
        if np.iscomplexobj(data):
            raise VolumeError(f"volume '{self.name}' is complex; give a real array")
        spacing, origin = check_geometry(self.name, self.spacing, self.origin)
        if data.dtype == np.bool_:
            data = data.astype(np.uint8)
        self.data = data
        self.spacing = spacing  # type: ignore[assignment]
        self.origin = origin  # type: ignore[assignment]
        if np.issubdtype(data.dtype, np.floating):
            finite = np.isfinite(data)
            self.nonfinite_count = int(data.size - np.count_nonzero(finite))
        else:
            finite = None
            self.nonfinite_count = 0
        if self.value_range is None:
            self.value_range = _finite_range(data, finite)
        else:
            self.value_range = check_value_range(self.name, self.value_range)
        self._token = new_token()

    #: Every voxel is in memory (see :class:`~sparse.SparseVolume` for the other layout).
    layout = "dense"

    @property
    def shape_xyz(self) -> tuple[int, int, int]:
        """Number of voxels along x, y and z."""
        nz, ny, nx = self.data.shape
        return nx, ny, nz

    @property
    def dtype(self) -> np.dtype:
        """The data's own dtype."""
        return self.data.dtype

    def content_key(self) -> tuple:
        """Identity of the content for device caches (volumes are treated as immutable)."""
        data = self.data
        return ("dense", self._token, data.shape, str(data.dtype), tuple(self.value_range), self.spacing,
                self.origin)

    # ------------------------------------------------------------------ values
    def normalized(self) -> np.ndarray:
        """Values mapped to ``0..1`` as float32, non-finite voxels kept as NaN.

        Returns
        -------
        numpy.ndarray
            C-contiguous float32 array of the same shape.  Values outside
            ``value_range`` are clipped, so an explicit window saturates.
        """
        return normalize_values(self.data, self.value_range, bool(self.nonfinite_count))

    def summary(self) -> dict:
        """JSON-ready description used by the render script and the results table."""
        return {
            "name": self.name,
            "shape": list(self.data.shape),
            "shape_order": "zyx",
            "layout": "dense",
            "spacing": list(self.spacing),
            "origin": list(self.origin),
            "dtype": str(self.data.dtype),
            "value_range": list(self.value_range),  # type: ignore[arg-type]
            "nonfinite_voxels": self.nonfinite_count,
            "info": self.info,
        }


def normalize_values(values: np.ndarray, value_range, has_nonfinite: bool = True,
                     out: np.ndarray | None = None) -> np.ndarray:
    """``values`` mapped to ``0..1`` with ``value_range`` as float32, clipped, non-finite values NaN.

    The one mapping both layouts use (dense voxels and sparse bricks), so they hold
    bit-identical numbers for the same voxel.  Works in chunks along the first axis, so the
    float64 intermediate costs a few MB, not eight bytes per voxel; ``out`` (float32, same
    shape) receives the result when given.
    """
    lo, hi = value_range
    scale = 1.0 / (hi - lo) if hi > lo else 0.0
    values = np.asarray(values)
    if out is None:
        out = np.empty(values.shape, dtype=np.float32)
    floating = has_nonfinite and np.issubdtype(values.dtype, np.floating)
    rows = max(1, _CHUNK // max(1, values[:1].size))
    for start in range(0, len(values), rows):
        part = values[start:start + rows]
        # float64 arithmetic before the cast: int32 CT and 1e30-scaled floats
        # keep their relative precision until the final rounding.
        unit = (part.astype(np.float64) - lo) * scale
        np.clip(unit, 0.0, 1.0, out=unit)
        if floating:
            unit[~np.isfinite(part)] = np.nan
        out[start:start + rows] = unit
    return out


#: Values per chunk of :func:`normalize_values`.
_CHUNK = 1 << 20


def _finite_range(data: np.ndarray, finite: np.ndarray | None) -> tuple[float, float]:
    """Min and max over finite voxels; ``(0, 0)`` when there are none."""
    if finite is None:
        return float(data.min()), float(data.max())
    if not finite.any():
        return 0.0, 0.0
    values = data[finite] if not finite.all() else data
    return float(values.min()), float(values.max())
