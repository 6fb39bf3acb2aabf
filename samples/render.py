"""Headless rendering: volumes in, one PNG per (volume, variant) and a JSON summary out.

Run either way:

    blender --background --python samples/render.py -- VOLUME [VOLUME...] [options]
    python samples/render.py VOLUME [VOLUME...] [options]

This is the ``benchmark`` command of Volray's command line (``addon/core/cli.py``), which the
installed extension also offers as ``blender --command volray render|benchmark|evic ...``.
A VOLUME is a file or folder any Volray reader accepts, or ``sample:NAME[:N]`` for a generated
sample (engine, metal_plate, abdomen, thin_shell, marschner_lobb...).  The JSON format is
documented in docs/results-format.md.  Bad input ends with one line on stderr and exit status 2;
nothing is written.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from addon.core.cli import render_script


def script_args(argv: list[str]) -> list[str]:
    """Arguments meant for this script: after ``--`` under Blender, else all but argv[0]."""
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def main(argv: list[str]) -> int:
    return render_script(script_args(argv))


if __name__ == "__main__":
    code = main(sys.argv)
    if code:
        sys.exit(code)
