"""Volray: a Blender extension that ray-casts volumes with OpenCL.

This file is the extension's entry point.  It only re-exports ``register`` and
``unregister``; importing it loads no heavy module, so the extension enables
even where OpenCL is missing.
"""

from .addon import register, unregister

__all__ = ["register", "unregister"]
