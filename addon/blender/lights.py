"""Blender's lights and world, read into the core's plain descriptions (``core/render/lighting.py``).

Main thread only (it reads bpy); the result is plain data the viewport's worker may use.  Cycles'
units: a light's strength is its colour times its energy (times ``2 ** exposure`` where Blender has a
light exposure), the world's radiance its Background node's Color times Strength.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.render import Light, Lighting, World

KINDS = {"SUN": "SUN", "POINT": "POINT", "SPOT": "SPOT", "AREA": "AREA"}


def _light(obj, matrix) -> tuple[Light | None, str | None]:
    data = obj.data
    kind = KINDS.get(data.type)
    if kind is None:
        return None, f"light '{obj.name}': type {data.type} is not rendered"
    m = np.array([list(row) for row in matrix], dtype=np.float64)
    energy = float(data.energy) * (2.0 ** float(getattr(data, "exposure", 0.0)))
    strength = tuple(float(c) * energy for c in data.color)
    direction = -m[:3, 2]
    note = None
    if getattr(data, "normalize", True) is False:
        note = f"light '{obj.name}': Normalize off is drawn as on (its strength is not divided by its size)"
    kwargs = {}
    if kind == "SPOT":
        kwargs = {"spot_size": float(data.spot_size), "spot_blend": float(data.spot_blend)}
    if kind == "AREA":
        kwargs = {"size": (float(data.size), float(getattr(data, "size_y", data.size)))}
    shadow = bool(getattr(data, "use_shadow", True))
    try:
        light = Light(kind, strength, position=tuple(m[:3, 3]), direction=tuple(direction), shadow=shadow,
                      name=obj.name, **kwargs)
    except Exception as exc:  # noqa: BLE001 - a degenerate light is left out, with the reason
        return None, f"light '{obj.name}': {exc}"
    return light, note


def world_of(scene) -> tuple[World, list[str]]:
    """The world's radiance (its Background node's, else ``World.color``) and whether it is seen behind."""
    notes = []
    back = not scene.render.film_transparent
    world = scene.world
    if world is None:
        return World((0.0, 0.0, 0.0), ambient=False, background=back, source="no world"), notes
    radiance, source = tuple(float(c) for c in world.color[:3]), "World.color"
    tree = getattr(world, "node_tree", None)
    if getattr(world, "use_nodes", False) and tree is not None:
        outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputWorld"]
        output = next((n for n in outputs if getattr(n, "is_active_output", False)), outputs[0] if outputs else None)
        surface = output.inputs.get("Surface") if output is not None else None
        if surface is not None and surface.is_linked:
            node = surface.links[0].from_node
            if node.bl_idname == "ShaderNodeBackground":
                colour, strength = node.inputs.get("Color"), node.inputs.get("Strength")
                if colour.is_linked or strength.is_linked:
                    notes.append(f"world: {node.name}'s Color or Strength is linked (a texture?): its own values "
                                 "were used, a uniform world")
                radiance = tuple(float(c) * float(strength.default_value) for c in list(colour.default_value)[:3])
                source = f"World node tree ({node.name})"
            else:
                notes.append(f"world: {node.name} ({node.bl_idname}) in its Surface is not a Background: "
                             "World.color was used")
        elif surface is not None:
            radiance, source = (0.0, 0.0, 0.0), "World node tree (nothing in its Surface)"
    return World(radiance, ambient=True, background=back, source=source), notes


def scene_lighting(depsgraph) -> tuple[Lighting, list[str]]:
    """Every visible light of the frame and the world; the notes say what was left out or approximated."""
    lights, notes = [], []
    for instance in depsgraph.object_instances:
        obj = instance.object
        if obj.type != "LIGHT":
            continue
        light, note = _light(obj, instance.matrix_world)
        if light is not None:
            lights.append(light)
        if note:
            notes.append(note)
        if obj.data.type == "SUN" and float(getattr(obj.data, "angle", 0.0)) > math.radians(1.0):
            notes.append(f"light '{obj.name}': a sun's angle softens its shadows in Cycles; Volray's are hard")
    world, world_notes = world_of(depsgraph.scene)
    return Lighting(tuple(lights), world), notes + world_notes
