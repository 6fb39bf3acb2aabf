"""Copy the real-Blender GUI scenario's screenshots into the docs, halved (``make screenshots``).

``make test-blender`` grabs the X screen (``out/test-blender/gui/shot*.rgb``, raw 1600x900 RGB); the
pictures in ``docs/images/`` are those, box-filtered to 800x450, so the docs show what the current
code draws in a real Blender; the sidebars (the Volray panel, the results table) are also kept at
full size, cropped around them, where halving would blur their text.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from addon.core.measure.images import write_png

#: screenshot -> docs picture (halved)
PICTURES = {"gui/shot1.rgb": "viewport_rendered.png", "gui/shot2.rgb": "viewport_orbited.png",
            "material/shot.rgb": "material_side_by_side.png"}
#: screenshot -> (docs picture, the region file whose area is kept at full size)
CROPS = {"gui/shot3.rgb": ("results_table.png", "gui/region3.json"),
         "gui/shot1.rgb": ("sidebar_panel.png", "gui/region1.json")}
WIDTH, HEIGHT = 1600, 900


def main() -> int:
    out = ROOT / "out" / "test-blender"
    target = ROOT / "docs" / "images"
    for source, name in PICTURES.items():
        path = out / source
        if not path.exists():
            print(f"screenshots: {path} is missing: run make test-blender first", file=sys.stderr)
            return 2
        rgb = np.fromfile(path, dtype=np.uint8).reshape(HEIGHT, WIDTH, 3).astype(np.float32)
        half = rgb.reshape(HEIGHT // 2, 2, WIDTH // 2, 2, 3).mean(axis=(1, 3))
        rgba = np.concatenate([np.rint(half), np.full(half.shape[:2] + (1,), 255.0)], axis=2).astype(np.uint8)
        print(f"screenshots: {write_png(target / name, rgba)}")
    for source, (name, regions) in CROPS.items():
        rgb = np.fromfile(out / source, dtype=np.uint8).reshape(HEIGHT, WIDTH, 3)
        box = json.loads((out / regions).read_text())
        side = box["sidebar"]  # the sidebar and as much of the image beside it again
        left = max(0, side["x"] - side["width"])
        crop = rgb[side["y"]:side["y"] + side["height"], left:side["x"] + side["width"]]
        alpha = np.full(crop.shape[:2] + (1,), 255, np.uint8)
        print(f"screenshots: {write_png(target / name, np.concatenate([crop, alpha], axis=2))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
