"""``blender -b --python exr_to_npy.py -- IN.exr OUT.npy``: an image's float pixels, row 0 at the top."""

import sys

import bpy
import numpy as np

src, dst = sys.argv[sys.argv.index("--") + 1:][:2]
img = bpy.data.images.load(src)
w, h = img.size
pixels = np.empty(w * h * 4, np.float32)
img.pixels.foreach_get(pixels)
np.save(dst, pixels.reshape(h, w, 4)[::-1])
