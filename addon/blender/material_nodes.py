"""A material's node tree, read into the core's material model (``core/look/material.py``).

Starts at the active Material Output's *Volume* socket and follows links back: Principled Volume,
Volume Scatter, Volume Absorption, Emission, Add Shader and Mix Shader become the core's closures;
the nodes artists put between a grid and an input (Attribute, Math, Map Range, ColorRamp, Value, RGB,
Blackbody, Reroute) become its expressions.  Everything else is named in the notes with what was used
instead (the socket's own value, or nothing), so the render's report and status line can say it.

The walk only reads node attributes (``bl_idname``, ``inputs``, ``links``, ``default_value``...), so it
runs on the main thread before a render and its result, a :class:`~..core.look.material.VolumeMaterial`,
is plain data the viewport's worker may use.  bpy is not imported here.
"""

from __future__ import annotations

from ..core.look import expressions as ex
from ..core.look import material as mat

#: Node types the walk understands (shaders, then the expressions between a grid and an input).
SHADERS = ("ShaderNodeVolumePrincipled", "ShaderNodeVolumeScatter", "ShaderNodeVolumeAbsorption",
           "ShaderNodeEmission", "ShaderNodeAddShader", "ShaderNodeMixShader")
VALUES = ("ShaderNodeAttribute", "ShaderNodeMath", "ShaderNodeMapRange", "ShaderNodeValToRGB", "ShaderNodeValue",
          "ShaderNodeRGB", "ShaderNodeBlackbody", "NodeReroute")
#: Principled Volume's attribute names: string sockets in Blender 4.x and 5.x.
ATTRIBUTES = ("Color Attribute", "Density Attribute", "Temperature Attribute")
#: Math node operations the core computes (Blender's own names).
MATH = ex.UNARY | ex.BINARY | {"MULTIPLY_ADD", "COMPARE", "SMOOTH_MIN", "SMOOTH_MAX", "WRAP"}


def volume_output(material):
    """The Material Output node whose Volume the renderer uses (the active one for all renderers or
    Cycles), or ``None``."""
    tree = getattr(material, "node_tree", None)
    if tree is None or not getattr(material, "use_nodes", True):
        return None
    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    for node in outputs:
        if getattr(node, "is_active_output", False) and getattr(node, "target", "ALL") in ("ALL", "CYCLES"):
            return node
    return outputs[0] if outputs else None


def _linked(socket):
    """The (node, output socket) feeding ``socket``, past reroutes; ``None`` when unlinked."""
    if socket is None or not getattr(socket, "is_linked", False) or not socket.links:
        return None
    link = socket.links[0]
    if not getattr(link, "is_valid", True) or getattr(link, "is_muted", False):
        return None
    node, out = link.from_node, link.from_socket
    while node.bl_idname == "NodeReroute":
        inner = node.inputs[0] if len(node.inputs) else None
        if inner is None or not inner.is_linked:
            return None
        link = inner.links[0]
        node, out = link.from_node, link.from_socket
    return node, out


def reaches_shader(material) -> tuple[bool, str]:
    """Whether the material's Volume output reaches a shader the model reads, and why (the panel's reason)."""
    out = volume_output(material)
    if out is None:
        return False, f"material '{material.name}' has no Material Output"
    found = _linked(out.inputs.get("Volume"))
    if found is None:
        return False, f"material '{material.name}' has nothing in its Volume output"
    node = found[0]
    if node.bl_idname in SHADERS:
        return True, f"material '{material.name}': {node.name} in its Volume output"
    return False, f"material '{material.name}': {node.name} ({node.bl_idname}) in its Volume output is not a volume shader"


class Translation:
    """One walk of a material: the closures, with every note it took."""

    def __init__(self, material, grid_names: set[str] | None) -> None:
        self.material = material
        self.grid_names = grid_names
        self.notes: list[str] = []
        self._memo: dict = {}

    def note(self, text: str) -> None:
        if text not in self.notes:
            self.notes.append(text)

    # ---------------------------------------------------------- values
    def value(self, socket, width: int):
        """The expression of an input socket: what is linked to it, else its own value."""
        found = _linked(socket)
        if found is None:
            return self._default(socket, width)
        node, out = found
        key = (node.name, out.identifier if hasattr(out, "identifier") else out.name, width)
        if key not in self._memo:
            self._memo[key] = self._node_value(node, out, socket, width)
        return self._memo[key]

    def _default(self, socket, width: int):
        value = getattr(socket, "default_value", 0.0) if socket is not None else 0.0
        try:
            values = [float(v) for v in value]
        except TypeError:
            values = [float(value)]
        if width == 1:
            return ex.const(values[0]) if len(values) == 1 else ex.luminance(ex.const(*values[:3]))
        return ex.const(*values[:3]) if len(values) >= 3 else ex.as_color(ex.const(values[0]))

    def _shape(self, node, width: int):
        return node if node.width == width else (ex.luminance(node) if width == 1 else ex.as_color(node))

    def _node_value(self, node, out, socket, width: int):
        kind = node.bl_idname
        if getattr(node, "mute", False):
            self.note(f"{node.name}: muted, so its input's default was used")
            return self._default(socket, width)
        if kind == "ShaderNodeValue":
            return ex.const(float(out.default_value)) if width == 1 else ex.as_color(ex.const(float(out.default_value)))
        if kind == "ShaderNodeRGB":
            return self._shape(ex.const(*list(out.default_value)[:3]), width)
        if kind == "ShaderNodeAttribute":
            return self._attribute(node, out, width)
        if kind == "ShaderNodeMath":
            return self._shape(self._math(node), width)
        if kind == "ShaderNodeMapRange":
            return self._shape(self._map_range(node), width)
        if kind == "ShaderNodeValToRGB":
            return self._shape(self._ramp(node, out), width)
        if kind == "ShaderNodeBlackbody":
            t = self.value(node.inputs.get("Temperature"), 1)
            return self._shape(ex.op("MAX0", ex.Op("BLACKBODY", (t,), 3)), width)  # the node clamps at 0
        self.note(f"{node.name} ({kind}) is not translated: used the socket's own value "
                  f"{_text(getattr(socket, 'default_value', 0.0))} instead")
        return self._default(socket, width)

    def _attribute(self, node, out, width: int):
        name = getattr(node, "attribute_name", "")
        if getattr(node, "attribute_type", "GEOMETRY") != "GEOMETRY":
            self.note(f"{node.name}: a {node.attribute_type.lower()} attribute is not a grid: read as 0")
            return ex.const(0.0) if width == 1 else ex.BLACK
        if self.grid_names is not None and name not in self.grid_names:
            self.note(f"{node.name}: the volume has no grid '{name}' (it has {', '.join(sorted(self.grid_names))}): "
                      "read as 0, as Cycles does")
            return ex.const(0.0) if width == 1 else ex.BLACK
        socket = out.name
        if socket == "Alpha":
            return self._shape(ex.ONE if self.grid_names is None or name in self.grid_names else ex.ZERO, width)
        if socket in ("Color", "Vector"):
            return self._shape(ex.Grid(name, 3), width)
        return self._shape(ex.Grid(name, 1), width)

    def _math(self, node):
        operation = getattr(node, "operation", "ADD")
        ins = [s for s in node.inputs if getattr(s, "enabled", True)]
        if operation not in MATH:
            self.note(f"{node.name}: Math {operation} is not translated: used its first input")
            return self.value(ins[0], 1) if ins else ex.ZERO
        arity = 1 if operation in ex.UNARY else 2 if operation in ex.BINARY else 3
        args = [self.value(node.inputs[i], 1) for i in range(arity)]
        return ex.op(operation, *args, clamp=bool(getattr(node, "use_clamp", False)))

    def _map_range(self, node):
        if getattr(node, "data_type", "FLOAT") != "FLOAT":
            self.note(f"{node.name}: Map Range on vectors is not translated: used its value as a float")
        names = ("Value", "From Min", "From Max", "To Min", "To Max", "Steps")
        sockets = {}
        for s in node.inputs:   # the float variant's sockets come first under each name
            if s.name in names and s.name not in sockets and getattr(s, "type", "VALUE") == "VALUE":
                sockets[s.name] = s
        args = [self.value(sockets.get(n), 1) for n in names]
        mode = getattr(node, "interpolation_type", "LINEAR")
        return ex.map_range(*args[:5], mode=mode, steps=args[5], clamp=bool(getattr(node, "clamp", True)))

    def _ramp(self, node, out):
        ramp = node.color_ramp
        interpolation = getattr(ramp, "interpolation", "LINEAR")
        if interpolation not in ("LINEAR", "CONSTANT", "EASE"):
            self.note(f"{node.name}: ColorRamp interpolation {interpolation} is drawn as Linear")
            interpolation = "LINEAR"
        if getattr(ramp, "color_mode", "RGB") != "RGB":
            self.note(f"{node.name}: ColorRamp colour mode {ramp.color_mode} is blended in RGB")
        stops = tuple(sorted(((float(e.position), tuple(float(c) for c in e.color)) for e in ramp.elements),
                             key=lambda s: s[0]))
        fac = self.value(node.inputs.get("Fac"), 1)
        return ex.Ramp(fac, stops, interpolation, "alpha" if out.name == "Alpha" else "color")

    # ---------------------------------------------------------- shaders
    def shader(self, socket, weight=None):
        """The closure of a shader socket (``None`` when nothing is linked)."""
        found = _linked(socket)
        if found is None:
            return None
        node, _ = found
        kind = node.bl_idname
        if getattr(node, "mute", False):
            self.note(f"{node.name}: a muted shader adds nothing")
            return None
        if kind == "ShaderNodeAddShader":
            a, b = (self.shader(s, weight) for s in list(node.inputs)[:2])
            return mat.add_shader(a or mat.Closure(), b or mat.Closure())
        if kind == "ShaderNodeMixShader":
            ins = list(node.inputs)
            fac = self.value(ins[0], 1)
            a, b = self.shader(ins[1]), self.shader(ins[2])
            return mat.mix_shader(fac, a or mat.Closure(), b or mat.Closure())
        if kind == "ShaderNodeVolumePrincipled":
            return self._principled(node)
        if kind == "ShaderNodeVolumeScatter":
            phase = getattr(node, "phase", "HENYEY_GREENSTEIN")
            if phase != "HENYEY_GREENSTEIN":
                self.note(f"{node.name}: phase {phase} is drawn as Henyey-Greenstein with its Anisotropy")
            return mat.volume_scatter(self.value(node.inputs.get("Color"), 3), self.value(node.inputs.get("Density"), 1),
                                      self.value(node.inputs.get("Anisotropy"), 1))
        if kind == "ShaderNodeVolumeAbsorption":
            return mat.volume_absorption(self.value(node.inputs.get("Color"), 3),
                                         self.value(node.inputs.get("Density"), 1))
        if kind == "ShaderNodeEmission":
            return mat.emission(self.value(node.inputs.get("Color"), 3), self.value(node.inputs.get("Strength"), 1))
        self.note(f"{node.name} ({kind}) is not a volume shader Volray reads: it adds nothing")
        return None

    def _principled(self, node):
        inputs = {}
        for name in mat.PRINCIPLED_DEFAULTS:
            socket = node.inputs.get(name)
            if socket is not None:
                inputs[name] = self.value(socket, 3 if isinstance(mat.PRINCIPLED_DEFAULTS[name], tuple) else 1)
        for name in ATTRIBUTES:
            socket = node.inputs.get(name)
            text = getattr(socket, "default_value", None) if socket is not None else getattr(
                node, name.lower().replace(" ", "_"), None)
            if socket is not None and getattr(socket, "is_linked", False):
                self.note(f"{node.name}: a link into {name} is not followed: used '{text}'")
            inputs[name] = str(text or "")
        for name in ATTRIBUTES:
            grid = inputs[name]
            if grid and self.grid_names is not None and grid not in self.grid_names:
                self.note(f"{node.name}: {name} '{grid}' is not a grid of this volume: no factor, as in Cycles")
        return mat.principled_volume(inputs, grid_names=self.grid_names)


def _text(value) -> str:
    try:
        return "(" + ", ".join(f"{float(v):g}" for v in value) + ")"
    except TypeError:
        return f"{float(value):g}"


def translate(material, grid_names: set[str] | None = None, space: str = "OBJECT") -> mat.VolumeMaterial:
    """The :class:`~..core.look.material.VolumeMaterial` of a Blender material's Volume output.

    ``grid_names`` are the volume's grids (``None``: unknown, every name exists).  A material that gives
    nothing (no output, nothing linked) is black and empty, with a note saying why.
    """
    t = Translation(material, grid_names)
    out = volume_output(material)
    closure = t.shader(out.inputs.get("Volume")) if out is not None else None
    if closure is None:
        t.note(f"material '{material.name}' has no volume shader in its Volume output: nothing is drawn")
        closure = mat.Closure()
    return mat.finish(closure, material.name, t.notes, space)
