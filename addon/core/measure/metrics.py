"""Image error against the float64 reference: RMSE, maximum absolute error and PSNR.

Errors are taken over every channel of premultiplied RGBA, in float64, with a peak of 1.0 for
PSNR (the images are linear values in 0..1).  Identical images have an infinite PSNR, which is
kept as ``float('inf')`` in Python; :func:`json_safe` turns it (and NaN) into ``None`` for
results files, because JSON has no infinity and a large sentinel would read as a real number.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

#: Peak signal for PSNR: full intensity of a linear 0..1 image.
PEAK = 1.0


@dataclass(frozen=True)
class ErrorReport:
    """Error of one image against its reference.

    Attributes
    ----------
    rmse : float
        Root mean square error over all pixels and channels.
    max_abs_error : float
        Largest absolute difference of any channel.
    psnr_db : float
        ``20 log10(PEAK / rmse)``; ``inf`` when the images are identical.
    max_error_pixel : tuple of int
        ``(row, column)`` of the largest difference (row 0 at the top).
    nonfinite : int
        NaN or infinite values in the image; when non-zero every error above is NaN, so a broken
        image can never look accurate.
    """

    rmse: float
    max_abs_error: float
    psnr_db: float
    max_error_pixel: tuple[int, int]
    nonfinite: int

    def to_dict(self) -> dict:
        """Plain dict with Python floats (infinite PSNR kept; use :func:`json_safe` for JSON)."""
        out = asdict(self)
        out["max_error_pixel"] = list(self.max_error_pixel)
        return out


def error_report(image, reference) -> ErrorReport:
    """Compare ``image`` with ``reference``, both ``(H, W, C)`` (or any equal shapes).

    Raises
    ------
    ValueError
        When the shapes differ (a caller's bug, not a user's input).
    """
    img = np.asarray(image, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    if img.shape != ref.shape:
        raise ValueError(f"image shape {img.shape} differs from reference shape {ref.shape}")
    if img.size == 0:
        raise ValueError("cannot measure the error of an empty image")
    nonfinite = int(img.size - np.count_nonzero(np.isfinite(img)))
    if nonfinite or not np.isfinite(ref).all():
        nan = float("nan")
        return ErrorReport(nan, nan, nan, (-1, -1), nonfinite)
    diff = np.abs(img - ref)
    rmse = float(np.sqrt(np.mean(diff * diff)))
    flat = int(np.argmax(diff))
    where = np.unravel_index(flat, diff.shape)
    psnr = float("inf") if rmse == 0.0 else 20.0 * math.log10(PEAK / rmse)
    pixel = (int(where[0]), int(where[1])) if diff.ndim >= 2 else (0, int(where[0]))
    return ErrorReport(rmse, float(diff.reshape(-1)[flat]), psnr, pixel, nonfinite)


def image_error(image, reference) -> dict:
    """:func:`error_report` as a dict: ``rmse``, ``max_abs_error``, ``psnr_db`` and the rest."""
    return error_report(image, reference).to_dict()


def json_safe(obj):
    """A copy of ``obj`` (dicts, lists, tuples, numbers) with non-finite floats replaced by ``None``.

    ``None`` means "not a finite number": for ``psnr_db`` it stands for identical images (infinite
    PSNR), for the other errors it means the image held NaN.  numpy scalars become Python numbers.
    """
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
