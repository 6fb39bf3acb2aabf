"""Domain errors raised by the bpy-free core.

The Blender layer catches :class:`VolrayError` and turns it into one ``ERROR``
report; the headless scripts print its message on one line and exit non-zero.
Each subclass names what went wrong so a caller can react to the kind.
"""

from __future__ import annotations


class VolrayError(Exception):
    """Base class of every error the core raises on purpose."""


class VolumeError(VolrayError):
    """A volume is malformed: wrong rank, empty, or inconsistent metadata."""


class ReaderError(VolrayError):
    """A file could not be read as a volume (missing, corrupt, unsupported)."""


class SeriesChoiceError(ReaderError):
    """A folder holds several DICOM series and none was chosen (or the choice matches none).

    ``series`` lists them (``list_dicom_series``'s entries: index, uid, number, description, modality,
    slices, rows, columns), so a command line can print one line per series and a panel can offer them.
    """

    def __init__(self, message: str, folder: str, series: list[dict]) -> None:
        super().__init__(message)
        self.folder = folder
        self.series = series


class TransferFunctionError(VolrayError):
    """A transfer function or preset is malformed or unknown."""


class CameraError(VolrayError):
    """Camera parameters cannot define a view (zero direction, bad field of view)."""


class SettingsError(VolrayError):
    """A render setting is out of range (size, step, threshold, brick, variant)."""


class DeviceError(VolrayError):
    """No usable OpenCL platform or device, or the device failed during work."""


class KernelBuildError(DeviceError):
    """An OpenCL program failed to build; the message carries the build log."""
