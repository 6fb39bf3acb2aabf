"""``make compare``: Volray against VTK on any volume files, with the benchmark's matched settings.

    python -m bench.compare_cli VOLUME... [--out out/compare] [--rounds 7] [--size 512] [--step 0.5]

Runs in ``.venv-bench`` (VTK, pyopencl, PoCL and the readers' libraries).  A
VOLUME is anything ``volray render`` reads (``addon/core/cli.py``: files,
DICOM or TIFF folders, ``sample:NAME[:N]``; ``--grid`` and ``--raw-*`` as
there).  ``.venv-bench`` has no OpenVDB module (only Blender ships one), so a
``.vdb`` is read by ``--reader-python`` (``make compare`` passes ``.venv``'s,
whose bpy has it) in a child process and handed over as a dense array.

Writes ``OUT/compare.json``, ``OUT/compare.md`` and the PNGs of
:func:`.compare.compare_volume`.  Bad input (a missing or unreadable file,
no VTK, no such device, an unwritable OUT) ends with one line on stderr,
exit status 2, and nothing written.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from addon.core import cli
from addon.core.errors import ReaderError, VolrayError
from addon.core.render.settings import RenderSettings
from addon.core.volumes.volume import Volume

PROG = "make compare"


def build_parser() -> cli.OneLineParser:
    """The options: ``volray render``'s volume options, the size, step, rounds and output folder."""
    parser = cli.OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0])
    cli._volume_options(parser)  # the same VOLUME, --grid, --raw-* and --device as the volray command
    parser.add_argument("--out", default="out/compare", help="output folder (default out/compare)")
    parser.add_argument("--size", type=int, default=512, help="image edge in pixels (default 512, the benchmark's)")
    parser.add_argument("--step", type=float, default=0.5, help="sampling step in voxels (default 0.5)")
    parser.add_argument("--rounds", type=int, default=7,
                        help="timed rounds per variant (default 7: VTK's own time is bimodal, 0.23 or 0.39 s on the abdomen CT)")
    parser.add_argument("--reader-python", default=None,
                        help="a Python with an OpenVDB module, to read .vdb files in (make compare: .venv's)")
    return parser


def have_vtk() -> bool:
    """Whether VTK imports here (it is only in .venv-bench); a function, so tests can stand in for VTK."""
    return importlib.util.find_spec("vtk") is not None


def _openvdb_here() -> bool:
    from addon.core.volumes.vdb_io import openvdb_module

    try:
        openvdb_module()
    except VolrayError:
        return False
    return True


def read_in_child(spec: str, args, python: str) -> Volume:
    """Read ``spec`` in ``python`` (:mod:`.read_child`) and rebuild the dense volume here."""
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="volray-compare-") as tmp:
        npz = Path(tmp) / "volume.npz"
        cmd = [python, "-m", "bench.read_child", spec, str(npz)] + (["--grid", args.grid] if args.grid else [])
        try:
            done = subprocess.run(cmd, cwd=root, capture_output=True, text=True, check=False, timeout=900)
        except OSError as exc:
            raise ReaderError(f"cannot run --reader-python {python}: {exc.strerror}") from None
        if done.returncode != 0:
            lines = (done.stderr or done.stdout).strip().splitlines()
            raise ReaderError(lines[-1] if lines else f"{python} could not read {spec}")
        with np.load(npz, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            return Volume(z["data"], spacing=tuple(meta["spacing"]), origin=tuple(meta["origin"]), name=meta["name"],
                          value_range=tuple(meta["value_range"]), info=meta["info"])


def load(args) -> list[tuple[str, Volume]]:
    """Every volume, read before anything is measured or written (bad input stops here)."""
    from addon.core.volumes.readers import detect_format

    volumes = []
    vdb_elsewhere = None
    for spec in args.volumes:
        if not spec.startswith("sample:") and Path(spec).exists() and detect_format(spec) == "vdb":
            if vdb_elsewhere is None:
                vdb_elsewhere = not _openvdb_here()
            if vdb_elsewhere:
                if not args.reader_python:
                    raise ReaderError(f"{spec}: no OpenVDB module in this Python; give --reader-python "
                                      "(a Python with bpy, e.g. .venv/bin/python)")
                volumes.append(read_in_child(spec, args, args.reader_python))
                continue
        volumes.extend(cli.load_volumes([spec], args))
    names = [v.name for v in volumes]
    return [(f"{v.name}-{i}" if names.count(v.name) > 1 else v.name, v) for i, v in enumerate(volumes)]


def main(argv: list[str]) -> int:
    """Run the comparison; 0, or 2 for bad input (1 when the driver fails to build a kernel)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        if args.rounds < 1 or args.size < 1 or args.step <= 0:
            raise VolrayError("--rounds and --size must be at least 1 and --step above 0")
        if not have_vtk():
            raise VolrayError("VTK is not installed in this Python: run `make compare`, which uses .venv-bench")
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise VolrayError(f"--out {out} is a file, not a folder")
        volumes = load(args)
        from addon.core.render.pool import parallel_renderer

        parallel_renderer(args.device)  # a device that is not there is refused before anything is written
        cli.writable_folder(out, "--out folder")
        from .compare import compare_volumes
        from .report_compare import compare_md

        settings = RenderSettings(width=args.size, height=args.size, step=args.step)
        result = compare_volumes(volumes, settings, rounds=args.rounds, out=out, device=args.device,
                                 log=lambda text: print(text, flush=True))
        result["sources"] = list(args.volumes)
        (out / "compare.json").write_text(json.dumps(result, indent=2, default=str), encoding="utf-8")
        (out / "compare.md").write_text(compare_md(result), encoding="utf-8")
    except (VolrayError, OSError) as exc:
        return cli.failed(PROG, exc)
    print(f"compare: wrote {out / 'compare.json'} and {out / 'compare.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
