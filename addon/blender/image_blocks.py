"""Render results as float image datablocks, shown in an open Image Editor."""

from __future__ import annotations

import bpy
import numpy as np


def result_image_name(volume: str, variant: str) -> str:
    """The datablock name for a (volume, variant) render: re-renders reuse it."""
    return f"Volray {volume} {variant}"


def store_image(name: str, image: np.ndarray) -> bpy.types.Image:
    """Put a premultiplied RGBA float image (row 0 at the top) into a datablock named ``name``.

    An existing datablock of that name is reused (resized if needed), so
    rendering again does not pile up ``.001`` copies.
    """
    height, width = image.shape[:2]
    img = bpy.data.images.get(name)
    if img is not None and (tuple(img.size) != (width, height) or not img.is_float):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, width, height, alpha=True, float_buffer=True)
    img.alpha_mode = "PREMUL"
    # Blender's rows start at the bottom; foreach_set is ~300x faster than pixels[:].
    img.pixels.foreach_set(np.ascontiguousarray(image[::-1], dtype=np.float32).ravel())
    img.update()
    img.use_fake_user = True  # keep results in the saved file even when no editor shows them
    return img


def show_in_image_editor(context, img) -> bool:
    """Show ``img`` in the first open Image Editor; False when there is none (as in background)."""
    wm = context.window_manager
    for window in getattr(wm, "windows", []):
        for area in window.screen.areas:
            if area.type == "IMAGE_EDITOR":
                area.spaces.active.image = img
                area.tag_redraw()
                return True
    return False
