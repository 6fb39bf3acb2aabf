"""The headless demo: bundled sample volumes through the same operators the panel uses.

    python samples/demo.py --out out/demo               (bpy module; what `make demo` runs)
    blender --background --python samples/demo.py -- --out out/demo

It generates the sample volumes (engine-like part, metal plate, abdomen-like
CT phantom in Hounsfield units), writes them as NIfTI files, imports each as a
VDB volume object with ``volray.import_volume``, computes EVIC with
``volray.evic``, times every variant with ``volray.benchmark``, and writes to
OUT: one PNG per (volume, variant), ``table.md`` and ``results.json`` (the
render script's format) and ``demo.blend`` with the objects, images and table.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

EXTENSION = "bl_ext.volray_demo.volray"


def script_args(argv: list[str]) -> list[str]:
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="demo.py", description="Volray's headless demo")
    parser.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--n", type=int, default=96, help="edge of the sample volumes in voxels (default 96)")
    parser.add_argument("--size", type=int, default=192, help="image edge in pixels (default 192)")
    parser.add_argument("--repeats", type=int, default=1, help="timed runs per measurement (default 1)")
    return parser.parse_args(script_args(argv))


def start_blender():
    """bpy with Volray enabled from this source tree, as an installed extension would be."""
    if "bpy" not in sys.modules and "BLENDER_USER_RESOURCES" not in os.environ:
        # the bpy module: keep its preferences out of the user's home, and the machine's /tmp clean after
        user = tempfile.mkdtemp(prefix="volray-demo-user-")
        os.environ["BLENDER_USER_RESOURCES"] = user
        atexit.register(shutil.rmtree, user, ignore_errors=True)
    # Made (and its removal registered) before bpy is imported: atexit runs last-in first-out, so
    # this goes after bpy's own exit, which disables Volray and still imports from this folder.
    repo_dir = Path(tempfile.mkdtemp(prefix="volray-demo-repo-"))
    atexit.register(shutil.rmtree, repo_dir, ignore_errors=True)  # a symlink to the tree: only the link goes
    import importlib

    import bpy

    # addon_utils is one of Blender's own modules: importable only once bpy is.
    addon_utils = importlib.import_module("addon_utils")

    if hasattr(bpy.utils, "expose_bundled_modules"):
        bpy.utils.expose_bundled_modules()
    (repo_dir / "volray").symlink_to(ROOT, target_is_directory=True)
    bpy.context.preferences.extensions.repos.new(name="Volray demo", module="volray_demo",
                                                 custom_directory=str(repo_dir), source="USER")
    errors: list[BaseException] = []
    addon_utils.enable(EXTENSION, default_set=True, handle_error=errors.append)
    if errors:
        raise SystemExit(f"demo.py: error: enabling Volray failed: {errors[0]}")
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy


def write_samples(folder: Path, n: int) -> list[Path]:
    """The bundled samples as NIfTI files (spacing and integer types kept)."""
    import nibabel
    import numpy as np

    from addon.core.volumes.phantoms import abdomen_like, engine_like, metal_plate

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, make in (("engine", engine_like), ("plate", metal_plate), ("abdomen", abdomen_like)):
        vol = make(n)
        affine = np.diag([*vol.spacing, 1.0])
        affine[:3, 3] = vol.origin
        path = folder / f"{name}.nii.gz"
        nibabel.save(nibabel.Nifti1Image(np.ascontiguousarray(vol.data.transpose(2, 1, 0)), affine), path)
        paths.append(path)
    return paths


def main(argv: list[str]) -> int:
    args = parse(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    bpy = start_blender()
    # Converted VDBs beside demo.blend (which references them), not in the throw-away user folder.
    bpy.context.preferences.addons[EXTENSION].preferences.cache_dir = str(out / "cache")
    from addon.core.measure.images import write_png
    from addon.core.measure.tables import results_markdown

    scene = bpy.context.scene
    props = scene.volray
    props.width = props.height = args.size
    props.repeats = args.repeats
    for flag in ("bvr", "ert", "ess", "tvs", "rbdv", "fast"):
        setattr(props, f"use_{flag}", True)
    for path in write_samples(out / "samples", args.n):
        for obj in bpy.context.selected_objects:
            obj.select_set(False)
        if bpy.ops.volray.import_volume(filepath=str(path)) != {"FINISHED"}:
            return 1
        obj = bpy.context.active_object
        bpy.ops.volray.evic()
        print(f"{obj.name}: EVIC {props.evic:.3f}; benchmarking", flush=True)
        bpy.ops.volray.benchmark()
        obj.hide_render = obj.hide_viewport = True  # the next volume renders alone

    import numpy as np

    results = json.loads(scene.volray_results.json)
    for row in scene.volray_results.runs:
        img = bpy.data.images[row.image]
        pixels = np.empty(img.size[0] * img.size[1] * 4, np.float32)
        img.pixels.foreach_get(pixels)
        png = out / f"{row.volume}_{row.variant}.png"
        write_png(png, pixels.reshape(img.size[1], img.size[0], 4)[::-1])
        for item in results["runs"]:
            if item["volume"] == row.volume and item["variant"] == row.variant:
                item["image"] = str(png)
    (out / "results.json").write_text(json.dumps(results, indent=2), encoding="utf-8")
    (out / "table.md").write_text(results_markdown(results, "Volray demo"), encoding="utf-8")
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "demo.blend"))
    print(f"wrote {out}/: {len(scene.volray_results.runs)} images, table.md, results.json, demo.blend")
    return 0


if __name__ == "__main__":
    code = main(sys.argv)
    if code:
        sys.exit(code)
