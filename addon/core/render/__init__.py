"""Rendering: rays through a volume, on the device and in the float64 reference.

``camera``          cameras and the ray basis both renderers share
``settings``        :class:`RenderSettings` (size, step, ERT threshold, brick, layout) and the variants
``renderer``        :class:`Renderer`: one volume, one variant, on one OpenCL device
``gradients``       the gradient volume shading reads, built on the device
``auto``            AUTO: the variant, brick size and layout chosen from what it measures
``scene``           several volumes in one frame, marched jointly, and their float64 reference
``scene_renderer``  :func:`render_scene`: a scene on the device (the render engine's kernel)
``reference``       the independent float64 renderer every variant is measured against
``pool``            the session's renderers, one per device
``lighting``        Blender's lights and world as the material model sees them, in Cycles' units
``material_scene``  :func:`render_material`: the material model on the device, with shadow volumes
``material_reference``  the float64 reference of the material model
"""

from .camera import Camera, ViewCamera
from .lighting import Light, Lighting, World
from .material_scene import MaterialItem, render_material
from .pool import parallel_renderer, release_all
from .renderer import Renderer
from .scene import SceneItem, similarity_scale
from .scene_renderer import render_scene
from .settings import CHOICES, LAYOUTS, RenderSettings

__all__ = ["CHOICES", "LAYOUTS", "Camera", "Light", "Lighting", "MaterialItem", "RenderSettings", "Renderer",
           "SceneItem", "ViewCamera", "World", "parallel_renderer", "release_all", "render_material", "render_scene",
           "similarity_scale"]
