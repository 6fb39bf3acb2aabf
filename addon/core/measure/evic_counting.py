"""What both EVIC walks share (the box in :mod:`.evic`, the bricks in :mod:`.evic_sparse`): the
result, the exact sum behind the mean, the intensity units, and the count of region changes.

Kept apart from both so that neither walk imports the other's module.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from fractions import Fraction

import numpy as np

from ..volumes.volume import Volume

#: Intensity choices: data units, shifted so the minimum is 0, or normalised with the value range.
INTENSITIES = ("normalized", "raw", "shifted")


@dataclass
class EvicResult:
    """One EVIC measurement and how it was made.

    Attributes
    ----------
    value : float
        ``region_changes / slices``.
    threshold : float
        Mean intensity, in the units chosen by ``options["intensities"]``.
    region_changes : int
        Pairs whose (signed or absolute) difference exceeds the threshold.
    slices : int
        The divisor: the volume's z extent (``shape[0]``).
    pairs : int
        Pairs compared (consecutive finite intensities).
    nan_excluded : int
        Non-finite voxels (or samples) left out of the mean and of every pair.
    pairs_excluded : int
        Pairs skipped because they touch a non-finite value.
    options : dict
        ``intensities``, ``absolute``, ``wrap_rows`` and ``order`` as used.
    """

    value: float
    threshold: float
    region_changes: int
    slices: int
    pairs: int
    nan_excluded: int
    pairs_excluded: int = 0
    options: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready form (a NaN threshold, from an all-NaN input, becomes ``None``)."""
        out = asdict(self)
        if not np.isfinite(out["threshold"]):
            out["threshold"] = None
        return out




class ExactSum:
    """The exact sum of float64 values, independent of their order.

    Each value is ``m * 2**e`` with an integer mantissa ``|m| < 2**53`` (``numpy.frexp``);
    mantissas are added per exponent as integers (split in 26-bit halves so that float64
    ``bincount`` sums of up to 2^24 values stay exact), and the bins are combined in Python
    integers.  :meth:`mean` rounds once.
    """

    _CHUNK = 1 << 24

    def __init__(self) -> None:
        self._bins: dict[int, int] = {}
        self._extra = Fraction(0)

    def add(self, values: np.ndarray) -> None:
        """Add finite float64 ``values`` (any shape)."""
        flat = np.asarray(values, dtype=np.float64).reshape(-1)
        for start in range(0, flat.size, self._CHUNK):
            part = flat[start:start + self._CHUNK]
            mantissa, exponent = np.frexp(part)
            m = (mantissa * 2.0**53).astype(np.int64)  # exact: |mantissa| < 1 has 53 bits
            high = m >> 26
            low = m - (high << 26)  # 0 <= low < 2**26
            e0 = int(exponent.min()) if part.size else 0
            index = exponent - e0
            sums_high = np.bincount(index, weights=high.astype(np.float64))
            sums_low = np.bincount(index, weights=low.astype(np.float64))
            for k in np.flatnonzero((sums_high != 0) | (sums_low != 0)):
                e = e0 + int(k)
                self._bins[e] = self._bins.get(e, 0) + (int(sums_high[k]) << 26) + int(sums_low[k])

    def add_repeated(self, value: float, times: int) -> None:
        """Add ``value`` ``times`` times (a constant brick or tile)."""
        self._extra += Fraction(float(value)) * int(times)

    def total(self) -> Fraction:
        """The exact sum."""
        total = self._extra
        for e, m in self._bins.items():
            total += Fraction(m) * (Fraction(2) ** (e - 53))
        return total

    def mean(self, count: int) -> float:
        """The exact mean over ``count`` values, rounded once to float64."""
        return float(self.total() / count)


def intensity_units(volume: Volume, intensities: str, data_lo: float, data_hi: float
           ) -> tuple[float, float, tuple[float, float] | None]:
    """``(offset, scale, clip)`` such that intensity = ``scale * (clip(v) - offset)``.

    Counts only depend on ``clip(v) - offset`` (a positive scale does not change ``diff > mean``),
    so every mode counts in offset units.  ``clip`` is ``None`` when nothing would be clipped.
    """
    if intensities == "normalized":
        lo, hi = volume.value_range
        if hi <= lo:
            return lo, 0.0, (lo, lo)  # a constant volume maps to 0 everywhere
        window = (lo, hi) if lo > data_lo or hi < data_hi else None
        return lo, 1.0 / (hi - lo), window
    if intensities == "shifted":
        return data_lo, 1.0, None
    return 0.0, 1.0, None  # raw: the threshold is the mean in data units, offset included


def is_integral(*values: float) -> bool:
    """Whether every value is an integer small enough for int64 arithmetic."""
    return all(float(v).is_integer() and abs(v) < 2.0**62 for v in values)


def count_changes(diff: np.ndarray, cut, absolute: bool, integer: bool) -> tuple[int, int, int]:
    """Region changes, pairs compared and pairs skipped (touching NaN) among ``diff``."""
    if absolute:
        diff = np.abs(diff)
    if integer:
        return int(np.count_nonzero(diff > cut)), diff.size, 0
    skipped = int(np.count_nonzero(np.isnan(diff)))
    return int(np.count_nonzero(diff > cut)), diff.size - skipped, skipped  # NaN > cut is False
