"""NIfTI-1/2 reader (``.nii``, ``.nii.gz``) through nibabel.

NIfTI stores voxels ``(x, y, z)`` with x fastest, which is the same memory
order as Volray's ``(z, y, x)``: the array is transposed, not copied around.
The affine's axis codes (``RAS``, ``LPS``...) are reported, not applied, unless
``canonical=True`` asks nibabel to reorder the axes to the closest RAS.
"""

from __future__ import annotations

import numpy as np

from ...errors import ReaderError
from ..volume import Volume
from ._common import check_file, check_voxels, describe, guarded, make_volume, rescale, value_range


@guarded
def read_nifti(path: str, frame: int = 0, canonical: bool = False, name: str | None = None) -> Volume:
    """Read a NIfTI volume.

    Parameters
    ----------
    path : str
        ``.nii`` or ``.nii.gz`` file.
    frame : int
        Which 3-D volume of a 4-D series (time or components) to take.
    canonical : bool
        Reorder the axes to the closest RAS orientation first, so that the
        volume's positive x, y, z point right, anterior and superior.
    name : str, optional
        Volume name; defaults to the file name without suffix.

    Returns
    -------
    Volume
        Stored integer types are kept when the scaling is the identity (or
        integral, as CT's -1024 intercept), so Hounsfield units stay exact.
        ``info`` holds ``orientation`` (axis codes), ``affine``, ``scl_slope``,
        ``scl_intercept``, ``original_dtype``, ``frames``.
    """
    import nibabel

    path = check_file(path, "NIfTI file")
    try:
        img = nibabel.load(path)
    except Exception as exc:  # noqa: BLE001 - nibabel raises many kinds for a corrupt header
        raise ReaderError(f"{path} is not a readable NIfTI file ({describe(exc)}); re-export it") from None
    if not isinstance(img, (nibabel.Nifti1Image, nibabel.Nifti2Image)):
        raise ReaderError(f"{path} is a {type(img).__name__}, not a NIfTI image; convert it to .nii")
    shape = tuple(int(s) for s in img.shape)
    if len(shape) < 3 or len(shape) > 5:
        raise ReaderError(f"{path} holds a {len(shape)}-D image of shape {shape}; Volray needs a 3-D volume")
    frames = int(np.prod(shape[3:])) if len(shape) > 3 else 1
    if not 0 <= int(frame) < frames:
        raise ReaderError(f"{path} has {frames} frame(s); frame {frame} does not exist (use 0..{frames - 1})")
    proxy = img.dataobj
    check_voxels(shape[:3] + (frames,), path)
    # get_unscaled keeps the stored dtype (get_fdata would turn int16 HU into
    # float64); the scaling is applied below by rescale, exactly for integers.
    raw = np.asarray(proxy.get_unscaled() if hasattr(proxy, "get_unscaled") else proxy)
    if raw.dtype.names is not None or np.iscomplexobj(raw):
        raise ReaderError(f"{path} stores {raw.dtype} voxels (RGB or complex); Volray reads scalar volumes")
    if raw.ndim > 3:
        raw = raw.reshape(raw.shape[:3] + (-1,))[..., int(frame)]
    # The proxy's slope/inter are scl_slope/scl_inter, already 1 and 0 when unset.
    slope = float(getattr(proxy, "slope", 1.0))
    inter = float(getattr(proxy, "inter", 0.0))
    affine = np.asarray(img.affine, dtype=float)
    finite = bool(np.isfinite(affine).all())
    if canonical and finite:
        # What nibabel's as_closest_canonical does, on the unscaled array so
        # the stored dtype survives: flip and permute to the closest RAS axes.
        ornt = nibabel.orientations.io_orientation(affine)
        raw = nibabel.orientations.apply_orientation(raw, ornt)
        affine = affine @ nibabel.orientations.inv_ornt_aff(ornt, shape[:3])
    data = rescale(raw, slope, inter)
    zooms = tuple(float(z) for z in img.header.get_zooms()[:3])
    # Column norms of the affine are the voxel sizes along the (possibly
    # reordered) array axes; pixdim is the fallback for a broken affine.
    norms = tuple(float(n) for n in np.linalg.norm(affine[:3, :3], axis=0)) if finite else zooms
    spacing = tuple(n if np.isfinite(n) and n > 0 else 1.0 for n in norms)
    info = {
        "original_dtype": str(raw.dtype),
        "stored_range": value_range(raw),
        "scl_slope": slope,
        "scl_intercept": inter,
        "orientation": _axcodes(nibabel, affine) if finite else None,
        "affine": affine.tolist(),
        "canonical": bool(canonical),
        "frames": frames,
        "frame": int(frame),
        "zooms": list(zooms),
    }
    if spacing != norms:
        info["note"] = f"invalid voxel sizes {norms} in the header replaced by 1"
    # (x, y, z) -> (z, y, x); make_volume makes it C-contiguous.
    origin = tuple(float(v) for v in affine[:3, 3]) if finite else (0.0, 0.0, 0.0)
    return make_volume(data.transpose(2, 1, 0), path, "nifti", info, spacing=spacing, origin=origin, name=name)


def _axcodes(nibabel, affine: np.ndarray) -> str | None:
    """Axis codes such as ``'RAS'``; ``None`` when the affine is degenerate."""
    codes = nibabel.aff2axcodes(affine)
    return None if any(c is None for c in codes) else "".join(codes)
