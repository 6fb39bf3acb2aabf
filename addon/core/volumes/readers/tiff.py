"""TIFF stack reader: one multi-page TIFF (plain, ImageJ hyperstack or OME-TIFF), or a folder of
single-page TIFFs, through tifffile.

Pages are the z axis; each page is ``(y, x)``. A microscopy stack can hold several channels and time
points (ImageJ's ``TZCYX`` hyperstacks, OME-TIFF's ``TCZYX`` and its other orders): :func:`read_tiff`
reads one channel at one time point (``channel``, ``frame``), :func:`read_tiff_stack` all of them
at once (what the import uses: one volume object per channel, a VDB sequence over time), and
:func:`list_tiff_channels` lists the channels with their names.

The voxel size is the file's where it says one: OME's ``PhysicalSizeX``/``Y``/``Z`` (in their units),
else ImageJ's pixel resolution and ``spacing`` (z) with its ``unit``; else 1, and ``spacing`` overrides
all (``info["spacing_from"]`` says which). Plain TIFF has no reliable voxel size.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from ...errors import ReaderError
from ..volume import Volume
from ._common import check_dir, check_file, check_voxels, describe, file_stem, guarded, make_volume, triple

_SUFFIXES = (".tif", ".tiff")
#: tifffile's names of a plain page sequence's axis, read as z when the file names no z.
_PAGE_AXES = "IQ"


def tiff_files(folder: str) -> list[str]:
    """The ``.tif``/``.tiff`` files of a folder in natural order (``img2`` before ``img10``)."""
    names = [n for n in os.listdir(folder) if n.lower().endswith(_SUFFIXES) and not n.startswith(".")]
    names.sort(key=lambda n: [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", n)])
    return [os.path.join(folder, n) for n in names if os.path.isfile(os.path.join(folder, n))]


@dataclass
class TiffStack:
    """Every channel and time point of a TIFF: ``data`` ``(t, c, z, y, x)``, the channels' names, the voxel
    size ``(x, y, z)`` the file says (None: it says none) and what the reader saw (``info``)."""

    data: np.ndarray
    channels: list[str]
    spacing: tuple[float, float, float] | None
    info: dict

    @property
    def frames(self) -> int:
        return int(self.data.shape[0])


@guarded
def read_tiff_stack(path: str) -> TiffStack:
    """All of a TIFF's channels and time points (see :class:`TiffStack`); a folder of slices is one of each."""
    if os.path.isdir(os.fspath(path)):
        data, info = _read_folder(check_dir(path, "TIFF images"))
        return TiffStack(data[None, None], ["channel 0"], None, info)
    return _read_file(check_file(path, "TIFF file"))


@guarded
def list_tiff_channels(path: str) -> list[dict]:
    """The channels of a TIFF: ``name``, ``index``, ``frames`` (time points) and ``shape`` (z, y, x), from
    its header alone (no pixels are read)."""
    if os.path.isdir(os.fspath(path)):
        stack = read_tiff_stack(path)
        return [{"name": "channel 0", "index": 0, "frames": 1, "shape": list(stack.data.shape[2:])}]
    shape, names, _spacing, _info = _read_file(check_file(path, "TIFF file"), pixels=False)
    return [{"name": name, "index": k, "frames": shape[0], "shape": list(shape[2:])} for k, name in enumerate(names)]


@guarded
def read_tiff(path: str, spacing=None, origin=(0.0, 0.0, 0.0), channel: int | str | None = None,
              frame: int = 0, name: str | None = None) -> Volume:
    """Read a TIFF stack: one channel at one time point.

    Parameters
    ----------
    path : str
        A multi-page ``.tif`` file (plain, ImageJ hyperstack or OME-TIFF), or a folder of single-page
        TIFFs (sorted naturally by name: ``slice2`` comes before ``slice10``).
    spacing : float or sequence of 3 floats, optional
        Voxel size ``(x, y, z)``; a single number for cubic voxels. Default: the file's (OME's physical
        sizes, ImageJ's resolution and spacing), else 1.
    origin : sequence of 3 floats
        World position of the centre of voxel ``(0, 0, 0)``.
    channel : int or str, optional
        Which channel, by index or name; needed when the stack has several.
    frame : int
        Which time point.
    name : str, optional
        Volume name; defaults to the file or folder name (and the channel's name when there are several).

    Returns
    -------
    Volume
        ``info`` holds ``pages`` (or ``files``), ``original_dtype``, ``source`` (``file`` or ``folder``),
        ``axes``, ``channels`` (their names), ``channel``, ``frames``, ``frame``, ``spacing_from``.
    """
    stack = read_tiff_stack(path)
    k = choose_channel(stack, channel, path)
    if not 0 <= int(frame) < stack.frames:
        raise ReaderError(f"{path} has {stack.frames} time point(s); frame {frame} does not exist "
                          f"(use 0..{stack.frames - 1})")
    label = name or (f"{file_stem(path)} {stack.channels[k]}" if len(stack.channels) > 1 else None)
    return channel_volume(stack, k, int(frame), path, spacing, origin, label)


def choose_channel(stack: TiffStack, channel, path) -> int:
    """The index of ``channel`` (an index or a name) in ``stack``; the only one when None."""
    names = stack.channels
    if channel is None:
        if len(names) == 1:
            return 0
        raise ReaderError(f"{path} holds {len(names)} channels ({', '.join(names)}); pass channel=<index or name> "
                          "(--channel on the command line; the import makes one object per channel)")
    if isinstance(channel, (int, np.integer)) and not isinstance(channel, bool):
        if 0 <= int(channel) < len(names):
            return int(channel)
    elif str(channel) in names:
        return names.index(str(channel))
    raise ReaderError(f"{path} has no channel {channel!r}; its channels are {', '.join(names)}")


def channel_volume(stack: TiffStack, k: int, frame: int, path, spacing, origin, name: str | None) -> Volume:
    """One channel at one time point of ``stack`` as a Volume (``spacing`` None: the file's, else 1)."""
    data = stack.data[frame, k]
    if data.dtype.names is not None or np.iscomplexobj(data):
        raise ReaderError(f"{path} holds {data.dtype} pixels; Volray reads scalar grayscale images")
    if spacing is not None:
        size, spacing_from = triple(spacing, "spacing", positive=True), "given"
    elif stack.spacing is not None:
        size, spacing_from = stack.spacing, stack.info.get("spacing_source", "file")
    else:
        size, spacing_from = (1.0, 1.0, 1.0), "none in the file: 1"
    info = {**{k2: v for k2, v in stack.info.items() if k2 != "spacing_source"},
            "original_dtype": str(data.dtype), "channels": list(stack.channels), "channel": k,
            "channel_name": stack.channels[k], "frames": stack.frames, "frame": frame, "spacing_from": spacing_from}
    return make_volume(data, path, "tiff", info, spacing=size, origin=triple(origin, "origin", positive=False),
                       name=name)


def _read_file(path: str, pixels: bool = True):
    """Every channel and time point of one TIFF file, ``(t, c, z, y, x)``, with its names and voxel size (a
    :class:`TiffStack`); with ``pixels`` False its ``(t, c, z, y, x)`` shape, names, voxel size and info alone."""
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            pages = len(tif.pages)
            series = tif.series[0]
            check_voxels(series.shape or (0,), path)
            axes, stored = str(series.axes), tuple(int(n) for n in series.shape)
            data = np.asarray(series.asarray()) if pixels else None
            ome = tif.ome_metadata if tif.is_ome else None
            imagej = tif.imagej_metadata if tif.is_imagej else None
            resolution = _page_resolution(tif.pages[0])
    except ReaderError:
        raise
    except Exception as exc:  # noqa: BLE001 - TiffFileError, ValueError, struct.error... on corrupt files
        raise ReaderError(f"{path} is not a readable TIFF ({describe(exc)}); re-export it") from None
    kept, letters = _axes_of(stored, path, axes)
    shape = tuple(kept[letters.index(a)] if a in letters else 1 for a in "TCZYX")
    if data is not None:
        data = _to_tczyx(data, kept, letters)
    names, spacing, source = None, None, None
    if ome:
        names, spacing = _ome_metadata(ome)
        source = "OME PhysicalSize" if spacing else None
    elif imagej and resolution:
        z = float(imagej.get("spacing", 1.0) or 1.0)
        spacing = (resolution[0], resolution[1], z) if z > 0 else None
        source = f"ImageJ resolution and spacing ({imagej.get('unit', 'no unit')})" if spacing else None
    channels = shape[1]
    if not names or len(names) != channels:
        names = [f"channel {k}" for k in range(channels)]
    info = {"source": "file", "pages": pages, "axes": axes}
    if source:
        info["spacing_source"] = source
    return TiffStack(data, names, spacing, info) if pixels else (shape, names, spacing, info)


def _axes_of(shape: tuple, path: str, axes: str) -> tuple[list[int], str]:
    """The series' sizes without its size-1 axes and their letters (a plain page axis read as z); colour
    and single images refused."""
    if len(axes) != len(shape):
        raise ReaderError(f"{path} has shape {shape} but axes {axes}; re-export it")
    if "S" in axes and shape[axes.index("S")] > 1:
        raise ReaderError(f"{path} is a colour image ({axes} {shape}); convert it to grayscale")
    keep = [(a, n) for a, n in zip(axes, shape) if n > 1 or a in "YX"]
    letters = "".join(a for a, _ in keep)
    pages = [a for a in letters if a in _PAGE_AXES]
    if "Z" not in letters and len(pages) == 1:
        letters = letters.replace(pages[0], "Z")
    if "Z" not in letters:
        raise ReaderError(f"{path} is a single 2-D image {shape}; give a multi-page TIFF or a folder of slices")
    if set(letters) - set("TCZYX") or len(set(letters)) != len(letters):
        raise ReaderError(f"{path} has shape {shape} ({axes}); Volray reads stacks of pages with channels (C) and "
                          "time points (T)")
    return [n for _, n in keep], letters


def _to_tczyx(data: np.ndarray, kept: list[int], letters: str) -> np.ndarray:
    """The series' pixels as ``(t, c, z, y, x)`` (:func:`_axes_of`'s sizes and letters)."""
    data = data.reshape(kept)
    for missing in "TC":
        if missing not in letters:
            data, letters = data[None], missing + letters
    return data.transpose([letters.index(a) for a in "TCZYX"])


def _page_resolution(page) -> tuple[float, float] | None:
    """The pixel size ``(x, y)`` a page's resolution tags give (their inverse), or None."""
    try:
        rx, ry = (page.tags[t].value for t in ("XResolution", "YResolution"))
        x, y = rx[1] / rx[0], ry[1] / ry[0]
    except Exception:  # noqa: BLE001 - no tags, or a zero resolution: the file says no size
        return None
    return (float(x), float(y)) if x > 0 and y > 0 and np.isfinite([x, y]).all() else None


def _ome_metadata(xml: str) -> tuple[list[str] | None, tuple[float, float, float] | None]:
    """The channels' names and the physical voxel size ``(x, y, z)`` of an OME-XML header (its first image)."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError:
        return None, None
    ns = {"ome": root.tag.split("}")[0][1:]} if root.tag.startswith("{") else {"ome": ""}
    pixels = root.find(".//ome:Pixels", ns)
    if pixels is None:
        return None, None
    names = [c.get("Name") or f"channel {k}" for k, c in enumerate(pixels.findall("ome:Channel", ns))]
    try:
        size = tuple(float(pixels.get(f"PhysicalSize{a}", "nan")) for a in "XYZ")
    except ValueError:
        size = (float("nan"),) * 3
    if not all(np.isfinite(v) and v > 0 for v in size[:2]):
        return names or None, None
    z = size[2] if np.isfinite(size[2]) and size[2] > 0 else 1.0
    return names or None, (size[0], size[1], z)


def _read_folder(folder: str) -> tuple[np.ndarray, dict]:
    """One page per file, all of the same shape and dtype, stacked along z."""
    import tifffile

    files = tiff_files(folder)
    if not files:
        raise ReaderError(f"no .tif or .tiff files in {folder}; give a folder of TIFF slices")
    slices = []
    for file in files:
        try:
            page = np.asarray(tifffile.imread(file))
        except Exception as exc:  # noqa: BLE001 - a library failure becomes one ReaderError
            raise ReaderError(f"{file} is not a readable TIFF ({describe(exc)}); fix or remove it") from None
        page = np.squeeze(page)
        if page.ndim != 2:
            raise ReaderError(
                f"{file} holds an image of shape {page.shape}; each file of a folder must be one grayscale slice"
            )
        if slices and (page.shape != slices[0].shape or page.dtype != slices[0].dtype):
            raise ReaderError(
                f"{file} is {page.shape} {page.dtype}, unlike {files[0]} ({slices[0].shape} {slices[0].dtype}); "
                "all slices must match"
            )
        slices.append(page)
        check_voxels((len(slices),) + page.shape, folder)
    return np.stack(slices), {
        "source": "folder",
        "files": len(files),
        "first_file": os.path.basename(files[0]),
    }
