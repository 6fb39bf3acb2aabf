"""Read one volume file in this Python and save it as a dense ``.npz`` (a child of :mod:`.compare_cli`).

    python -m bench.read_child PATH OUT.npz [--grid NAME]

``.venv-bench`` has VTK but no OpenVDB module; ``.venv`` has OpenVDB (through
bpy) but no VTK.  So a ``.vdb`` is read here, densified (VTK needs the box), and
handed back with its spacing, origin, value range and reader info.  A failure
is one line on stderr and exit status 2, like the ``volray`` command's.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from addon.core.errors import VolrayError
from addon.core.volumes.readers import read_volume


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="read_child")
    parser.add_argument("path")
    parser.add_argument("out")
    parser.add_argument("--grid", default=None)
    args = parser.parse_args(argv)
    try:
        volume = read_volume(args.path, **({"grid": args.grid} if args.grid else {}))
        if volume.layout != "dense":
            volume = volume.to_dense()
        meta = {"spacing": list(volume.spacing), "origin": list(volume.origin), "name": volume.name,
                "value_range": list(volume.value_range), "info": volume.info}
        np.savez(args.out, data=volume.data, meta=np.array(json.dumps(meta, default=str)))
    except VolrayError as exc:
        print(str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
