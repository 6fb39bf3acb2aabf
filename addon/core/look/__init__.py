"""The look: what a voxel's value becomes on screen.

``transfer``     :class:`TransferFunction` (a colour and opacity ramp), its presets and its step table
``first_look``   the automatic first ramp for a volume: a preset from its values, its onset from its histogram
``material``     the material model: Cycles' volume shaders as coefficients per unit length (:class:`VolumeMaterial`)
``expressions``  the per-sample expressions between a grid and a material's input: evaluated, bounded, compiled
``blackbody``    the colour of a blackbody, as Cycles computes it
"""

from . import expressions
from .first_look import preset_for
from .material import VolumeMaterial
from .transfer import PRESETS, TransferFunction, preset, resolve

__all__ = ["PRESETS", "TransferFunction", "VolumeMaterial", "expressions", "material", "preset", "preset_for",
           "resolve"]
