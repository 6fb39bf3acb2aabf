"""Scene and object properties: render settings, per-volume transfer functions, the results table.

All live in datablocks (scene, object), so they are saved in the .blend file and
a reopened file renders and shows its table as before.
"""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core.look import PRESETS
from ..core.render import CHOICES, LAYOUTS

PRESET_ITEMS = [("auto", "Auto", "Pick a preset from the volume's values (CT window for Hounsfield units)")] + [
    (name, name.replace("-", " ").title(), spec["description"]) for name, spec in PRESETS.items()]

#: The transfer-function choices: Auto, every preset, and the panel's colour ramp.
TRANSFER_ITEMS = PRESET_ITEMS + [
    ("RAMP", "Colour Ramp", ("The colour ramp below: position 0..1 spans the volume's value range, or the data "
                             "window when Data Window is on; alpha is the opacity per voxel step"))]

RAMP_SPACE_ITEMS = [
    ("NORMALIZED", "Value Range", "Ramp 0..1 spans the volume's own value range (any unitless data)"),
    ("DATA", "Data Window", ("Ramp 0..1 spans Window Min..Max in data units (Hounsfield units for CT), the "
                             "same for every volume")),
]

#: A volume object's own transfer function, or the scene's.
OBJECT_TRANSFER_ITEMS = [("SCENE", "Scene Default", "Use the scene's transfer function (Volray tab > Transfer Function)")
                         ] + TRANSFER_ITEMS

#: What the render engine runs: AUTO (measures the scene and picks) or one variant.
ENGINE_VARIANT_ITEMS = [("AUTO", "AUTO", "Measure the scene and pick the variant, brick size and layout")] + [
    (v, v, f"Always render with {v}") for v in CHOICES if v != "AUTO"]

LAYOUT_ITEMS = [(name.upper(), name.title(), text) for name, text in zip(LAYOUTS, (
    "The volume's own layout; AUTO measures and picks", "The whole box on the device",
    "The non-constant bricks on the device"))]

TVS_TEST_ITEMS = [
    ("OPACITY", "Opacity", "A sample is transparent when its classified opacity is zero (the model's test)"),
    ("VALUE", "Value", "A sample is transparent when its value is zero: the thesis's literal test"),
]

PROJECTION_ITEMS = [("PERSPECTIVE", "Perspective", "A pinhole camera with the field of view below"),
                    ("ORTHOGRAPHIC", "Orthographic", "Parallel rays framing the volume's bounding sphere")]

EVIC_INTENSITY_ITEMS = [
    ("NORMALIZED", "Normalised", "0..1 over the volume's value range, the values the renderer classifies"),
    ("RAW", "Raw", "The data's own units (the thesis's literal reading; not invariant to an offset)"),
    ("SHIFTED", "Shifted", "Data units shifted so that the minimum is 0"),
]

CAMERA_ITEMS = [
    ("SCENE", "Scene Camera", "Render from the scene's active camera"),
    ("VIEW", "Current View", "Render from the 3D Viewport's current view"),
    ("ORBIT", "Orbit", "Render from an orbit around the volume (azimuth, elevation)"),
]


class VolraySettings(bpy.types.PropertyGroup):
    """What the Volray panel renders and how."""

    transfer: EnumProperty(name="Transfer Function", items=TRANSFER_ITEMS, default="auto",
                           description="Transfer-function preset, or the colour ramp, mapping values to colour "
                                       "and opacity")
    ramp: PointerProperty(type=bpy.types.Texture, name="Colour Ramp",
                          description="Texture whose colour ramp is the transfer function when Transfer Function "
                                      "is Colour Ramp (made by 'Ramp from Preset')")
    width: IntProperty(name="Width", default=256, min=1, max=4096, description="Image width in pixels")
    height: IntProperty(name="Height", default=256, min=1, max=4096, description="Image height in pixels")
    step: FloatProperty(name="Step", default=0.5, min=1 / 64, max=8.0, precision=3,
                        description="Sampling step in voxels of the smallest spacing")
    ert_threshold: FloatProperty(name="ERT Threshold", default=0.98, min=0.0, max=1.0, precision=3,
                                 description="Accumulated opacity at which ERT and FAST stop a ray")
    brick: IntProperty(name="Brick", default=8, min=1, max=256, description="ESS brick edge in voxels")
    camera_source: EnumProperty(name="Camera", items=CAMERA_ITEMS, default="ORBIT",
                                description="Where the view comes from")
    match_scene_aspect: BoolProperty(name="Scene Aspect", default=True,
                                     description="With the scene camera, the height follows the scene's output "
                                                 "aspect ratio, so the image frames what the camera view shows")
    azimuth: FloatProperty(name="Azimuth", default=30.0, description="Orbit azimuth in degrees")
    elevation: FloatProperty(name="Elevation", default=20.0, min=-89.0, max=89.0,
                             description="Orbit elevation in degrees")
    orbit_distance: FloatProperty(name="Distance", default=0.0, min=0.0, soft_max=20.0,
                                  description="Orbit distance in radii of the volume's bounding sphere (0: the "
                                              "distance that just fits it in the view)")
    projection: EnumProperty(name="Projection", items=PROJECTION_ITEMS, default="PERSPECTIVE",
                             description="How the orbit camera projects")
    fov: FloatProperty(name="Field of View", default=30.0, min=1.0, max=170.0,
                       description="The orbit camera's vertical field of view in degrees")
    tvs_test: EnumProperty(name="TVS Test", items=TVS_TEST_ITEMS, default="OPACITY",
                           description="What makes a sample transparent for TVS, RBDV, DELAY and FAST")
    evic_intensities: EnumProperty(name="Intensities", items=EVIC_INTENSITY_ITEMS, default="NORMALIZED",
                                   description="What EVIC takes a voxel's intensity to be")
    evic_absolute: BoolProperty(name="Absolute Differences", default=False,
                                description="Count |difference| above the mean (off: the signed difference, as "
                                            "the thesis writes it)")
    evic_wrap_rows: BoolProperty(name="Wrap Rows", default=True,
                                 description="Pair the last voxel of a row with the first of the next, as the "
                                             "thesis's single loop over the volume does")
    device: StringProperty(name="Device", default="",
                           description="OpenCL device: empty for automatic (GPU if any), 'cpu', 'gpu', 'P:D' "
                                       "or part of the device name")
    sequential: BoolProperty(name="Sequential Baseline", default=True,
                             description="Benchmark also times the one-core baseline for the speedup")
    reference: BoolProperty(name="Float64 Reference", default=False,
                            description="Benchmark also renders the float64 reference and reports the error")
    repeats: IntProperty(name="Repeats", default=3, min=1, max=50, description="Timed runs per measurement")
    evic: FloatProperty(name="EVIC", default=-1.0, description="EVIC of the active volume (-1: not computed)")
    evic_volume: StringProperty(name="EVIC Volume", default="")
    engine_variant: EnumProperty(name="Variant", items=ENGINE_VARIANT_ITEMS, default="AUTO",
                                 description="What the Volray render engine runs for F12, animations and the "
                                             "viewport (several volumes in one image are always marched jointly)")
    layout_choice: EnumProperty(name="Layout", items=LAYOUT_ITEMS, default="AUTO",
                                description="How volumes are held on the device")


def _ramp_span_properties() -> dict:
    """What the ramp's 0..1 spans: the same three settings on the scene and on each volume object."""
    return {
        "ramp_space": EnumProperty(name="Ramp Span", items=RAMP_SPACE_ITEMS, default="NORMALIZED",
                                   description="What the ramp's 0..1 positions stand for"),
        "ramp_window_min": FloatProperty(name="Window Min", default=-1000.0,
                                         description="Data value at ramp position 0 (Data Window)"),
        "ramp_window_max": FloatProperty(name="Window Max", default=3000.0,
                                         description="Data value at ramp position 1 (Data Window)"),
    }


VolraySettings.__annotations__.update(_ramp_span_properties())
for _variant in CHOICES:  # one checkbox per variant (and AUTO); BVR and FAST on by default
    VolraySettings.__annotations__[f"use_{_variant.lower()}"] = BoolProperty(
        name=_variant, default=_variant in ("BVR", "FAST"), description=f"Run the {_variant} variant")


def chosen_variants(settings: VolraySettings) -> list[str]:
    """The variants whose checkboxes are on, in table order."""
    return [v for v in CHOICES if getattr(settings, f"use_{v.lower()}")]


class VolrayRun(bpy.types.PropertyGroup):
    """One row of the results table."""

    volume: StringProperty(name="Volume")
    variant: StringProperty(name="Variant")
    sequential_s: FloatProperty(name="Sequential (s)", default=-1.0)
    parallel_s: FloatProperty(name="Parallel (s)", default=-1.0)
    speedup: FloatProperty(name="Speedup", default=-1.0)
    rmse: FloatProperty(name="RMSE", default=-1.0)
    max_abs_error: FloatProperty(name="Max Error", default=-1.0)
    psnr_db: FloatProperty(name="PSNR (dB)", default=-1.0)
    samples_taken: FloatProperty(name="Samples Taken", default=0.0)  # may exceed 2^31
    samples_shaded: FloatProperty(name="Samples Shaded", default=0.0)
    bricks_skipped: FloatProperty(name="Bricks Skipped", default=0.0)
    rays_terminated: FloatProperty(name="Rays Terminated", default=0.0)
    image: StringProperty(name="Image", description="Name of the image datablock")


class VolrayVolumeRow(bpy.types.PropertyGroup):
    """What the table says of one volume: its EVIC, size and layout."""

    name: StringProperty(name="Volume")
    evic: FloatProperty(name="EVIC", default=-1.0, description="EVIC of the volume (-1: not computed)")
    shape: StringProperty(name="Shape", description="Voxels as x by y by z")
    layout: StringProperty(name="Layout", description="dense (the whole box) or sparse (bricks)")
    transfer: StringProperty(name="Transfer Function")


class VolrayResults(bpy.types.PropertyGroup):
    """The latest results: rows, volumes, devices and settings, as the table shows them."""

    runs: CollectionProperty(type=VolrayRun)
    volumes: CollectionProperty(type=VolrayVolumeRow)
    active: IntProperty(name="Active Row", default=0)
    parallel_device: StringProperty(name="Parallel Device")
    parallel_device_full: StringProperty(name="Parallel Device (full)", description="Name, platform and driver")
    sequential_device: StringProperty(name="Sequential Device")
    settings_text: StringProperty(name="Settings")
    complete: BoolProperty(name="Complete", default=True)
    json: StringProperty(name="JSON", description="The full results object, as the render script writes it")


#: How a volume object is shaded: chosen from its material, or fixed here.
SHADING_ITEMS = [
    ("AUTO", "Automatic", ("The material model when the object's material has a volume shader Volray reads in its "
                          "Volume output, else the transfer function")),
    ("MATERIAL", "Material", "The object's material, lit by the scene's lights and world, as Cycles renders it"),
    ("TRANSFER", "Transfer Function", "A colour and opacity ramp with gradient lighting (the scientific view)"),
]


class VolrayObjectSettings(bpy.types.PropertyGroup):
    """A volume object's shading model and own transfer function (Properties editor > Object Data > Volray)."""

    shading: EnumProperty(name="Shading", items=SHADING_ITEMS, default="AUTO",
                          description="How Volray shades this volume: its material, or a transfer function")
    transfer: EnumProperty(name="Transfer Function", items=OBJECT_TRANSFER_ITEMS, default="SCENE",
                           description="This volume's transfer function: the scene's, a preset, or its own ramp")
    ramp: PointerProperty(type=bpy.types.Texture, name="Colour Ramp",
                          description="Texture whose colour ramp is this volume's transfer function")


VolrayObjectSettings.__annotations__.update(_ramp_span_properties())

CLASSES = (VolraySettings, VolrayRun, VolrayVolumeRow, VolrayResults, VolrayObjectSettings)


def register_properties() -> None:
    bpy.types.Scene.volray = PointerProperty(type=VolraySettings)
    bpy.types.Scene.volray_results = PointerProperty(type=VolrayResults)
    bpy.types.Object.volray = PointerProperty(type=VolrayObjectSettings)


def unregister_properties() -> None:
    del bpy.types.Object.volray
    del bpy.types.Scene.volray_results
    del bpy.types.Scene.volray
