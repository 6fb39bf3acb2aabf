"""The command line: ``volray render | benchmark | evic`` on any volume files.

The installed extension registers it with Blender (``blender --command volray ...``, Blender 4.2+),
and ``samples/render.py`` runs its ``benchmark`` from a source checkout or the ``bpy`` module, so the
three share options, output and errors:

* ``render``: each variant once (default FAST, no sequential baseline), one PNG per (volume, variant)
  and ``results.json`` in ``--out``;
* ``benchmark``: every variant timed (default all, with the sequential baseline, ``--repeats`` runs,
  medians), PNGs and ``results.json``;
* ``evic``: EVIC of each volume as JSON on stdout (and ``--json`` when given).

The JSON is ``docs/results-format.md``'s.  A VOLUME is a file or folder a Volray reader accepts
(``--raw-*`` give a headerless raw file its layout, ``--grid`` picks a VDB grid, ``--series`` a DICOM
series and ``--resample`` resamples one with uneven gaps, ``--channel`` and ``--frame`` a TIFF's channel
and time point), or
``sample:NAME[:N]`` for a generated sample.  Bad input ends with one line on stderr and exit status
2 (a DICOM folder of several series without ``--series``: that line, then one per series), and nothing
is written (a device named that is not there counts as bad input); a kernel the OpenCL driver fails to
build is one line and exit status 1.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .errors import KernelBuildError, SeriesChoiceError, VolrayError

#: Exit status of bad input (as argparse uses).
BAD_INPUT = 2
#: Exit status when the input was fine but the driver failed to build a kernel.
DEVICE_FAILED = 1
#: What a headerless raw file is read as, by default.
RAW_TYPES = ("uint8", "uint16", "int16", "uint32", "int32", "float32", "float64")


class OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line and exit status 2, like every other bad input."""

    def error(self, message: str):
        self.exit(BAD_INPUT, f"{self.prog}: error: {message}\n")


def _volume_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("volumes", nargs="+", help="volume files/folders, or sample:NAME[:N]")
    parser.add_argument("--grid", default=None, help="VDB grid name (for .vdb files)")
    parser.add_argument("--raw-shape", nargs=3, type=int, default=None, metavar=("Z", "Y", "X"),
                        help="voxels of a headerless .raw/.bin file: slices, rows, columns")
    parser.add_argument("--raw-dtype", choices=RAW_TYPES, default="uint8", help="voxel type of a raw file")
    parser.add_argument("--raw-endian", choices=("little", "big"), default="little")
    parser.add_argument("--raw-offset", type=int, default=0, help="header bytes before a raw file's voxels")
    parser.add_argument("--series", default=None, metavar="INDEX|UID|DESCRIPTION",
                        help="which series of a DICOM folder that holds several (its index in the listing a "
                             "folder without --series prints, its SeriesInstanceUID or its description)")
    parser.add_argument("--resample", action="store_true",
                        help="resample a DICOM series with uneven slice gaps onto its usual gap (else refused)")
    parser.add_argument("--channel", default=None, metavar="INDEX|NAME",
                        help="which channel of a multi-channel TIFF (OME-TIFF, ImageJ hyperstack)")
    parser.add_argument("--frame", type=int, default=None,
                        help="which time point of a TIFF, volume of a 4-D NIfTI or of an MRC volume stack")
    parser.add_argument("--device", default=None, help="gpu, cpu, P:D or a device-name substring")


def _render_options(parser: argparse.ArgumentParser, variants: str, sequential: bool, repeats: int) -> None:
    _volume_options(parser)
    parser.add_argument("--variants", default=variants, help=f"comma-separated variants or 'all' (default {variants})")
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
    parser.add_argument("--sequential", action=argparse.BooleanOptionalAction, default=sequential,
                        help=f"also time the sequential baseline (default {'on' if sequential else 'off'})")
    parser.add_argument("--reference", action="store_true", help="measure error against the float64 reference")
    parser.add_argument("--repeats", type=int, default=repeats, help=f"timed runs per measurement (default {repeats})")
    parser.add_argument("--out", default="out/render", help="folder for the PNG images and results.json")
    parser.add_argument("--json", default=None, help="results file (default OUT/results.json)")


def _evic_options(parser: argparse.ArgumentParser) -> None:
    _volume_options(parser)
    parser.add_argument("--intensities", choices=("normalized", "raw", "shifted"), default="normalized")
    parser.add_argument("--absolute", action="store_true", help="compare |difference| (default: signed)")
    parser.add_argument("--wrap-rows", action=argparse.BooleanOptionalAction, default=True,
                        help="pair the last voxel of a row with the first of the next (default on)")
    parser.add_argument("--json", default=None, help="also write the results to this file")


def build_parser(prog: str = "volray") -> argparse.ArgumentParser:
    """The ``volray`` parser with its three commands."""
    parser = OneLineParser(prog=prog, description="Volray: render, benchmark and measure EVIC of volume files")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    _render_options(commands.add_parser("render", help="render each variant once (default FAST)"), "FAST", False, 1)
    _render_options(commands.add_parser("benchmark", help="time every variant (default all, with the baseline)"),
                    "all", True, 3)
    _evic_options(commands.add_parser("evic", help="EVIC of each volume, as JSON"))
    return parser


def benchmark_parser(prog: str) -> argparse.ArgumentParser:
    """The ``benchmark`` command's options alone (``samples/render.py``'s interface)."""
    parser = OneLineParser(prog=prog, description="Headless rendering: one PNG per (volume, variant) and a JSON "
                                                  "summary")
    _render_options(parser, "all", True, 3)
    return parser


def parse_camera(text: str, projection: str, fov: float):
    """A camera factory from the ``--camera`` text."""
    from .render.camera import Camera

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


def reader_options(path: str, args) -> dict:
    """The options the reader of ``path`` takes from the command line (``--grid`` for VDB, ``--raw-*``,
    ``--series`` and ``--resample`` for DICOM, ``--channel`` and ``--frame``)."""
    from .volumes.readers import detect_format

    fmt = detect_format(path)
    if fmt == "vdb" and args.grid:
        return {"grid": args.grid}
    options = {}
    if args.frame is not None and fmt in ("tiff", "nifti", "mrc"):
        options["frame"] = args.frame
    if fmt == "tiff" and args.channel is not None:
        options["channel"] = _index_or_name(args.channel)
    if fmt == "dicom":
        if args.resample:
            options["resample"] = True
        if args.series is not None:
            options["series"] = _index_or_name(args.series)
        return options
    if fmt == "raw":
        if args.raw_shape is None:
            raise VolrayError(f"{path} is a headerless raw file: give --raw-shape Z Y X (and --raw-dtype)")
        return {"shape": tuple(args.raw_shape), "dtype": args.raw_dtype, "endian": args.raw_endian,
                "offset": args.raw_offset}
    return options


def _index_or_name(text: str) -> int | str:
    """``--series`` and ``--channel``: digits are an index in the file's listing, anything else a name
    (a UID, a description, a channel's name)."""
    return int(text) if text.strip().isdigit() else text


def load_volumes(specs: list[str], args):
    """Volumes from files or ``sample:NAME[:N]`` specs."""
    from .volumes.phantoms import make_sample
    from .volumes.readers import read_volume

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
            volumes.append(read_volume(spec, **reader_options(spec, args)))
    names = [v.name for v in volumes]
    for i, vol in enumerate(volumes):  # image names must not collide
        if names.count(vol.name) > 1:
            vol.name = f"{vol.name}-{i}"
    return volumes


def failed(prog: str, exc: Exception) -> int:
    """One line on stderr (a DICOM folder of several series: one line, then one per series); the exit
    status: 1 when the driver failed to build a kernel, 2 for bad input."""
    if isinstance(exc, SeriesChoiceError):
        from .volumes.readers.dicom import series_line

        print(f"{prog}: error: {exc.folder} holds {len(exc.series)} series; choose one with --series "
              "INDEX|UID|DESCRIPTION:", file=sys.stderr)
        for entry in exc.series:
            print(f"  {series_line(entry)}", file=sys.stderr)
        return BAD_INPUT
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    print(f"{prog}: error: {first}", file=sys.stderr)
    return DEVICE_FAILED if isinstance(exc, KernelBuildError) else BAD_INPUT


def writable_folder(path: Path, what: str) -> Path:
    """``path`` as a folder that exists and can be written, made if missing; else a VolrayError."""
    if path.exists() and not path.is_dir():
        raise VolrayError(f"{what} {path} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VolrayError(f"cannot create {what} {path}: {exc.strerror}") from None
    if not os.access(path, os.W_OK):
        raise VolrayError(f"{what} {path} is not writable")
    return path


def run_benchmark(args, prog: str, warmup: int = 1) -> int:
    """``render`` and ``benchmark``: images, ``results.json`` and a line per run."""
    from .measure.benchmark import BenchmarkConfig, benchmark, to_json
    from .render.settings import RenderSettings

    json_path = Path(args.json) if args.json else Path(args.out) / "results.json"
    try:
        settings = RenderSettings(width=args.size[0], height=args.size[1], step=args.step,
                                  ert_threshold=args.ert, brick=args.brick, tvs_test=args.tvs_test,
                                  layout=args.layout)
        config = BenchmarkConfig(variants=[args.variants], settings=settings, repeats=args.repeats, warmup=warmup,
                                 sequential=args.sequential, reference=args.reference, device=args.device)
        camera = parse_camera(args.camera, args.projection, args.fov)
        if args.transfer != "auto":
            from .look.transfer import resolve

            resolve(args.transfer)  # fail on a bad preset before reading any volume
        volumes = load_volumes(args.volumes, args)
        from .render.pool import parallel_renderer

        parallel_renderer(args.device)  # a device that is not there is refused before anything is written
        if json_path.is_dir():
            raise VolrayError(f"--json {json_path} is a folder: give a file name")
        # checked before any image is written: a results file that cannot be written must not
        # leave the images without it
        out_dir = writable_folder(Path(args.out), "--out folder")
        writable_folder(json_path.parent, "the folder of --json")
        results = benchmark(volumes, config, transfer=args.transfer, camera=camera, out_dir=out_dir)
        json_path.write_text(json.dumps(to_json(results), indent=2), encoding="utf-8")
    except (VolrayError, OSError) as exc:
        return failed(prog, exc)
    for row in results["runs"]:
        speed = f"x{row['speedup']:.1f}" if row["speedup"] else "-"
        err = f" psnr {row['psnr_db']:.1f} dB" if row["psnr_db"] else ""
        print(f"{row['volume']:>16} {row['variant']:>5} parallel {row['parallel_s'] * 1e3:8.1f} ms  {speed}{err}")
    print(f"wrote {json_path}")
    return 0


def run_evic(args, prog: str) -> int:
    """``evic``: one JSON object per volume on stdout (a list)."""
    from .measure.evic_cl import evic_on_device

    try:
        if args.json:
            if Path(args.json).is_dir():
                raise VolrayError(f"--json {args.json} is a folder: give a file name")
            writable_folder(Path(args.json).parent, "the folder of --json")
        rows = []
        for volume in load_volumes(args.volumes, args):
            result = evic_on_device(volume, args.device, intensities=args.intensities, absolute=args.absolute,
                                    wrap_rows=args.wrap_rows)
            rows.append({"volume": volume.name, "shape": list(volume.shape_xyz[::-1]), "layout": volume.layout,
                         **result.to_dict()})
        text = json.dumps(rows, indent=2, default=str)
        if args.json:
            Path(args.json).write_text(text, encoding="utf-8")
    except (VolrayError, OSError) as exc:
        return failed(prog, exc)
    print(text)
    return 0


def main(argv: list[str], prog: str = "volray") -> int:
    """Run one command; the exit status (0, or 2 for bad input)."""
    try:
        args = build_parser(prog).parse_args(argv)
    except SystemExit as exc:  # argparse's own exit (bad arguments 2, --help 0): give the status back
        return int(exc.code or 0)
    if args.command == "evic":
        return run_evic(args, f"{prog} evic")
    return run_benchmark(args, f"{prog} {args.command}", warmup=1 if args.command == "benchmark" else 0)


def render_script(argv: list[str], prog: str = "render.py") -> int:
    """``samples/render.py``: the ``benchmark`` command without its name."""
    try:
        args = benchmark_parser(prog).parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return run_benchmark(args, prog)
