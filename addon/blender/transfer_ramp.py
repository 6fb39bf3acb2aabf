"""The panel's transfer-function editor: a Blender colour ramp turned into a core ``TransferFunction``.

The ramp lives in a texture datablock ("Volray Transfer", kept with a fake
user), because a ``ColorRamp`` can only be owned by a datablock and a texture
is the lightest one that has one; the scene points at it, so the ramp is
saved with the .blend file.  Blender's own ``template_color_ramp`` edits it.

Ramp positions 0..1 span the volume's value range (``space="normalized"``),
or, with *Data Window*, the data values Window Min..Max (``space="data"``,
Hounsfield units for CT), so one ramp fits every CT scan.  Colours are taken
as linear RGB (Blender stores ramp colours scene-linear) and alpha is the
opacity per voxel step, as in every preset.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..core.errors import TransferFunctionError
from ..core.look import TransferFunction

#: Name of the texture datablock that owns the ramp.
RAMP_NAME = "Volray Transfer"

#: Blender's ColorRamp holds at most 32 stops.
MAX_STOPS = 32

#: Samples taken of a ramp whose interpolation is not piecewise linear (ease, constant, splines,
#: HSV blending): 1/256 of the axis is finer than the eye can tell in a transfer function.
RAMP_SAMPLES = 257


def ramp_texture(props, create: bool = False, name: str | None = None):
    """The texture owning the ramp, or None; ``create`` makes (or re-adopts) "Volray Transfer"
    (or ``name``: a volume object's own ramp is "Volray Transfer <object>")."""
    tex = props.ramp
    if tex is None and create:
        name = name or RAMP_NAME
        tex = bpy.data.textures.get(name) or bpy.data.textures.new(name, type="BLEND")
        props.ramp = tex
    if tex is not None and create:
        tex.use_color_ramp = True  # allocates the ramp
        tex.use_fake_user = True  # no material uses it: keep it in the saved file anyway
    return tex


def ramp_stops(ramp) -> list[tuple[float, float, float, float, float]]:
    """``(position, r, g, b, a)`` rows that reproduce ``ramp``: its stops when linear, else samples.

    A linear RGB ramp is exactly piecewise linear between its stops, which is
    what a core transfer function is, so the stops are taken as they are; any
    other interpolation or colour mode is sampled with ``ColorRamp.evaluate``.
    """
    if ramp.interpolation == "LINEAR" and ramp.color_mode == "RGB":
        rows = [(e.position, *e.color) for e in ramp.elements]
    else:
        rows = [(x, *ramp.evaluate(x)) for x in np.linspace(0.0, 1.0, RAMP_SAMPLES)]
    # Ramp colours may be typed above 1 in Blender; the core wants 0..1.
    return [(float(p), *(min(1.0, max(0.0, float(c))) for c in rgba)) for p, *rgba in rows]


def ramp_transfer(props) -> TransferFunction:
    """The core transfer function of the scene's colour ramp.

    Raises
    ------
    TransferFunctionError
        When there is no ramp yet, or the data window is empty.
    """
    tex = ramp_texture(props)
    ramp = getattr(tex, "color_ramp", None) if tex is not None else None
    if ramp is None:
        raise TransferFunctionError("no colour ramp yet: click 'Ramp from Preset' in the Transfer Function panel")
    stops = ramp_stops(ramp)
    if props.ramp_space == "DATA":
        lo, hi = props.ramp_window_min, props.ramp_window_max
        if not hi > lo:
            raise TransferFunctionError(f"the data window is empty ({lo:g} .. {hi:g}): Window Max must exceed "
                                        "Window Min")
        points = tuple((lo + p * (hi - lo), r, g, b, a) for p, r, g, b, a in stops)
        return TransferFunction(points=points, space="data", name="colour-ramp",
                                meta={"window": [lo, hi], "texture": tex.name})
    return TransferFunction(points=tuple(stops), space="normalized", name="colour-ramp",
                            meta={"texture": tex.name})


def fill_ramp(ramp, tf: TransferFunction) -> tuple[str, tuple[float, float] | None]:
    """Set ``ramp``'s stops to ``tf``'s points; returns the ramp span and, for data space, the window.

    A data-space function gets the window from its first to its last point,
    so its points land on 0..1 and converting back gives the same function.
    """
    pts = np.asarray(tf.points, dtype=np.float64)
    if len(pts) > MAX_STOPS:
        raise TransferFunctionError(f"transfer function '{tf.name}' has {len(pts)} points; a colour ramp holds "
                                    f"at most {MAX_STOPS}")
    window = None
    positions = pts[:, 0]
    if tf.space == "data":
        lo, hi = float(positions[0]), float(positions[-1])
        if hi <= lo:
            hi = lo + 1.0
        window = (lo, hi)
        positions = (positions - lo) / (hi - lo)
    positions = np.clip(positions, 0.0, 1.0)
    ramp.interpolation = "LINEAR"
    ramp.color_mode = "RGB"
    elements = ramp.elements
    while len(elements) > 1:  # a ramp always keeps one stop
        elements.remove(elements[len(elements) - 1])
    elements[0].position = float(positions[0])
    elements[0].color = tuple(float(c) for c in pts[0, 1:])
    for pos, row in zip(positions[1:], pts[1:], strict=True):
        stop = elements.new(float(pos))
        stop.color = tuple(float(c) for c in row[1:])
    return ("DATA" if window else "NORMALIZED"), window


def transfer_for(props) -> str | TransferFunction:
    """What ``benchmark(transfer=...)`` gets: a preset name, ``"auto"``, or the ramp's function."""
    if props.transfer == "RAMP":
        return ramp_transfer(props)
    return props.transfer


def object_transfer(obj, scene_props) -> str | TransferFunction:
    """A volume object's own transfer function, or the scene's when it has none ("Scene Default")."""
    own = getattr(obj, "volray", None)
    if own is None or own.transfer == "SCENE":
        return transfer_for(scene_props)
    return transfer_for(own)


def resolve_transfer(spec: str | TransferFunction, volume) -> TransferFunction:
    """The core function of ``spec`` for ``volume``: ``"auto"`` measures it (``preset_for``)."""
    from ..core.look import preset_for, resolve

    if isinstance(spec, TransferFunction):
        return spec
    return preset_for(volume) if spec == "auto" else resolve(spec)
