"""Volray's Python package: a bpy-free ``core`` and a thin Blender layer.

``core`` imports with plain Python (no ``bpy``); ``blender`` holds properties,
operators and panels.  ``register`` imports the Blender layer only when
Blender calls it, so ``import addon.core`` works in any interpreter.
"""


def register() -> None:
    """Register the Blender layer's classes (called by Blender on enable)."""
    from . import blender

    blender.register()


def unregister() -> None:
    """Unregister everything :func:`register` added (called on disable)."""
    from . import blender

    blender.unregister()
