"""The look: what a voxel's value becomes on screen.

``transfer``    :class:`TransferFunction` (a colour and opacity ramp), its presets and its step table
``first_look``  the automatic first ramp for a volume: a preset from its values, its onset from its histogram
"""

from .first_look import preset_for
from .transfer import PRESETS, TransferFunction, preset, resolve

__all__ = ["PRESETS", "TransferFunction", "preset", "preset_for", "resolve"]
