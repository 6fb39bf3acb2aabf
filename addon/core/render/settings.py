"""Render settings shared by the kernels, the reference renderer and the UI.

All checks live here so a script, an operator and the headless entry point
refuse the same bad values with the same message.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from ..errors import SettingsError

#: The thesis's variants, DELAY (RBDV with iteration delaying, its future work) and FAST
#: (ERT + ESS + RBDV), in table order: one kernel each.
VARIANTS: tuple[str, ...] = ("BVR", "ERT", "ESS", "TVS", "RBDV", "DELAY", "FAST")

#: Picks one of VARIANTS and its brick size from what it measures of the scene (see auto.py).
AUTO = "AUTO"

#: Everything a user may ask for, in table order.
CHOICES: tuple[str, ...] = (*VARIANTS, AUTO)

#: Largest number of samples one ray may take; beyond it the step is too small
#: for the volume and the render is refused before it starts.
MAX_STEPS_LIMIT = 1 << 20

#: Largest image edge in pixels.
MAX_IMAGE_EDGE = 16384

#: Device layouts: the volume's own (AUTO measures and picks), the whole box, or the brick atlas.
LAYOUTS: tuple[str, ...] = ("auto", "dense", "sparse")


@dataclass(frozen=True)
class ShadingSettings:
    """Blinn-Phong headlight constants (see ``docs/model.md``)."""

    ambient: float = 0.3
    diffuse: float = 0.7
    specular: float = 0.2
    shininess: float = 32.0
    gradient_epsilon: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("ambient", "diffuse", "specular", "shininess", "gradient_epsilon"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise SettingsError(f"shading {name} must be a non-negative number; got {value!r}")
        if self.gradient_epsilon == 0:
            raise SettingsError("shading gradient_epsilon must be positive")


@dataclass(frozen=True)
class RenderSettings:
    """What a render needs besides the volume, transfer function and camera.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    step : float
        Sampling step in voxels of the smallest spacing.
    ert_threshold : float
        Accumulated opacity at which ERT and FAST stop a ray (0..1; 1 never stops).
    brick : int
        Edge of the ESS bricks in voxels.
    tvs_test : {"opacity", "value"}
        What TVS and RBDV test: the classified opacity, or the thesis's raw ``sample > 0``.
    shading : ShadingSettings
        Lighting constants.
    max_steps : int
        Upper bound of samples per ray.
    layout : {"auto", "dense", "sparse"}
        How the volume is held on the device: ``"dense"`` the whole box, ``"sparse"`` an atlas
        of its non-constant bricks (``docs/model.md``).  ``"auto"``: a variant renders the
        volume in its own layout (a file's dense array dense, a ``.vdb``'s bricks sparse)
        and AUTO chooses from the measured occupancy.  Converting costs a pass over the data
        once per renderer.
    """

    width: int = 256
    height: int = 256
    step: float = 0.5
    ert_threshold: float = 0.98
    brick: int = 8
    tvs_test: str = "opacity"
    shading: ShadingSettings = ShadingSettings()
    max_steps: int = MAX_STEPS_LIMIT
    layout: str = "auto"

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not (1 <= value <= MAX_IMAGE_EDGE):
                raise SettingsError(f"image {name} must be an integer from 1 to {MAX_IMAGE_EDGE}; got {value!r}")
        if not (isinstance(self.step, (int, float)) and math.isfinite(self.step) and self.step > 0):
            raise SettingsError(f"step must be a positive number of voxels; got {self.step!r}")
        if not (isinstance(self.ert_threshold, (int, float)) and 0.0 <= self.ert_threshold <= 1.0):
            raise SettingsError(f"ERT threshold must lie in 0..1; got {self.ert_threshold!r}")
        if not isinstance(self.brick, int) or isinstance(self.brick, bool) or self.brick < 1:
            raise SettingsError(f"brick size must be a positive integer; got {self.brick!r}")
        if self.tvs_test not in ("opacity", "value"):
            raise SettingsError(f"tvs_test must be 'opacity' or 'value'; got {self.tvs_test!r}")
        if self.layout not in LAYOUTS:
            raise SettingsError(f"layout must be one of {', '.join(LAYOUTS)}; got {self.layout!r}")
        if not isinstance(self.max_steps, int) or not (1 <= self.max_steps <= MAX_STEPS_LIMIT):
            raise SettingsError(f"max_steps must be an integer from 1 to {MAX_STEPS_LIMIT}; got {self.max_steps!r}")

    def with_(self, **changes) -> RenderSettings:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return asdict(self)


def check_variant(name: str) -> str:
    """Upper-case variant name (one of :data:`CHOICES`), or :class:`SettingsError` listing them."""
    upper = str(name).upper()
    if upper not in CHOICES:
        raise SettingsError(f"unknown variant {name!r}; choose from {', '.join(CHOICES)} or 'all'")
    return upper


def parse_variants(spec: str | list[str] | tuple[str, ...]) -> list[str]:
    """Variants from ``'all'``, ``'BVR,ERT'`` or a list, de-duplicated in table order.

    ``all`` means every kernel (:data:`VARIANTS`); AUTO joins only when named.
    """
    parts = [spec] if isinstance(spec, str) else list(spec)
    items = [item for part in parts for item in str(part).replace(",", " ").split()]
    if not items:
        raise SettingsError("no variant given; choose from " + ", ".join(CHOICES) + " or 'all'")
    chosen = set()
    for item in items:
        chosen |= set(VARIANTS) if item.lower() == "all" else {check_variant(item)}
    return [v for v in CHOICES if v in chosen]
