"""What the GUI scenarios share: a log the shell prints, the file that tells it a step failed, and a
region's rectangle on the X screen (what the shell crops its screenshots to).

The shell (``gui.sh``, ``material_gui.sh``) waits for step files in OUT; a step that raises writes
``OUT/failed`` instead, so the shell stops waiting and prints ``OUT/log.txt``.
"""

import time
from pathlib import Path


class ScenarioLog:
    def __init__(self, out: Path) -> None:
        self.out = out
        self.path = out / "log.txt"

    def log(self, text: str) -> None:
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(f"{time.strftime('%H:%M:%S')} {text}\n")

    def fail(self, step: str, exc: Exception) -> None:
        self.log(f"{step} failed: {exc!r}")
        (self.out / "failed").write_text(repr(exc))


def screen_box(region, window) -> dict:
    """A region's rectangle on the X screen (y down; Blender's window coordinates are y up)."""
    return {"x": region.x, "y": window.height - region.y - region.height, "width": region.width,
            "height": region.height}
