"""The Blender layer: properties, operators, panels, preferences and the import menu.

``register`` adds classes in dependency order and ``unregister`` removes them
in reverse, so disabling and enabling again leaves no stale classes.
"""

from __future__ import annotations

import bpy

from . import device_menu, engine, panels, preferences, properties
from .ops import CLASSES as OPERATOR_CLASSES
from .ops.import_volume import VOLRAY_FH_import_volume, menu_import

CLASSES = (*preferences.CLASSES, *properties.CLASSES, *OPERATOR_CLASSES, VOLRAY_FH_import_volume,
           *device_menu.CLASSES, *panels.CLASSES, engine.VolrayRenderEngine)

#: The handle of ``blender --command volray`` (Blender 4.2+), to unregister it.
_cli = None


def cli_command(argv: list[str]) -> int:
    """``blender --command volray render|benchmark|evic ...`` (see ``addon/core/cli.py``)."""
    from ..core.cli import main

    return main(list(argv), prog="blender --command volray")


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    properties.register_properties()
    engine.register_engine()
    bpy.types.TOPBAR_MT_file_import.append(menu_import)
    global _cli
    if hasattr(bpy.utils, "register_cli_command"):
        _cli = bpy.utils.register_cli_command("volray", cli_command)


def unregister() -> None:
    from ..core.render import release_all
    from .volume_objects import forget_voxels

    global _cli
    if _cli is not None:
        bpy.utils.unregister_cli_command(_cli)
        _cli = None
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    engine.unregister_engine()
    properties.unregister_properties()
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
    forget_voxels()
    release_all()
