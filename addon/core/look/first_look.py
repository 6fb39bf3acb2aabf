"""A sensible first look: the automatic transfer function's opacity onset from the volume's histogram.

The presets place their opacity onset by value alone (the industrial-CT ramp is clear below 0.2
of the value range).  A scan whose background is not exactly its minimum (noisy air in a CT, a
smoke grid with a non-zero floor) has its background *above* that onset, and shows as a grey fog
box.  :func:`fit_onset` looks at the histogram first:

* the *background mode* is the most common value (air, or the empty space of a fog volume);
* when it lies at or below the preset's onset, the preset is kept as it is: its clear range
  already hides the background;
* otherwise, when the background is a single value (its bin four times fuller than both
  neighbours: exact zeros amid negative and positive values, a constant tile), the onset moves
  just above that bin;
* else (a noisy background) it moves to the *first valley above the background mode*: on a
  histogram of 256 bins smoothed over 7, the first local minimum past the background's peak
  that something rises above again; when there is none, to where the background's tail falls
  below 1% of its peak.  The preset's colours and opacities are kept and its value axis
  stretched so its clear range ends at the new onset.

The choice, what was measured and why are in the transfer function's ``meta`` and so in every
result that names it.
"""

from __future__ import annotations

import numpy as np

from .transfer import TransferFunction, preset

#: Histogram bins over the normalised value axis.
BINS = 256
#: Width of the moving average that smooths the histogram before the valley is looked for.
SMOOTH = 7
#: With no peak above the background, the onset is where the background's tail falls below this.
TAIL = 0.01
#: A background bin this many times fuller than both neighbours is one value, not noise.
SPIKE = 4.0
#: The onset is never moved above this (the object must keep some range to be seen in).
MAX_ONSET = 0.9
#: A density map's first threshold: this many rms (standard deviations) above its mean.
THRESHOLD_RMS = 3.0


def histogram(volume, bins: int = BINS) -> np.ndarray:
    """Counts of finite voxels over ``bins`` bins of the normalised axis (a dense or sparse volume).

    A dense volume is subsampled to about 4 million voxels; a sparse one counts its stored
    voxels (subsampled by brick) and each constant slot by the voxels it stands for.
    """
    lo, hi = volume.value_range
    scale = 1.0 / (hi - lo) if hi > lo else 0.0

    def counts(values: np.ndarray, weights=None) -> np.ndarray:
        unit = np.clip((np.asarray(values, dtype=np.float64) - lo) * scale, 0.0, 1.0)
        finite = np.isfinite(unit)
        index = np.minimum((unit[finite] * bins).astype(np.int64), bins - 1)
        w = None if weights is None else np.asarray(weights, dtype=np.float64)[finite]
        return np.bincount(index, weights=w, minlength=bins).astype(np.float64)

    if volume.layout == "dense":
        data = volume.data
        step = max(1, round((data.size / 4e6) ** (1 / 3)))
        return counts(data[::step, ::step, ::step].reshape(-1))
    total = np.zeros(bins)
    stored = volume.stored_bricks
    voxels = volume.slot_voxels()
    if stored:
        step = max(1, round(stored * 512 / 4e6))
        inside = volume.interior_mask()[::step]  # a brick on the box's faces holds copies beyond it
        part = counts(volume.atlas[::step, :8, :8, :8][inside])
        total += part * (voxels[:stored].sum() / max(1.0, part.sum()))
    if len(volume.constants):
        total += counts(volume.constants, voxels[stored:])
    return total


def preset_onset(tf: TransferFunction, volume) -> float:
    """Where ``tf``'s first run of zero opacity ends, on ``volume``'s normalised axis."""
    pts = np.asarray(tf.points, dtype=np.float64)
    positions = pts[:, 0] if tf.space == "normalized" else np.array([volume.normalize_value(v) for v in pts[:, 0]])
    onset = 0.0
    for position, alpha in zip(positions, pts[:, 4]):
        if alpha > 0:
            break
        onset = float(position)
    return float(np.clip(onset, 0.0, 1.0))


def first_valley(hist: np.ndarray) -> tuple[float, str]:
    """The onset above the background mode: ``(value, how it was found)``.

    Walks down the smoothed histogram from the mode to each local minimum in turn and takes the
    first one that something rises above again (by at least a fifth, to at least 1% of the
    background's peak): the valley between the background and the object.  Without one, the end
    of the background's tail.
    """
    bins = len(hist)
    smooth = np.convolve(hist, np.ones(SMOOTH) / SMOOTH, mode="same")
    mode = int(np.argmax(hist))
    i = mode
    while i + 1 < bins and smooth[i + 1] > smooth[i]:  # the smoothed background peak may sit a bin or two right
        i += 1
    top = float(smooth[i])
    while i + 1 < bins:
        while i + 1 < bins and smooth[i + 1] <= smooth[i]:
            i += 1
        if i + 1 >= bins:
            break
        rise = float(smooth[i:].max())
        if rise >= 1.2 * smooth[i] and rise >= TAIL * top:  # a real object peak, not a ripple in the tail
            peak = i + int(np.argmax(smooth[i:]))
            return (i + 0.5) / bins, f"the first valley above the background (the next peak is at {(peak + 0.5) / bins:.2f})"
        while i + 1 < bins and smooth[i + 1] >= smooth[i]:
            i += 1
    tail = np.flatnonzero(smooth[mode:] < TAIL * smooth[mode])
    end = mode + int(tail[0]) if tail.size else bins - 1
    return (end + 0.5) / bins, f"where the background's tail falls below {TAIL:.0%} of its peak (no valley)"


_CACHE: dict[tuple, TransferFunction] = {}


def fit_onset(tf: TransferFunction, volume) -> TransferFunction:
    """``tf`` with its opacity onset moved above a background that would otherwise show (see module doc).

    Only normalised-space functions are moved; data-space ones (CT windows in Hounsfield units)
    are measured and kept.  The result's ``meta["first_look"]`` records the decision.  Kept per
    (volume content, function): a render of the same volume does not measure again.
    """
    key = (volume.content_key(), tf.points, tf.space, tf.name)
    cached = _CACHE.get(key)
    if cached is None:
        if len(_CACHE) >= 32:
            _CACHE.clear()
        cached = _CACHE[key] = _fit(tf, volume)
    return cached


def _fit(tf: TransferFunction, volume) -> TransferFunction:
    hist = histogram(volume)
    if hist.sum() == 0:
        return _with_meta(tf, {"kept": True, "reason": "no finite voxels: nothing to measure"})
    onset = preset_onset(tf, volume)
    bins = len(hist)
    mode = int(np.argmax(hist))
    mode_value = (mode + 0.5) / bins
    measured = {"background_mode": mode_value, "preset_onset": onset,
                "background_fraction": float(hist[mode] / hist.sum())}
    if tf.space != "normalized":
        return _with_meta(tf, {**measured, "kept": True,
                               "reason": "a window in data units (Hounsfield units) is kept as it is"})
    # The mode's bin starts at or below the onset: the background (often exactly the minimum, 0) is clear.
    if mode / bins <= onset:
        return _with_meta(tf, {**measured, "kept": True,
                               "reason": f"the background (the most common values, {mode / bins:.3f} to "
                                         f"{(mode + 1) / bins:.3f}) starts within the preset's clear range (up to "
                                         f"{onset:.3f}): kept"})
    neighbours = max(hist[mode - 1] if mode > 0 else 0.0, hist[mode + 1] if mode + 1 < bins else 0.0)
    if hist[mode] >= SPIKE * neighbours:
        # The background is one value (exact zeros, a constant tile): just above it is clear of it.
        valley, how = (mode + 1) / bins, "just above the background, which is a single value (a spike)"
    else:
        valley, how = first_valley(hist)
    new = float(min(MAX_ONSET, max(valley, onset)))
    return _stretched(tf, onset, new, {
        **measured, "reason": f"the background mode {mode_value:.3f} lies above the preset's onset {onset:.3f} (it "
                              f"would show as fog): onset moved to {new:.3f}, {how}"})


def _stretched(tf: TransferFunction, onset: float, new: float, measured: dict) -> TransferFunction:
    """``tf`` (normalised) with its value axis stretched so that its clear range ends at ``new`` instead of
    ``onset``: the points below the onset scaled into ``[0, new]``, the others into ``[new, 1]``."""
    pts = np.asarray(tf.points, dtype=np.float64).copy()
    x = pts[:, 0]
    if onset > 0:
        x = np.where(x <= onset, x * (new / onset), new + (x - onset) * (1.0 - new) / (1.0 - onset))
    else:
        x = new + x * (1.0 - new)
    pts[:, 0] = x
    meta = {**measured, "kept": False, "onset": new}
    return TransferFunction(points=tuple(map(tuple, pts)), space=tf.space, unit_step=tf.unit_step,
                            name=f"{tf.name} (onset {new:.2f})", meta={**tf.meta, "first_look": meta})


def density_threshold(tf: TransferFunction, volume) -> TransferFunction:
    """``tf`` with its onset at :data:`THRESHOLD_RMS` rms above the mean of a density map (what its reader
    kept in ``info``: ``map_mean``, ``map_rms``), as density map viewers set their first threshold; the
    histogram's choice (:func:`fit_onset`) where the map has no spread."""
    mean, rms = volume.info.get("map_mean"), volume.info.get("map_rms")
    lo, hi = volume.value_range
    if mean is None or rms is None or not rms > 0 or not hi > lo:
        return fit_onset(tf, volume)
    level = mean + THRESHOLD_RMS * rms
    new = float(np.clip(volume.normalize_value(level), 0.0, MAX_ONSET))
    onset = preset_onset(tf, volume)
    return _stretched(tf, onset, new, {
        "preset_onset": onset, "threshold": level, "map_mean": mean, "map_rms": rms,
        "reason": f"a density map: onset at the mean {mean:.4g} + {THRESHOLD_RMS:g} rms ({rms:.4g}) = {level:.4g} "
                  f"({new:.3f} of the value range), as density map viewers set their first threshold"})


def _with_meta(tf: TransferFunction, first_look: dict) -> TransferFunction:
    return TransferFunction(points=tf.points, space=tf.space, unit_step=tf.unit_step, name=tf.name,
                            meta={**tf.meta, "first_look": first_look})


def preset_for(volume) -> TransferFunction:
    """A sensible preset for a volume: CT in Hounsfield units gets a CT window.

    Hounsfield data shows as a minimum near or below -1000 (air); other
    volumes get the industrial-CT ramp on the normalised axis, density maps (MRC) the density-map
    ramp with its onset a few rms above the map's mean (:func:`density_threshold`), fog volumes
    (float data starting at 0 with mostly empty space) the smoke preset, except
    a scan that Volray itself converted to a ``.vdb`` (it keeps its scan ramp).  The
    opacity onset then comes from the volume's histogram, so a background that is
    not the minimum does not show as fog (:func:`fit_onset`; its
    decision is in ``meta["first_look"]``).
    """
    lo, hi = volume.value_range
    if "mrc" in (volume.info.get("format"), volume.info.get("volray_source_format")):
        return density_threshold(preset("density-map"), volume)
    if lo <= -500 and hi >= 300:
        base = preset("ct-soft-tissue")
    elif (volume.info.get("grid_class") == "fog volume" or volume.info.get("format") == "vdb") \
            and not volume.info.get("volray_source"):  # a scan Volray converted is read back as a fog grid
        base = preset("smoke")
    else:
        base = preset("industrial-ct")
    return fit_onset(base, volume)
