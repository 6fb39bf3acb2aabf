"""Through a real Blender binary (Debian's 4.3.2 in a chroot, ``tools/real_blender.sh``): ``make test-blender``.

The zip that ``make extension`` built is installed the way a user installs it
(``blender --command extension install-file``) into a fresh home, then:

* the render engine through the binary's own command line (``blender -b scene.blend -f 1`` and
  ``-a``), on a scene saved by ``engine_scenario.py``;
* the GUI under Xvfb (``gui.sh`` and ``viewport_scenario.py``): the 3D View in Rendered mode with
  Volray as the engine, grabbed from the X server before and after the view is orbited.

Every picture stays in ``out/test-blender/`` (the test artifacts).  Marked ``real_blender`` and
left out of ``make test``: it needs root and, once, Debian's package mirror.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.real_blender

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "real_blender.sh"
OUT = Path(os.environ.get("VOLRAY_BLENDER_OUT", ROOT / "out" / "test-blender"))
ENGINE_CT = ROOT.parent / "shared" / "data" / "engine_ct" / "engine.npy"


def chroot(*command: str, timeout: int = 600) -> subprocess.CompletedProcess:
    """Run ``command`` inside the chroot (repository at /repo, ../shared at /shared, OUT at /out)."""
    env = dict(os.environ, VOLRAY_BLENDER_OUT=str(OUT))
    done = subprocess.run(["bash", str(TOOL), "run", *command], capture_output=True, text=True, timeout=timeout,
                          env=env, check=False)
    return done


def ok(done: subprocess.CompletedProcess) -> str:
    assert done.returncode == 0, f"exit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def rgb(path: Path, width: int, height: int) -> np.ndarray:
    """A raw RGB dump (ImageMagick's ``rgb:``) as ``(height, width, 3)`` uint8."""
    return np.fromfile(path, dtype=np.uint8).reshape(height, width, 3)


@pytest.fixture(scope="session")
def installed():
    """The chroot, with the freshly built zip installed for a user whose home starts empty."""
    if os.geteuid() != 0:
        pytest.fail("make test-blender needs root (debootstrap, chroot, mount)")
    zips = sorted((ROOT / "dist").glob("volray-*-linux_x64.zip"))
    assert zips, "no dist/volray-*-linux_x64.zip: run make extension first (make test-blender does)"
    OUT.mkdir(parents=True, exist_ok=True)
    ok(chroot("bash", "-c", "rm -rf /tmp/volray-home && mkdir -p /tmp/volray-home && blender --command extension "
              f"install-file -r user_default -e /repo/dist/{zips[-1].name}"))
    return zips[-1]


@pytest.fixture(scope="session")
def volume_file() -> str:
    """The engine CT when ../shared is there (CI has it); else a generated shell written to OUT."""
    if ENGINE_CT.exists():
        return "/shared/data/engine_ct/engine.npy"
    n = 64
    z, y, x = np.mgrid[:n, :n, :n]
    r = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 2) ** 2)
    np.save(OUT / "shell.npy", (np.clip(1 - np.abs(r - 20) / 3, 0, 1) * 220).astype(np.uint8))
    return "/out/shell.npy"


def test_f12_and_an_animation_through_the_binary(installed, volume_file):
    ok(chroot("blender", "-b", "--python", "/repo/tests/real_blender/engine_scenario.py", "--", "/out/engine",
              volume_file))
    # F12 in a new process, from the saved file, as float: it must equal Volray's own render of the scene
    ok(chroot("blender", "-b", "/out/engine/scene.blend", "-o", "/out/engine/still_####", "-F", "OPEN_EXR", "-f", "1"))
    ok(chroot("blender", "-b", "--python", "/repo/tests/real_blender/exr_to_npy.py", "--",
              "/out/engine/still_0001.exr", "/out/engine/still_0001.npy"))
    still, own = np.load(OUT / "engine" / "still_0001.npy"), np.load(OUT / "engine" / "own_0001.npy")
    assert still.shape == own.shape == (120, 160, 4)
    assert np.abs(still - own).max() <= 1e-5, "F12 of the saved scene equals Volray's own render"
    ok(chroot("blender", "-b", "/out/engine/scene.blend", "-a"))
    frames = []
    for frame in (1, 2, 3):
        path = f"/out/engine/frame_{frame:04d}"
        ok(chroot("convert", f"{path}.png", "-depth", "8", f"rgb:{path}.rgb"))
        frames.append(rgb(OUT / "engine" / f"frame_{frame:04d}.rgb", 160, 120).astype(np.int16))
    for image in frames:
        colours, counts = np.unique(image.reshape(-1, 3), axis=0, return_counts=True)
        world = colours[np.argmax(counts)]  # the world's colour after the view transform: the commonest
        volume = np.abs(image - world).sum(axis=2) > 30
        assert 0.02 < volume.mean() < 0.9, f"the volume shows on the world's colour ({volume.mean():.3f})"
    assert np.abs(frames[0] - frames[1]).mean() > 1 and np.abs(frames[1] - frames[2]).mean() > 1, \
        "the camera moves: three different frames"


def test_the_viewport_draws_the_volume_in_rendered_mode_and_follows_the_view(installed, volume_file):
    log = ok(chroot("bash", "/repo/tests/real_blender/gui.sh", "/out/gui", volume_file, timeout=300))
    assert "engine VOLRAY, shading RENDERED" in log, log
    region = json.loads((OUT / "gui" / "region.json").read_text())
    shots = [rgb(OUT / "gui" / f"shot{i}.rgb", 1600, 900).astype(np.int16) for i in (1, 2)]
    top = region["window_height"] - region["y"] - region["height"]
    views = [s[top + 60:top + region["height"] - 60, region["x"] + 60:region["x"] + region["width"] - 60] for s in shots]
    for view in views:
        # the viewport's grey background is flat; the ray-cast volume is bright and lit
        bright = (view.mean(axis=2) > 150).mean()
        assert bright > 0.03, f"the volume is visible: {bright:.3f} of the viewport is bright"
    moved = np.abs(views[0] - views[1]).mean()
    assert moved > 2.0, f"orbiting the view moves the volume (mean change {moved:.1f})"
    text = (OUT / "gui" / "log.txt").read_text()
    assert "failed" not in text
