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

:class:`VtkView` sets the scene up once; :mod:`.compare` times its ``Render()``
alternately with Volray's renders in the same process (the first, untimed render
builds the mapper's gradient and min/max tables and is reported apart) and
reads the framebuffer back to compare the two images.
"""

from __future__ import annotations

import os
import time

import numpy as np

from addon.core.look.transfer import TransferFunction
from addon.core.render.camera import Camera
from addon.core.render.settings import RenderSettings
from addon.core.volumes.volume import Volume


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


class VtkView:
    """One volume in an offscreen VTK window with the fixed-point mapper, matched to Volray's view.

    Parameters
    ----------
    volume, tf, camera, settings
        What Volray renders: the same data, transfer function, view, image size and step.
    """

    def __init__(self, volume: Volume, tf: TransferFunction, camera: Camera, settings: RenderSettings) -> None:
        if not os.environ.get("DISPLAY"):  # no X server: go straight to EGL instead of warning about X first
            os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        import vtk

        self._vtk = vtk
        image, self.dtype = _image_data(vtk, volume)
        self.mapper = vtk.vtkFixedPointVolumeRayCastMapper()
        self.mapper.SetInputData(image)
        self.mapper.SetSampleDistance(settings.step * volume.min_spacing)
        self.mapper.AutoAdjustSampleDistancesOff()
        self.mapper.SetImageSampleDistance(1.0)
        actor = vtk.vtkVolume()
        actor.SetMapper(self.mapper)
        actor.SetProperty(_property(vtk, volume, tf))
        renderer = vtk.vtkRenderer()
        renderer.SetBackground(0.0, 0.0, 0.0)
        renderer.AddVolume(actor)
        self.window = vtk.vtkRenderWindow()
        self.window.SetOffScreenRendering(1)
        self.window.AddRenderer(renderer)
        self.window.SetSize(settings.width, settings.height)
        cam = renderer.GetActiveCamera()
        cam.SetPosition(*camera.position)
        cam.SetFocalPoint(*camera.target)
        cam.SetViewUp(*camera.up)
        cam.SetViewAngle(camera.fov_deg)
        renderer.ResetCameraClippingRange()
        self._settings = {"sample_distance": settings.step * volume.min_spacing,
                          "opacity_unit_distance": tf.unit_step * volume.min_spacing,
                          "image": [settings.width, settings.height]}

    def render(self) -> float:
        """Wall seconds of one ``Render()`` (the mapper casts on the CPU inside it, so wall is its time)."""
        t0 = time.perf_counter()
        self.window.Render()
        return time.perf_counter() - t0

    def image(self) -> np.ndarray:
        """The last render's framebuffer: ``(H, W, 3)`` float64 in 0..1, row 0 at the top, over black.

        VTK writes the composited transfer-function colours to the framebuffer
        without a transfer curve (no sRGB framebuffer), so these are the linear
        values, quantised to 8 bits.
        """
        from vtkmodules.util import numpy_support

        grab = self._vtk.vtkWindowToImageFilter()
        grab.SetInput(self.window)
        grab.SetInputBufferTypeToRGB()
        grab.Update()
        data = grab.GetOutput()
        width, height, _ = data.GetDimensions()
        pixels = numpy_support.vtk_to_numpy(data.GetPointData().GetScalars()).reshape(height, width, -1)[..., :3]
        return np.flipud(pixels).astype(np.float64) / 255.0  # OpenGL's row 0 is the bottom one

    def info(self) -> dict:
        """What ran: threads, the data type VTK was given, the window class, VTK's version, the matched settings."""
        return {"threads": int(self.mapper.GetNumberOfThreads()), "dtype_given": self.dtype,
                "window": self.window.GetClassName(), "vtk_version": self._vtk.vtkVersion.GetVTKVersion(),
                **self._settings}

    def close(self) -> None:
        """Release the window's OpenGL context (one per volume otherwise piles up)."""
        self.window.Finalize()
