"""Headless rendering: volumes in, one PNG per (volume, variant) and a JSON summary out.

Run either way:

    blender --background --python samples/render.py -- VOLUME [VOLUME...] [options]
    python samples/render.py VOLUME [VOLUME...] [options]

A VOLUME is a file or folder any Volray reader accepts, or ``sample:NAME[:N]``
for a generated sample (engine, metal_plate, abdomen, thin_shell, marschner_lobb...).  The JSON format
is documented in docs/results-format.md.  Bad input ends with one line on
stderr and exit status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from addon.core.errors import VolrayError


def script_args(argv: list[str]) -> list[str]:
    """Arguments meant for this script: after ``--`` under Blender, else all but argv[0]."""
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


class OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line and exit status 2, like every other bad input."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="render.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("volumes", nargs="+", help="volume files/folders, or sample:NAME[:N]")
    parser.add_argument("--variants", default="all", help="comma-separated variants or 'all' (default)")
    parser.add_argument("--size", nargs=2, type=int, default=[256, 256], metavar=("W", "H"))
    parser.add_argument("--step", type=float, default=0.5, help="sampling step in voxels (default 0.5)")
    parser.add_argument("--ert", type=float, default=0.98, help="ERT opacity threshold (default 0.98)")
    parser.add_argument("--brick", type=int, default=8, help="ESS brick edge in voxels (default 8)")
    parser.add_argument("--tvs-test", choices=("opacity", "value"), default="opacity")
    parser.add_argument("--layout", choices=("auto", "dense", "sparse"), default="auto",
                        help="device layout: the volume's own (auto, AUTO measures), the whole box, or the brick atlas")
    parser.add_argument("--transfer", default="auto", help="preset name, JSON file, or 'auto'")
    parser.add_argument("--camera", default="orbit:30,20",
                        help="orbit:AZIMUTH,ELEVATION[,DISTANCE] or PX,PY,PZ:TX,TY,TZ[:FOV] (world units)")
    parser.add_argument("--projection", choices=("perspective", "orthographic"), default="perspective")
    parser.add_argument("--fov", type=float, default=30.0, help="vertical field of view in degrees")
    parser.add_argument("--device", default=None, help="gpu, cpu, P:D or a device-name substring")
    parser.add_argument("--sequential", action=argparse.BooleanOptionalAction, default=True,
                        help="also time the sequential baseline (default on)")
    parser.add_argument("--reference", action="store_true", help="measure error against the float64 reference")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per measurement (median reported)")
    parser.add_argument("--grid", default=None, help="VDB grid name")
    parser.add_argument("--out", default="out/render", help="folder for the PNG images")
    parser.add_argument("--json", default=None, help="results file (default OUT/results.json)")
    return parser


def parse_camera(text: str, projection: str, fov: float):
    """A camera factory from the --camera text."""
    from addon.core.camera import Camera

    try:
        if text.startswith("orbit"):
            values = [float(v) for v in text.partition(":")[2].split(",") if v.strip()] or [30.0, 20.0]
            az, el = values[0], values[1] if len(values) > 1 else 20.0
            dist = values[2] if len(values) > 2 else None
            return lambda vol: Camera.orbit_volume(vol, az, el, dist, fov_deg=fov, projection=projection)
        parts = text.split(":")
        pos = tuple(float(v) for v in parts[0].split(","))
        target = tuple(float(v) for v in parts[1].split(","))
        fov = float(parts[2]) if len(parts) > 2 else fov
    except (ValueError, IndexError):
        raise VolrayError(f"bad --camera {text!r}: use orbit:AZ,EL[,DIST] or PX,PY,PZ:TX,TY,TZ[:FOV]") from None
    cam = Camera(position=pos, target=target, fov_deg=fov, projection=projection)
    return lambda vol: cam


def load_volumes(specs: list[str], grid: str | None):
    """Volumes from files or ``sample:NAME[:N]`` specs."""
    from addon.core.phantoms import make_sample
    from addon.core.readers import read_volume

    volumes = []
    for spec in specs:
        if spec.startswith("sample:"):
            _, name, *size = spec.split(":")
            try:
                n = int(size[0]) if size else 96
            except ValueError:
                raise VolrayError(f"bad sample size in {spec!r}; use sample:NAME:N") from None
            volumes.append(make_sample(name, n))
        else:
            volumes.append(read_volume(spec, **({"grid": grid} if grid else {})))
    names = [v.name for v in volumes]
    for i, vol in enumerate(volumes):  # image names must not collide
        if names.count(vol.name) > 1:
            vol.name = f"{vol.name}-{i}"
    return volumes


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(script_args(argv))
    from addon.core.benchmark import BenchmarkConfig, benchmark, to_json
    from addon.core.settings import RenderSettings

    try:
        settings = RenderSettings(width=args.size[0], height=args.size[1], step=args.step,
                                  ert_threshold=args.ert, brick=args.brick, tvs_test=args.tvs_test,
                                  layout=args.layout)
        config = BenchmarkConfig(variants=[args.variants], settings=settings, repeats=args.repeats,
                                 sequential=args.sequential, reference=args.reference, device=args.device)
        camera = parse_camera(args.camera, args.projection, args.fov)
        if args.transfer != "auto":
            from addon.core.transfer import resolve

            resolve(args.transfer)  # fail on a bad preset before reading any volume
        volumes = load_volumes(args.volumes, args.grid)
        results = benchmark(volumes, config, transfer=args.transfer, camera=camera, out_dir=args.out)
    except VolrayError as exc:
        print(f"render.py: error: {exc}", file=sys.stderr)
        return 2
    json_path = Path(args.json) if args.json else Path(args.out) / "results.json"
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(to_json(results), indent=2), encoding="utf-8")
    for row in results["runs"]:
        speed = f"x{row['speedup']:.1f}" if row["speedup"] else "-"
        err = f" psnr {row['psnr_db']:.1f} dB" if row["psnr_db"] else ""
        print(f"{row['volume']:>16} {row['variant']:>5} parallel {row['parallel_s'] * 1e3:8.1f} ms  {speed}{err}")
    print(f"wrote {json_path}")
    return 0


if __name__ == "__main__":
    code = main(sys.argv)
    if code:
        sys.exit(code)
