"""Transfer functions: piecewise-linear RGBA over the value axis, baked to tables.

A transfer function maps a sample's value to a linear-RGB colour and an
opacity.  Opacity is given *per unit step*: the fraction of light a slab of
thickness ``unit_step`` voxels (of the smallest spacing) absorbs.  Rendering
with another step ``dt`` uses the corrected opacity

    alpha' = 1 - (1 - alpha) ** (dt / unit)

computed as ``tau = -log1p(-alpha) * dt / unit`` (optical depth per step), so
tiny opacities keep their precision in float32 and the kernels accumulate
optical depth instead of multiplying transmittances close to 1.

JSON form (see ``docs/transfer-functions.md``)::

    {"name": "ct-bone", "space": "data",
     "points": [[value, r, g, b, a], ...], "unit_step": 1.0}

``space`` is ``"normalized"`` (values on 0..1) or ``"data"`` (values in the
volume's own units, Hounsfield units for CT); data-space points are placed on
the normalised axis with the volume's value range when the table is baked.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import TransferFunctionError

#: Number of entries of a baked table: 1024 steps resolve 12-bit CT windows.
LUT_SIZE = 1024

#: Largest optical depth per step: alpha = 1 - 1e-13, opaque for any purpose,
#: yet finite so sums stay finite in float32.
MAX_TAU = 30.0


@dataclass(frozen=True)
class TransferFunction:
    """Piecewise-linear RGBA control points over the value axis.

    Parameters
    ----------
    points : sequence of (value, r, g, b, a)
        Control points; sorted by value on construction.  Colours are linear
        RGB in 0..1, ``a`` is the opacity per ``unit_step``.  Outside the first
        and last point the end values hold.
    space : {"normalized", "data"}
        Whether ``value`` is on the normalised 0..1 axis or in data units.
    unit_step : float
        Length, in voxels of the smallest spacing, that ``a`` refers to.
    name : str
        Label reported in results.
    """

    points: tuple[tuple[float, float, float, float, float], ...]
    space: str = "normalized"
    unit_step: float = 1.0
    name: str = "custom"
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.space not in ("normalized", "data"):
            raise TransferFunctionError(f"transfer function space must be 'normalized' or 'data', not {self.space!r}")
        try:
            pts = np.asarray(self.points, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TransferFunctionError(f"transfer function '{self.name}': points must be numbers ({exc})") from None
        if pts.ndim != 2 or pts.shape[1] != 5 or len(pts) < 1:
            raise TransferFunctionError(
                f"transfer function '{self.name}': points must be a list of [value, r, g, b, a]; got shape {pts.shape}"
            )
        if not np.isfinite(pts).all():
            raise TransferFunctionError(f"transfer function '{self.name}': points must be finite")
        if (pts[:, 1:] < 0).any() or (pts[:, 1:] > 1).any():
            raise TransferFunctionError(f"transfer function '{self.name}': colours and opacities must lie in 0..1")
        if not (np.isfinite(self.unit_step) and self.unit_step > 0):
            raise TransferFunctionError(f"transfer function '{self.name}': unit_step must be positive")
        order = np.argsort(pts[:, 0], kind="stable")
        object.__setattr__(self, "points", tuple(tuple(float(v) for v in row) for row in pts[order]))

    # ------------------------------------------------------------------ tables
    def rgba_table(self, value_range: tuple[float, float], size: int = LUT_SIZE) -> np.ndarray:
        """Colour and per-unit-step opacity sampled on the normalised axis.

        Parameters
        ----------
        value_range : (lo, hi)
            The volume's range, used to place data-space points.
        size : int
            Number of table entries; entry ``i`` holds the value ``i / (size - 1)``.

        Returns
        -------
        numpy.ndarray
            ``(size, 4)`` float64 array of linear RGB and opacity.
        """
        pts = np.asarray(self.points, dtype=np.float64)
        xs = pts[:, 0]
        if self.space == "data":
            lo, hi = value_range
            xs = (xs - lo) / (hi - lo) if hi > lo else np.where(xs <= lo, 0.0, 1.0)
        grid = np.linspace(0.0, 1.0, size)
        if len(xs) == 1:
            return np.repeat(pts[:, 1:], size, axis=0)
        return np.stack([np.interp(grid, xs, pts[:, c]) for c in range(1, 5)], axis=1)

    def step_table(self, value_range: tuple[float, float], step_ratio: float, size: int = LUT_SIZE) -> np.ndarray:
        """Table the kernels read: colour and optical depth per render step.

        Parameters
        ----------
        value_range : (lo, hi)
            The volume's range.
        step_ratio : float
            Render step divided by ``unit_step`` (both in voxels).

        Returns
        -------
        numpy.ndarray
            ``(size, 4)`` float32 array ``(r, g, b, tau)`` with
            ``tau = -log1p(-alpha) * step_ratio`` clamped to :data:`MAX_TAU`;
            the corrected opacity is ``alpha' = -expm1(-tau)``.
        """
        table = self.rgba_table(value_range, size)
        alpha = table[:, 3]
        with np.errstate(divide="ignore"):
            tau = -np.log1p(-alpha) * float(step_ratio)
        table[:, 3] = np.minimum(tau, MAX_TAU)
        return np.ascontiguousarray(table, dtype=np.float32)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        """The documented JSON form."""
        return {"name": self.name, "space": self.space, "unit_step": self.unit_step,
                "points": [list(p) for p in self.points]}

    @classmethod
    def from_dict(cls, obj: dict) -> TransferFunction:
        """Build from the JSON form, with a clear error for each missing part."""
        if not isinstance(obj, dict) or "points" not in obj:
            raise TransferFunctionError("a transfer function JSON object needs a 'points' list of [value, r, g, b, a]")
        unknown = set(obj) - {"name", "space", "unit_step", "points", "description"}
        if unknown:
            raise TransferFunctionError(f"unknown transfer function keys: {sorted(unknown)}")
        try:
            points = tuple(tuple(p) for p in obj["points"])
        except TypeError:
            raise TransferFunctionError("transfer function 'points' must be a list of lists") from None
        return cls(points=points, space=obj.get("space", "normalized"), unit_step=float(obj.get("unit_step", 1.0)),
                   name=str(obj.get("name", "custom")))

    @classmethod
    def from_json_file(cls, path: str | Path) -> TransferFunction:
        """Read a transfer function from a JSON file."""
        path = Path(path)
        try:
            obj = json.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise TransferFunctionError(f"cannot read transfer function file {path}: {exc.strerror}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise TransferFunctionError(f"transfer function file {path} is not valid JSON: {exc}") from None
        return cls.from_dict(obj)


def visible_span(table: np.ndarray) -> tuple[float, float]:
    """The table positions ``[lo, hi)`` outside which classification gives an optical depth of exactly 0.

    The kernels classify a sample at ``f = s (L - 1)`` from entries ``i = min(floor(f), L - 2)`` and
    ``i + 1`` (``docs/model.md``), so a sample whose two entries both have ``tau = 0`` is transparent
    whatever its weight.  Their ``classify_packet`` tests ``lo <= f < hi`` on whole packets and reads
    the table only when some lane lies inside: most samples of a CT lie in air or tissue that the
    transfer function hides, and the table lookup is a third to a half of a trilinear read's cost.

    With ``j0`` and ``j1`` the first and last entries with ``tau > 0``, ``lo = j0 - 1`` and
    ``hi = j1 + 1``, both integers, so the float32 comparison is exact.  ``lo`` is ``-inf`` when
    ``j0 < 2`` (a sample a rounding error below 0 reads entries 0 and 1, with a negative weight) and
    ``hi`` is ``+inf`` when ``j1 > L - 3`` (a sample above 1 reads the last two); a table with no
    visible entry has the empty span ``(0, 0)``.  A NaN sample is outside every span, as it is
    transparent.  Nothing the image depends on changes: a lane outside gets zero colour as well,
    and the colour of a sample with ``tau = 0`` is weighted by its opacity, 0.

    Parameters
    ----------
    table : numpy.ndarray
        ``(L, 4)`` step table ``(r, g, b, tau)`` (:meth:`TransferFunction.step_table`).

    Returns
    -------
    tuple of float
        ``(lo, hi)`` in table positions.
    """
    size = len(table)
    shown = np.flatnonzero(np.asarray(table)[:, 3] > 0)
    if shown.size == 0:
        return 0.0, 0.0
    first, last = int(shown[0]), int(shown[-1])
    lo = float(first - 1) if first >= 2 else -np.inf
    hi = float(last + 1) if last <= size - 3 else np.inf
    return lo, hi


# ---------------------------------------------------------------------- presets
# Values follow the usual CT windows (bone from ~200 HU, soft tissue -100..300 HU,
# as in 3D Slicer's CT presets); opacities are per voxel step.
PRESETS: dict[str, dict] = {
    "ct-bone": {
        "space": "data", "description": "CT in Hounsfield units: bone opaque and ivory, soft tissue hidden",
        "points": [[-1000, 0, 0, 0, 0], [150, 0.55, 0.25, 0.15, 0], [300, 0.9, 0.82, 0.7, 0.25],
                   [1200, 1.0, 0.98, 0.92, 0.8], [3071, 1.0, 1.0, 1.0, 0.9]],
    },
    "ct-soft-tissue": {
        "space": "data", "description": "CT in Hounsfield units: fat and organs translucent, bone bright",
        "points": [[-1000, 0, 0, 0, 0], [-150, 0.6, 0.3, 0.2, 0], [20, 0.8, 0.4, 0.3, 0.05],
                   [80, 0.9, 0.6, 0.5, 0.12], [300, 1.0, 0.95, 0.85, 0.5], [3071, 1.0, 1.0, 1.0, 0.7]],
    },
    "mr": {
        "space": "normalized", "description": "MR or any unitless scan: a grey ramp over the upper range",
        "points": [[0.0, 0, 0, 0, 0], [0.15, 0.3, 0.3, 0.35, 0], [0.5, 0.8, 0.75, 0.7, 0.1],
                   [1.0, 1.0, 1.0, 1.0, 0.4]],
    },
    "industrial-ct": {
        "space": "normalized", "description": "industrial CT (engine, castings): air clear, metal opaque",
        "points": [[0.0, 0, 0, 0, 0], [0.2, 0.3, 0.45, 0.7, 0], [0.35, 0.55, 0.65, 0.8, 0.15],
                   [0.6, 0.9, 0.8, 0.6, 0.6], [1.0, 1.0, 1.0, 1.0, 0.9]],
    },
    "smoke": {
        "space": "normalized", "description": "fog volumes such as simulated smoke: grey, mostly translucent",
        "points": [[0.0, 0.9, 0.9, 0.9, 0], [0.02, 0.9, 0.9, 0.9, 0.01], [1.0, 1.0, 1.0, 1.0, 0.5]],
    },
    "density-map": {
        "space": "normalized", "description": "cryo-EM and crystallographic density maps: clear up to the "
                                              "threshold, then a golden surface-like rise",
        "points": [[0.0, 0.9, 0.75, 0.45, 0], [0.2, 0.9, 0.75, 0.45, 0], [0.24, 0.95, 0.82, 0.55, 0.35],
                   [0.5, 1.0, 0.9, 0.7, 0.7], [1.0, 1.0, 1.0, 0.9, 0.9]],
    },
    "grayscale": {
        "space": "normalized", "description": "linear grey ramp, opacity rising with value",
        "points": [[0.0, 0, 0, 0, 0], [1.0, 1, 1, 1, 0.5]],
    },
}


def preset(name: str) -> TransferFunction:
    """A preset by name; raises :class:`TransferFunctionError` listing the choices."""
    try:
        spec = PRESETS[name]
    except KeyError:
        raise TransferFunctionError(f"unknown transfer function preset {name!r}; choose one of {sorted(PRESETS)}") from None
    return TransferFunction(points=tuple(tuple(p) for p in spec["points"]), space=spec["space"], name=name)


def resolve(spec: str | dict | TransferFunction) -> TransferFunction:
    """A transfer function from a preset name, a JSON file path, a dict or itself."""
    if isinstance(spec, TransferFunction):
        return spec
    if isinstance(spec, dict):
        return TransferFunction.from_dict(spec)
    if spec in PRESETS:
        return preset(spec)
    if str(spec).endswith(".json") or Path(str(spec)).is_file():
        return TransferFunction.from_json_file(spec)
    raise TransferFunctionError(f"unknown transfer function {spec!r}: give a preset ({', '.join(sorted(PRESETS))}) or a .json file")
