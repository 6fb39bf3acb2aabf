"""Blender's lights and world as the material model sees them: plain descriptions, in Cycles' units.

The Blender layer reads ``bpy.types.Light`` objects and the World into :class:`Light` and
:class:`World`; the renderers and the float64 reference evaluate them here, so both agree.  Units and
conventions follow Cycles (``intern/cycles/scene/light.cpp``, ``kernel/light/*.h``):

* a **sun** of Strength S (W/m^2) gives irradiance S from the direction it points away from (its
  object's +Z), whatever the distance; its angle (a soft disc) is not modelled;
* a **point** light of Power P (W) has radiant intensity ``P / (4 pi)`` W/sr, so irradiance
  ``P / (4 pi d^2)``; its radius softens shadows in Cycles and is not modelled;
* a **spot** is the point light inside its cone: ``smoothstep((cos a - cos(size / 2)) /
  ((1 - cos(size / 2)) blend))``, a hard edge at blend 0 (Cycles' ``spot_attenuation``);
* an **area** light of Power P is a Lambertian emitter of radiance ``P / (pi A)``; Volray treats it as a
  point at its centre with intensity ``(P / pi) max(cos a, 0)`` towards its front (the object's -Z),
  right beyond a few sizes from the light, too bright nearer (the whole area is concentrated at its
  centre), and with hard shadows; its spread is not modelled;
* the **world** is uniform radiance ``W = colour * strength`` from the World's Background node (or
  ``World.color``): it lights the volume as an ambient term (below) and is seen behind it.

Colour is Cycles' strength: the light's colour times its energy, linear Rec. 709 RGB.

Single scattering of this light uses the Henyey-Greenstein phase :func:`phase_hg`, with the scattering
angle between the light's travel and the ray's: ``cos = dot(towards the light, ray direction)``, so
``g > 0`` scatters light from behind the volume towards the camera.

**The ambient term.**  The world's in-scattered radiance at a point is ``sigma_s W T_amb``, where
``T_amb`` is the transmittance from the point out of every volume averaged over the directions of
:data:`AMBIENT_DIRECTIONS`.  Against the exact ``sigma_s W (1 / 4 pi) integral p T`` it is biased in two
ways, both stated in the results: the phase function is dropped (exact for an isotropic volume, where
``p = 1 / 4 pi``), and the sphere of directions is sampled by those fixed directions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SettingsError

LIGHT_KINDS = ("SUN", "POINT", "SPOT", "AREA")

#: Directions the ambient occlusion of the world averages over: the 6 faces and the 8 corners of a
#: cube, unit length (14 directions, symmetric, so a volume lit from every side is lit evenly).
AMBIENT_DIRECTIONS = np.array(
    [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    + [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
AMBIENT_DIRECTIONS /= np.linalg.norm(AMBIENT_DIRECTIONS, axis=1, keepdims=True)


def _vec(v, n: int, what: str) -> tuple[float, ...]:
    t = tuple(float(x) for x in v)
    if len(t) != n or not all(math.isfinite(x) for x in t):
        raise SettingsError(f"{what} needs {n} finite numbers; got {v!r}")
    return t


@dataclass(frozen=True)
class Light:
    """One light, in world space.

    Attributes
    ----------
    kind : {"SUN", "POINT", "SPOT", "AREA"}
    strength : tuple of float
        Colour times energy: W/m^2 for a sun, W for the others (Cycles' strength).
    position : tuple of float
        Where a point, spot or area light is (unused by a sun).
    direction : tuple of float
        The direction the light shines along (its object's -Z), unit length.
    spot_size, spot_blend : float
        A spot's full cone angle (radians) and its blend, 0..1.
    size : tuple of float
        An area light's size (only reported: it is treated as a point).
    shadow : bool
        Whether it casts shadows through the volumes (Blender's *Cast Shadow*).
    name : str
    """

    kind: str
    strength: tuple
    position: tuple = (0.0, 0.0, 0.0)
    direction: tuple = (0.0, 0.0, -1.0)
    spot_size: float = math.radians(45.0)
    spot_blend: float = 0.15
    size: tuple = (1.0, 1.0)
    shadow: bool = True
    name: str = "light"

    def __post_init__(self) -> None:
        if self.kind not in LIGHT_KINDS:
            raise SettingsError(f"light '{self.name}': kind {self.kind!r} is not one of {', '.join(LIGHT_KINDS)}")
        object.__setattr__(self, "strength", _vec(self.strength, 3, f"light '{self.name}' strength"))
        object.__setattr__(self, "position", _vec(self.position, 3, f"light '{self.name}' position"))
        d = np.asarray(_vec(self.direction, 3, f"light '{self.name}' direction"))
        norm = float(np.linalg.norm(d))
        if norm == 0.0:
            raise SettingsError(f"light '{self.name}' has no direction (a zero-scale object?)")
        object.__setattr__(self, "direction", tuple(float(x) for x in d / norm))
        if not (0.0 < self.spot_size <= math.pi + 1e-9):
            raise SettingsError(f"spot light '{self.name}': size {self.spot_size} must be in (0, pi]")

    @property
    def dark(self) -> bool:
        return max(self.strength) <= 0.0

    def key(self) -> tuple:
        """Identity for the shadow-volume cache: everything that moves a shadow."""
        return (self.kind, self.position, self.direction, round(self.spot_size, 6), round(self.spot_blend, 6),
                self.shadow)

    def incoming(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What this light sends to world ``points`` ``(N, 3)``, before any shadow.

        Returns ``(irradiance (N, 3), towards the light (N, 3) unit, distance to it (N,))``; a sun's
        distance is ``inf``.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        strength = np.asarray(self.strength)
        shine = np.asarray(self.direction)
        if self.kind == "SUN":
            towards = np.broadcast_to(-shine, p.shape).copy()
            return np.broadcast_to(strength, p.shape).copy(), towards, np.full(len(p), np.inf)
        offset = np.asarray(self.position) - p
        d = np.linalg.norm(offset, axis=1)
        safe = np.where(d > 0, d, 1.0)
        towards = offset / safe[:, None]
        cos_out = -(towards @ shine)  # the angle between the light's axis and the way to the point
        if self.kind in ("POINT", "SPOT"):
            scale = np.full(len(p), 1.0 / (4.0 * math.pi))
            if self.kind == "SPOT":
                scale = scale * spot_factor(cos_out, self.spot_size, self.spot_blend)
        else:  # AREA, as a point: Lambertian intensity (P / pi) cos towards its front
            scale = np.maximum(cos_out, 0.0) / math.pi
        irradiance = strength[None, :] * (scale / np.where(d > 0, d * d, np.inf))[:, None]
        return irradiance, towards, d


def spot_factor(cos_angle, size: float, blend: float) -> np.ndarray:
    """Cycles' spot cone: ``smoothstep((cos a - cos(size / 2)) / ((1 - cos(size / 2)) blend))``."""
    c = np.asarray(cos_angle, dtype=np.float64)
    cos_half = math.cos(0.5 * size)
    if blend <= 0.0:
        return (c > cos_half).astype(np.float64)
    x = np.clip((c - cos_half) / ((1.0 - cos_half) * blend), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class World:
    """The world's uniform radiance (``colour * strength``), whether it lights the volumes
    (``ambient``) and whether it is seen behind them (``background``: off for *Film > Transparent*)."""

    radiance: tuple = (0.0, 0.0, 0.0)
    ambient: bool = True
    background: bool = True
    source: str = "World.color"

    def __post_init__(self) -> None:
        object.__setattr__(self, "radiance", _vec(self.radiance, 3, "the world's colour"))

    @property
    def lights(self) -> bool:
        """Whether the world adds light to the volumes at all."""
        return self.ambient and max(self.radiance) > 0.0


def phase_hg(cos_theta, g: float) -> np.ndarray:
    """Henyey-Greenstein phase, per steradian: ``(1 - g^2) / (4 pi (1 + g^2 - 2 g cos)^1.5)``;
    isotropic ``1 / 4 pi`` for ``|g| < 1e-3``, as Cycles."""
    c = np.asarray(cos_theta, dtype=np.float64)
    if abs(g) < 1e-3:
        return np.full(c.shape, 1.0 / (4.0 * math.pi))
    denom = 1.0 + g * g - 2.0 * g * c
    return (1.0 - g * g) / (4.0 * math.pi * denom * np.sqrt(denom))


@dataclass(frozen=True)
class Lighting:
    """Every light of a frame and the world."""

    lights: tuple = ()
    world: World = World()

    def key(self) -> tuple:
        return tuple(light.key() for light in self.lights), self.world.ambient

    def describe(self) -> dict:
        """JSON-ready, for results: each light and the world, with the approximations that apply."""
        notes = []
        if any(light.kind == "AREA" for light in self.lights):
            notes.append("area lights are points at their centre with a cosine falloff (hard shadows, no spread)")
        if self.world.lights:
            notes.append(f"the world lights the volumes as ambient light occluded along {len(AMBIENT_DIRECTIONS)} "
                         "directions, without the phase function")
        return {"lights": [{"name": light.name, "kind": light.kind, "strength": list(light.strength),
                            "shadow": light.shadow} for light in self.lights],
                "world": {"radiance": list(self.world.radiance), "ambient": self.world.ambient,
                          "background": self.world.background, "source": self.world.source},
                "notes": notes}
