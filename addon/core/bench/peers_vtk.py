"""Part "vtk": VTK's ``vtkFixedPointVolumeRayCastMapper`` on the same volumes, view and settings.

Runs only in the benchmark environment ``.venv-bench`` (``requirements-bench.txt``):
VTK is no dependency of the extension.  The render window is offscreen
(``SetOffScreenRendering(1)``); the PyPI VTK wheel then opens an EGL context
(Mesa's software driver here, no X server needed), and the fixed-point mapper
itself ray-casts on the CPU with its own threads, space leaping (min/max per
4^3 block) and early termination.  Matched to Volray:

* image size, camera (position, target, up, vertical field of view);
* sample distance ``step * min(spacing)`` in world units, with
  ``AutoAdjustSampleDistances`` off and ``SetImageSampleDistance(1)``;
* the same transfer function's control points, in data units, as a
  ``vtkColorTransferFunction`` and a ``vtkPiecewiseFunction``, with the opacity
  unit distance ``unit_step * min(spacing)`` (Volray's opacity is per unit step);
* Phong shading with ambient 0.3, diffuse 0.7, specular 0.2, power 32, trilinear
  interpolation, and VTK's default headlight.

Only ``Render()`` is timed (median of ``repeats`` after one untimed render,
which builds the mapper's gradient and min/max tables and is reported apart).
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

from ..camera import Camera
from ..settings import RenderSettings
from ..transfer import TransferFunction
from ..volume import Volume


def _image_data(vtk, volume: Volume):
    from vtkmodules.util import numpy_support

    data = volume.data
    if data.dtype == np.int32 and data.min() >= np.iinfo(np.int16).min and data.max() <= np.iinfo(np.int16).max:
        data = data.astype(np.int16)  # what Volray stores too: exact, and a type the mapper handles natively
    image = vtk.vtkImageData()
    nx, ny, nz = volume.shape_xyz
    image.SetDimensions(nx, ny, nz)
    image.SetSpacing(*volume.spacing)
    image.SetOrigin(*volume.origin)
    array = numpy_support.numpy_to_vtk(np.ascontiguousarray(data).reshape(-1), deep=True)
    array.SetName("scalars")
    image.GetPointData().SetScalars(array)
    return image, str(data.dtype)


def _property(vtk, volume: Volume, tf: TransferFunction):
    lo, hi = volume.value_range
    colour, opacity = vtk.vtkColorTransferFunction(), vtk.vtkPiecewiseFunction()
    for value, r, g, b, a in tf.points:
        x = lo + value * (hi - lo) if tf.space == "normalized" else value
        colour.AddRGBPoint(x, r, g, b)
        opacity.AddPoint(x, a)
    prop = vtk.vtkVolumeProperty()
    prop.SetColor(colour)
    prop.SetScalarOpacity(opacity)
    prop.SetScalarOpacityUnitDistance(tf.unit_step * volume.min_spacing)
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOn()
    prop.SetAmbient(0.3)
    prop.SetDiffuse(0.7)
    prop.SetSpecular(0.2)
    prop.SetSpecularPower(32.0)
    return prop


def render_vtk(volume: Volume, tf: TransferFunction, camera: Camera, settings: RenderSettings, repeats: int = 3,
               png: str | None = None) -> dict:
    """Median seconds of ``Render()`` with the fixed-point mapper, and what ran."""
    if not os.environ.get("DISPLAY"):  # no X server: go straight to EGL instead of warning about X first
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import vtk

    image, dtype = _image_data(vtk, volume)
    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputData(image)
    mapper.SetSampleDistance(settings.step * volume.min_spacing)
    mapper.AutoAdjustSampleDistancesOff()
    mapper.SetImageSampleDistance(1.0)
    actor = vtk.vtkVolume()
    actor.SetMapper(mapper)
    actor.SetProperty(_property(vtk, volume, tf))
    renderer = vtk.vtkRenderer()
    renderer.SetBackground(0.0, 0.0, 0.0)
    renderer.AddVolume(actor)
    window = vtk.vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.AddRenderer(renderer)
    window.SetSize(settings.width, settings.height)
    cam = renderer.GetActiveCamera()
    cam.SetPosition(*camera.position)
    cam.SetFocalPoint(*camera.target)
    cam.SetViewUp(*camera.up)
    cam.SetViewAngle(camera.fov_deg)
    renderer.ResetCameraClippingRange()
    t0 = time.perf_counter()
    window.Render()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        window.Render()
        times.append(time.perf_counter() - t0)
    if png:
        grab = vtk.vtkWindowToImageFilter()
        grab.SetInput(window)
        grab.Update()
        writer = vtk.vtkPNGWriter()
        writer.SetFileName(png)
        writer.SetInputConnection(grab.GetOutputPort())
        writer.Write()
    result = {"volume": volume.name, "render_s": statistics.median(times), "render_all_s": times,
              "first_render_s": first, "threads": int(mapper.GetNumberOfThreads()), "dtype_given": dtype,
              "sample_distance": settings.step * volume.min_spacing,
              "opacity_unit_distance": tf.unit_step * volume.min_spacing, "image": [settings.width, settings.height],
              "window": window.GetClassName(), "vtk_version": vtk.vtkVersion.GetVTKVersion(),
              "transfer_function": tf.name, "png": png}
    window.Finalize()
    return result
