"""Which shading model renders a volume object, and why: the object's material, or a transfer function.

*Automatic* picks the material model when the object has a material whose Volume output reaches a
volume shader the core reads (:func:`~.material_nodes.reaches_shader`), else the transfer function
(a CT that Volray imported has no material).  The Object Data panel shows the choice and its reason;
the results and the status line say which model rendered each volume.
"""

from __future__ import annotations

from .material_nodes import reaches_shader


def object_material(obj):
    """The material a volume object renders with: its first filled slot (a volume has one shader)."""
    for slot in getattr(obj, "material_slots", ()):
        if slot.material is not None:
            return slot.material
    data = getattr(obj, "data", None)
    for material in getattr(data, "materials", ()) or ():
        if material is not None:
            return material
    return None


def shading_model(obj) -> tuple[str, str]:
    """``("MATERIAL" | "TRANSFER", reason)`` for a volume object."""
    original = getattr(obj, "original", obj)
    chosen = getattr(getattr(original, "volray", None), "shading", "AUTO")
    material = object_material(original)
    reaches, why = reaches_shader(material) if material is not None else (False, "no material")
    if chosen == "MATERIAL":
        if material is None:
            return "TRANSFER", "Material chosen, but the object has no material: the transfer function is used"
        return "MATERIAL", f"chosen in the panel ({why})"
    if chosen == "TRANSFER":
        return "TRANSFER", "chosen in the panel"
    if reaches:
        return "MATERIAL", f"automatic: {why}"
    return "TRANSFER", f"automatic: {why}"


_GRIDS: dict = {}


def file_grids(path: str) -> dict[str, str]:
    """Grid name to value type of a ``.vdb`` file, from its metadata, kept per (path, modification time)
    so a panel's redraw does not open the file again."""
    import os

    from ..core.volumes import list_vdb_grids

    try:
        stamp = os.stat(path).st_mtime_ns
    except OSError:
        return {}
    key = (path, stamp)
    found = _GRIDS.get(key)
    if found is None:
        if len(_GRIDS) > 64:
            _GRIDS.clear()
        found = _GRIDS[key] = {e["name"]: e["type"] for e in list_vdb_grids(path)}
    return found
