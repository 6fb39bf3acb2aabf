"""Which grid of a ``.vdb`` file to read, and which grids cannot be read as a density.

Pure Python over :func:`~..vdb_io.list_vdb_grids` entries (no OpenVDB call), so the
rules are easy to read and test: ``density`` first, then the first fog volume,
then any other scalar grid; duplicate names are told apart by file position.
"""

from __future__ import annotations

import numpy as np

from ...errors import ReaderError

#: numpy dtype of each scalar grid value type that can be densified.
SCALAR_TYPES = {
    "float": np.float32,
    "double": np.float64,
    "int32": np.int32,
    "int64": np.int64,
    "bool": np.bool_,
}


def choose_grid(path: str, entries: list[dict], grid, index) -> tuple[dict, list[str]]:
    """The entry asked for (by index, then name) or the default one, with a note on ambiguity.

    Parameters
    ----------
    path : str
        The file, for messages.
    entries : list of dict
        :func:`~..vdb_io.list_vdb_grids` output.
    grid : str or None
        Grid name asked for.
    index : int or None
        Position in the file asked for; wins over ``grid`` (which must then match).

    Returns
    -------
    tuple
        The chosen entry and a list of notes (empty, or one about duplicate names).
    """
    names = ", ".join(f"{e['index']}: '{e['name']}' ({e['class']}, {e['type']})" for e in entries)
    if index is not None:
        try:
            index = int(index)
        except (TypeError, ValueError):
            raise ReaderError(f"grid index must be an integer; got {index!r}") from None
        if not 0 <= index < len(entries):
            raise ReaderError(f"{path} has {len(entries)} grid(s); no index {index} ({names})")
        if grid is not None and entries[index]["name"] != grid:
            raise ReaderError(f"grid {index} of {path} is not named '{grid}' ({names})")
        return entries[index], []
    if grid is not None:
        pool = [e for e in entries if e["name"] == grid]
        if not pool:
            raise ReaderError(f"{path} has no grid named '{grid}'; it holds {names}")
    else:
        scalar = [e for e in entries if e["type"] in SCALAR_TYPES]
        # density by name, the first fog volume, any other scalar grid; else the first grid,
        # and _refuse explains why a level set, vector or point grid cannot be read as it is.
        choices = (
            [e for e in entries if e["name"] == "density"],
            [e for e in scalar if e["class"] == "fog volume"],
            [e for e in scalar if e["class"] != "level set"],
            scalar,
        )
        pool = next((c for c in choices if c), entries)
    chosen = pool[0]
    same = sum(e["name"] == chosen["name"] for e in entries)
    if same > 1:
        return chosen, [f"{same} grids named '{chosen['name']}': took index {chosen['index']}; pass index"]
    return chosen, []


def refuse_grid(path: str, entry: dict, entries: list[dict], levelset: str) -> None:
    """Refuse point, vector and other non-scalar grids, and level sets unless converting.

    Raises
    ------
    ReaderError
        With what the grid is and what to do instead.
    """
    label = f"grid '{entry['name']}' (index {entry['index']}) of {path}"
    others = ", ".join(f"'{e['name']}'" for e in entries if e["type"] in SCALAR_TYPES and e is not entry) or "none"
    if entry["type"].startswith("ptdata"):
        raise ReaderError(
            f"{label} is a point data grid (points in {entry['active_voxels']} voxels), not a volume; "
            f"convert the points to a density volume first (other scalar grids: {others})"
        )
    if entry["type"].startswith("vec3"):
        raise ReaderError(f"{label} is a vector grid ({entry['type']}); Volray reads scalar grids (others: {others})")
    if entry["type"] not in SCALAR_TYPES:
        raise ReaderError(f"{label} has value type '{entry['type']}'; Volray reads float, double, int and bool grids")
    if entry["class"] == "level set" and levelset == "refuse":
        raise ReaderError(
            f"{label} is a level set (a signed distance, not a density); pass levelset='inside' to fill its inside"
        )
