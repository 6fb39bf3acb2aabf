"""Through a real Blender binary (Debian's 4.3.2 in a chroot, ``tools/real_blender.sh``): ``make test-blender``.

The zip that ``make extension`` built is installed the way a user installs it
(``blender --command extension install-file``) into a fresh home, then:

* what a user does with the panel, headless (``workflow_scenario.py``): every reader's format
  imported and compared voxel for voxel, EVIC, render, benchmark, export, save, and the file
  opened again in a new process (``reopen_scenario.py``);
* ``samples/render.py`` through ``blender --background --python``, and the extension's own
  command line, ``blender --command volray render|benchmark|evic``, bad input included;
* the import without OpenVDB's module (as on a distribution that lacks ``python3-openvdb``);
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
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.real_blender

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "real_blender.sh"
OUT = Path(os.environ.get("VOLRAY_BLENDER_OUT", ROOT / "out" / "test-blender"))
SHARED = ROOT.parent / "shared" / "data"
ENGINE_CT = SHARED / "engine_ct" / "engine.npy"
#: What Blender itself prints to stderr at every start in the chroot (real-blender.md): not Volray's.
BLENDER_NOISE = ("could not get a list of mounted file-systems",)


def chroot(*command: str, timeout: int = 600) -> subprocess.CompletedProcess:
    """Run ``command`` inside the chroot (repository at /repo, ../shared at /shared, OUT at /out)."""
    env = dict(os.environ, VOLRAY_BLENDER_OUT=str(OUT))
    done = subprocess.run(["bash", str(TOOL), "run", *command], capture_output=True, text=True, timeout=timeout,
                          env=env, check=False)
    return done


def ok(done: subprocess.CompletedProcess) -> str:
    assert done.returncode == 0, f"exit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def fresh(name: str) -> Path:
    """``OUT/name``, emptied: what a test checks there is what this run wrote."""
    folder = OUT / name
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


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


def text_lines(crop: np.ndarray) -> int:
    """Lines of text in a crop of Blender's dark UI: bands of pixel rows holding light (text) pixels."""
    texty = (crop.mean(axis=2) > 170).sum(axis=1) >= 2
    return int((np.diff(np.r_[0, texty.astype(np.int8), 0]) == 1).sum())


def crops(shot: np.ndarray, regions: dict) -> tuple[np.ndarray, np.ndarray]:
    """The main region left of the sidebar (60 px in from its edges) and the sidebar without its tabs."""
    main, side = regions["main"], regions["sidebar"]
    view = shot[main["y"] + 60:main["y"] + main["height"] - 60, main["x"] + 60:side["x"] - 10]
    panel = shot[side["y"]:side["y"] + side["height"], side["x"]:side["x"] + side["width"] - 24]
    return view, panel


def test_the_gui_sidebar_the_rendered_viewport_and_the_results_table(installed, volume_file):
    log = ok(chroot("bash", "/repo/tests/real_blender/gui.sh", "/out/gui", volume_file, timeout=400))
    assert "engine VOLRAY, shading RENDERED" in log, log
    assert "failed" not in log and "no Volray tab" not in log, log
    assert "3D View sidebar tab: Volray" in log and "Image Editor sidebar tab: Volray" in log, log
    shots = [rgb(OUT / "gui" / f"shot{i}.rgb", 1600, 900).astype(np.int16) for i in (1, 2, 3)]
    viewport = json.loads((OUT / "gui" / "region1.json").read_text())
    (view1, panel1), (view2, _) = crops(shots[0], viewport), crops(shots[1], viewport)
    for view in (view1, view2):
        # the viewport's grey background is flat; the ray-cast volume is bright and lit
        bright = (view.mean(axis=2) > 150).mean()
        assert bright > 0.03, f"the volume is visible: {bright:.3f} of the viewport is bright"
    moved = np.abs(view1 - view2).mean()
    assert moved > 2.0, f"orbiting the view moves the volume (mean change {moved:.1f})"
    assert text_lines(panel1) >= 15, f"the Volray sidebar is drawn ({text_lines(panel1)} lines of text)"
    # the Image Editor: the FAST image, and the table beside it (4 variants of two lines, the volume's box...)
    image, table = crops(shots[2], json.loads((OUT / "gui" / "region3.json").read_text()))
    assert (image.mean(axis=2) > 150).mean() > 0.03, "the rendered image shows in the Image Editor"
    rows = int(log.split("benchmark: ")[1].split(" rows")[0])
    # devices and settings 3, the volume's box 2 + 2 per row + the TVS/RBDV ratio, the selected run 5, export 1
    assert rows == 4 and text_lines(table) >= 2 * rows + 12, f"the table shows its rows ({text_lines(table)} lines)"
    blender_log = (OUT / "gui" / "blender.log").read_text()  # a panel's draw() that raised prints here
    errors = [line for line in blender_log.splitlines() if "Traceback" in line or line.startswith("Error")]
    assert errors == [], blender_log[-3000:]


def test_every_format_evic_render_benchmark_export_save_and_reopen(installed):
    fresh("workflow")
    extra = [f"/shared/data/{name}" for name in ("vdb/smoke1.vdb", "engine_ct/engine.nrrd") if (SHARED / name).exists()]
    ok(chroot("blender", "-b", "--python", "/repo/tests/real_blender/workflow_scenario.py", "--", "/out/workflow",
              *extra))
    report = json.loads((OUT / "workflow" / "workflow.json").read_text())
    assert not report["errors"], "\n".join(report["errors"])
    formats = report["formats"]
    assert sorted(formats) == ["dicom", "dicomdir", "mrc", "nifti", "npy", "npz", "nrrd", "raw", "tiff", "tiff_folder",
                               "vdb"]
    for fmt, seen in formats.items():
        assert seen.get("shape") == [20, 24, 28] and seen["max_abs_difference"] == 0.0, (fmt, seen)
    assert report["channels"] == {name: {"sequence": True, "frames": 2, "max_abs_difference": 0.0}
                                  for name in ("cells.ome DAPI", "cells.ome GFP")}, report["channels"]
    assert report["evic"]["operator"] > 0 and report["evic"]["operator"] == pytest.approx(report["evic"]["numpy"],
                                                                                          rel=1e-6)
    alphas = {variant: seen["alpha_mean"] for variant, seen in report["render"].items()}
    assert sorted(alphas) == ["BVR", "FAST", "RBDV", "TVS"] and min(alphas.values()) > 0.02, alphas
    assert alphas["TVS"] == pytest.approx(alphas["BVR"], abs=1e-4) == alphas["RBDV"]
    for row in report["benchmark"]:
        assert row["sequential_s"] > 0 and row["parallel_s"] > 0 and row["speedup"] > 0, row
        assert row["psnr_db"] > 40, f"against the float64 reference: {row}"
    assert report["table_volumes"][-1]["evic"] == report["evic"]["operator"]
    assert report["export"] == ["table.csv", "table.json", "table.md"]
    assert "| BVR" in (OUT / "workflow" / "table.md").read_text()

    ok(chroot("blender", "-b", "/out/workflow/workflow.blend", "--python", "/repo/tests/real_blender/reopen_scenario.py",
              "--", "/out/workflow"))
    again = json.loads((OUT / "workflow" / "reopen.json").read_text())
    assert not again["errors"], "\n".join(again["errors"])
    assert again["objects"] == report["saved"]["objects"] and again["runs"] == report["saved"]["runs"]
    assert again["settings"] == {"width": 96, "height": 72}
    active = report["extra"][extra[-1]]["shape"] if extra else [20, 24, 28]  # the last import is the active one
    assert again["voxels"]["shape"] == active, "the volume comes back from its VDB"
    before, after = np.load(OUT / "workflow" / "fast.npy"), np.load(OUT / "workflow" / "fast_reopened.npy")
    assert before.shape == after.shape and after[..., 3].mean() > 0.02
    assert np.abs(before - after).max() <= 1e-5, "the reopened file renders the same image"


def volray_errors(stderr: str) -> list[str]:
    """stderr without Blender's own start-up lines."""
    return [line for line in stderr.splitlines() if line.strip() and line.strip() not in BLENDER_NOISE]


def test_samples_render_py_through_blender_python(installed):
    fresh("samples")
    done = ok(chroot("bash", "-c", "cd /tmp && blender -b --python /repo/samples/render.py -- sample:metal_plate:40 "
                     "--variants BVR,FAST --size 48 32 --repeats 1 --out /out/samples"))
    results = json.loads((OUT / "samples" / "results.json").read_text())
    assert [r["variant"] for r in results["runs"]] == ["BVR", "FAST"] and "wrote /out/samples/results.json" in done
    assert all(r["speedup"] > 0 for r in results["runs"])
    assert sorted(p.name for p in (OUT / "samples").glob("*.png")) == ["metal_plate_BVR.png", "metal_plate_FAST.png"]


def test_the_command_line_of_the_installed_extension(installed, volume_file):
    fresh("cli")
    command = ("blender", "--command", "volray")
    ok(chroot(*command, "render", volume_file, "--variants", "BVR,FAST", "--size", "64", "48", "--out", "/out/cli/render"))
    rendered = json.loads((OUT / "cli" / "render" / "results.json").read_text())
    assert [r["variant"] for r in rendered["runs"]] == ["BVR", "FAST"]
    assert all(r["sequential_s"] is None for r in rendered["runs"]), "render: no baseline"
    ok(chroot(*command, "benchmark", volume_file, "--variants", "TVS,RBDV", "--size", "64", "48", "--repeats", "1",
              "--reference", "--out", "/out/cli/benchmark"))
    timed = json.loads((OUT / "cli" / "benchmark" / "results.json").read_text())["runs"]
    assert all(r["speedup"] > 0 and r["psnr_db"] > 40 for r in timed), timed
    done = chroot(*command, "evic", volume_file, "--json", "/out/cli/evic.json")
    ok(done)
    evic = json.loads((OUT / "cli" / "evic.json").read_text())
    assert evic[0]["value"] > 0 and evic[0]["shape"] == rendered["volumes"][0]["shape"]
    for bad in (["render", "/no/such/volume.nrrd", "--out", "/out/cli/bad"],
                ["render", volume_file, "--variants", "WARP", "--out", "/out/cli/bad"],
                ["benchmark", volume_file, "--size", "0", "9", "--out", "/out/cli/bad"],
                ["evic", "/no/such/volume.nii"],
                ["nonsense"]):
        done = chroot(*command, *bad)
        lines = volray_errors(done.stderr)
        assert done.returncode == 2 and len(lines) == 1 and "error:" in lines[0], (bad, done.returncode, done.stderr)
    assert not (OUT / "cli" / "bad").exists(), "bad input writes nothing"


def test_without_openvdb_the_import_names_the_package_to_install(installed):
    # New content (the cache would otherwise hold its VDB already), pyopenvdb blocked as if not installed.
    fresh("no_vdb")
    np.save(OUT / "no_vdb" / "fresh.npy", np.random.default_rng(os.getpid()).random((12, 10, 8), dtype=np.float32))
    script = ("import sys; sys.modules['pyopenvdb'] = sys.modules['openvdb'] = None\n"
              "import bpy\n"
              "before = len(bpy.data.objects)\n"
              "try:\n"
              "    bpy.ops.volray.import_volume(filepath='/out/no_vdb/fresh.npy')\n"
              "except RuntimeError as exc:\n"
              "    print('REFUSED', exc)\n"
              "print('OBJECTS', before, len(bpy.data.objects))\n")
    (OUT / "no_vdb" / "script.py").write_text(script)
    done = ok(chroot("blender", "-b", "--python", "/out/no_vdb/script.py"))
    refused = next(line for line in done.splitlines() if line.startswith("REFUSED"))
    assert "install the package python3-openvdb (sudo apt install python3-openvdb)" in refused, refused
    assert "Debian GNU/Linux" in refused, refused
    counts = next(line for line in done.splitlines() if line.startswith("OBJECTS")).split()[1:]
    assert counts[0] == counts[1], "a refused import leaves nothing behind"


SMOKE = SHARED / "vdb" / "smoke1.vdb"


def luminance(image: np.ndarray) -> np.ndarray:
    return image[..., :3] @ np.array([0.2126, 0.7152, 0.0722], np.float32)


@pytest.mark.skipif(not SMOKE.exists(), reason="needs ../shared/data/vdb/smoke1.vdb")
def test_a_smoke_vdb_with_its_material_looks_as_cycles_renders_it(installed):
    # An artist's scene built with Blender's own importer, node-tree material, sun and world; F12 by both
    # engines; the screen shows Volray's Rendered viewport beside Cycles' F12 (material_scenario.py).
    fresh("material")
    log = ok(chroot("bash", "/repo/tests/real_blender/material_gui.sh", "/out/material",
                    "/shared/data/vdb/smoke1.vdb", timeout=500))
    assert "failed" not in log and "engine VOLRAY, viewport RENDERED, image editor showing Cycles F12" in log, log
    images = {}
    for name in ("cycles", "volray"):
        ok(chroot("blender", "-b", "--python", "/repo/tests/real_blender/exr_to_npy.py", "--",
                  f"/out/material/{name}.exr", f"/out/material/{name}.npy"))
        images[name] = np.load(OUT / "material" / f"{name}.npy")
    cycles, volray = images["cycles"], images["volray"]
    assert cycles.shape == volray.shape == (240, 320, 4)
    world = luminance(cycles[:4, :4]).mean()  # a corner: the world's Background, in both
    assert luminance(volray[:4, :4]).mean() == pytest.approx(world, rel=0.01)
    smoke = np.abs(luminance(cycles) - world) > 0.02
    assert 0.05 < smoke.mean() < 0.9, f"the smoke covers part of the frame ({smoke.mean():.3f})"
    # Cycles at 128 samples is noisy: compare the images as a whole and blurred over 8x8 pixels
    lum_c, lum_v = luminance(cycles), luminance(volray)
    assert lum_v.mean() == pytest.approx(lum_c.mean(), rel=0.03), "the mean luminance agrees with Cycles'"
    blur = lambda a: a.reshape(30, 8, 40, 8).mean(axis=(1, 3))
    rel = np.sqrt(np.mean((blur(lum_v) - blur(lum_c)) ** 2)) / lum_c.mean()
    assert rel < 0.08, f"blurred relative RMSE against Cycles {rel:.3f}"
    seconds = {line.split("F12 ")[1].split(":")[0]: float(line.rsplit(": ", 1)[1].split()[0])
               for line in log.splitlines() if "F12 " in line}
    assert seconds["VOLRAY"] < seconds["CYCLES"], seconds
    shot = rgb(OUT / "material" / "shot.rgb", 1600, 900).astype(np.int16)
    regions = json.loads((OUT / "material" / "regions.json").read_text())
    assert regions["image"]["x"] < regions["viewport"]["x"], "Cycles on the left, as docs/blender.md says"
    for name in ("viewport", "image"):
        r = regions[name]
        crop = shot[r["y"] + 40:r["y"] + r["height"] - 40, r["x"] + 40:r["x"] + r["width"] - 40]
        assert crop.std() > 12, f"the {name} shows the smoke (contrast {crop.std():.1f})"
    blender_log = (OUT / "material" / "blender.log").read_text()
    errors = [line for line in blender_log.splitlines() if "Traceback" in line or line.startswith("Error")]
    assert errors == [], blender_log[-3000:]
