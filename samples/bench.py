"""The benchmark suite behind ``make bench``: measurements in, docs/results/ out.

    python samples/bench.py [--only PARTS] [--out docs/results] [--quick]

PARTS (comma-separated; default every part this environment can run):

    table1   Table 1 and 2 of the thesis via benchmark(): 5 volumes, every variant and AUTO
    single   the same variants with one PoCL thread (a subprocess, POCL_MAX_PTHREAD_COUNT=1)
    sweep    error against run time (steps, ERT thresholds), Marschner-Lobb error split
    scaling  time against volume size, image size and brick occupancy
    limit    trilinear samples/s of kernels/sample_only.cl; each variant as a fraction of it
    leaveout footprint, compact storage, gradient volume, macrocells, buffer reuse, transfer-function change
    delay    iteration delaying (DELAY) against RBDV at 1, 2, 4 and 8 waiting lanes, every Table 1 volume
    sparse   brick atlas against dense box: a 20-million-voxel smoke grid in 1024^3, a 4096^3 box
    engine   the render engine: F12 at 1920x1080, the viewport's coarse and refined frames at 800x600 (bpy)
    import   256^3 import through volray.import_volume (bpy)
    cycles   Cycles CPU, 16 samples, same volume, size and camera (bpy)
    vtk      vtkFixedPointVolumeRayCastMapper alternating with Volray in one process (only in .venv-bench)
    drivers  every variant on every CPU OpenCL driver found (PoCL; Intel's in .venv-bench), 1 and 8 lanes
    report   Markdown tables, plots (matplotlib) and README.md from the JSON files

Each part writes OUT/<part>.json as soon as it is measured; ``report`` reads
whatever is there.  Sizes and repeats are chosen to fit 30 minutes on a
2-core machine (docs/benchmarks.md); ``--quick`` shrinks everything for the
smoke test.
"""

from __future__ import annotations

import argparse
import atexit
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# First on the path, always: this script is itself named bench.py, and its own folder (samples/)
# comes first otherwise, so `import bench` would find this file instead of the package bench/.
if str(ROOT) in sys.path:
    sys.path.remove(str(ROOT))
sys.path.insert(0, str(ROOT))

from bench import config as cfg
from bench.machine import machine

ALL = ("table1", "single", "sweep", "scaling", "limit", "leaveout", "delay", "sparse", "engine", "import", "cycles",
       "vtk", "drivers", "report")


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="bench.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default=None, help="comma-separated parts (default: all this environment runs)")
    parser.add_argument("--skip", default="", help="comma-separated parts to leave out")
    parser.add_argument("--out", default=str(ROOT / "docs" / "results"), help="output folder (default docs/results)")
    parser.add_argument("--quick", action="store_true", help="tiny sizes for the smoke test (seconds, not minutes)")
    parser.add_argument("--started", type=float, default=None, help="epoch seconds the whole run began (make bench)")
    parser.add_argument("--device", default=None, help="OpenCL device (gpu, cpu, P:D or a name substring)")
    args = parser.parse_args(argv)
    if args.only:
        args.parts = [p.strip() for p in args.only.split(",") if p.strip()]
        unknown = sorted(set(args.parts) - set(ALL) - {"single-worker"})
        if unknown:
            parser.error(f"unknown part(s) {', '.join(unknown)}; choose from {', '.join(ALL)}")
    else:
        have_vtk = importlib.util.find_spec("vtk") is not None
        have_bpy = importlib.util.find_spec("bpy") is not None
        args.parts = [p for p in ALL if (p != "vtk" or have_vtk) and (p not in ("import", "cycles", "sparse", "engine") or have_bpy)]
    skip = {p.strip() for p in args.skip.split(",") if p.strip()}
    args.parts = [p for p in args.parts if p not in skip]
    return args


def record(out: Path, part: str, seconds: float, quick: bool) -> None:
    """Add a part's wall seconds to OUT/bench.json (two environments write to it in turn)."""
    path = out / "bench.json"
    data = json.loads(path.read_text()) if path.exists() else {"parts": {}}
    data["parts"][part] = {"wall_s": seconds, "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    data["quick"] = quick
    path.write_text(json.dumps(data, indent=2))


def run_single(args, out: Path) -> None:
    """Part "single" in a child process with one PoCL thread, so the baseline is really one thread."""
    env = dict(os.environ, POCL_MAX_PTHREAD_COUNT="1")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--only", "single-worker", "--out", str(out)]
    if args.quick:
        cmd.append("--quick")
    subprocess.run(cmd, env=env, check=True)


def isolate_blender_user_dir() -> None:
    """Give every part's bpy (this process and its children) a scratch user folder, before any bpy import.

    Whichever part imports bpy first would otherwise use the user's own Blender folder, and enabling
    Volray there installs its bundled wheels into ``~/.config/blender/<v>/extensions/.local``, where the
    next run's bpy then finds a pyopencl without PoCL beside it.
    """
    if "BLENDER_USER_RESOURCES" not in os.environ and "bpy" not in sys.modules:
        import shutil
        import tempfile

        folder = tempfile.mkdtemp(prefix="volray-bench-user-")
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        os.environ["BLENDER_USER_RESOURCES"] = folder


def main(argv: list[str]) -> int:
    args = parse(argv)
    isolate_blender_user_dir()
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    plan = cfg.quick() if args.quick else cfg.full()
    print(f"bench: parts {', '.join(args.parts)} -> {out}", flush=True)
    for part in args.parts:
        t0 = time.perf_counter()
        print(f"bench: {part} ...", flush=True)
        if part == "single":
            run_single(args, out)
        elif part == "report":
            from bench.report import write_report

            write_report(out, started=args.started)
        else:
            from bench import parts

            function = {"import": "import_"}.get(part, part.replace("-", "_"))  # `import` is a keyword
            data = getattr(parts, function)(plan, out, args.device)
            data["host"] = machine()
            data["plan"] = plan.describe(part)
            (out / f"{part}.json").write_text(json.dumps(data, indent=2, default=str))
        seconds = time.perf_counter() - t0
        if part != "single-worker":
            record(out, part, seconds, args.quick)
        print(f"bench: {part} took {seconds:.1f} s", flush=True)
    if args.started:
        print(f"bench: total wall time so far {time.time() - args.started:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
