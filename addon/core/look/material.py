"""The material model of a volume: Cycles' volume shaders as coefficients per unit length.

A :class:`VolumeMaterial` is what a material's Volume output computes at a sample, as three colour
expressions over the volume's grids (:mod:`.expressions`): the scattering coefficient ``sigma_s``,
the absorption coefficient ``sigma_a`` (extinction ``sigma_t = sigma_s + sigma_a``) and the emitted
radiance per unit length, with one Henyey-Greenstein anisotropy.  The shader nodes build it exactly
as Cycles' SVM does (``intern/cycles/kernel/svm/closure.h``):

* **Principled Volume**: ``rho = w max(Density, 0) max(grid(density attribute), 0)`` (the grid factor
  only where the grid exists), ``c = Color * grid(color attribute)``, ``sigma_s = c rho``,
  ``sigma_a = max(1 - c, 0) max(1 - sqrt(max(Absorption Color, 0)), 0) rho``; emission
  ``Emission Strength * Emission Color * w``, not multiplied by density; blackbody, when its intensity
  is above 0, ``Tint * (sigma_SB 1e-6 / pi) mix(1, T^4, B) * blackbody(T)`` with
  ``T = max(Temperature * max(grid(temperature attribute), 0), 0)``; Cycles reads that grid one voxel at
  a time (a stochastic lookup), so the radiance is blended from its voxels' (:mod:`.per_voxel`);
* **Volume Scatter**: ``sigma_s = Color * max(Density, 0) w``; **Volume Absorption**:
  ``sigma_a = (1 - Color) max(Density, 0) w``; **Emission**: ``Color * Strength * w``;
* **Add Shader** sums, **Mix Shader** weighs its two sides by ``1 - Fac`` and ``Fac``.

``w`` is the mix weight; the object's space factor (Space Object: per object unit; World: per world
unit) is applied by the renderer, which knows the object's scale.  Where several scattering shaders
with different anisotropies meet, Cycles keeps one lobe each; Volray keeps one, the scattering-weighted
mean where the weights are constants, and says so in :attr:`VolumeMaterial.notes`.

bpy never reaches this module: the Blender layer reads the node tree and calls these builders.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .blackbody import INTENSITY_SCALE
from .expressions import (
    BLACK,
    ONE,
    PER_VOXEL,
    ZERO,
    Const,
    Grid,
    Op,
    as_color,
    const,
    fold,
    grids_of,
    is_zero,
    luminance,
    op,
)

#: Cycles' Principled Volume defaults (``intern/cycles/scene/shader_nodes.cpp``).
PRINCIPLED_DEFAULTS = {
    "Color": (0.5, 0.5, 0.5), "Density": 1.0, "Anisotropy": 0.0, "Absorption Color": (0.0, 0.0, 0.0),
    "Emission Strength": 0.0, "Emission Color": (1.0, 1.0, 1.0), "Blackbody Intensity": 0.0,
    "Blackbody Tint": (1.0, 1.0, 1.0), "Temperature": 1000.0,
}
#: Cycles clamps |g| to 1 - 1e-3 (``intern/cycles/kernel/closure/volume_util.h``).
G_LIMIT = 1.0 - 1e-3


@dataclass(frozen=True)
class Closure:
    """The coefficients of one shader node, or of a sum of them, before folding.

    ``lobes`` are ``(anisotropy, weight)`` of each scattering part, the weight a float expression
    (its share of the scattering) so that mixing keeps track of which lobe scatters how much.
    """

    scatter: object = BLACK
    absorb: object = BLACK
    emission: object = BLACK
    lobes: tuple = ()

    def scaled(self, factor) -> Closure:
        """Every coefficient times ``factor`` (a float expression)."""
        return Closure(_mul(self.scatter, factor), _mul(self.absorb, factor), _mul(self.emission, factor),
                       tuple((g, _mul(w, factor)) for g, w in self.lobes))


def _mul(a, b):
    return op("MULTIPLY", a, b)


def _add(a, b):
    return op("ADD", a, b)


def _max0(a):
    return op("MAX0", a)


def _weight(mix_weight):
    return mix_weight if mix_weight is not None else ONE


def principled_volume(inputs: dict, mix_weight=None, grid_names: set[str] | None = None) -> Closure:
    """Principled Volume from its inputs: sockets by their Blender names to expressions (unlinked ones
    constants), plus ``"Density Attribute"``, ``"Color Attribute"``, ``"Temperature Attribute"`` as
    names.  ``grid_names`` are the grids the volume has: an attribute it lacks contributes no factor,
    as in Cycles (``None``: every named grid exists)."""
    def get(name):
        v = inputs.get(name)
        if v is None:
            d = PRINCIPLED_DEFAULTS[name]
            return const(*d) if isinstance(d, tuple) else const(d)
        return v

    def has(attr):
        name = inputs.get(attr) or ""
        return name and (grid_names is None or name in grid_names)

    w = _weight(mix_weight)
    rho = _mul(w, _max0(luminance(get("Density"))))
    if has("Density Attribute"):
        rho = _max0(_mul(rho, _max0(Grid(inputs["Density Attribute"]))))
    color = as_color(get("Color"))
    if has("Color Attribute"):
        color = _mul(color, Grid(inputs["Color Attribute"], 3))
    scatter = _mul(color, rho)
    absorption_colour = op("MAX0", op("SQRT", op("MAX0", as_color(get("Absorption Color")))))
    absorb = _mul(_mul(_max0(op("ONE_MINUS", color)), _max0(op("ONE_MINUS", absorption_colour))), rho)
    emission = _mul(_mul(luminance(get("Emission Strength")), as_color(get("Emission Color"))), w)
    # Cycles adds emission only where Emission Strength > 0 (a negative strength adds nothing)
    emission = _mul(emission, op("GREATER_THAN", luminance(get("Emission Strength")), ZERO))
    intensity_b = luminance(get("Blackbody Intensity"))
    temperature = luminance(get("Temperature"))
    if has("Temperature Attribute"):
        temperature = _mul(temperature, _max0(Grid(inputs["Temperature Attribute"])))
    temperature = _max0(temperature)
    t4 = _mul(_mul(temperature, temperature), _mul(temperature, temperature))
    strength = _mul(const(INTENSITY_SCALE), op("MIX", intensity_b, ONE, t4))
    radiance = _mul(_mul(Op("BLACKBODY", (temperature,), 3), strength), op("GREATER_THAN", strength, ZERO))
    if has("Temperature Attribute"):  # read by a stochastic lookup: its expectation is per voxel (per_voxel.py)
        radiance = Op(PER_VOXEL, (radiance,), 3)
    blackbody = _mul(_mul(as_color(get("Blackbody Tint")), radiance), w)
    blackbody = _mul(blackbody, op("GREATER_THAN", intensity_b, ZERO))
    g = _anisotropy(get("Anisotropy"))
    return Closure(scatter, absorb, _add(emission, blackbody), ((g, luminance(rho)),))


def volume_scatter(color, density, anisotropy, mix_weight=None) -> Closure:
    """Volume Scatter: ``sigma_s = Color * max(Density, 0) * w`` (its extinction is its scattering)."""
    rho = _mul(_weight(mix_weight), _max0(luminance(density)))
    return Closure(scatter=_mul(as_color(color), rho), lobes=((_anisotropy(anisotropy), rho),))


def volume_absorption(color, density, mix_weight=None) -> Closure:
    """Volume Absorption: ``sigma_a = (1 - Color) * max(Density, 0) * w``."""
    rho = _mul(_weight(mix_weight), _max0(luminance(density)))
    return Closure(absorb=_mul(op("ONE_MINUS", as_color(color)), rho))


def emission(color, strength, mix_weight=None) -> Closure:
    """Emission: radiance per unit length ``Color * Strength * w``."""
    return Closure(emission=_mul(_mul(as_color(color), luminance(strength)), _weight(mix_weight)))


def add_shader(a: Closure, b: Closure) -> Closure:
    """Add Shader: the coefficients summed."""
    return Closure(_add(a.scatter, b.scatter), _add(a.absorb, b.absorb), _add(a.emission, b.emission),
                   a.lobes + b.lobes)


def mix_shader(fac, a: Closure, b: Closure) -> Closure:
    """Mix Shader: ``(1 - Fac) a + Fac b`` (Fac clamped to 0..1, as Cycles does)."""
    f = op("CLAMP01", luminance(fac))
    return add_shader(a.scaled(op("ONE_MINUS", f)), b.scaled(f))


def _anisotropy(value) -> float | None:
    """A constant anisotropy, clamped as Cycles clamps it; ``None`` when it varies per sample."""
    folded = fold(luminance(value))
    if isinstance(folded, Const):
        g = folded.value[0]
        return max(-G_LIMIT, min(G_LIMIT, g))
    return None


@dataclass(frozen=True)
class VolumeMaterial:
    """What a material's Volume output computes, folded: three colour expressions and one anisotropy.

    Attributes
    ----------
    scatter, absorb, emission : expression
        ``sigma_s``, ``sigma_a`` per unit length and the emitted radiance per unit length (colours).
    anisotropy : float
        The Henyey-Greenstein ``g`` of the scattering (|g| <= 1 - 1e-3).
    name : str
        The material's name, for reports.
    notes : tuple of str
        What the translation folded, approximated or left out, one line each.
    space : str
        ``"OBJECT"`` (coefficients per object-space unit, Blender's default for volume objects) or
        ``"WORLD"``.
    """

    scatter: object
    absorb: object
    emission: object
    anisotropy: float = 0.0
    name: str = "material"
    notes: tuple = ()
    space: str = "OBJECT"
    extras: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def extinction(self):
        """``sigma_t = sigma_s + sigma_a`` (folded)."""
        return fold(op("ADD", self.scatter, self.absorb))

    @property
    def grids(self) -> set[str]:
        """Every grid the material reads."""
        return grids_of(self.scatter) | grids_of(self.absorb) | grids_of(self.emission)

    @property
    def scatters(self) -> bool:
        return not is_zero(self.scatter)

    @property
    def emits(self) -> bool:
        return not is_zero(self.emission)

    def key(self) -> tuple:
        """Identity for the kernel cache and the shadow volumes (what the coefficients are)."""
        return (self.scatter, self.absorb, self.emission, round(self.anisotropy, 6), self.space)

    def describe(self) -> dict:
        """JSON-ready summary for results: grids read, what is constant, the notes."""
        def kind(node):
            folded = fold(node)
            return ("zero" if is_zero(folded) else f"constant {list(folded.value)}" if isinstance(folded, Const)
                    else f"per sample, from {', '.join(sorted(grids_of(folded))) or 'no grid'}")
        return {"name": self.name, "model": "material", "grids": sorted(self.grids), "scatter": kind(self.scatter),
                "absorb": kind(self.absorb), "emission": kind(self.emission), "anisotropy": self.anisotropy,
                "space": self.space, "notes": list(self.notes)}


def finish(closure: Closure, name: str = "material", notes=(), space: str = "OBJECT") -> VolumeMaterial:
    """The folded :class:`VolumeMaterial` of a closure; one anisotropy for all its lobes."""
    notes = list(notes)
    scatter, absorb, emit = fold(closure.scatter), fold(closure.absorb), fold(closure.emission)
    lobes = [(g, fold(w)) for g, w in closure.lobes if not is_zero(fold(w))]
    gs = {g for g, _ in lobes}
    if not lobes:
        g = 0.0
    elif None in gs:
        g = next((x for x in gs if x is not None), 0.0)
        notes.append(f"Anisotropy varies per sample; Volray used a constant {g:g}")
    elif len(gs) == 1:
        g = gs.pop()
    else:
        weights = [(g, w.value[0]) for g, w in lobes if isinstance(w, Const)]
        if len(weights) == len(lobes) and sum(w for _, w in weights) > 0:
            g = sum(g * w for g, w in weights) / sum(w for _, w in weights)
        else:
            g = lobes[0][0]
        notes.append(f"{len(lobes)} scattering shaders with anisotropies {sorted(gs)}: Volray scatters with one "
                     f"lobe of g = {g:.3f} (Cycles keeps one each)")
    return VolumeMaterial(scatter, absorb, emit, float(g), name, tuple(notes), space)


def density_material(density_grid: str = "density", density: float = 1.0, color=(0.5, 0.5, 0.5),
                     name: str = "Principled Volume") -> VolumeMaterial:
    """Principled Volume with its defaults but ``Density`` and ``Color``: what Blender gives a volume
    object that has no material (Cycles renders it with the default volume shader)."""
    return finish(principled_volume({"Density": const(density), "Color": const(*color),
                                     "Density Attribute": density_grid}), name)


__all__ = ["Closure", "VolumeMaterial", "add_shader", "density_material", "emission", "finish", "mix_shader",
           "principled_volume", "volume_absorption", "volume_scatter"]
