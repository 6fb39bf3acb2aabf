"""Turning rendered images into files people look at.

Renders are premultiplied linear RGBA float32 with row 0 at the top.  PNG files
get straight alpha and the sRGB transfer curve, written with zlib alone so the
core needs no imaging library.
"""

from __future__ import annotations

import os
import struct
import tempfile
import zlib
from pathlib import Path

import numpy as np


def linear_to_srgb(values: np.ndarray) -> np.ndarray:
    """The sRGB encoding curve (IEC 61966-2-1) on 0..1 values."""
    v = np.clip(values, 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1.0 / 2.4) - 0.055)


def to_rgba8(image: np.ndarray) -> np.ndarray:
    """Premultiplied linear RGBA float to straight-alpha sRGB ``uint8``.

    Non-finite pixels become transparent black rather than garbage.
    """
    img = np.nan_to_num(np.asarray(image, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    alpha = np.clip(img[..., 3:4], 0.0, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        straight = np.where(alpha > 0, img[..., :3] / np.maximum(alpha, 1e-12), 0.0)
    rgb = linear_to_srgb(straight)
    out = np.concatenate([rgb, alpha], axis=-1)
    return np.round(out * 255.0).astype(np.uint8)


def encode_png(rgba8: np.ndarray) -> bytes:
    """PNG bytes of an ``(H, W, 4)`` uint8 image (8-bit RGBA, no filtering)."""
    height, width = rgba8.shape[:2]
    raw = np.zeros((height, width * 4 + 1), dtype=np.uint8)  # filter byte 0 per row
    raw[:, 1:] = rgba8.reshape(height, width * 4)

    def chunk(tag: bytes, payload: bytes) -> bytes:
        return struct.pack(">I", len(payload)) + tag + payload + struct.pack(">I", zlib.crc32(tag + payload))

    header = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
            + chunk(b"IEND", b""))


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write a rendered float image (or a uint8 RGBA array) as PNG, atomically.

    The file appears complete or not at all: it is written beside the target
    and renamed, so an interrupted run never leaves a truncated PNG.
    """
    path = Path(path)
    rgba8 = image if image.dtype == np.uint8 else to_rgba8(image)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".png")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(encode_png(rgba8))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; an image is an ordinary file
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def decode_png_rgba8(data: bytes) -> np.ndarray:
    """Read back a PNG written by :func:`encode_png` (tests and tools only)."""
    pos, width, height, idat = 8, 0, 0, b""
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        tag = data[pos + 4:pos + 8]
        payload = data[pos + 8:pos + 8 + length]
        if tag == b"IHDR":
            width, height = struct.unpack(">II", payload[:8])
        elif tag == b"IDAT":
            idat += payload
        pos += 12 + length
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(height, width * 4 + 1)
    return raw[:, 1:].reshape(height, width, 4).copy()
