"""AUTO: the variant and brick size a scene needs, from what it measures of that scene.

The user should not have to know which optimisation fits their volume.  AUTO
measures three things, all cheap next to a render, and records them with its
reasons in the results:

* **occupancy**: the fraction of bricks *in view* (inside the camera's
  frustum) that are visible under the transfer function, for bricks of 4, 8
  and 16 voxels.  Few visible bricks means empty space skipping pays.
* **transparent fraction**: the fraction of finite voxels whose value
  classifies to zero opacity.  Many transparent samples inside visible bricks
  means transparent voxel skipping pays.
* **opacity**: the mean per-step opacity of the non-transparent voxels; the
  higher it is, the sooner rays saturate and early termination stops them.

Rules: if any skipping can pay (occupancy below 95% or more than 5%
transparent voxels) AUTO renders FAST (ERT + ESS + RBDV), else ERT, which has
no per-sample brick lookup or branch to pay for.  It takes the coarsest
bricks whose occupancy stays within 1 point of 4-voxel bricks' (fewer jumps
for the same skipping), else 4: with macrocells of 4^3 bricks over them
(kernels/dense.h) the jumps through empty space stay long, and fine bricks
leave fewer transparent samples to take inside visible bricks.  ERT uses the user's threshold,
so AUTO's image is within ERT's bound of BVR's.

Before that, with the settings' layout ``"auto"``, AUTO picks the device layout
(:func:`choose_layout`): the sparse brick atlas for large, mostly constant boxes
and for boxes too large to hold dense, the dense box otherwise.  On the sparse
layout bricks are 8^3 and occupancy is measured over the box's voxels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..volumes.bricks import macrocell_visible, visible_bricks
from ..volumes.volume import Volume
from .camera import RayBasis, project

#: Skipping pays below this occupancy of visible bricks in view ...
OCCUPANCY_LIMIT = 0.95
#: ... or above this fraction of transparent voxels.
TRANSPARENT_LIMIT = 0.05
#: Coarse bricks are taken while their occupancy is within this of the fine ones'.
COARSE_SLACK = 0.01
BRICK_CHOICES = (4, 8, 16)
#: The brick size the frustum test projects (the others' flags are derived from it).
PROJECTED = 8
#: The sparse layout is taken below this fraction of stored bricks ...
SPARSE_OCCUPANCY = 0.25
#: ... in boxes of at least this many voxels (about 320^3); smaller boxes render faster dense.
SPARSE_MIN_BOX = 1 << 25


@dataclass
class AutoChoice:
    """What AUTO picked, what it measured and why."""

    variant: str
    brick: int
    measured: dict
    reasons: list[str] = field(default_factory=list)

    layout: str = "dense"

    def to_dict(self) -> dict:
        return {"variant": self.variant, "brick": self.brick, "layout": self.layout, "measured": self.measured,
                "reasons": self.reasons}

    def absorb_layout(self, choice: LayoutChoice) -> None:
        """Put AUTO's layout decision in front of its variant reasons."""
        self.layout = choice.layout
        self.measured = {**choice.measured, **self.measured}
        self.reasons = choice.reasons + self.reasons


@dataclass
class LayoutChoice:
    """Dense or sparse on the device, what was measured and why."""

    layout: str
    measured: dict
    reasons: list[str] = field(default_factory=list)


def choose_layout(volume, max_alloc_bytes: int) -> LayoutChoice:
    """Dense box or sparse atlas for ``volume``, from its size and the fraction of bricks the atlas stores.

    Measured on PoCL (``docs/results/sparse.md``): the sparse layout's index lookups cost about
    15% per sample, so a box that fits the caches renders faster dense whatever its occupancy;
    on a large, mostly empty box the sparse layout wins (it jumps empty space a 128^3 cell at a
    time where the dense one steps through every 8^3 brick) and holds a fraction of the memory.
    """
    from ..volumes.sparse import DENSIFY_LIMIT, constant_fraction

    occupancy = volume.occupancy if volume.layout == "sparse" else 1.0 - constant_fraction(volume)
    box = volume.voxel_count
    measured = {"stored_brick_fraction": occupancy, "box_voxels": box}
    dense_bytes = box * 4  # float32, the widest device storage
    limit = DENSIFY_LIMIT if volume.layout == "sparse" else 2**31 - 1
    if box > limit or dense_bytes > max_alloc_bytes:
        reason = (f"sparse layout: a dense box of {box} voxels ({dense_bytes / 2**20:.0f} MiB as float) does not "
                  f"fit (limit {min(limit, max_alloc_bytes // 4)} voxels); {occupancy:.1%} of its bricks are stored")
        return LayoutChoice("sparse", measured, [reason])
    if occupancy < SPARSE_OCCUPANCY and box >= SPARSE_MIN_BOX:
        reason = (f"sparse layout: {occupancy:.1%} of the bricks vary in a box of {box} voxels (at least "
                  f"{SPARSE_MIN_BOX}): empty space is jumped a cell at a time")
        return LayoutChoice("sparse", measured, [reason])
    why = (f"only {box} voxels (below {SPARSE_MIN_BOX})" if box < SPARSE_MIN_BOX
           else f"{occupancy:.0%} of the bricks vary (at least {SPARSE_OCCUPANCY:.0%})")
    reason = f"dense layout: {why}, so the sparse index lookups (about 15% per sample) would not pay"
    return LayoutChoice("dense", measured, [reason])


def bricks_in_view(basis: RayBasis, volume: Volume, brick: int, grid_shape: tuple[int, int, int]) -> np.ndarray:
    """Bricks whose box can appear in the image: outside the frustum, no ray reaches them.

    Projects every brick's eight corners with the rays' own basis; a brick
    with a corner behind a perspective eye is kept (conservative).

    Returns
    -------
    numpy.ndarray
        bool array of ``grid_shape`` (z, y, x).
    """
    bz, by, bx = grid_shape
    spacing, origin = np.asarray(volume.spacing), np.asarray(volume.origin)
    edges = [np.minimum(np.arange(n + 1) * brick, size) - 0.5 for n, size in zip((bx, by, bz), volume.shape_xyz)]
    # Neighbouring bricks share corners: project the lattice of brick corners once (8x fewer points
    # than brick by brick), then take each brick's extremes over its eight lattice neighbours.
    lattice = np.stack(np.meshgrid(*edges, indexing="ij"), -1)  # (bx + 1, by + 1, bz + 1, 3)
    u, v, depth = project(basis, lattice * spacing + origin)
    corners = [(slice(i, i + bx), slice(j, j + by), slice(k, k + bz)) for i, j, k in np.ndindex(2, 2, 2)]
    behind = np.zeros((bx, by, bz), bool)
    if not basis.orthographic:
        behind = np.logical_or.reduce([depth[c] <= 0 for c in corners])
        u, v = np.where(depth > 0, u, 0.0), np.where(depth > 0, v, 0.0)
    u_max, u_min = np.maximum.reduce([u[c] for c in corners]), np.minimum.reduce([u[c] for c in corners])
    v_max, v_min = np.maximum.reduce([v[c] for c in corners]), np.minimum.reduce([v[c] for c in corners])
    inside = (u_max >= -1) & (u_min <= 1) & (v_max >= -1) & (v_min <= 1)
    return (inside | behind).transpose(2, 1, 0)


def choose(volume, table: np.ndarray, basis: RayBasis, ranges_for, exact: bool = False,
           value_error: float | None = None) -> AutoChoice:
    """Pick the variant and brick size for one render.

    Parameters
    ----------
    volume : Volume
        The volume.
    table : numpy.ndarray
        The step table the render will use.
    basis : RayBasis
        The render's rays.
    ranges_for : callable
        ``ranges_for(brick)`` gives the brick min/max table (cached by the renderer).
    exact, value_error
        How the device holds the values (see :func:`~..volumes.bricks.visible_bricks`).
    """
    if volume.layout == "sparse":
        return _choose_sparse(volume, table, ranges_for(8), exact, value_error)
    measured: dict = {}
    # Per render only the view changes: the visibility per brick size is kept per transfer function, and
    # the frustum is tested once, on bricks of PROJECTED voxels (this runs before every viewport frame): a
    # coarser brick is in view when one of its parts is, a finer one when its parent is (conservative).
    table_key = _table_key(table)
    view = None
    for brick in BRICK_CHOICES:
        visible = _memo(("visible", volume.content_key(), table_key, brick, exact, value_error),
                        lambda b=brick: visible_bricks(ranges_for(b), table, exact, value_error).astype(bool))
        if view is None:
            view = bricks_in_view(basis, volume, PROJECTED, tuple(-(-n // PROJECTED) for n in volume.data.shape))
        in_view = _regrid(view, PROJECTED, brick, visible.shape)
        seen = int(in_view.sum())
        measured[f"occupancy_{brick}"] = float(visible[in_view].sum() / seen) if seen else 0.0
        measured[f"bricks_in_view_{brick}"] = seen
        measured[f"bricks_total_{brick}"] = int(visible.size)
    transparent, opacity = _memo(("dense", volume.content_key(), table_key),
                                 lambda: _value_statistics(volume, table))
    measured["transparent_fraction"] = transparent
    measured["mean_opacity"] = opacity
    occ4, occ8, occ16 = measured["occupancy_4"], measured["occupancy_8"], measured["occupancy_16"]
    variant, reasons = _skipping(occ8, transparent, f"{occ8:.0%} of the bricks in view are visible",
                                 "empty space skipping pays", f"{transparent:.0%} of the voxels")
    # Measured (PoCL, 2-core Xeon, FAST, 512^2, macrocells on): 4-voxel bricks 0.062 s against 0.074 s with 8
    # and 0.089 s with 16 on the engine CT, 0.389 / 0.400 / 0.418 s on the abdomen CT.  Coarse bricks are
    # taken only when they skip practically as much.
    brick = 16 if occ16 <= occ4 + COARSE_SLACK else 8 if occ8 <= occ4 + COARSE_SLACK else 4
    if variant == "FAST":
        reasons.append(f"bricks of {brick}: occupancy {occ4:.0%} with 4, {occ8:.0%} with 8, {occ16:.0%} with 16")
    reasons.append(f"early termination on: mean opacity per step {opacity:.3f} of the non-transparent voxels")
    return AutoChoice(variant=variant, brick=brick, measured=measured, reasons=reasons)


def _choose_sparse(volume, table: np.ndarray, ranges: np.ndarray, exact: bool, value_error) -> AutoChoice:
    """AUTO on the sparse layout: bricks are 8^3; FAST unless nothing can be skipped."""
    visible = visible_bricks(ranges, table, exact, value_error).astype(bool)
    voxels = _memo(("voxels", volume.content_key()), volume.slot_voxels)
    fraction = float(voxels[visible].sum() / max(1, voxels.sum()))
    stored = volume.stored_bricks
    transparent, opacity = _memo(("sparse", volume.content_key(), _table_key(table)),
                                 lambda: _value_statistics_sparse(volume, table, voxels))
    measured = {"visible_voxel_fraction": fraction, "stored_bricks": stored, "box_bricks": volume.box_bricks,
                "stored_bricks_visible": int(visible[:stored].sum()), "transparent_fraction": transparent,
                "mean_opacity": opacity}
    variant, reasons = _skipping(fraction, transparent, f"{fraction:.1%} of the box's voxels lie in visible bricks",
                                 "empty space skipping pays, a brick or a whole invisible cell at a time",
                                 f"{transparent:.0%} of the voxels")
    reasons.append(f"early termination on: mean opacity per step {opacity:.3f} of the non-transparent voxels")
    return AutoChoice(variant=variant, brick=8, measured=measured, reasons=reasons, layout="sparse")


#: What AUTO measured of a (volume, table): it does not depend on the view, so a viewport or an animation
#: that only moves the camera measures once.
_MEMO: dict[tuple, object] = {}


def _skipping(occupancy: float, transparent: float, occupied: str, pays: str, voxels: str) -> tuple[str, list[str]]:
    """FAST when any skipping can pay (occupancy below :data:`OCCUPANCY_LIMIT` or more than
    :data:`TRANSPARENT_LIMIT` transparent), else ERT; with the reasons in the layout's own words."""
    if occupancy < OCCUPANCY_LIMIT or transparent > TRANSPARENT_LIMIT:
        reasons = [f"{occupied}: {pays}"] if occupancy < OCCUPANCY_LIMIT else []
        if transparent > TRANSPARENT_LIMIT:
            reasons.append(f"{voxels} are transparent: transparent voxel skipping pays")
        return "FAST", reasons
    return "ERT", [f"{occupied} and {voxels} are transparent: nothing to skip, so no brick lookups or branches"]


def _regrid(in_view: np.ndarray, size: int, brick: int, shape: tuple[int, int, int]) -> np.ndarray:
    """In-view flags of ``size``-voxel bricks as flags of ``brick``-voxel bricks of ``shape``."""
    if brick == size:
        return in_view
    if brick > size:  # any of its parts
        return macrocell_visible(in_view, brick // size).astype(bool)[:shape[0], :shape[1], :shape[2]]
    f = size // brick  # its parent's flag
    return np.repeat(np.repeat(np.repeat(in_view, f, 0), f, 1), f, 2)[:shape[0], :shape[1], :shape[2]]


def _memo(key: tuple, compute):
    value = _MEMO.get(key)
    if value is None:
        if len(_MEMO) >= 64:
            _MEMO.clear()
        value = _MEMO[key] = compute()
    return value


def _table_key(table: np.ndarray) -> int:
    return hash(np.ascontiguousarray(table).tobytes())


def _value_statistics(volume: Volume, table: np.ndarray) -> tuple[float, float]:
    """Fraction of finite voxels classified transparent, and mean opacity of the others.

    From a histogram with one bin per table entry, so the cost is one pass
    over the voxels and nothing per render beyond it.
    """
    values = volume.data
    step = max(1, round((values.size / 4e6) ** (1 / 3)))  # a 4-million-voxel subsample is plenty
    sample = values[::step, ::step, ::step]
    return _histogram_statistics(_bins(sample, volume.value_range, len(table)), table)


def _value_statistics_sparse(volume, table: np.ndarray, voxels: np.ndarray) -> tuple[float, float]:
    """:func:`_value_statistics` of a sparse volume: stored voxels (subsampled) and constants by voxel count."""
    size = len(table)
    stored = volume.stored_bricks
    counts = np.zeros(size, dtype=np.float64)
    if stored:
        step = max(1, round(stored * 512 / 4e6))
        inside = volume.interior_mask()[::step]  # a brick on the box's faces holds copies beyond it
        part = _bins(volume.atlas[::step, :8, :8, :8][inside], volume.value_range, size)
        counts += part * (voxels[:stored].sum() / max(1, part.sum()))
    if len(volume.constants):
        unit = np.clip((volume.constants.astype(np.float64) - volume.value_range[0])
                       * (1.0 / (volume.value_range[1] - volume.value_range[0])
                          if volume.value_range[1] > volume.value_range[0] else 0.0), 0.0, 1.0)
        finite = np.isfinite(unit)
        counts += np.bincount(np.rint(unit[finite] * (size - 1)).astype(np.int64),
                              weights=voxels[stored:][finite].astype(np.float64), minlength=size)
    return _histogram_statistics(counts, table)


def _bins(values: np.ndarray, value_range, size: int) -> np.ndarray:
    """Histogram of finite values over the table's entries."""
    lo, hi = value_range
    scale = 1.0 / (hi - lo) if hi > lo else 0.0
    unit = np.clip((values.astype(np.float64) - lo) * scale, 0.0, 1.0)
    unit = unit[np.isfinite(unit)]
    return np.bincount(np.rint(unit * (size - 1)).astype(np.int64), minlength=size).astype(np.float64)


def _histogram_statistics(counts: np.ndarray, table: np.ndarray) -> tuple[float, float]:
    """Transparent fraction and mean opacity of the rest, from a histogram over the table's entries."""
    if counts.sum() == 0:
        return 1.0, 0.0
    tau = table[:, 3].astype(np.float64)
    clear = tau <= 0
    transparent = float(counts[clear].sum() / counts.sum())
    dense = counts[~clear].sum()
    opacity = float((counts[~clear] * -np.expm1(-tau[~clear])).sum() / dense) if dense else 0.0
    return transparent, opacity
